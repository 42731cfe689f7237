//! The bench rig's seat as measured: where the platform actually holds the
//! component's axis under its settings.
//!
//! A setting fixes `φ = 0`, `t_y = 0` and `t_z` = the seated height
//! (`reference-device.md` §5) — on a perfect rig. A real rig's seat is off the
//! nominal by its assembly (a seat 0.5 mm high, a slide a little tilted), but the
//! same at every setting. So the seat is estimated from the free poses of the
//! frames under settings so far: per quantity, the mean of the samples within
//! three robust σ (1.4826 · MAD) of their median, with the standard error of that
//! mean. Under a setting the bench prior holds `φ`, `t_y`, `t_z` to that estimate,
//! with its standard error and the rig's constancy from setting to setting added
//! in quadrature; before enough frames are in, to the nominal seat within what an
//! unmeasured rig may be off by.
//!
//! Every sample enters rounded as `frames.csv` prints it ([`SeatEstimate::push`]),
//! so an estimate rebuilt from a log (a resumed sweep) is the same as the one that
//! was built live.

use super::PosePrior;
use crate::geometry::{Pose, rotation_from_euler};

/// Frames under settings before the estimate replaces the nominal seat.
pub const MIN_SAMPLES: usize = 6;
/// How far an unmeasured rig's seat may be off the nominal, mm (and degrees of
/// roll): the prior's σ before the estimate takes over.
pub const UNMEASURED_SIGMA: f64 = 0.5;
/// How constant a rig's seat is from setting to setting, mm (and degrees): the
/// machining tolerance of the track, turntable and slide.
pub const RIG_SIGMA: f64 = 0.05;

/// The seat as measured: `φ` (degrees), `t_y` and `t_z` (mm), each with its
/// standard error, over `n` frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seat {
    /// φ, degrees
    pub roll_deg: f64,
    /// `t_y`, mm
    pub ty_mm: f64,
    /// `t_z`, mm
    pub tz_mm: f64,
    /// standard errors of the three, in their units
    pub sigma: [f64; 3],
    /// frames behind the estimate
    pub n: usize,
}

/// The running estimate of the seat.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SeatEstimate {
    samples: [Vec<f64>; 3],
}

/// A number as `frames.csv` prints it (6 decimals).
#[must_use]
pub fn as_logged(x: f64) -> f64 {
    format!("{x:.6}").parse().unwrap_or(x)
}

/// The robust mean of `v` and its standard error.
fn robust_mean(v: &[f64]) -> (f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let median = s[s.len() / 2];
    let mut dev: Vec<f64> = s.iter().map(|x| (x - median).abs()).collect();
    dev.sort_by(f64::total_cmp);
    let spread = (1.4826 * dev[dev.len() / 2]).max(1e-6);
    let kept: Vec<f64> = s
        .iter()
        .copied()
        .filter(|x| (x - median).abs() <= 3.0 * spread)
        .collect();
    let n = kept.len() as f64;
    let mean = kept.iter().sum::<f64>() / n;
    let var = if kept.len() > 1 {
        kept.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        spread * spread
    };
    (mean, (var / n).sqrt())
}

impl SeatEstimate {
    /// Adds one frame's free pose under a setting: `φ` (degrees), `t_y`, `t_z` (mm).
    pub fn push(&mut self, roll_deg: f64, ty_mm: f64, tz_mm: f64) {
        for (s, v) in self.samples.iter_mut().zip([roll_deg, ty_mm, tz_mm]) {
            if v.is_finite() {
                s.push(as_logged(v));
            }
        }
    }

    /// Frames so far.
    #[must_use]
    pub fn len(&self) -> usize {
        self.samples[0].len()
    }

    /// Whether no frame is in yet.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.samples[0].is_empty()
    }

    /// The estimate, once there are [`MIN_SAMPLES`] frames.
    #[must_use]
    pub fn seat(&self) -> Option<Seat> {
        if self.samples.iter().any(|s| s.len() < MIN_SAMPLES) {
            return None;
        }
        let [r, y, z] = [0, 1, 2].map(|k| robust_mean(&self.samples[k]));
        Some(Seat {
            roll_deg: r.0,
            ty_mm: y.0,
            tz_mm: z.0,
            sigma: [r.1, y.1, z.1],
            n: self.len(),
        })
    }

    /// The bench prior under a setting: `φ`, `t_y`, `t_z` at the measured seat
    /// (or the nominal one, `seated_height_mm`, until it is measured); pitch, yaw
    /// and `t_x` free.
    #[must_use]
    pub fn prior(&self, seated_height_mm: f64) -> PosePrior {
        let (roll, ty, tz, sigma) = match self.seat() {
            Some(s) => (
                s.roll_deg,
                s.ty_mm,
                s.tz_mm,
                s.sigma.map(|e| e.hypot(RIG_SIGMA)),
            ),
            None => (0.0, 0.0, seated_height_mm, [UNMEASURED_SIGMA; 3]),
        };
        PosePrior {
            pose: Pose {
                rotation: rotation_from_euler(0.0, 0.0, roll.to_radians()),
                translation: nalgebra::Vector3::new(0.0, ty, tz),
            },
            sigma: [
                f64::INFINITY,
                f64::INFINITY,
                sigma[0],
                f64::INFINITY,
                sigma[1],
                sigma[2],
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_seat_is_the_robust_mean_of_the_frames_so_far() {
        let mut e = SeatEstimate::default();
        assert!(e.seat().is_none());
        let nominal = e.prior(37.0);
        assert!((nominal.pose.translation.z - 37.0).abs() < 1e-12);
        assert!((nominal.sigma[5] - UNMEASURED_SIGMA).abs() < 1e-12);
        for i in 0..20 {
            let wobble = f64::from(i % 5) * 0.01 - 0.02;
            e.push(0.3 + wobble, -0.2 + wobble, 37.5 + wobble);
        }
        // an outlier far off moves nothing
        e.push(5.0, 4.0, 45.0);
        let s = e.seat().unwrap();
        assert!(
            (s.roll_deg - 0.3).abs() < 1e-9
                && (s.ty_mm + 0.2).abs() < 1e-9
                && (s.tz_mm - 37.5).abs() < 1e-9,
            "{s:?}"
        );
        assert_eq!(s.n, 21);
        let p = e.prior(37.0);
        assert!((p.pose.translation.z - 37.5).abs() < 1e-9);
        assert!((p.pose.euler().roll - 0.3).abs() < 1e-9);
        assert!(
            p.sigma[5] >= RIG_SIGMA && p.sigma[5] < 0.06,
            "{:?}",
            p.sigma
        );
        assert!(p.sigma[0].is_infinite() && p.sigma[1].is_infinite() && p.sigma[3].is_infinite());
    }

    #[test]
    fn samples_enter_as_logged() {
        let mut a = SeatEstimate::default();
        let mut b = SeatEstimate::default();
        for i in 0..8 {
            let x = 37.0 + f64::from(i) * 1.234_567_891e-3;
            a.push(0.1, 0.2, x);
            b.push(0.1, 0.2, format!("{x:.6}").parse().unwrap());
        }
        assert_eq!(a, b);
    }
}
