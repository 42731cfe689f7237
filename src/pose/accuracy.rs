//! The accuracy harness: solutions under known platform settings to the error
//! statistics of `reference-device.md` §6 (error = estimate − setting), printed in the
//! paper's Table 2 format plus RMS and worst (the fluoroscopy paper's Table 1).

use std::fmt::Write as _;

use super::{ImagePoint, Method, PoseInput, PosePrior, PoseSolution, Result, solve};
use crate::camera::Camera;
use crate::profile::Profile;

/// A platform setting `(θ, ψ, t_x)`: `φ = 0`, `t_y = 0`, `t_z` = the seated height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettingPose {
    /// degrees
    pub pitch_deg: f64,
    /// degrees
    pub yaw_deg: f64,
    /// mm
    pub tx_mm: f64,
}

/// The statistics of one quantity's errors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QuantityStats {
    /// frames
    pub n: usize,
    /// largest |error|
    pub max_abs: f64,
    /// mean |error|
    pub mean_abs: f64,
    /// mean error
    pub mean: f64,
    /// sample standard deviation (n − 1)
    pub std: f64,
    /// root mean square
    pub rms: f64,
    /// the signed error of largest magnitude
    pub worst: f64,
}

impl QuantityStats {
    /// Statistics of a list of errors (the one implementation is
    /// [`crate::stats::ErrorStats`]; this is its fixed-size form for the tables).
    #[must_use]
    pub fn of(errors: &[f64]) -> Self {
        let mut acc = crate::stats::ErrorStats::default();
        for &e in errors {
            acc.push(e);
        }
        acc.summary().map_or_else(Self::default, |s| Self {
            n: s.n as usize,
            max_abs: s.max_abs,
            mean_abs: s.mean_abs,
            mean: s.mean,
            std: s.std.unwrap_or(0.0),
            rms: s.rms,
            worst: s.worst,
        })
    }
}

/// Errors of a set of frames.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AccuracyReport {
    /// θ, degrees
    pub pitch: QuantityStats,
    /// ψ, degrees
    pub yaw: QuantityStats,
    /// φ, degrees
    pub roll: QuantityStats,
    /// `t_x`, mm
    pub tx: QuantityStats,
    /// `t_y`, mm
    pub ty: QuantityStats,
    /// `t_z`, mm
    pub tz: QuantityStats,
    /// frames without a pose
    pub no_pose: usize,
    /// frames flagged ambiguous
    pub ambiguous: usize,
}

/// Statistics from solutions already computed (`Err` counts as no pose).
#[must_use]
pub fn report<'a>(
    frames: impl IntoIterator<Item = (SettingPose, &'a Result<PoseSolution>)>,
    seated_height_mm: f64,
) -> AccuracyReport {
    let mut e: [Vec<f64>; 6] = Default::default();
    let mut out = AccuracyReport::default();
    for (s, r) in frames {
        match r {
            Ok(sol) => {
                let t = sol.pose.translation;
                for (k, v) in [
                    sol.euler.pitch - s.pitch_deg,
                    sol.euler.yaw - s.yaw_deg,
                    sol.euler.roll,
                    t.x - s.tx_mm,
                    t.y,
                    t.z - seated_height_mm,
                ]
                .into_iter()
                .enumerate()
                {
                    e[k].push(v);
                }
                out.ambiguous += usize::from(sol.ambiguity_flag);
            }
            Err(_) => out.no_pose += 1,
        }
    }
    [out.pitch, out.yaw, out.roll, out.tx, out.ty, out.tz] =
        [0, 1, 2, 3, 4, 5].map(|k| QuantityStats::of(&e[k]));
    out
}

/// Solves every frame `(setting, detected points)` with `method` (and the optional
/// constraint, e.g. [`PosePrior::bench_platform`]) and reports the errors.
#[must_use]
pub fn evaluate(
    frames: &[(SettingPose, Vec<ImagePoint>)],
    camera: &Camera,
    profile: &Profile,
    method: Method,
    constraint: Option<&PosePrior>,
) -> AccuracyReport {
    let solutions: Vec<(SettingPose, Result<PoseSolution>)> = frames
        .iter()
        .map(|(s, pts)| {
            (
                *s,
                solve(&PoseInput {
                    points: pts,
                    camera,
                    profile,
                    method,
                    prior: None,
                    constraint,
                }),
            )
        })
        .collect();
    report(
        solutions.iter().map(|(s, r)| (*s, r)),
        profile.platform.seated_height_mm,
    )
}

impl AccuracyReport {
    /// The paper's Table 2 columns (max |e|, mean |e|, mean, std) plus RMS and worst, for
    /// pitch, yaw and mediolateral translation, as a Markdown table.
    #[must_use]
    pub fn table(&self, title: &str) -> String {
        let mut s = format!(
            "{title}\n\n| quantity | n | max abs | mean abs | mean | std | rms | worst |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n"
        );
        for (name, q) in [
            ("pitch (deg)", &self.pitch),
            ("yaw (deg)", &self.yaw),
            ("tx (mm)", &self.tx),
        ] {
            let _ = writeln!(
                s,
                "| {name} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
                q.n, q.max_abs, q.mean_abs, q.mean, q.std, q.rms, q.worst
            );
        }
        let _ = writeln!(
            s,
            "\nno pose: {}, ambiguous: {}",
            self.no_pose, self.ambiguous
        );
        s
    }
}
