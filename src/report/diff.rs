//! Comparing two runs' directories (`kneebench diff`): their provenance
//! (`run.json`), their frames (`frames.csv`, row by row in stream order: status and
//! the six pose parameters against a tolerance) and their `summary.csv`.
//!
//! Both `frames.csv` are read in step, a row of each at a time, so a comparison of
//! long runs takes constant memory; only the worst frames are kept.

use std::path::{Path, PathBuf};

use super::run::RUN_FILE;

/// Why two runs could not be compared.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read.
    #[error("run {path:?}: {source}")]
    Io {
        /// the file
        path: PathBuf,
        /// what the OS said
        source: std::io::Error,
    },
    /// A CSV file could not be parsed.
    #[error("run {path:?}: {message}")]
    Csv {
        /// the file
        path: PathBuf,
        /// what is wrong with it
        message: String,
    },
    /// `run.json` is not JSON.
    #[error("run {path:?}: not json: {message}")]
    Json {
        /// the file
        path: PathBuf,
        /// the parser's words
        message: String,
    },
    /// The directory holds neither a run nor runs.
    #[error("{path:?} holds no run.json, neither itself nor in a directory under it")]
    NotARun {
        /// the directory
        path: PathBuf,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// A run directory: one run, or a batch of them (a directory per capture).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunDir {
    /// `run.json` in the directory itself
    Single(PathBuf),
    /// directories holding `run.json`, by name
    Batch(Vec<(String, PathBuf)>),
}

impl RunDir {
    /// What `dir` holds.
    pub fn open(dir: &Path) -> Result<Self> {
        if dir.join(RUN_FILE).is_file() {
            return Ok(Self::Single(dir.to_owned()));
        }
        let entries = std::fs::read_dir(dir).map_err(|source| Error::Io {
            path: dir.to_owned(),
            source,
        })?;
        let mut runs: Vec<(String, PathBuf)> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join(RUN_FILE).is_file())
            .filter_map(|p| Some((p.file_name()?.to_string_lossy().into_owned(), p)))
            .collect();
        if runs.is_empty() {
            return Err(Error::NotARun {
                path: dir.to_owned(),
            });
        }
        runs.sort();
        Ok(Self::Batch(runs))
    }
}

/// Reads a run's `run.json`.
pub fn run_info(dir: &Path) -> Result<serde_json::Value> {
    let path = dir.join(RUN_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| Error::Io {
        path: path.clone(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| Error::Json {
        path,
        message: e.to_string(),
    })
}

/// The provenance keys compared, in the order they are reported.
pub const PROVENANCE_KEYS: &[&str] = &[
    "version",
    "command",
    "capture_sha256",
    "profile_sha256",
    "method",
    "options",
];

/// The provenance that differs between two `run.json`: `(key, a, b)`, nested values
/// by dotted key (`version.commit`, `options.jobs`).
#[must_use]
pub fn provenance_differences(
    a: &serde_json::Value,
    b: &serde_json::Value,
) -> Vec<(String, String, String)> {
    fn walk(
        key: &str,
        a: Option<&serde_json::Value>,
        b: Option<&serde_json::Value>,
        out: &mut Vec<(String, String, String)>,
    ) {
        let show = |v: Option<&serde_json::Value>| match v {
            None | Some(serde_json::Value::Null) => "—".to_owned(),
            Some(serde_json::Value::String(s)) => s.clone(),
            Some(v) => v.to_string(),
        };
        match (a, b) {
            (Some(serde_json::Value::Object(x)), Some(serde_json::Value::Object(y))) => {
                let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
                keys.sort();
                keys.dedup();
                for k in keys {
                    walk(&format!("{key}.{k}"), x.get(k), y.get(k), out);
                }
            }
            _ if a == b => {}
            _ => out.push((key.to_owned(), show(a), show(b))),
        }
    }
    let mut out = Vec::new();
    for key in PROVENANCE_KEYS {
        walk(key, a.get(key), b.get(key), &mut out);
    }
    out
}

/// How far a frame's pose may move before it counts as changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// pitch, yaw, roll, °
    pub deg: f64,
    /// t_x, t_y, t_z, mm
    pub mm: f64,
}

/// The pose columns compared, and whether each is an angle (else a length).
pub const POSE_COLUMNS: [(&str, bool); 6] = [
    ("pitch_deg", true),
    ("yaw_deg", true),
    ("roll_deg", true),
    ("tx_mm", false),
    ("ty_mm", false),
    ("tz_mm", false),
];

/// The columns that name a frame's setting, shown beside a changed frame.
pub const SETTING_COLUMNS: [&str; 4] = ["gt_label", "gt_pitch_deg", "gt_yaw_deg", "gt_tx_mm"];

/// One frame that differs between the runs.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameChange {
    /// row of `frames.csv`, from 0
    pub row: u64,
    /// `frame_seq` (A's)
    pub frame_seq: String,
    /// `status` in A and B
    pub status: (String, String),
    /// the pose column that moved most against its tolerance, with A's and B's value
    /// (`None` when only the status changed or a pose is missing)
    pub worst: Option<(&'static str, f64, f64)>,
    /// the setting in force ([`SETTING_COLUMNS`], A's)
    pub setting: Vec<String>,
    /// how far beyond the tolerance: ∞ for a change of status, otherwise
    /// |Δ| / tolerance of the worst column
    pub score: f64,
}

/// What differs between two `frames.csv`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FramesDiff {
    /// rows of A and of B
    pub rows: (u64, u64),
    /// rows compared (the shorter file's)
    pub compared: u64,
    /// rows at the same place that are not the same frame (`frame_seq`,
    /// `device_time_us`), and rows only one file has
    pub unmatched: u64,
    /// frames whose status changed
    pub status_changed: u64,
    /// frames posed in both whose pose moved beyond the tolerance
    pub pose_changed: u64,
    /// the largest |Δ| per pose column over the frames posed in both
    pub max_delta: [f64; 6],
    /// the worst changed frames, worst first
    pub worst: Vec<FrameChange>,
}

