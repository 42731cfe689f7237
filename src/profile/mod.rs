//! Device profiles: TOML files describing one sensing spacer (camera, femoral
//! component, control points, force channels) and its test platform.
//!
//! `profiles/reference.toml` holds exactly the numbers of `reference-device.md`.
//! A profile is found by path or by name under `profiles/` ([`Profile::find`]).
//! Unknown keys are errors (`deny_unknown_fields`), and every error names the file,
//! the line and column or key, and what is allowed.

mod schema;

pub use schema::*;

use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use crate::camera::{Camera, Distortion};

/// The commented template printed by `kneebench profile template`.
pub const TEMPLATE: &str = include_str!("template.toml");
/// The reference device's profile, built in so `reference` is always found.
pub const REFERENCE: &str = include_str!("../../profiles/reference.toml");

/// Why a profile could not be used.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be read.
    #[error("profile {path:?}: {source}")]
    Io {
        /// the file
        path: PathBuf,
        /// what the OS said
        source: std::io::Error,
    },
    /// The TOML did not parse or did not match the schema.
    #[error("profile {path:?}, line {line}, column {column}: {message}")]
    Parse {
        /// the file
        path: PathBuf,
        /// 1-based line
        line: usize,
        /// 1-based column
        column: usize,
        /// what was wrong, with the allowed keys or values
        message: String,
    },
    /// The values parse but are not a usable device.
    #[error("profile {path:?}, key `{key}`: {message}")]
    Invalid {
        /// the file
        path: PathBuf,
        /// the offending key
        key: String,
        /// what was wrong and what is allowed
        message: String,
    },
    /// No file of that name was found.
    #[error("profile {name:?} not found (looked in {searched})")]
    NotFound {
        /// the name asked for
        name: String,
        /// the places looked in
        searched: String,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// One of the ten control points, e.g. `3L`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ControlPointId {
    /// pair number, 1–5
    pub pair: u8,
    /// `false` = L (x < 0), `true` = R (x > 0)
    pub right: bool,
}

impl std::fmt::Display for ControlPointId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}{}", self.pair, if self.right { 'R' } else { 'L' })
    }
}

/// A control point of the femoral component, in F.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlPoint {
    /// its name
    pub id: ControlPointId,
    /// centre of its marker in F, mm
    pub position_f: Vector3<f64>,
    /// arc angle α, radians
    pub alpha: f64,
    /// marker shape
    pub marker: MarkerShape,
    /// marker size along the surface, mm (side, or diameter for round)
    pub size_mm: f64,
}

/// Where a profile was found and its text.
#[derive(Debug, Clone)]
pub struct ProfileSource {
    /// the file, or `<built-in reference.toml>`
    pub path: PathBuf,
    /// the file's text
    pub text: String,
}

