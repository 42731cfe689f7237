//! Resuming a sweep from its logs: which settings are finished, cutting `frames.csv`
//! back to the end of the last finished setting (the rows of a setting cut short are
//! taken again), and the summary recomputed from `frames.csv` itself, so a resumed
//! sweep and one run straight through end with the same logs.

use std::collections::HashSet;
use std::path::Path;

use crate::analysis::{Forces, FrameRecord, GroundTruth, PoseOutcome, PoseRecord, SweepSummary};
use crate::contact::{CELL_MM, Compartment, CrossCheck, FrameContact};
use crate::pipeline::LoggedPose;
use crate::protocol::{FrameHeader, Setting};

use super::{Error, FRAME_COLUMNS, Result};

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_owned(),
        source,
    }
}

fn csv_err(path: &Path) -> impl Fn(csv::Error) -> Error + '_ {
    move |e| Error::Io {
        path: path.to_owned(),
        source: std::io::Error::other(e),
    }
}

/// Cuts `frames.csv` just after the last row taken under one of the `finished` setting
/// labels (a torn last line goes too). Returns the rows kept.
pub fn truncate_frames<S: std::hash::BuildHasher>(
    frames_csv: &Path,
    finished: &HashSet<String, S>,
) -> Result<u64> {
    if !frames_csv.exists() {
        return Ok(0);
    }
    let mut rdr = csv::Reader::from_path(frames_csv).map_err(csv_err(frames_csv))?;
    let headers = rdr.headers().map_err(csv_err(frames_csv))?.clone();
    let col = |n: &str| headers.iter().position(|h| h == n);
    let (Some(kind), Some(label)) = (col("gt_kind"), col("gt_label")) else {
        return Err(io(frames_csv)(std::io::Error::other(
            "not a frames.csv: no gt_kind or gt_label column",
        )));
    };
    let mut keep_end = rdr.position().byte();
    let mut kept = 0;
    let mut rows = 0;
    let mut rec = csv::StringRecord::new();
    while let Ok(true) = rdr.read_record(&mut rec) {
        if rec.len() != headers.len() {
            break; // torn
        }
        rows += 1;
        if &rec[kind] == "setting" && finished.contains(&rec[label]) {
            keep_end = rdr.position().byte();
            kept = rows;
        }
    }
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(frames_csv)
        .map_err(io(frames_csv))?;
    f.set_len(keep_end).map_err(io(frames_csv))?;
    f.sync_all().map_err(io(frames_csv))?;
    Ok(kept)
}

/// The columns of a frame's measure of the seat, in the order of `PoseRecord::seat`.
const SEAT_COLUMNS: [&str; 3] = ["seat_roll_deg", "seat_ty_mm", "seat_tz_mm"];

/// The rig's seat as each frame under a setting measured it, in stream order
/// (`seat_roll_deg`, `seat_ty_mm`, `seat_tz_mm` of `frames.csv`): what a resumed
/// sweep's seat estimate starts from ([`crate::pose::seat`]). Rows without them
/// (no pose, or a log of another version) are skipped.
pub fn seat_samples(frames_csv: &Path) -> Result<Vec<[f64; 3]>> {
    if !frames_csv.exists() {
        return Ok(Vec::new());
    }
    let mut rdr = csv::Reader::from_path(frames_csv).map_err(csv_err(frames_csv))?;
    let headers = rdr.headers().map_err(csv_err(frames_csv))?.clone();
    let col = |n: &str| headers.iter().position(|h| h == n);
    let [Some(r), Some(y), Some(z)] = SEAT_COLUMNS.map(col) else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    let mut rec = csv::StringRecord::new();
    while let Ok(true) = rdr.read_record(&mut rec) {
        if rec.len() != headers.len() {
            break; // torn
        }
        let f = |i: usize| rec[i].parse::<f64>().ok();
        if let (Some(a), Some(b), Some(c)) = (f(r), f(y), f(z)) {
            out.push([a, b, c]);
        }
    }
    Ok(out)
}