impl FramesDiff {
    /// Whether the runs agree within the tolerance.
    #[must_use]
    pub fn agree(&self) -> bool {
        self.unmatched == 0 && self.status_changed == 0 && self.pose_changed == 0
    }
}

/// A `frames.csv` read a row at a time, its columns found by name.
struct Frames {
    path: PathBuf,
    reader: csv::Reader<std::io::BufReader<std::fs::File>>,
    seq: usize,
    time: usize,
    status: usize,
    pose: [usize; 6],
    setting: [Option<usize>; 4],
    row: csv::StringRecord,
}

impl Frames {
    fn open(dir: &Path) -> Result<Self> {
        let path = dir.join("frames.csv");
        let file = std::fs::File::open(&path).map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        let mut reader = csv::Reader::from_reader(std::io::BufReader::new(file));
        let csv_error = |e: csv::Error| Error::Csv {
            path: path.clone(),
            message: e.to_string(),
        };
        let header = reader.headers().map_err(csv_error)?.clone();
        let find = |name: &str| header.iter().position(|h| h == name);
        let need = |name: &str| {
            find(name).ok_or_else(|| Error::Csv {
                path: path.clone(),
                message: format!("no column {name:?}"),
            })
        };
        let mut pose = [0; 6];
        for (slot, (name, _)) in pose.iter_mut().zip(POSE_COLUMNS) {
            *slot = need(name)?;
        }
        Ok(Self {
            seq: need("frame_seq")?,
            time: need("device_time_us")?,
            status: need("status")?,
            pose,
            setting: SETTING_COLUMNS.map(find),
            path,
            reader,
            row: csv::StringRecord::new(),
        })
    }

    /// The next row, `false` at the end.
    fn next(&mut self) -> Result<bool> {
        self.reader
            .read_record(&mut self.row)
            .map_err(|e| Error::Csv {
                path: self.path.clone(),
                message: e.to_string(),
            })
    }

    fn cell(&self, i: usize) -> &str {
        self.row.get(i).unwrap_or("")
    }

    fn pose(&self) -> Option<[f64; 6]> {
        let mut p = [0.0; 6];
        for (v, &i) in p.iter_mut().zip(&self.pose) {
            *v = self.cell(i).parse().ok()?;
        }
        Some(p)
    }
}

