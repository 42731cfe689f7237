//! The error summary of a sweep (`summary.csv`): estimate minus setting, per quantity,
//! over the frames taken under a `setting` annotation; frames under `moving` count in
//! none of them.

use crate::stats::ErrorStats;

use crate::protocol::Setting;

use super::{FrameRecord, GroundTruth, PoseOutcome};

/// The quantities of the summary, in the order written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Quantity {
    /// θ, degrees
    Pitch,
    /// ψ, degrees
    Yaw,
    /// φ, degrees (the setting's is 0)
    Roll,
    /// mediolateral translation, mm
    Tx,
    /// anteroposterior translation, mm (the setting's is 0)
    Ty,
    /// height, mm (the setting's is the seated height)
    Tz,
    /// medial compartment force, N
    Medial,
    /// lateral compartment force, N
    Lateral,
    /// medial − lateral, N
    Imbalance,
    /// medial contact area, mm² (`contact.md` §2)
    ContactMedialArea,
    /// medial contact centroid's x, mm
    ContactMedialX,
    /// medial contact centroid's y, mm
    ContactMedialY,
    /// lateral contact area, mm²
    ContactLateralArea,
    /// lateral contact centroid's x, mm
    ContactLateralX,
    /// lateral contact centroid's y, mm
    ContactLateralY,
}

impl Quantity {
    /// All, in order.
    pub const ALL: [Self; QUANTITIES] = [
        Self::Pitch,
        Self::Yaw,
        Self::Roll,
        Self::Tx,
        Self::Ty,
        Self::Tz,
        Self::Medial,
        Self::Lateral,
        Self::Imbalance,
        Self::ContactMedialArea,
        Self::ContactMedialX,
        Self::ContactMedialY,
        Self::ContactLateralArea,
        Self::ContactLateralX,
        Self::ContactLateralY,
    ];

    /// The `quantity` column's word.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Pitch => "pitch",
            Self::Yaw => "yaw",
            Self::Roll => "roll",
            Self::Tx => "tx",
            Self::Ty => "ty",
            Self::Tz => "tz",
            Self::Medial => "medial",
            Self::Lateral => "lateral",
            Self::Imbalance => "imbalance",
            Self::ContactMedialArea => "contact_medial_area",
            Self::ContactMedialX => "contact_medial_x",
            Self::ContactMedialY => "contact_medial_y",
            Self::ContactLateralArea => "contact_lateral_area",
            Self::ContactLateralX => "contact_lateral_x",
            Self::ContactLateralY => "contact_lateral_y",
        }
    }

    /// The `unit` column's word.
    #[must_use]
    pub const fn unit(self) -> &'static str {
        match self {
            Self::Pitch | Self::Yaw | Self::Roll => "deg",
            Self::Tx
            | Self::Ty
            | Self::Tz
            | Self::ContactMedialX
            | Self::ContactMedialY
            | Self::ContactLateralX
            | Self::ContactLateralY => "mm",
            Self::Medial | Self::Lateral | Self::Imbalance => "N",
            Self::ContactMedialArea | Self::ContactLateralArea => "mm2",
        }
    }

    /// Whether it is a force quantity (reported only when settings carry loads).
    #[must_use]
    pub const fn is_force(self) -> bool {
        matches!(self, Self::Medial | Self::Lateral | Self::Imbalance)
    }
}

/// How many quantities the summary has.
pub const QUANTITIES: usize = 15;

/// Running error statistics of a sweep.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct SweepSummary {
    /// per quantity, in [`Quantity::ALL`] order
    pub errors: [ErrorStats; QUANTITIES],
    /// frames under settings without a pose (`no_pose` and `bad_frame`)
    pub no_pose: u64,
    /// frames under settings
    pub frames_under_settings: u64,
    /// frames under `moving`
    pub frames_moving: u64,
    /// whether any setting carried known loads
    pub settings_with_loads: bool,
    /// per pose quantity (θ, ψ, φ, t_x, t_y, t_z): Σ (error / reported σ)² and how
    /// many frames gave a σ, for [`SweepSummary::sigma_calibration`]
    #[serde(skip)]
    pub normalised: [(f64, u64); 6],
}