/// The pose of the last frame logged in `frames.csv` that the pose stage saw
/// (rows `ok` or `no_pose`; `None` for a `no_pose` one or an empty log): where a
/// resumed sweep's track starts.
pub fn last_pose(frames_csv: &Path) -> Result<Option<LoggedPose>> {
    if !frames_csv.exists() {
        return Ok(None);
    }
    let mut rdr = csv::Reader::from_path(frames_csv).map_err(csv_err(frames_csv))?;
    let headers = rdr.headers().map_err(csv_err(frames_csv))?.clone();
    let col = |n: &str| {
        headers.iter().position(|h| h == n).ok_or_else(|| {
            io(frames_csv)(std::io::Error::other(format!(
                "not a frames.csv: no {n:?} column"
            )))
        })
    };
    let status = col("status")?;
    let time = col("device_time_us")?;
    // pitch, yaw, roll, t_x, t_y, t_z: consecutive columns (console-interface.md)
    let pitch = col("pitch_deg")?;
    let pose: Vec<usize> = (pitch..pitch + 6).collect();
    let mut last = None;
    let mut rec = csv::StringRecord::new();
    while let Ok(true) = rdr.read_record(&mut rec) {
        if rec.len() != headers.len() {
            break; // torn
        }
        match &rec[status] {
            "ok" => {
                let v: Vec<f64> = pose.iter().filter_map(|&i| rec[i].parse().ok()).collect();
                last = match (rec[time].parse::<u64>(), v.as_slice()) {
                    (Ok(us), &[pitch, yaw, roll, tx, ty, tz]) => Some(LoggedPose {
                        time_s: us as f64 * 1e-6,
                        euler_deg: [pitch, yaw, roll],
                        t_mm: [tx, ty, tz],
                    }),
                    _ => None,
                };
            }
            "no_pose" => last = None,
            _ => {}
        }
    }
    Ok(last)
}

/// The rows of `frames.csv` by status (a torn last line ends it).
pub fn frame_counts(frames_csv: &Path) -> Result<super::run::FrameCounts> {
    let mut rdr = csv::Reader::from_path(frames_csv).map_err(csv_err(frames_csv))?;
    let headers = rdr.headers().map_err(csv_err(frames_csv))?.clone();
    let Some(status) = headers.iter().position(|h| h == "status") else {
        return Err(io(frames_csv)(std::io::Error::other(
            "not a frames.csv: no status column",
        )));
    };
    let mut c = super::run::FrameCounts::default();
    for rec in rdr.records() {
        let Ok(rec) = rec else { break };
        c.total += 1;
        match &rec[status] {
            "ok" => c.ok += 1,
            "bad_frame" => c.bad_frame += 1,
            _ => c.no_pose += 1,
        }
    }
    Ok(c)
}

/// Cuts a torn last line off a CSV log (a crash in the middle of a write).
pub fn drop_torn_tail(path: &Path) -> Result<()> {
    let Ok(bytes) = std::fs::read(path) else {
        return Ok(());
    };
    if bytes.is_empty() || bytes.ends_with(b"\n") {
        return Ok(());
    }
    let end = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(io(path))?;
    f.set_len(end as u64).map_err(io(path))
}

