//! The TOML schema of a profile (kebab-case keys, unknown keys refused).

use serde::{Deserialize, Serialize};

/// A device profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Profile {
    /// short name
    pub name: String,
    /// free text
    #[serde(default)]
    pub description: String,
    /// the spacer camera
    pub camera: CameraSection,
    /// the femoral component and its control points
    pub femoral: Femoral,
    /// the six force sensors
    pub force: Force,
    /// the bench test platform
    pub platform: Platform,
    /// the reference sweep grid
    pub sweep: Sweep,
    /// thresholds of the kinetic trajectory verdict (optional section)
    #[serde(default)]
    pub trajectory: TrajectorySection,
    /// the insert's articular surface (optional section: the reference insert)
    #[serde(default)]
    pub insert: InsertSection,
    /// the force–vision cross-check (optional section)
    #[serde(default)]
    pub contact: ContactSection,
    /// the limits of the commissioning certificate (optional section)
    #[serde(default)]
    pub acceptance: AcceptanceSection,
    /// how sections were measured, written by `kneebench calibrate` (optional)
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub provenance: Vec<Provenance>,
}

/// `[[provenance]]`: when, from what data and with what residuals a section of the
/// profile was measured (one entry per section, replaced when it is measured again).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Provenance {
    /// which section: `camera 240x240` (one per resolution) or `force`
    pub section: String,
    /// when, UTC, RFC 3339
    pub made_utc: String,
    /// the command line that made it
    #[serde(default)]
    pub command: String,
    /// the files it was made from
    #[serde(default)]
    pub input: Vec<InputFile>,
    /// its residuals and figures of merit, by name (e.g. `rms-px`, `max-error-n`)
    #[serde(default)]
    pub residuals: std::collections::BTreeMap<String, f64>,
}

/// `[[provenance.input]]`: one input file, identified by its size and CRC-32.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct InputFile {
    /// as given on the command line
    pub path: String,
    /// its size
    pub bytes: u64,
    /// CRC-32 (IEEE) of its bytes, 8 hex digits
    pub crc32: String,
}

/// `[camera]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct CameraSection {
    /// one entry per resolution the device streams
    pub calibration: Vec<Calibration>,
}

/// The lens model a calibration uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraModel {
    /// OpenCV `fisheye`: k1..k4
    KannalaBrandt,
    /// OpenCV `calibrateCamera`: k1, k2, p1, p2, k3
    BrownConrady,
}

/// `[[camera.calibration]]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Calibration {
    /// px
    pub width: u32,
    /// px
    pub height: u32,
    /// `kannala-brandt` or `brown-conrady`
    pub model: CameraModel,
    /// px
    pub fx: f64,
    /// px
    pub fy: f64,
    /// px, full frame
    pub cx: f64,
    /// px, full frame
    pub cy: f64,
    /// first coefficient of either model
    pub k1: f64,
    /// second coefficient of either model
    pub k2: f64,
    /// third radial coefficient of either model
    pub k3: f64,
    /// Kannala-Brandt only
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k4: Option<f64>,
    /// Brown-Conrady only
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p1: Option<f64>,
    /// Brown-Conrady only
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p2: Option<f64>,
}

/// `[femoral]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Femoral {
    /// radius of the condylar cylinder about `X_F`, mm
    pub condyle_radius_mm: f64,
    /// the condyles span `inner ≤ |x| ≤ outer`, mm
    pub condyle_inner_x_mm: f64,
    /// see `condyle_inner_x_mm`
    pub condyle_outer_x_mm: f64,
    /// the kinetic trajectory point P in F, mm
    pub trajectory_point_mm: [f64; 3],
    /// the control-point pairs
    pub pair: Vec<Pair>,
}

/// A printed marker's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MarkerShape {
    /// equilateral, apex towards increasing α; size is the side
    Triangle,
    /// size is the diameter
    Round,
    /// sides along x and along the arc; size is the side
    Square,
}

/// `[[femoral.pair]]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Pair {
    /// 1–5
    pub number: u8,
    /// arc angle α of the pair, degrees
    pub alpha_deg: f64,
    /// `iL` at `x = −x_mm`, `iR` at `+x_mm`
    pub x_mm: f64,
    /// `triangle`, `round` or `square`
    pub marker: MarkerShape,
    /// measured along the surface, mm
    pub size_mm: f64,
}

/// Which side of the spacer is medial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MedialSide {
    /// channels with x < 0 are medial (the reference device)
    XNegative,
    /// channels with x > 0 are medial
    XPositive,
}

/// `[force]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Force {
    /// each sensor's range, N (from 0)
    pub range_n: f64,
    /// ADC sample rate, Hz
    pub sample_rate_hz: f64,
    /// `x-negative` or `x-positive`
    pub medial_side: MedialSide,
    /// exactly six channels, in channel order
    pub channel: Vec<Channel>,
}

/// `[[force.channel]]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Channel {
    /// position on the spacer, mm in C
    pub x_mm: f64,
    /// position on the spacer, mm in C
    pub y_mm: f64,
    /// zero-load ADC code
    pub offset: f64,
    /// newtons per code
    pub gain_n_per_code: f64,
}

/// `[platform]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Platform {
    /// `t_z` of every setting: the condyles seated on the spacer, mm
    pub seated_height_mm: f64,
}

/// An inclusive range of grid values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct GridRange {
    /// first value
    pub from: f64,
    /// last value (included when on the grid)
    pub to: f64,
    /// spacing, > 0
    pub step: f64,
}