impl Profile {
    /// Parses profile text; `path` is only used in messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let profile: Self = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_column(text, s.start));
            Error::Parse {
                path: path.to_owned(),
                line,
                column,
                message: e.message().trim().replace('\n', " "),
            }
        })?;
        profile
            .validate()
            .map_err(|(key, message)| Error::Invalid {
                path: path.to_owned(),
                key,
                message,
            })?;
        Ok(profile)
    }

    /// Reads and checks a profile file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Finds a profile by path, or by name under `profiles/` (in the working directory,
    /// in `$KNEEBENCH_PROFILES`, next to the executable, in the source tree); the
    /// `reference` profile is also built in.
    pub fn find(name_or_path: &str) -> Result<Self> {
        Self::find_with_source(name_or_path).map(|(p, _)| p)
    }

    /// [`Profile::find`], with where the profile was found and its text as read
    /// (what a run's provenance hashes).
    pub fn find_with_source(name_or_path: &str) -> Result<(Self, ProfileSource)> {
        let (path, text) = Self::locate(name_or_path)?;
        let profile = Self::from_toml(&text, &path)?;
        Ok((profile, ProfileSource { path, text }))
    }

    fn locate(name_or_path: &str) -> Result<(PathBuf, String)> {
        let read = |path: &Path| {
            std::fs::read_to_string(path)
                .map(|text| (path.to_owned(), text))
                .map_err(|source| Error::Io {
                    path: path.to_owned(),
                    source,
                })
        };
        let as_path = Path::new(name_or_path);
        let looks_like_path =
            name_or_path.contains(['/', '\\']) || as_path.extension().is_some_and(|e| e == "toml");
        if looks_like_path || as_path.is_file() {
            return read(as_path);
        }
        let file = format!("{name_or_path}.toml");
        let mut dirs: Vec<PathBuf> = vec![PathBuf::from("profiles")];
        if let Some(d) = std::env::var_os("KNEEBENCH_PROFILES") {
            dirs.push(PathBuf::from(d));
        }
        if let Some(exe_dir) = std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(Path::to_owned))
        {
            dirs.push(exe_dir.join("profiles"));
        }
        dirs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles"));
        for d in &dirs {
            let p = d.join(&file);
            if p.is_file() {
                return read(&p);
            }
        }
        if name_or_path == "reference" {
            return Ok((
                PathBuf::from("<built-in reference.toml>"),
                REFERENCE.to_owned(),
            ));
        }
        Err(Error::NotFound {
            name: name_or_path.to_owned(),
            searched: dirs
                .iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
        })
    }

    /// The built-in reference profile.
    #[must_use]
    pub fn reference() -> Self {
        Self::from_toml(REFERENCE, Path::new("<built-in reference.toml>"))
            .expect("the built-in reference profile is valid (tested)")
    }

    /// The camera calibrated for a resolution, if the profile has one.
    #[must_use]
    pub fn camera(&self, width: u32, height: u32) -> Option<Camera> {
        self.camera
            .calibration
            .iter()
            .find(|c| c.width == width && c.height == height)
            .map(|c| Camera {
                width: c.width,
                height: c.height,
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                distortion: match c.model {
                    CameraModel::KannalaBrandt => {
                        Distortion::KannalaBrandt([c.k1, c.k2, c.k3, c.k4.unwrap_or(0.0)])
                    }
                    CameraModel::BrownConrady => Distortion::BrownConrady {
                        k1: c.k1,
                        k2: c.k2,
                        p1: c.p1.unwrap_or(0.0),
                        p2: c.p2.unwrap_or(0.0),
                        k3: c.k3,
                    },
                },
            })
    }

    /// The ten control points in F: `iL` at `x = −x_mm`, `iR` at `+x_mm`, at
    /// `(x, R sin α, −R cos α)` on the condylar cylinder.
    #[must_use]
    pub fn control_points(&self) -> Vec<ControlPoint> {
        let r = self.femoral.condyle_radius_mm;
        let mut out = Vec::with_capacity(self.femoral.pair.len() * 2);
        for p in &self.femoral.pair {
            let alpha = p.alpha_deg.to_radians();
            for right in [false, true] {
                let x = if right { p.x_mm } else { -p.x_mm };
                out.push(ControlPoint {
                    id: ControlPointId {
                        pair: p.number,
                        right,
                    },
                    position_f: Vector3::new(x, r * alpha.sin(), -r * alpha.cos()),
                    alpha,
                    marker: p.marker,
                    size_mm: p.size_mm,
                });
            }
        }
        out
    }

    /// Force of channel `i` from an ADC code: `F = gain · (code − offset)` (spec §4).
    #[must_use]
    pub fn force_n(&self, channel: usize, code: f64) -> f64 {
        let c = &self.force.channel[channel];
        c.gain_n_per_code * (code - c.offset)
    }

    /// Whether channel `i` is under the medial compartment.
    #[must_use]
    pub fn is_medial(&self, channel: usize) -> bool {
        let x = self.force.channel[channel].x_mm;
        match self.force.medial_side {
            MedialSide::XNegative => x < 0.0,
            MedialSide::XPositive => x > 0.0,
        }
    }

    /// The trajectory point P in F, mm.
    #[must_use]
    pub fn trajectory_point(&self) -> Vector3<f64> {
        Vector3::from(self.femoral.trajectory_point_mm)
    }

    /// The settings of the profile's sweep grid, pitch-major.
    #[must_use]
    pub fn sweep_grid(&self) -> Vec<(f64, f64, f64)> {
        let mut out = Vec::new();
        for p in self.sweep.pitch_deg.values() {
            for y in self.sweep.yaw_deg.values() {
                for t in self.sweep.tx_mm.values() {
                    out.push((p, y, t));
                }
            }
        }
        out
    }

    fn validate(&self) -> std::result::Result<(), (String, String)> {
        let bad = |k: &str, m: String| Err((k.to_owned(), m));
        if self.camera.calibration.is_empty() {
            return bad("camera.calibration", "needs at least one resolution".into());
        }
        for (i, c) in self.camera.calibration.iter().enumerate() {
            let key = |f: &str| format!("camera.calibration[{i}].{f}");
            if c.width == 0 || c.height == 0 || c.width > 4096 || c.height > 4096 {
                return bad(
                    &key("width"),
                    format!("{}x{} is not an image size (1 to 4096)", c.width, c.height),
                );
            }
            for (name, v) in [("fx", c.fx), ("fy", c.fy)] {
                if !(v.is_finite() && v > 0.0) {
                    return bad(
                        &key(name),
                        format!("'{v}' must be a positive focal length in px"),
                    );
                }
            }
            match c.model {
                CameraModel::KannalaBrandt if c.p1.is_some() || c.p2.is_some() => {
                    return bad(&key("p1"), "kannala-brandt takes k1..k4, not p1/p2".into());
                }
                CameraModel::BrownConrady if c.k4.is_some() => {
                    return bad(
                        &key("k4"),
                        "brown-conrady takes k1, k2, p1, p2, k3, not k4".into(),
                    );
                }
                _ => {}
            }
            if self.camera.calibration[..i]
                .iter()
                .any(|o| o.width == c.width && o.height == c.height)
            {
                return bad(
                    &key("width"),
                    format!("resolution {}x{} is calibrated twice", c.width, c.height),
                );
            }
        }
        let f = &self.femoral;
        if !(f.condyle_radius_mm > 0.0) {
            return bad(
                "femoral.condyle-radius-mm",
                format!("'{}' must be positive", f.condyle_radius_mm),
            );
        }
        if !(0.0 <= f.condyle_inner_x_mm && f.condyle_inner_x_mm < f.condyle_outer_x_mm) {
            return bad(
                "femoral.condyle-inner-x-mm",
                "needs 0 ≤ inner < outer".into(),
            );
        }
        for (i, p) in f.pair.iter().enumerate() {
            if f.pair[..i].iter().any(|o| o.number == p.number) {
                return bad(
                    &format!("femoral.pair[{i}].number"),
                    format!("pair {} appears twice", p.number),
                );
            }
            if !(p.size_mm > 0.0) {
                return bad(
                    &format!("femoral.pair[{i}].size-mm"),
                    format!("'{}' must be positive", p.size_mm),
                );
            }
        }
        if f.pair.len() < 2 {
            return bad(
                "femoral.pair",
                "needs at least two control-point pairs".into(),
            );
        }
        if self.force.channel.len() != 6 {
            return bad(
                "force.channel",
                format!(
                    "needs exactly 6 channels, found {}",
                    self.force.channel.len()
                ),
            );
        }
        for (i, c) in self.force.channel.iter().enumerate() {
            if !(c.gain_n_per_code.is_finite() && c.gain_n_per_code != 0.0) {
                return bad(
                    &format!("force.channel[{i}].gain-n-per-code"),
                    format!("'{}' must be non-zero", c.gain_n_per_code),
                );
            }
        }
        for (k, r) in [
            ("sweep.pitch-deg", &self.sweep.pitch_deg),
            ("sweep.yaw-deg", &self.sweep.yaw_deg),
            ("sweep.tx-mm", &self.sweep.tx_mm),
        ] {
            if !(r.step > 0.0 && r.from <= r.to && r.values().len() <= 10_000) {
                return bad(
                    k,
                    format!(
                        "from {} to {} step {}: needs step > 0 and from ≤ to",
                        r.from, r.to, r.step
                    ),
                );
            }
        }
        let a = &self.acceptance;
        for (k, v) in [
            ("acceptance.pitch-max-abs-deg", a.pitch_max_abs_deg),
            ("acceptance.pitch-rms-deg", a.pitch_rms_deg),
            ("acceptance.yaw-max-abs-deg", a.yaw_max_abs_deg),
            ("acceptance.yaw-rms-deg", a.yaw_rms_deg),
            ("acceptance.tx-max-abs-mm", a.tx_max_abs_mm),
            ("acceptance.tx-rms-mm", a.tx_rms_mm),
            ("acceptance.rig-max-deg", a.rig_max_deg),
            ("acceptance.rig-max-mm", a.rig_max_mm),
            ("acceptance.force-bias-max-n", a.force_bias_max_n),
            ("acceptance.force-loa-max-n", a.force_loa_max_n),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(k, format!("'{v}' must be a positive limit"));
            }
        }
        for (k, v) in [
            ("acceptance.posed-min-percent", a.posed_min_percent),
            (
                "acceptance.contact-ok-min-percent",
                a.contact_ok_min_percent,
            ),
        ] {
            if !(0.0..=100.0).contains(&v) {
                return bad(k, format!("'{v}' must be a percentage, 0 to 100"));
            }
        }
        // the insert surface and the cross-check limit (contact.md §1, §3)
        if let Err(e) = crate::contact::ContactModel::new(self) {
            return bad(e.key(), e.reason().to_owned());
        }
        Ok(())
    }
}

fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

#[cfg(test)]
mod tests;
