//! `rig.csv`, the rig as registered over a run's frames under settings
//! ([`crate::pose::seat::RigEstimate`]): `quantity,unit,estimate,sigma,n`, rows
//! `pitch0`, `yaw0`, `tx0` (the zero offsets of the platform's scales, measured −
//! set) and `roll`, `ty`, `tz` (the seat's offsets from the nominal one: `φ`,
//! `t_y` and `t_z` − the seated height of the free poses).
//! Beside it `registered.csv`: the errors of pitch, yaw and `t_x` in `summary.csv`'s
//! columns after removing those zero offsets. Both are computed from `frames.csv`,
//! so a replay, a sweep and a resumed sweep write them alike.

use std::path::Path;

use crate::analysis::FrameRecord;
use crate::analysis::registration::{SCALE_AXES, registered, rig_of};
use crate::pose::seat::Rig;

use super::{Result, SUMMARY_COLUMNS, num, summary_row, write_rows};

/// The registration's file.
pub const RIG_FILE: &str = "rig.csv";
/// The errors after registration.
pub const REGISTERED_FILE: &str = "registered.csv";
/// The columns of `rig.csv`.
pub const RIG_COLUMNS: [&str; 5] = ["quantity", "unit", "estimate", "sigma", "n"];

/// The rows of `rig.csv` (an estimate and its σ are empty below
/// [`crate::pose::seat::MIN_SAMPLES`] frames).
#[must_use]
pub fn rig_rows(rig: &Rig) -> Vec<Vec<String>> {
    let mut rows = vec![RIG_COLUMNS.map(str::to_owned).to_vec()];
    for q in &rig.0 {
        rows.push(vec![
            q.quantity.to_owned(),
            q.unit.to_owned(),
            q.estimate.map(num).unwrap_or_default(),
            q.sigma.map(num).unwrap_or_default(),
            q.n.to_string(),
        ]);
    }
    rows
}

/// The rows of `registered.csv`.
#[must_use]
pub fn registered_rows(records: &[FrameRecord], rig: &Rig) -> Vec<Vec<String>> {
    let mut rows = vec![SUMMARY_COLUMNS.iter().map(ToString::to_string).collect()];
    for (q, m) in SCALE_AXES.iter().zip(registered(records, rig.scale_zero())) {
        rows.push(summary_row(q.name(), q.unit(), Some(m)));
    }
    rows
}

/// Registers the rig over `dir/frames.csv` and writes `dir/rig.csv` and
/// `dir/registered.csv`; returns the registration.
pub fn write(dir: &Path, seated_height_mm: f64) -> Result<Rig> {
    let records = super::resume::records(&dir.join("frames.csv"))?;
    let rig = rig_of(&records, seated_height_mm);
    write_rows(&dir.join(RIG_FILE), &rig_rows(&rig))?;
    write_rows(&dir.join(REGISTERED_FILE), &registered_rows(&records, &rig))?;
    Ok(rig)
}