impl SweepSummary {
    /// The statistics of one quantity.
    #[must_use]
    pub fn get(&self, q: Quantity) -> &ErrorStats {
        &self.errors[q as usize]
    }

    /// How well the reported σ of a pose quantity describe its errors: the RMS over
    /// the frames of (error / reported σ), 1 when calibrated; `None` for a force
    /// quantity or when no frame reported a σ.
    #[must_use]
    pub fn sigma_calibration(&self, q: Quantity) -> Option<f64> {
        let &(sum, n) = self.normalised.get(q as usize)?;
        (n > 0).then(|| (sum / n as f64).sqrt())
    }

    /// Adds one frame (it counts only under a `setting`).
    pub fn on_frame(&mut self, r: &FrameRecord, seated_height_mm: f64) {
        let setting = match &r.truth {
            GroundTruth::Setting(s) => s,
            GroundTruth::Moving(_) => {
                self.frames_moving += 1;
                return;
            }
            GroundTruth::None => return,
        };
        self.frames_under_settings += 1;
        if r.pose().is_none() {
            self.no_pose += 1;
        }
        if setting.medial_n.is_some() || setting.lateral_n.is_some() {
            self.settings_with_loads = true;
        }
        let sigma = match &r.outcome {
            PoseOutcome::Pose(p) => p.sigma,
            _ => None,
        };
        for (q, e) in frame_errors(r, setting, seated_height_mm) {
            self.errors[q as usize].push(e);
            // the pose quantities come first, in the σ's order
            if let Some(sd) = sigma.and_then(|s| s.get(q as usize).copied()) {
                if sd.is_finite() && sd > 0.0 {
                    let slot = &mut self.normalised[q as usize];
                    slot.0 += (e / sd).powi(2);
                    slot.1 += 1;
                }
            }
        }
    }
}

/// The errors (estimate minus setting) one frame under `setting` contributes: the pose
/// quantities when it has a pose, the force quantities when it has samples and the
/// setting carries the loads.
pub(super) fn frame_errors(
    r: &FrameRecord,
    setting: &Setting,
    seated_height_mm: f64,
) -> Vec<(Quantity, f64)> {
    let mut out = Vec::with_capacity(QUANTITIES);
    let mut push = |q: Quantity, est: f64, truth: Option<f64>| {
        if let Some(t) = truth {
            out.push((q, est - t));
        }
    };
    if let PoseOutcome::Pose(p) = &r.outcome {
        push(Quantity::Pitch, p.pitch_deg, setting.pitch_deg);
        push(Quantity::Yaw, p.yaw_deg, setting.yaw_deg);
        push(Quantity::Roll, p.roll_deg, Some(0.0));
        push(Quantity::Tx, p.t_mm[0], setting.tx_mm);
        push(Quantity::Ty, p.t_mm[1], Some(0.0));
        push(Quantity::Tz, p.t_mm[2], Some(seated_height_mm));
        // contact at the pose against contact at the setting's pose: the area
        // always, the centroid where both have one
        if let (Some(est), Some(truth)) = (r.contact.contact, r.contact.truth) {
            let quantities = [
                [
                    Quantity::ContactMedialArea,
                    Quantity::ContactMedialX,
                    Quantity::ContactMedialY,
                ],
                [
                    Quantity::ContactLateralArea,
                    Quantity::ContactLateralX,
                    Quantity::ContactLateralY,
                ],
            ];
            for (k, [area, x, y]) in quantities.into_iter().enumerate() {
                push(area, est[k].area_mm2, Some(truth[k].area_mm2));
                if let (Some(e), Some(t)) = (est[k].centroid_mm, truth[k].centroid_mm) {
                    push(x, e.0, Some(t.0));
                    push(y, e.1, Some(t.1));
                }
            }
        }
    }
    if let Some(f) = &r.forces {
        push(Quantity::Medial, f.medial_n, setting.medial_n);
        push(Quantity::Lateral, f.lateral_n, setting.lateral_n);
        let known = setting.medial_n.zip(setting.lateral_n).map(|(m, l)| m - l);
        push(Quantity::Imbalance, f.imbalance_n(), known);
    }
    out
}
