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
//!
//! [`RigEstimate`] registers the whole rig: the seat as above, and the zero offsets
//! of the platform's pitch, yaw and translation scales (`pitch0`, `yaw0`, `tx0`),
//! each the same robust mean of measured − set over the frames of every setting
//! (one fit over all settings at once: a setting whose frames are off, or a frame
//! off within a setting, falls outside the three robust σ and counts in nothing).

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
    samples: Samples3,
}

/// Samples of three quantities, each with its own count (a non-finite value is
/// left out of its quantity only).
#[derive(Debug, Clone, Default, PartialEq)]
struct Samples3([Vec<f64>; 3]);

impl Samples3 {
    fn push(&mut self, values: [f64; 3]) {
        for (s, v) in self.0.iter_mut().zip(values) {
            if v.is_finite() {
                s.push(as_logged(v));
            }
        }
    }

    /// Per quantity: the robust mean and its standard error once there are
    /// [`MIN_SAMPLES`], and the samples.
    fn estimates(&self) -> [(Option<(f64, f64)>, usize); 3] {
        [0, 1, 2].map(|k| {
            let v = &self.0[k];
            ((v.len() >= MIN_SAMPLES).then(|| robust_mean(v)), v.len())
        })
    }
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
        self.samples.push([roll_deg, ty_mm, tz_mm]);
    }

    /// Frames so far.
    #[must_use]
    pub fn len(&self) -> usize {
        self.samples.0[0].len()
    }

    /// Whether no frame is in yet.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.samples.0[0].is_empty()
    }

    /// The estimate, once there are [`MIN_SAMPLES`] frames.
    #[must_use]
    pub fn seat(&self) -> Option<Seat> {
        let [(Some(r), _), (Some(y), _), (Some(z), _)] = self.samples.estimates() else {
            return None;
        };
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

/// One registered quantity of the rig.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RigQuantity {
    /// `pitch0`, `yaw0`, `tx0`, `roll`, `ty` or `tz` (`tz`: the seat's height above
    /// the nominal)
    pub quantity: &'static str,
    /// `deg` or `mm`
    pub unit: &'static str,
    /// the robust mean, once there are [`MIN_SAMPLES`] frames
    pub estimate: Option<f64>,
    /// its standard error
    pub sigma: Option<f64>,
    /// frames behind it
    pub n: usize,
}

/// The rig as registered: the scales' zero offsets, then the seat's offsets from the
/// nominal one.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Rig(pub [RigQuantity; 6]);

/// The names and units of [`Rig`]'s rows, in order.
pub const RIG_QUANTITIES: [(&str, &str); 6] = [
    ("pitch0", "deg"),
    ("yaw0", "deg"),
    ("tx0", "mm"),
    ("roll", "deg"),
    ("ty", "mm"),
    ("tz", "mm"),
];

impl Rig {
    /// The zero offsets of the pitch, yaw and translation scales (0 where unmeasured).
    #[must_use]
    pub fn scale_zero(&self) -> [f64; 3] {
        [0, 1, 2].map(|k| self.0[k].estimate.unwrap_or(0.0))
    }

    /// A row by its name.
    #[must_use]
    pub fn get(&self, quantity: &str) -> Option<&RigQuantity> {
        self.0.iter().find(|q| q.quantity == quantity)
    }
}

/// The running registration of the rig over the frames under settings.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RigEstimate {
    seat: SeatEstimate,
    zero: Samples3,
}

impl RigEstimate {
    /// Adds one frame under a setting: its pose's pitch, yaw (degrees) and `t_x`
    /// (mm), the setting's (each `None` where the setting does not give it), and
    /// the frame's measure of the seat off the nominal one: its free `φ`, `t_y`
    /// and `t_z` − the seated height.
    pub fn push(&mut self, measured: [f64; 3], set: [Option<f64>; 3], seat: [f64; 3]) {
        let err = [0, 1, 2].map(|k| set[k].map_or(f64::NAN, |s| as_logged(measured[k]) - s));
        self.zero.push(err);
        self.seat.push(seat[0], seat[1], seat[2]);
    }

    /// The six quantities as registered so far.
    #[must_use]
    pub fn rig(&self) -> Rig {
        let [a, b, c] = self.zero.estimates();
        let [d, e, f] = self.seat.samples.estimates();
        let all = [a, b, c, d, e, f];
        Rig(std::array::from_fn(|k| {
            let (quantity, unit) = RIG_QUANTITIES[k];
            let (est, n) = all[k];
            RigQuantity {
                quantity,
                unit,
                estimate: est.map(|e| e.0),
                sigma: est.map(|e| e.1),
                n,
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rig_is_registered_from_errors_and_seats_robustly() {
        let mut e = RigEstimate::default();
        assert!(e.rig().0.iter().all(|q| q.estimate.is_none()));
        for i in 0..30 {
            let w = f64::from(i % 3) * 0.02 - 0.02;
            let set = f64::from(i) * 3.0;
            e.push(
                [set + 0.2 + w, -5.0 - 0.1 + w, 2.0 + 0.05 + w],
                [Some(set), Some(-5.0), Some(2.0)],
                [0.3 + w, 0.3 + w, 0.5 + w],
            );
        }
        // an outlier in every quantity, and a frame under a setting without a pitch
        e.push(
            [90.0, 9.0, 9.0],
            [Some(0.0), Some(0.0), Some(0.0)],
            [4.0, 4.0, 7.0],
        );
        e.push(
            [1.0, 1.0, 1.0],
            [None, Some(1.1), Some(0.95)],
            [0.3, 0.3, 0.5],
        );
        let rig = e.rig();
        let want = [0.2, -0.1, 0.05, 0.3, 0.3, 0.5];
        for (q, w) in rig.0.iter().zip(want) {
            assert!((q.estimate.unwrap() - w).abs() < 1e-3, "{q:?}");
            assert!(q.sigma.unwrap() > 0.0 && q.sigma.unwrap() < 0.01, "{q:?}");
        }
        assert_eq!(rig.get("pitch0").unwrap().n, 31);
        assert_eq!(rig.get("yaw0").unwrap().n, 32);
        assert_eq!(rig.get("tz").unwrap().n, 32);
        assert!((rig.scale_zero()[0] - 0.2).abs() < 1e-3);
    }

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
