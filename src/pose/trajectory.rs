//! The kinetic trajectory (paper Section 4.4): P in C over time (equation 27) and the
//! paper's two checks. "A successful surgery will lead to a trajectory that is central
//! symmetric and smooth": symmetry is measured as P's distance from the `Y_C Z_C` plane
//! (its `x`), smoothness as the RMS of P about a local smoothing fit and as the RMS
//! jerk of the smoothed P. The thresholds are the profile's `[trajectory]` section.
//!
//! The smoothing fit is a local cubic least-squares fit (a Savitzky-Golay filter on the
//! actual sample times, so dropped frames are fine) over `smoothing-window-s` seconds:
//! a slow flexion sweep is locally cubic over a second, a knee that catches or
//! judders is not.

// `!(x > 0.0)` on purpose: NaN must fail.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{Matrix4, Vector3, Vector4};

use super::{Error, Result};
use crate::profile::TrajectorySection;

/// One sample of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySample {
    /// time, s (increasing)
    pub time_s: f64,
    /// P in C, mm (`PoseSolution::trajectory_point_c`)
    pub p_c: Vector3<f64>,
}

/// The checks of one trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryReport {
    /// samples analysed
    pub samples: usize,
    /// largest |x| of the smoothed P, mm
    pub symmetry_max_abs_x_mm: f64,
    /// mean x of P (signed: which side it leans to), mm
    pub symmetry_mean_x_mm: f64,
    /// RMS distance of P from its smoothing fit, mm
    pub smoothness_rms_mm: f64,
    /// RMS jerk of the smoothed P, mm/s³
    pub jerk_rms_mm_s3: f64,
    /// passed the symmetry check
    pub symmetric: bool,
    /// passed the smoothness checks
    pub smooth: bool,
    /// why a check failed, one line each
    pub reasons: Vec<String>,
}

impl TrajectoryReport {
    /// Both checks passed.
    #[must_use]
    pub fn ok(&self) -> bool {
        self.symmetric && self.smooth
    }
}

/// The smoothed P and its jerk at each sample, from a cubic fitted over the samples
/// within `window_s` centred on it (shifted inwards at the ends).
fn local_cubic(
    samples: &[TrajectorySample],
    window_s: f64,
) -> Result<Vec<(Vector3<f64>, Vector3<f64>)>> {
    let n = samples.len();
    let (first, last) = (samples[0].time_s, samples[n - 1].time_s);
    let mut out = Vec::with_capacity(n);
    let (mut lo, mut hi) = (0usize, 0usize);
    for s0 in samples {
        let t0 = s0.time_s;
        let start = (t0 - window_s / 2.0)
            .max(first)
            .min((last - window_s).max(first));
        let end = start + window_s;
        while lo < n && samples[lo].time_s < start - 1e-9 {
            lo += 1;
        }
        hi = hi.max(lo);
        while hi < n && samples[hi].time_s <= end + 1e-9 {
            hi += 1;
        }
        let win = &samples[lo..hi];
        if win.len() < 5 {
            return Err(Error::Trajectory {
                reason: format!(
                    "only {} samples within {window_s} s around t = {t0:.3} s, the cubic fit needs 5",
                    win.len()
                ),
            });
        }
        let scale = window_s / 2.0;
        let mut ata = Matrix4::zeros();
        let mut atb = [Vector4::zeros(); 3];
        for s in win {
            let tau = (s.time_s - t0) / scale;
            let row = Vector4::new(1.0, tau, tau * tau, tau * tau * tau);
            ata += row * row.transpose();
            for (b, v) in atb.iter_mut().zip(s.p_c.iter()) {
                *b += row * *v;
            }
        }
        let chol = ata.cholesky().ok_or_else(|| Error::Trajectory {
            reason: format!("samples around t = {t0:.3} s do not determine a cubic"),
        })?;
        let mut smooth = Vector3::zeros();
        let mut jerk = Vector3::zeros();
        for k in 0..3 {
            let c = chol.solve(&atb[k]);
            smooth[k] = c[0];
            jerk[k] = 6.0 * c[3] / scale.powi(3);
        }
        out.push((smooth, jerk));
    }
    Ok(out)
}

/// Analyses a trajectory against the thresholds.
pub fn analyze(
    samples: &[TrajectorySample],
    limits: &TrajectorySection,
) -> Result<TrajectoryReport> {
    let w = limits.smoothing_window_s;
    if !(w.is_finite() && w > 0.0) {
        return Err(Error::Trajectory {
            reason: format!("smoothing-window-s '{w}' must be a positive duration"),
        });
    }
    if samples.len() < 5 {
        return Err(Error::Trajectory {
            reason: format!(
                "{} samples, the smoothing fit needs at least 5",
                samples.len()
            ),
        });
    }
    for (i, s) in samples.iter().enumerate() {
        if !(s.time_s.is_finite() && s.p_c.iter().all(|v| v.is_finite())) {
            return Err(Error::Trajectory {
                reason: format!("sample {i} is not finite ({:?}, {:?})", s.time_s, s.p_c),
            });
        }
        if i > 0 && s.time_s <= samples[i - 1].time_s {
            return Err(Error::Trajectory {
                reason: format!(
                    "sample {i} at t = {} s is not after the previous one",
                    s.time_s
                ),
            });
        }
    }
    let fit = local_cubic(samples, w)?;
    let n = samples.len() as f64;
    let symmetry_max_abs_x_mm = fit.iter().map(|(s, _)| s.x.abs()).fold(0.0, f64::max);
    let symmetry_mean_x_mm = samples.iter().map(|s| s.p_c.x).sum::<f64>() / n;
    let smoothness_rms_mm = (samples
        .iter()
        .zip(&fit)
        .map(|(s, (f, _))| (s.p_c - f).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    let jerk_rms_mm_s3 = (fit.iter().map(|(_, j)| j.norm_squared()).sum::<f64>() / n).sqrt();
    let mut reasons = Vec::new();
    let symmetric = symmetry_max_abs_x_mm <= limits.symmetry_max_mm;
    if !symmetric {
        reasons.push(format!(
            "asymmetric: P leaves the YOZ plane by {symmetry_max_abs_x_mm:.2} mm (limit {:.2} mm)",
            limits.symmetry_max_mm
        ));
    }
    let mut smooth = true;
    if smoothness_rms_mm > limits.smoothness_max_rms_mm {
        smooth = false;
        reasons.push(format!(
            "not smooth: P fluctuates by {smoothness_rms_mm:.3} mm rms about its smoothing fit (limit {:.3} mm)",
            limits.smoothness_max_rms_mm
        ));
    }
    if let Some(max_jerk) = limits.jerk_max_mm_s3 {
        if jerk_rms_mm_s3 > max_jerk {
            smooth = false;
            reasons.push(format!(
                "not smooth: rms jerk {jerk_rms_mm_s3:.1} mm/s³ (limit {max_jerk:.1} mm/s³)"
            ));
        }
    }
    Ok(TrajectoryReport {
        samples: samples.len(),
        symmetry_max_abs_x_mm,
        symmetry_mean_x_mm,
        smoothness_rms_mm,
        jerk_rms_mm_s3,
        symmetric,
        smooth,
        reasons,
    })
}
