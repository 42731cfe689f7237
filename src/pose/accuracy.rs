//! The accuracy harness: solutions under known platform settings to the error
//! statistics of `reference-device.md` §6 (error = estimate − setting), printed in the
//! paper's Table 2 format plus RMS and worst (the fluoroscopy paper's Table 1).

use std::fmt::Write as _;

use super::{ImagePoint, Method, PoseInput, PosePrior, PoseSolution, Result, solve};
use crate::camera::Camera;
use crate::profile::Profile;
use crate::stats::Summary;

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

/// Errors of a set of frames.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AccuracyReport {
    /// θ, degrees
    pub pitch: Summary,
    /// ψ, degrees
    pub yaw: Summary,
    /// φ, degrees
    pub roll: Summary,
    /// `t_x`, mm
    pub tx: Summary,
    /// `t_y`, mm
    pub ty: Summary,
    /// `t_z`, mm
    pub tz: Summary,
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
        [0, 1, 2, 3, 4, 5].map(|k| Summary::of(&e[k]));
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
                q.n,
                q.max_abs,
                q.mean_abs,
                q.mean,
                q.std.unwrap_or(0.0),
                q.rms,
                q.worst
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
