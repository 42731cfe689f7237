//! The CSV logs of `console-interface.md`: `frames.csv` (one row per accepted FRAME,
//! append-only, flushed per row so a crash or unplug loses nothing measured) and
//! `summary.csv` (the statistics of `reference-device.md` §6).
//!
//! `frames.csv` carries the contact columns of `contact.md` §5 (and, under a setting,
//! the contact at the setting's pose, the truth of the summary's contact rows).
//!
//! Numbers are plain decimals (Rust's `Display` never writes exponents) rounded to
//! 6 places; angles in degrees, lengths in millimetres, forces in newtons.

pub mod certificate;
pub mod diff;
pub mod plots;
pub mod resume;
pub mod rig;
pub mod run;

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::analysis::{
    FrameRecord, KineticOutcome, Quantity, SegmentLog, SegmentVerdict, SettingRow, SweepSummary,
};
use crate::profile::TrajectorySection;

/// The columns of `frames.csv`, in order: those of the interface, then extras.
pub const FRAME_COLUMNS: &[&str] = &[
    "frame_seq",
    "device_time_us",
    "status",
    "pairs",
    "pitch_deg",
    "yaw_deg",
    "roll_deg",
    "tx_mm",
    "ty_mm",
    "tz_mm",
    "p_x_mm",
    "p_y_mm",
    "p_z_mm",
    "f0_n",
    "f1_n",
    "f2_n",
    "f3_n",
    "f4_n",
    "f5_n",
    "medial_n",
    "lateral_n",
    "imbalance_n",
    "gt_label",
    "gt_pitch_deg",
    "gt_yaw_deg",
    "gt_tx_mm",
    "gt_medial_n",
    "gt_lateral_n",
    // contact.md §5
    "contact_medial_mm2",
    "contact_medial_x_mm",
    "contact_medial_y_mm",
    "gap_medial_mm",
    "contact_lateral_mm2",
    "contact_lateral_x_mm",
    "contact_lateral_y_mm",
    "gap_lateral_mm",
    "cop_medial_x_mm",
    "cop_medial_y_mm",
    "cop_lateral_x_mm",
    "cop_lateral_y_mm",
    "cross_check_medial",
    "cross_check_lateral",
    // extras
    "gt_kind",
    "host_time_us",
    "width",
    "height",
    "rssi_dbm",
    "radio_expected",
    "radio_received",
    "lost_rows",
    "force_samples",
    "force_block",
    "missing_samples",
    "pitch_sd_deg",
    "yaw_sd_deg",
    "roll_sd_deg",
    "tx_sd_mm",
    "ty_sd_mm",
    "tz_sd_mm",
    "rms_px",
    "seat_roll_deg",
    "seat_ty_mm",
    "seat_tz_mm",
    // the contact at the setting's pose, the truth of summary.csv's contact rows
    "gt_contact_medial_mm2",
    "gt_contact_medial_x_mm",
    "gt_contact_medial_y_mm",
    "gt_contact_lateral_mm2",
    "gt_contact_lateral_x_mm",
    "gt_contact_lateral_y_mm",
    "reason",
];

/// The six ±1σ columns of `frames.csv` (`pitch_sd_deg` … `tz_sd_mm`), as
/// [`FRAME_COLUMNS`] names them.
#[must_use]
pub fn sigma_columns() -> &'static [&'static str] {
    let first = FRAME_COLUMNS
        .iter()
        .position(|c| *c == "pitch_sd_deg")
        .unwrap_or(FRAME_COLUMNS.len());
    &FRAME_COLUMNS[first..(first + 6).min(FRAME_COLUMNS.len())]
}

/// The columns of `summary.csv`.
pub const SUMMARY_COLUMNS: &[&str] = &[
    "quantity", "unit", "n", "max_abs", "mean_abs", "mean", "std", "rms", "worst",
];

/// Why a log could not be written.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be created or written.
    #[error("log {path:?}: {source}")]
    Io {
        /// the file
        path: PathBuf,
        /// what the OS said
        source: std::io::Error,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// A number as the logs write it.
#[must_use]
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return String::new();
    }
    let s = format!("{v:.6}");
    // trim trailing zeros: "1.500000" → "1.5", "2.000000" → "2"
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    };
    if s == "-0" { "0".to_owned() } else { s }
}