/// Compares the `frames.csv` of two run directories, keeping the `keep` worst
/// changed frames.
pub fn frames(a: &Path, b: &Path, tolerance: Tolerance, keep: usize) -> Result<FramesDiff> {
    let mut fa = Frames::open(a)?;
    let mut fb = Frames::open(b)?;
    let mut d = FramesDiff::default();
    let mut row = 0u64;
    loop {
        let (more_a, more_b) = (fa.next()?, fb.next()?);
        match (more_a, more_b) {
            (false, false) => break,
            (true, false) => {
                d.rows.0 += 1;
                d.unmatched += 1;
                while fa.next()? {
                    d.rows.0 += 1;
                    d.unmatched += 1;
                }
                break;
            }
            (false, true) => {
                d.rows.1 += 1;
                d.unmatched += 1;
                while fb.next()? {
                    d.rows.1 += 1;
                    d.unmatched += 1;
                }
                break;
            }
            (true, true) => {}
        }
        d.rows.0 += 1;
        d.rows.1 += 1;
        d.compared += 1;
        let setting = fa
            .setting
            .iter()
            .map(|i| i.map(|i| fa.cell(i).to_owned()).unwrap_or_default())
            .collect();
        let status = (fa.cell(fa.status).to_owned(), fb.cell(fb.status).to_owned());
        let same_frame = fa.cell(fa.seq) == fb.cell(fb.seq) && fa.cell(fa.time) == fb.cell(fb.time);
        let change = if !same_frame {
            d.unmatched += 1;
            Some((None, f64::INFINITY))
        } else if status.0 != status.1 {
            d.status_changed += 1;
            Some((None, f64::INFINITY))
        } else if let (Some(pa), Some(pb)) = (fa.pose(), fb.pose()) {
            let mut worst: Option<(&'static str, f64, f64)> = None;
            let mut score = 0.0;
            for (k, (name, angle)) in POSE_COLUMNS.iter().enumerate() {
                let delta = (pa[k] - pb[k]).abs();
                d.max_delta[k] = d.max_delta[k].max(delta);
                let tol = if *angle { tolerance.deg } else { tolerance.mm };
                let s = delta / tol.max(f64::MIN_POSITIVE);
                if delta > tol && s > score {
                    score = s;
                    worst = Some((name, pa[k], pb[k]));
                }
            }
            worst.is_some().then(|| {
                d.pose_changed += 1;
                (worst, score)
            })
        } else {
            None
        };
        if let Some((worst, score)) = change {
            d.worst.push(FrameChange {
                row,
                frame_seq: fa.cell(fa.seq).to_owned(),
                status,
                worst,
                setting,
                score,
            });
            if d.worst.len() > 4 * keep.max(1) {
                trim(&mut d.worst, keep);
            }
        }
        row += 1;
    }
    trim(&mut d.worst, keep);
    Ok(d)
}

/// Keeps the `keep` worst, worst first (in stream order among equals).
fn trim(worst: &mut Vec<FrameChange>, keep: usize) {
    worst.sort_by(|x, y| y.score.total_cmp(&x.score).then(x.row.cmp(&y.row)));
    worst.truncate(keep);
}

/// A run's `summary.csv`, header row included.
pub fn summary(dir: &Path) -> Result<Vec<Vec<String>>> {
    let path = dir.join("summary.csv");
    let file = std::fs::File::open(&path).map_err(|source| Error::Io {
        path: path.clone(),
        source,
    })?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(file);
    reader
        .records()
        .map(|r| {
            r.map(|r| r.iter().map(str::to_owned).collect())
                .map_err(|e| Error::Csv {
                    path: path.clone(),
                    message: e.to_string(),
                })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_provenance_is_named_by_dotted_key() {
        let a = serde_json::json!({
            "version": {"crate": "0.1.0", "commit": "aa"},
            "capture_sha256": "c", "profile_sha256": "p", "method": "refined",
            "options": {"profile": "reference"}, "started_utc": "x"
        });
        let mut b = a.clone();
        b["version"]["commit"] = serde_json::Value::Null;
        b["profile_sha256"] = "q".into();
        b["started_utc"] = "y".into();
        let d = provenance_differences(&a, &b);
        assert_eq!(
            d,
            vec![
                ("version.commit".into(), "aa".into(), "—".into()),
                ("profile_sha256".into(), "p".into(), "q".into()),
            ],
            "the start time is not provenance"
        );
        assert!(provenance_differences(&a, &a).is_empty());
    }
}