impl GridRange {
    /// The values from `from` to `to` inclusive.
    #[must_use]
    pub fn values(&self) -> Vec<f64> {
        if !(self.step > 0.0) || self.from > self.to {
            return Vec::new();
        }
        let n = ((self.to - self.from) / self.step + 1e-9).floor() as usize + 1;
        (0..n.min(100_000))
            .map(|i| self.from + self.step * i as f64)
            .collect()
    }
}

/// `[sweep]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Sweep {
    /// pitch θ, degrees
    pub pitch_deg: GridRange,
    /// yaw ψ, degrees
    pub yaw_deg: GridRange,
    /// mediolateral translation, mm
    pub tx_mm: GridRange,
}

/// `[trajectory]`: thresholds of the kinetic trajectory checks (paper Section 4.4); every
/// key is optional.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct TrajectorySection {
    /// symmetry: largest |x| of the smoothed P allowed (distance from the YOZ plane), mm
    pub symmetry_max_mm: f64,
    /// smoothness: largest RMS of P about its local smoothing fit allowed, mm
    pub smoothness_max_rms_mm: f64,
    /// duration of the local smoothing fit, s (at least 5 samples)
    pub smoothing_window_s: f64,
    /// smoothness: largest RMS jerk of the smoothed P allowed, mm/s³ (no check if absent)
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jerk_max_mm_s3: Option<f64>,
}

impl Default for TrajectorySection {
    fn default() -> Self {
        Self {
            symmetry_max_mm: 2.0,
            smoothness_max_rms_mm: 0.5,
            smoothing_window_s: 1.0,
            jerk_max_mm_s3: None,
        }
    }
}

/// `[insert]`: the insert's articular surface, fixed in C (`contact.md` §1). Two
/// compartments mirrored about `x = 0`; over each footprint
/// `inner ≤ |x| ≤ outer`, `|y| ≤ half-depth` the surface is
/// `z = height + (R_s − √(R_s² − y²)) − (R_c − √(R_c² − (|x| − crown_x)²))`.
/// Every key is optional; the defaults are the reference insert's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct InsertSection {
    /// `z` of the surface on the crown line at `y = 0`, mm
    pub height_mm: f64,
    /// `R_s`, the sagittal dish's radius, mm
    pub sagittal_radius_mm: f64,
    /// `R_c`, the crown's radius across the compartment, mm
    pub crown_radius_mm: f64,
    /// `|x|` of the crown line (the surface's highest line), mm
    pub crown_x_mm: f64,
    /// each compartment's footprint spans `inner ≤ |x| ≤ outer`, mm
    pub footprint_x_mm: [f64; 2],
    /// and `|y| ≤` this, mm
    pub footprint_half_depth_mm: f64,
}

impl Default for InsertSection {
    fn default() -> Self {
        Self {
            height_mm: 17.0,
            sagittal_radius_mm: 40.0,
            crown_radius_mm: 60.0,
            crown_x_mm: 19.0,
            footprint_x_mm: [4.0, 34.0],
            footprint_half_depth_mm: 14.0,
        }
    }
}

/// `[contact]`: the force–vision cross-check (`contact.md` §3); optional.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct ContactSection {
    /// largest distance between a compartment's centre of pressure and its contact
    /// centroid the cross-check calls `ok`, mm
    pub cross_check_limit_mm: f64,
}

impl Default for ContactSection {
    fn default() -> Self {
        Self {
            cross_check_limit_mm: 3.0,
        }
    }
}

/// `[acceptance]`: the limits `kneebench certificate` judges a commissioning sweep
/// against, one PASS / FAIL per line; every key is optional. The pose limits apply
/// to the errors after registration (the rig's scale zero offsets removed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct AcceptanceSection {
    /// largest |pitch error| (Table 2's max), degrees
    pub pitch_max_abs_deg: f64,
    /// largest RMS pitch error (Table 1), degrees
    pub pitch_rms_deg: f64,
    /// largest |yaw error|, degrees
    pub yaw_max_abs_deg: f64,
    /// largest RMS yaw error, degrees
    pub yaw_rms_deg: f64,
    /// largest |mediolateral translation error|, mm
    pub tx_max_abs_mm: f64,
    /// largest RMS mediolateral translation error, mm
    pub tx_rms_mm: f64,
    /// fewest frames under settings with a pose, percent
    pub posed_min_percent: f64,
    /// largest |offset| of the rig's angles (roll, pitch0, yaw0), degrees
    pub rig_max_deg: f64,
    /// largest |offset| of the rig's lengths (t_y, t_z off the seat, tx0), mm
    pub rig_max_mm: f64,
    /// largest |bias| of a compartment force against its load cell, N
    pub force_bias_max_n: f64,
    /// largest |limit of agreement| of a compartment force, N
    pub force_loa_max_n: f64,
    /// fewest cross-checks of force against contact called `ok`, percent of those
    /// decided
    pub contact_ok_min_percent: f64,
}

impl Default for AcceptanceSection {
    fn default() -> Self {
        Self {
            pitch_max_abs_deg: 0.5,
            pitch_rms_deg: 0.25,
            yaw_max_abs_deg: 0.5,
            yaw_rms_deg: 0.25,
            tx_max_abs_mm: 0.25,
            tx_rms_mm: 0.1,
            posed_min_percent: 99.0,
            rig_max_deg: 1.0,
            rig_max_mm: 1.0,
            force_bias_max_n: 1.0,
            force_loa_max_n: 2.0,
            contact_ok_min_percent: 95.0,
        }
    }
}