fn opt(v: Option<f64>) -> String {
    v.map(num).unwrap_or_default()
}

/// The cells of one `frames.csv` row, in [`FRAME_COLUMNS`] order.
#[must_use]
pub fn frame_row(r: &FrameRecord) -> Vec<String> {
    let h = &r.header;
    let pose = r.pose();
    let pf = |f: fn(&crate::analysis::PoseRecord) -> f64| pose.map(f).map(num).unwrap_or_default();
    let forces = r.forces.as_ref();
    let setting = r.truth.setting();
    let sd = |i: usize| opt(pose.and_then(|p| p.sigma).map(|s| s[i]));
    let reason = match &r.outcome {
        crate::analysis::PoseOutcome::Pose(_) => String::new(),
        crate::analysis::PoseOutcome::NoPose(why) | crate::analysis::PoseOutcome::BadFrame(why) => {
            why.clone()
        }
    };
    let mut row = vec![
        h.frame_seq.to_string(),
        h.device_time_us.to_string(),
        r.status().as_str().to_owned(),
        pose.map(|p| {
            p.pairs
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("-")
        })
        .unwrap_or_default(),
        pf(|p| p.pitch_deg),
        pf(|p| p.yaw_deg),
        pf(|p| p.roll_deg),
        pf(|p| p.t_mm[0]),
        pf(|p| p.t_mm[1]),
        pf(|p| p.t_mm[2]),
        pf(|p| p.p_mm[0]),
        pf(|p| p.p_mm[1]),
        pf(|p| p.p_mm[2]),
    ];
    for i in 0..6 {
        row.push(opt(forces.map(|f| f.channel_n[i])));
    }
    row.push(opt(forces.map(|f| f.medial_n)));
    row.push(opt(forces.map(|f| f.lateral_n)));
    row.push(opt(forces.map(crate::analysis::Forces::imbalance_n)));
    row.push(r.truth.label().unwrap_or_default().to_owned());
    row.push(opt(setting.and_then(|s| s.pitch_deg)));
    row.push(opt(setting.and_then(|s| s.yaw_deg)));
    row.push(opt(setting.and_then(|s| s.tx_mm)));
    row.push(opt(setting.and_then(|s| s.medial_n)));
    row.push(opt(setting.and_then(|s| s.lateral_n)));
    let c = &r.contact;
    for k in 0..2 {
        let comp = c.contact.map(|m| m[k]);
        row.push(opt(comp.map(|m| m.area_mm2)));
        row.push(opt(comp.and_then(|m| m.centroid_mm).map(|p| p.0)));
        row.push(opt(comp.and_then(|m| m.centroid_mm).map(|p| p.1)));
        row.push(opt(comp.and_then(|m| m.gap_mm)));
    }
    for k in 0..2 {
        row.push(opt(c.cop_mm[k].map(|p| p.0)));
        row.push(opt(c.cop_mm[k].map(|p| p.1)));
    }
    for k in 0..2 {
        row.push(c.cross_check[k].as_str().to_owned());
    }
    row.push(
        match r.truth {
            crate::analysis::GroundTruth::Setting(_) => "setting",
            crate::analysis::GroundTruth::Moving(_) => "moving",
            crate::analysis::GroundTruth::None => "",
        }
        .to_owned(),
    );
    row.push(r.host_time_us.map(|t| t.to_string()).unwrap_or_default());
    row.push(h.width.to_string());
    row.push(h.height.to_string());
    row.push(h.rssi_dbm.to_string());
    row.push(h.radio_expected.to_string());
    row.push(h.radio_received.to_string());
    row.push(r.lost_rows.to_string());
    row.push(forces.map_or(0, |f| f.samples).to_string());
    row.push(r.force_block_error.map_or("ok", |e| e.code()).to_owned());
    row.push(r.missing_samples.to_string());
    for i in 0..6 {
        row.push(sd(i));
    }
    row.push(opt(pose.and_then(|p| p.rms_px)));
    for k in 0..3 {
        row.push(opt(pose.and_then(|p| p.seat).map(|s| s[k])));
    }
    for k in 0..2 {
        let comp = c.truth.map(|m| m[k]);
        row.push(opt(comp.map(|m| m.area_mm2)));
        row.push(opt(comp.and_then(|m| m.centroid_mm).map(|p| p.0)));
        row.push(opt(comp.and_then(|m| m.centroid_mm).map(|p| p.1)));
    }
    row.push(reason);
    row
}