/// The records `frames.csv` holds, as far as the statistics and the plots need them:
/// the one reader of the log (a torn last line, from a crash, ends it).
pub fn records(frames_csv: &Path) -> Result<Vec<FrameRecord>> {
    let mut rdr = csv::Reader::from_path(frames_csv).map_err(csv_err(frames_csv))?;
    let headers = rdr.headers().map_err(csv_err(frames_csv))?.clone();
    let col = |n: &str| headers.iter().position(|h| h == n);
    let cols: Vec<Option<usize>> = [
        "frame_seq",
        "status",
        "pitch_deg",
        "yaw_deg",
        "roll_deg",
        "tx_mm",
        "ty_mm",
        "tz_mm",
        "medial_n",
        "lateral_n",
        "gt_kind",
        "gt_label",
        "gt_pitch_deg",
        "gt_yaw_deg",
        "gt_tx_mm",
        "gt_medial_n",
        "gt_lateral_n",
        "p_x_mm",
        "p_y_mm",
        "p_z_mm",
    ]
    .iter()
    .chain(super::sigma_columns())
    .chain(&SEAT_COLUMNS)
    .map(|n| col(n))
    .collect();
    if cols[1].is_none() || cols[2].is_none() {
        return Err(io(frames_csv)(std::io::Error::other(
            "not a frames.csv: no status or pitch_deg column",
        )));
    }
    let contact_cols: Vec<Option<usize>> = contact_columns().map(col).collect();
    let mut out = Vec::new();
    for rec in rdr.records() {
        let Ok(rec) = rec else { break };
        let contact = contact_of(&|i: usize| {
            contact_cols[i]
                .and_then(|c| rec.get(c))
                .unwrap_or("")
                .to_owned()
        });
        let s = |i: usize| cols[i].and_then(|c| rec.get(c)).unwrap_or("");
        let f = |i: usize| s(i).parse::<f64>().ok();
        // `n` numbers from column `from` on, when the row has them all
        let all = |from: usize, n: usize| -> Option<Vec<f64>> { (from..from + n).map(f).collect() };
        let outcome = if s(1) == "ok" {
            PoseOutcome::Pose(PoseRecord {
                pitch_deg: f(2).unwrap_or(f64::NAN),
                yaw_deg: f(3).unwrap_or(f64::NAN),
                roll_deg: f(4).unwrap_or(f64::NAN),
                t_mm: [
                    f(5).unwrap_or(f64::NAN),
                    f(6).unwrap_or(f64::NAN),
                    f(7).unwrap_or(f64::NAN),
                ],
                p_mm: [
                    f(17).unwrap_or(f64::NAN),
                    f(18).unwrap_or(f64::NAN),
                    f(19).unwrap_or(f64::NAN),
                ],
                // the σ when the row has them all (the error summary's calibration)
                sigma: all(20, 6).and_then(|v| <[f64; 6]>::try_from(v).ok()),
                // the frame's measure of the seat (the rig's registration)
                seat: all(26, 3).and_then(|v| <[f64; 3]>::try_from(v).ok()),
                ..PoseRecord::default()
            })
        } else {
            PoseOutcome::NoPose(s(1).to_owned())
        };
        let forces = f(8).zip(f(9)).map(|(m, l)| Forces {
            channel_n: [0.0; 6],
            medial_n: m,
            lateral_n: l,
            samples: 1,
        });
        let label = (!s(11).is_empty()).then(|| s(11).to_owned());
        let truth = match s(10) {
            "setting" => GroundTruth::Setting(Setting {
                pitch_deg: f(12),
                yaw_deg: f(13),
                tx_mm: f(14),
                medial_n: f(15),
                lateral_n: f(16),
                label,
                channel_n: None,
            }),
            "moving" => GroundTruth::Moving(label),
            _ => GroundTruth::None,
        };
        out.push(FrameRecord {
            header: FrameHeader {
                frame_seq: s(0).parse().unwrap_or(0),
                ..FrameHeader::default()
            },
            host_time_us: None,
            offset: 0,
            outcome,
            forces,
            force_block_error: None,
            missing_samples: 0,
            lost_rows: 0,
            truth,
            contact,
        });
    }
    Ok(out)
}

/// The contact columns [`contact_of`] reads, in its order: `frames.csv`'s fourteen
/// from `contact_medial_mm2` on, then its six from `gt_contact_medial_mm2` on.
fn contact_columns() -> impl Iterator<Item = &'static str> {
    let run = |first: &str, n: usize| {
        let at = FRAME_COLUMNS
            .iter()
            .position(|c| *c == first)
            .unwrap_or(FRAME_COLUMNS.len());
        FRAME_COLUMNS[at..].iter().take(n).copied()
    };
    run("contact_medial_mm2", 14).chain(run("gt_contact_medial_mm2", 6))
}

/// A row's contact, from its cells in [`contact_columns`] order.
fn contact_of(cell: &dyn Fn(usize) -> String) -> FrameContact {
    let f = |i: usize| cell(i).parse::<f64>().ok();
    let compartment = |area: usize, gap: Option<usize>| {
        let a = f(area)?;
        Some(Compartment {
            cells: (a / (CELL_MM * CELL_MM)).round() as usize,
            area_mm2: a,
            centroid_mm: f(area + 1).zip(f(area + 2)),
            gap_mm: gap.and_then(f),
        })
    };
    let both = |m: Option<Compartment>, l: Option<Compartment>| m.zip(l).map(|(m, l)| [m, l]);
    FrameContact {
        contact: both(compartment(0, Some(3)), compartment(4, Some(7))),
        cop_mm: [f(8).zip(f(9)), f(10).zip(f(11))],
        load_n: None,
        cross_check: [12, 13].map(|i| CrossCheck::parse(&cell(i)).unwrap_or_default()),
        truth: both(compartment(14, None), compartment(17, None)),
    }
}

/// The summary of the rows of `frames.csv`.
pub fn summary_from_frames(frames_csv: &Path, seated_height_mm: f64) -> Result<SweepSummary> {
    let mut s = SweepSummary::default();
    for r in records(frames_csv)? {
        s.on_frame(&r, seated_height_mm);
    }
    Ok(s)
}
