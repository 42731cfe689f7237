//! The rig's registration over a sweep ([`crate::pose::seat::RigEstimate`]) and the
//! errors of the platform's axes after removing its scales' zero offsets.

use crate::pose::seat::{Rig, RigEstimate};
use crate::stats::Summary;

use super::{FrameRecord, Quantity};

/// The axes whose scales have a zero offset, in the order of [`Rig::scale_zero`].
pub const SCALE_AXES: [Quantity; 3] = [Quantity::Pitch, Quantity::Yaw, Quantity::Tx];

/// Adds a frame under a setting with a pose to the rig's registration: its errors
/// against the setting's scales, and its free pose's seat (the pose itself when
/// it was solved free, without the bench prior) off the nominal one, `φ = 0`,
/// `t_y = 0`, `t_z = seated_height_mm`.
pub fn register(rig: &mut RigEstimate, r: &FrameRecord, seated_height_mm: f64) {
    let (Some(p), Some(s)) = (r.pose(), r.truth.setting()) else {
        return;
    };
    let [roll, ty, tz] = p.seat.unwrap_or([p.roll_deg, p.t_mm[1], p.t_mm[2]]);
    rig.push(
        [p.pitch_deg, p.yaw_deg, p.t_mm[0]],
        [s.pitch_deg, s.yaw_deg, s.tx_mm],
        [roll, ty, tz - seated_height_mm],
    );
}

/// The rig registered over `records` (a sweep's `frames.csv`).
#[must_use]
pub fn rig_of(records: &[FrameRecord], seated_height_mm: f64) -> Rig {
    let mut e = RigEstimate::default();
    for r in records {
        register(&mut e, r, seated_height_mm);
    }
    e.rig()
}

/// The errors of pitch, yaw and `t_x` over the frames under settings with a pose,
/// estimate minus setting minus the scale's zero offset `zero`.
#[must_use]
pub fn registered(records: &[FrameRecord], zero: [f64; 3]) -> [Summary; 3] {
    let mut errors: [Vec<f64>; 3] = Default::default();
    for r in records {
        let (Some(p), Some(s)) = (r.pose(), r.truth.setting()) else {
            continue;
        };
        let pairs = [
            (p.pitch_deg, s.pitch_deg),
            (p.yaw_deg, s.yaw_deg),
            (p.t_mm[0], s.tx_mm),
        ];
        for (k, (est, set)) in pairs.into_iter().enumerate() {
            if let Some(set) = set {
                errors[k].push(est - set - zero[k]);
            }
        }
    }
    errors.map(|e| Summary::of(&e))
}