/// The header of `by_setting.csv`.
#[must_use]
pub fn by_setting_header() -> Vec<String> {
    let mut h: Vec<String> = [
        "setting_index",
        "gt_label",
        "gt_pitch_deg",
        "gt_yaw_deg",
        "gt_tx_mm",
        "gt_medial_n",
        "gt_lateral_n",
        "frames",
        "no_pose",
    ]
    .iter()
    .map(ToString::to_string)
    .collect();
    for q in Quantity::ALL {
        let unit = q.unit().to_lowercase();
        h.push(format!("{}_n", q.name()));
        h.push(format!("{}_mean_{unit}", q.name()));
        h.push(format!("{}_std_{unit}", q.name()));
    }
    h
}

/// One `by_setting.csv` row.
#[must_use]
pub fn by_setting_row(r: &SettingRow) -> Vec<String> {
    let s = &r.setting;
    let mut row = vec![
        r.index.to_string(),
        s.label.clone().unwrap_or_default(),
        opt(s.pitch_deg),
        opt(s.yaw_deg),
        opt(s.tx_mm),
        opt(s.medial_n),
        opt(s.lateral_n),
        r.frames.to_string(),
        r.no_pose.to_string(),
    ];
    for q in Quantity::ALL {
        let (mean, std) = r.mean_std(q);
        row.push(r.errors[q as usize].n().to_string());
        row.push(opt(mean));
        row.push(opt(std));
    }
    row
}

/// An append-only CSV log, flushed after every row; the header goes in only when the
/// file is new or empty.
#[derive(Debug)]
pub struct CsvLog {
    path: PathBuf,
    csv: csv::Writer<BufWriter<File>>,
    rows: u64,
}

impl CsvLog {
    /// Creates (or with `append` continues) `path`.
    pub fn create(path: &Path, header: &[String], append: bool) -> Result<Self> {
        let io = |source| Error::Io {
            path: path.to_owned(),
            source,
        };
        let file = crate::capture::open_to_write(path, append).map_err(io)?;
        let empty = file.metadata().map_err(io)?.len() == 0;
        let mut csv = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(BufWriter::new(file));
        if empty {
            csv.write_record(header).map_err(|e| io(e.into()))?;
            csv.flush().map_err(io)?;
        }
        Ok(Self {
            path: path.to_owned(),
            csv,
            rows: 0,
        })
    }

    /// Appends one row and flushes it to the OS.
    pub fn write(&mut self, row: &[String]) -> Result<()> {
        let io = |source| Error::Io {
            path: self.path.clone(),
            source,
        };
        self.csv.write_record(row).map_err(|e| io(e.into()))?;
        self.csv.flush().map_err(io)?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written by this writer.
    #[must_use]
    pub fn rows(&self) -> u64 {
        self.rows
    }
}

/// `frames.csv`, written a row at a time and flushed after each.
#[derive(Debug)]
pub struct FramesLog(CsvLog);

impl FramesLog {
    /// Creates `path` with its header row (or, with `append`, continues it, writing the
    /// header only if the file is empty).
    pub fn create(path: &Path, append: bool) -> Result<Self> {
        let header: Vec<String> = FRAME_COLUMNS.iter().map(ToString::to_string).collect();
        CsvLog::create(path, &header, append).map(Self)
    }

    /// Appends one row and flushes it to the OS.
    pub fn write(&mut self, r: &FrameRecord) -> Result<()> {
        self.0.write(&frame_row(r))
    }

    /// Rows written by this writer.
    #[must_use]
    pub fn rows(&self) -> u64 {
        self.0.rows()
    }
}

/// `by_setting.csv`, a row per finished setting, flushed after each.
#[derive(Debug)]
pub struct BySettingLog(CsvLog);

impl BySettingLog {
    /// Creates (or with `append` continues) `path`.
    pub fn create(path: &Path, append: bool) -> Result<Self> {
        CsvLog::create(path, &by_setting_header(), append).map(Self)
    }

    /// Appends one finished setting.
    pub fn write(&mut self, r: &SettingRow) -> Result<()> {
        self.0.write(&by_setting_row(r))
    }
}

/// The rows of `summary.csv` for a sweep summary, header included.
#[must_use]
pub fn summary_rows(s: &SweepSummary) -> Vec<Vec<String>> {
    let mut rows = vec![SUMMARY_COLUMNS.iter().map(ToString::to_string).collect()];
    for q in Quantity::ALL {
        if q.is_force() && !s.settings_with_loads {
            continue;
        }
        rows.push(summary_row(q.name(), q.unit(), s.get(q).summary()));
    }
    let mut last = vec![
        "no_pose".to_owned(),
        "frames".to_owned(),
        s.no_pose.to_string(),
    ];
    last.extend(std::iter::repeat_n(String::new(), 6));
    rows.push(last);
    rows
}

/// One row in [`SUMMARY_COLUMNS`]: `n` 0 and empty cells without samples.
#[must_use]
pub fn summary_row(quantity: &str, unit: &str, m: Option<crate::stats::Summary>) -> Vec<String> {
    let mut row = vec![quantity.to_owned(), unit.to_owned()];
    if let Some(m) = m.filter(|m| m.n > 0) {
        row.extend([
            m.n.to_string(),
            num(m.max_abs),
            num(m.mean_abs),
            num(m.mean),
            opt(m.std),
            num(m.rms),
            num(m.worst),
        ]);
    } else {
        row.push("0".to_owned());
        row.extend(std::iter::repeat_n(String::new(), 6));
    }
    row
}

/// Writes `summary.csv` whole (it is small and rewritten as a sweep goes on); written
/// to a temporary file and renamed so a reader never sees half of it.
pub fn write_summary(path: &Path, s: &SweepSummary) -> Result<()> {
    write_rows(path, &summary_rows(s))
}

/// Writes a small CSV file whole, through a temporary file renamed into place, so a
/// reader never sees half of it.
pub fn write_rows(path: &Path, rows: &[Vec<String>]) -> Result<()> {
    let io = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let tmp = path.with_extension("csv.tmp");
    {
        let mut w = csv::Writer::from_path(&tmp).map_err(|e| io(e.into()))?;
        for row in rows {
            w.write_record(row).map_err(|e| io(e.into()))?;
        }
        w.flush().map_err(io)?;
        w.into_inner()
            .map_err(|e| io(e.into_error()))?
            .sync_all()
            .map_err(io)?;
    }
    std::fs::rename(&tmp, path).map_err(io)?;
    Ok(())
}

/// Writes `path` whole through a temporary file beside it, renamed into place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Flushes a writer, mapping the error to this module's.
pub fn flush(w: &mut impl Write, path: &Path) -> Result<()> {
    w.flush().map_err(|source| Error::Io {
        path: path.to_owned(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The resume reads the σ back by these names: the six ±1σ columns, in the
    /// order of `PoseRecord::sigma`.
    #[test]
    fn sigma_columns_are_the_six_sd_columns_in_order() {
        let names = sigma_columns();
        assert_eq!(names.len(), 6, "{names:?}");
        assert_eq!((names[0], names[5]), ("pitch_sd_deg", "tz_sd_mm"));
        let axes: Vec<&str> = names.iter().map(|n| n.split('_').next().unwrap()).collect();
        assert_eq!(axes, ["pitch", "yaw", "roll", "tx", "ty", "tz"]);
    }

    #[test]
    fn numbers_are_plain_decimals() {
        assert_eq!(num(1.5), "1.5");
        assert_eq!(num(2.0), "2");
        assert_eq!(num(-0.000_000_1), "0");
        assert_eq!(num(2e-6), "0.000002");
        assert_eq!(num(1e20), "100000000000000000000");
        assert_eq!(num(-12.345_678_9), "-12.345679");
        assert_eq!(num(f64::NAN), "");
    }
}

/// The columns of `trajectory.csv`: one row per kinetic segment.
pub const TRAJECTORY_COLUMNS: &[&str] = &[
    "segment",
    "label",
    "first_frame_seq",
    "last_frame_seq",
    "frames",
    "poses",
    "span_s",
    "smoothing_window_s",
    "verdict",
    "symmetry_max_abs_x_mm",
    "symmetry_limit_mm",
    "symmetry_mean_x_mm",
    "smoothness_rms_mm",
    "smoothness_limit_mm",
    "jerk_rms_mm_s3",
    "jerk_limit_mm_s3",
    "reason",
];

/// The cells of one `trajectory.csv` row.
#[must_use]
pub fn trajectory_row(index: u64, s: &SegmentVerdict, limits: &TrajectorySection) -> Vec<String> {
    let v = &s.verdict;
    let report = match &v.outcome {
        KineticOutcome::Report(r) => Some(r),
        _ => None,
    };
    let (verdict, reason) = match &v.outcome {
        KineticOutcome::Report(r) if r.ok() => ("PASS", String::new()),
        KineticOutcome::Report(r) => ("FAIL", r.reasons.join("; ")),
        KineticOutcome::Undecided(why) => ("undecided", why.clone()),
        KineticOutcome::Waiting => ("undecided", "no kinetic frame".to_owned()),
    };
    vec![
        index.to_string(),
        v.label.clone().unwrap_or_default(),
        s.frames_seq.0.to_string(),
        s.frames_seq.1.to_string(),
        v.frames.to_string(),
        v.poses.to_string(),
        num(v.span_s),
        num(v.window_s),
        verdict.to_owned(),
        opt(report.map(|r| r.symmetry_max_abs_x_mm)),
        num(limits.symmetry_max_mm),
        opt(report.map(|r| r.symmetry_mean_x_mm)),
        opt(report.map(|r| r.smoothness_rms_mm)),
        num(limits.smoothness_max_rms_mm),
        opt(report.map(|r| r.jerk_rms_mm_s3)),
        opt(limits.jerk_max_mm_s3),
        reason,
    ]
}

/// The logs of a run in one directory: `frames.csv`, `by_setting.csv` and
/// `trajectory.csv` (appended a row at a time) and `summary.csv` (rewritten whole
/// at the end).
#[derive(Debug)]
pub struct Logs {
    dir: PathBuf,
    /// `frames.csv`
    pub frames: FramesLog,
    by_setting: BySettingLog,
    trajectory: CsvLog,
    segments: SegmentLog,
    limits: TrajectorySection,
    /// kinetic segments logged
    segments_logged: u64,
}

impl Logs {
    /// Creates the directory and the logs (or with `append` continues them); the
    /// kinetic segments are judged against `limits` (the profile's
    /// `[trajectory]`).
    pub fn create(dir: &Path, append: bool, limits: TrajectorySection) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|source| Error::Io {
            path: dir.to_owned(),
            source,
        })?;
        let header: Vec<String> = TRAJECTORY_COLUMNS.iter().map(|c| (*c).to_owned()).collect();
        Ok(Self {
            dir: dir.to_owned(),
            frames: FramesLog::create(&dir.join("frames.csv"), append)?,
            by_setting: BySettingLog::create(&dir.join("by_setting.csv"), append)?,
            trajectory: CsvLog::create(&dir.join("trajectory.csv"), &header, append)?,
            segments: SegmentLog::new(limits),
            limits,
            segments_logged: 0,
        })
    }

    /// Logs a frame (and the kinetic segment it ends, if any).
    pub fn frame(&mut self, r: &FrameRecord) -> Result<()> {
        self.segments.push(r);
        self.write_segments()?;
        self.frames.write(r)
    }

    /// Judges and logs the open kinetic segment (at the end of the stream).
    pub fn close_segment(&mut self) -> Result<()> {
        self.segments.close();
        self.write_segments()
    }

    fn write_segments(&mut self) -> Result<()> {
        for s in self.segments.drain() {
            let row = trajectory_row(self.segments_logged, &s, &self.limits);
            self.trajectory.write(&row)?;
            self.segments_logged += 1;
        }
        Ok(())
    }

    /// Logs finished settings.
    pub fn settings(&mut self, rows: &[SettingRow]) -> Result<()> {
        rows.iter().try_for_each(|r| self.by_setting.write(r))
    }

    /// Writes `summary.csv`.
    pub fn summary(&self, s: &SweepSummary) -> Result<()> {
        write_summary(&self.dir.join("summary.csv"), s)
    }
}
