//! The commissioning certificate of one spacer (`kneebench certificate DIR`):
//! `certificate.html`, one self-contained page (every picture inline as a `data:`
//! URI, no script, nothing fetched), and `certificate.json`, the same numbers.
//!
//! It reads only what the run wrote into `DIR` — `frames.csv`, `summary.csv`,
//! `rig.csv`, `registered.csv` and `run.json` (`replay` and `sweep` write them
//! all) — and checks them against each other first: the summary, the rig and the
//! errors after registration are recomputed from `frames.csv`, and the frame count
//! of `run.json` must be `frames.csv`'s. A directory without a sweep or whose logs
//! disagree gets one error naming the file, and nothing is written. Both files
//! are written whole (a temporary file renamed into place); the same run gives
//! the same bytes (no clock is read, the pictures are encoded deterministically).
//!
//! Every number on the page sits in a table cell saying where it comes from
//! (`data-src` the file, `data-row` the row, `data-col` the column), so a reader —
//! or a test — can check each against its source.
//!
//! The acceptance limits are the profile's `[acceptance]`, and the seated height
//! the `t_z` errors are taken against the profile's, as the run recorded them in
//! `run.json`. The pose errors are judged after registration (the rig's
//! scale zero offsets removed; the raw errors are shown beside them), the rig's
//! offsets against the rig limits, and the forces against the load cells.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use serde::Serialize;

use super::rig::{REGISTERED_FILE, RIG_FILE, registered_rows, rig_rows};
use super::run::{FrameCounts, RUN_FILE, RunInfo, Version};
use super::{num, summary_rows};
use crate::analysis::agreement::{BlandAltman, force_agreement};
use crate::analysis::registration::rig_of;
use crate::analysis::{FrameRecord, SweepSummary};
use crate::contact::CrossCheck;
use crate::profile::{AcceptanceSection, Provenance};
use crate::protocol::Info;

/// The page.
pub const HTML_FILE: &str = "certificate.html";
/// The numbers.
pub const JSON_FILE: &str = "certificate.json";

/// Why no certificate could be made.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file of the run is missing, unreadable or disagrees with the others.
    #[error("{path:?}: {reason}")]
    Input {
        /// the file
        path: PathBuf,
        /// what is wrong with it
        reason: String,
    },
    /// A log could not be read or the certificate not written.
    #[error(transparent)]
    Log(#[from] super::Error),
    /// A picture could not be drawn.
    #[error(transparent)]
    Plot(#[from] super::plots::PlotError),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

fn input(path: &Path, reason: impl Into<String>) -> Error {
    Error::Input {
        path: path.to_owned(),
        reason: reason.into(),
    }
}

/// A small CSV file as written: its header and rows of cells.
struct Table {
    path: PathBuf,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn read(path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(input(path, "missing: the run did not write it"));
        }
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(false)
            .from_path(path)
            .map_err(|e| input(path, e.to_string()))?;
        let mut rows = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(|e| input(path, e.to_string()))?;
            rows.push(rec.iter().map(str::to_owned).collect());
        }
        Ok(Self {
            path: path.to_owned(),
            rows,
        })
    }

    /// The cell of the row whose first cell is `row`, in the column named `col`.
    fn cell(&self, row: &str, col: &str) -> Option<&str> {
        let c = self.rows.first()?.iter().position(|h| h == col)?;
        let r = self.rows.iter().skip(1).find(|r| r[0] == row)?;
        r.get(c).map(String::as_str)
    }

    fn number(&self, row: &str, col: &str) -> Option<f64> {
        self.cell(row, col).and_then(|s| s.parse().ok())
    }

    /// Checks the rows against `want` (what `frames.csv` gives): the same rows,
    /// `n` equal, numbers within `tol` (the summary of a replay is accumulated
    /// from the unrounded values, `frames.csv` holds them to 6 decimals).
    fn agrees_with(&self, want: &[Vec<String>], tol: f64) -> Result<()> {
        let name = |r: &[String]| r.first().cloned().unwrap_or_default();
        let have: Vec<String> = self.rows.iter().map(|r| name(r)).collect();
        let expected: Vec<String> = want.iter().map(|r| name(r)).collect();
        if have != expected {
            return Err(input(
                &self.path,
                format!(
                    "rows {:?}, but frames.csv gives {:?}: the logs disagree",
                    have.join(","),
                    expected.join(",")
                ),
            ));
        }
        let header = &want[0];
        for (got, w) in self.rows.iter().zip(want).skip(1) {
            for (k, (a, b)) in got.iter().zip(w).enumerate().skip(2) {
                let same = match (a.parse::<f64>(), b.parse::<f64>()) {
                    (Ok(x), Ok(y)) if header[k] != "n" => (x - y).abs() <= tol * (1.0 + y.abs()),
                    _ => a == b,
                };
                if !same {
                    return Err(input(
                        &self.path,
                        format!(
                            "{} {} is '{a}', but frames.csv gives '{b}': the logs disagree",
                            w[0], header[k]
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// One row of error statistics as a log holds it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorRow {
    /// the quantity (`pitch`, …)
    pub quantity: String,
    /// its unit
    pub unit: String,
    /// the file it is read from
    pub source: &'static str,
    /// samples
    pub n: u64,
    /// largest |error|
    pub max_abs: Option<f64>,
    /// mean |error|
    pub mean_abs: Option<f64>,
    /// mean error
    pub mean: Option<f64>,
    /// sample standard deviation
    pub std: Option<f64>,
    /// root mean square
    pub rms: Option<f64>,
    /// the signed error of largest magnitude
    pub worst: Option<f64>,
}

impl ErrorRow {
    fn read(t: &Table, source: &'static str, quantity: &str) -> Option<Self> {
        let f = |c: &str| t.number(quantity, c);
        Some(Self {
            quantity: quantity.to_owned(),
            unit: t.cell(quantity, "unit")?.to_owned(),
            source,
            n: t.cell(quantity, "n")?.parse().ok()?,
            max_abs: f("max_abs"),
            mean_abs: f("mean_abs"),
            mean: f("mean"),
            std: f("std"),
            rms: f("rms"),
            worst: f("worst"),
        })
    }
}

/// One row of `rig.csv`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigRow {
    /// `pitch0`, `yaw0`, `tx0`, `roll`, `ty`, `tz`
    pub quantity: String,
    /// `deg` or `mm`
    pub unit: String,
    /// the estimate
    pub estimate: Option<f64>,
    /// its σ
    pub sigma: Option<f64>,
    /// frames behind it
    pub n: u64,
}

/// Force–contact cross-checks of the frames under settings, both compartments.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct CrossChecks {
    /// `ok`
    pub ok: u64,
    /// `disagree`
    pub disagree: u64,
    /// `unchecked`
    pub unchecked: u64,
    /// `ok` of those decided, percent (none decided: none)
    pub ok_percent: Option<f64>,
}

/// The Bland–Altman analysis of one compartment
/// ([`crate::analysis::agreement::BlandAltman`]), flat.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Agreement {
    /// `medial` or `lateral`
    pub compartment: &'static str,
    /// pairs
    pub n: u64,
    /// mean of spacer − load cell, N
    pub bias: f64,
    /// sample standard deviation of the differences, N
    pub sd: Option<f64>,
    /// bias − 1.96 sd, N
    pub loa_low: Option<f64>,
    /// bias + 1.96 sd, N
    pub loa_high: Option<f64>,
    /// the larger |limit|, N
    pub loa_max_abs: Option<f64>,
    /// slope of the difference against the mean
    pub slope: Option<f64>,
    /// intercept of that line, N
    pub intercept: Option<f64>,
}

impl From<&BlandAltman> for Agreement {
    fn from(b: &BlandAltman) -> Self {
        Self {
            compartment: b.compartment,
            n: b.difference.n,
            bias: b.difference.mean,
            sd: b.difference.std,
            loa_low: b.loa_low,
            loa_high: b.loa_high,
            loa_max_abs: b.loa_low.zip(b.loa_high).map(|(l, h)| l.abs().max(h.abs())),
            slope: b.slope,
            intercept: b.intercept,
        }
    }
}

/// One line judged against a limit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Judged {
    /// what is judged
    pub what: String,
    /// where the value comes from: file, row, column
    pub source: [String; 3],
    /// the value (none: not measured, which fails)
    pub value: Option<f64>,
    /// the `[acceptance]` key of the limit
    pub limit_key: &'static str,
    /// the limit
    pub limit: f64,
    /// `<=` (|value| at most the limit) or `>=` (the value at least the limit)
    pub comparison: &'static str,
    /// `PASS` or `FAIL`
    pub verdict: &'static str,
}

/// The certificate's numbers (`certificate.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Certificate {
    /// `PASS` when every judged line passes
    pub verdict: &'static str,
    /// the receiver's identity and firmware, and the paired device, from INFO
    pub receiver: Option<Info>,
    /// the profile's own name
    pub profile_name: String,
    /// the profile as named on the command line and where it was found
    pub profile: String,
    /// where it was found
    pub profile_path: String,
    /// SHA-256 of its text
    pub profile_sha256: String,
    /// its calibration provenance and residuals
    pub provenance: Vec<Provenance>,
    /// the capture the run read or recorded (empty: none recorded)
    pub capture: String,
    /// its SHA-256 as it lies on disk
    pub capture_sha256: String,
    /// its size
    pub capture_bytes: u64,
    /// the software that made the run
    pub version: Version,
    /// the run's command, method, options and start
    pub command: String,
    /// the pose method
    pub method: String,
    /// the run's options
    pub options: std::collections::BTreeMap<String, String>,
    /// when the run started, UTC
    pub started_utc: String,
    /// frames by status
    pub frames: FrameCounts,
    /// frames under settings
    pub under_settings: u64,
    /// of them with a pose
    pub posed_under_settings: u64,
    /// the same, percent
    pub posed_percent: f64,
    /// the rig as registered (`rig.csv`)
    pub rig: Vec<RigRow>,
    /// Table 2 and Table 1 for pitch, yaw and tx: raw (`summary.csv`) and after
    /// registration (`registered.csv`)
    pub errors: Vec<ErrorRow>,
    /// the contact quantities (`summary.csv`)
    pub contact: Vec<ErrorRow>,
    /// the force–contact cross-checks
    pub cross_check: CrossChecks,
    /// the force quantities (`summary.csv`), when settings carry loads
    pub force: Vec<ErrorRow>,
    /// the Bland–Altman agreement of the compartment forces with the load cells
    pub agreement: Vec<Agreement>,
    /// the limits as the run recorded them
    pub acceptance: AcceptanceSection,
    /// every judged line
    pub judged: Vec<Judged>,
    /// the pictures on the page, by name
    pub pictures: Vec<String>,
}

/// A certificate and its pictures (name, PNG).
pub struct Made {
    /// the numbers
    pub certificate: Certificate,
    /// the pictures
    pub pictures: Vec<(String, Vec<u8>)>,
}

const POSE_ROWS: [&str; 3] = ["pitch", "yaw", "tx"];
const CONTACT_ROWS: [&str; 6] = [
    "contact_medial_area",
    "contact_medial_x",
    "contact_medial_y",
    "contact_lateral_area",
    "contact_lateral_x",
    "contact_lateral_y",
];
const FORCE_ROWS: [&str; 3] = ["medial", "lateral", "imbalance"];

/// Reads and checks the run in `dir` and makes its certificate.
pub fn make(dir: &Path) -> Result<Made> {
    let frames_csv = dir.join("frames.csv");
    if !frames_csv.is_file() {
        return Err(input(&frames_csv, "missing: no run in this directory"));
    }
    let run_path = dir.join(RUN_FILE);
    if !run_path.is_file() {
        return Err(input(&run_path, "missing: the run did not write it"));
    }
    let run = RunInfo::read(dir)?;
    let records = super::resume::records(&frames_csv)?;
    let under: Vec<&FrameRecord> = records
        .iter()
        .filter(|r| r.truth.setting().is_some())
        .collect();
    if under.is_empty() {
        return Err(input(
            &frames_csv,
            format!(
                "no frame under a setting in its {} rows: not a sweep",
                records.len()
            ),
        ));
    }
    if run.frames.total != records.len() as u64 {
        return Err(input(
            &run_path,
            format!(
                "frames.total is {}, but frames.csv has {} rows: the logs disagree",
                run.frames.total,
                records.len()
            ),
        ));
    }
    let Some(seated) = run.seated_height_mm else {
        return Err(input(
            &run_path,
            "no seated_height_mm: not a run this version can certify",
        ));
    };
    let mut recomputed = SweepSummary::default();
    for r in &records {
        recomputed.on_frame(r, seated);
    }
    let summary = Table::read(&dir.join("summary.csv"))?;
    summary.agrees_with(&summary_rows(&recomputed), 1e-5)?;
    let rig = rig_of(&records, seated);
    let rig_t = Table::read(&dir.join(RIG_FILE))?;
    rig_t.agrees_with(&rig_rows(&rig), 0.0)?;
    let registered = Table::read(&dir.join(REGISTERED_FILE))?;
    registered.agrees_with(&registered_rows(&records, &rig), 0.0)?;

    let rows = |t: &Table, source, names: &[&str]| -> Vec<ErrorRow> {
        names
            .iter()
            .filter_map(|q| ErrorRow::read(t, source, q))
            .collect()
    };
    let mut errors = rows(&summary, "summary.csv", &POSE_ROWS);
    errors.extend(rows(&registered, REGISTERED_FILE, &POSE_ROWS));
    let no_pose: u64 = summary
        .cell("no_pose", "n")
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    let under_settings = under.len() as u64;
    let posed = under_settings.saturating_sub(no_pose);
    let mut cross = CrossChecks::default();
    for r in &under {
        for c in r.contact.cross_check {
            match c {
                CrossCheck::Ok => cross.ok += 1,
                CrossCheck::Disagree => cross.disagree += 1,
                CrossCheck::Unchecked => cross.unchecked += 1,
            }
        }
    }
    let decided = cross.ok + cross.disagree;
    cross.ok_percent = (decided > 0).then(|| percent(cross.ok, decided));
    let rig_rows_read: Vec<RigRow> = rig
        .0
        .iter()
        .map(|q| RigRow {
            quantity: q.quantity.to_owned(),
            unit: q.unit.to_owned(),
            estimate: rig_t.number(q.quantity, "estimate"),
            sigma: rig_t.number(q.quantity, "sigma"),
            n: q.n as u64,
        })
        .collect();
    let agreement = force_agreement(&records)
        .iter()
        .map(Agreement::from)
        .collect();
    let mut c = Certificate {
        verdict: "PASS",
        receiver: run.receiver.clone(),
        profile_name: run.profile_name.clone(),
        profile: run.profile.clone(),
        profile_path: run.profile_path.clone(),
        profile_sha256: run.profile_sha256.clone(),
        provenance: run.provenance.clone(),
        capture: run.capture.clone(),
        capture_sha256: run.capture_sha256.clone(),
        capture_bytes: run.capture_bytes,
        version: run.version.clone(),
        command: run.command.clone(),
        method: run.method.clone(),
        options: run.options.clone(),
        started_utc: run.started_utc.clone(),
        frames: run.frames,
        under_settings,
        posed_under_settings: posed,
        posed_percent: percent(posed, under_settings),
        rig: rig_rows_read,
        errors,
        contact: rows(&summary, "summary.csv", &CONTACT_ROWS),
        cross_check: cross,
        force: rows(&summary, "summary.csv", &FORCE_ROWS),
        agreement,
        acceptance: run.acceptance,
        judged: Vec::new(),
        pictures: Vec::new(),
    };
    c.judged = judge(&c);
    if c.judged.iter().any(|j| j.verdict == "FAIL") {
        c.verdict = "FAIL";
    }
    let plot_rows: Vec<super::plots::PlotRow> =
        records.iter().map(super::plots::PlotRow::from).collect();
    let mut pictures: Vec<(String, Vec<u8>)> = super::plots::heatmaps(&plot_rows)?
        .into_iter()
        .map(|(n, b)| (n.to_owned(), b))
        .collect();
    if let Some(png) = super::plots::agreement_png(&records)? {
        pictures.push((super::plots::AGREEMENT_PNG.to_owned(), png));
    }
    c.pictures = pictures.iter().map(|(n, _)| n.clone()).collect();
    Ok(Made {
        certificate: c,
        pictures,
    })
}

fn percent(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        // as the page prints it, so the page, the JSON and a reader agree
        let p = 100.0 * part as f64 / whole as f64;
        (p * 1e6).round() / 1e6
    }
}

/// Every line the profile's limits judge.
fn judge(c: &Certificate) -> Vec<Judged> {
    let a = &c.acceptance;
    let mut out = Vec::new();
    let mut line = |what: String,
                    source: [&str; 3],
                    value: Option<f64>,
                    limit_key: &'static str,
                    limit: f64,
                    at_least: bool| {
        let pass = value.is_some_and(|v| {
            if at_least {
                v >= limit
            } else {
                v.abs() <= limit
            }
        });
        out.push(Judged {
            what,
            source: source.map(str::to_owned),
            value,
            limit_key,
            limit,
            comparison: if at_least { ">=" } else { "<=" },
            verdict: if pass { "PASS" } else { "FAIL" },
        });
    };
    let reg = |q: &str| {
        c.errors
            .iter()
            .find(|e| e.quantity == q && e.source == REGISTERED_FILE)
    };
    for (q, max_key, max, rms_key, rms) in [
        (
            "pitch",
            "pitch-max-abs-deg",
            a.pitch_max_abs_deg,
            "pitch-rms-deg",
            a.pitch_rms_deg,
        ),
        (
            "yaw",
            "yaw-max-abs-deg",
            a.yaw_max_abs_deg,
            "yaw-rms-deg",
            a.yaw_rms_deg,
        ),
        (
            "tx",
            "tx-max-abs-mm",
            a.tx_max_abs_mm,
            "tx-rms-mm",
            a.tx_rms_mm,
        ),
    ] {
        let e = reg(q);
        line(
            format!("{q} max |error| after registration"),
            [REGISTERED_FILE, q, "max_abs"],
            e.and_then(|e| e.max_abs),
            max_key,
            max,
            false,
        );
        line(
            format!("{q} RMS error after registration"),
            [REGISTERED_FILE, q, "rms"],
            e.and_then(|e| e.rms),
            rms_key,
            rms,
            false,
        );
    }
    line(
        "frames under settings with a pose (%)".to_owned(),
        [JSON_FILE, "frames", "posed_percent"],
        Some(c.posed_percent),
        "posed-min-percent",
        a.posed_min_percent,
        true,
    );
    for r in &c.rig {
        let (key, limit) = if r.unit == "deg" {
            ("rig-max-deg", a.rig_max_deg)
        } else {
            ("rig-max-mm", a.rig_max_mm)
        };
        line(
            format!("rig {} ({})", r.quantity, r.unit),
            [RIG_FILE, &r.quantity, "estimate"],
            r.estimate,
            key,
            limit,
            false,
        );
    }
    for ba in &c.agreement {
        line(
            format!("{} force bias against the load cell (N)", ba.compartment),
            [JSON_FILE, ba.compartment, "bias"],
            Some(ba.bias),
            "force-bias-max-n",
            a.force_bias_max_n,
            false,
        );
        line(
            format!("{} force 95 % limits of agreement (N)", ba.compartment),
            [JSON_FILE, ba.compartment, "loa_max_abs"],
            ba.loa_max_abs,
            "force-loa-max-n",
            a.force_loa_max_n,
            false,
        );
    }
    if let Some(p) = c.cross_check.ok_percent {
        line(
            "force–contact cross-checks ok (%)".to_owned(),
            [JSON_FILE, "cross_check", "ok_percent"],
            Some(p),
            "contact-ok-min-percent",
            a.contact_ok_min_percent,
            true,
        );
    }
    out
}

/// Writes `dir/certificate.html` and `dir/certificate.json` (each whole); returns
/// the certificate.
pub fn write(dir: &Path) -> Result<Certificate> {
    let made = make(dir)?;
    let html = render_html(&made);
    let json = serde_json::to_string_pretty(&made.certificate).map_err(|e| super::Error::Io {
        path: dir.join(JSON_FILE),
        source: e.into(),
    })? + "\n";
    super::write_atomic(&dir.join(JSON_FILE), json.as_bytes())?;
    super::write_atomic(&dir.join(HTML_FILE), html.as_bytes())?;
    Ok(made.certificate)
}

/// Text made safe for HTML.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A number's cell, saying where it comes from; `–` where there is none.
fn cell(src: &str, row: &str, col: &str, v: Option<f64>) -> String {
    format!(
        "<td class=\"num\" data-src=\"{}\" data-row=\"{}\" data-col=\"{}\">{}</td>",
        esc(src),
        esc(row),
        esc(col),
        v.map_or_else(|| "–".to_owned(), num)
    )
}

fn error_table(out: &mut String, rows: &[ErrorRow]) {
    out.push_str(
        "<table><tr><th>quantity</th><th>from</th><th>unit</th><th>n</th><th>max |e|</th>\
         <th>mean |e|</th><th>mean</th><th>σ</th><th>RMS</th><th>worst</th></tr>\n",
    );
    for e in rows {
        let _ = write!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{}</td>",
            esc(&e.quantity),
            esc(e.source),
            esc(&e.unit)
        );
        let s = e.source;
        let q = &e.quantity;
        out.push_str(&cell(s, q, "n", Some(e.n as f64)));
        for (col, v) in [
            ("max_abs", e.max_abs),
            ("mean_abs", e.mean_abs),
            ("mean", e.mean),
            ("std", e.std),
            ("rms", e.rms),
            ("worst", e.worst),
        ] {
            out.push_str(&cell(s, q, col, v));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n");
}

fn kv(out: &mut String, key: &str, value: &str) {
    let _ = writeln!(
        out,
        "<tr><th>{}</th><td class=\"id\">{}</td></tr>",
        esc(key),
        esc(value)
    );
}

/// The page.
#[must_use]
pub fn render_html(made: &Made) -> String {
    let c = &made.certificate;
    let mut o = String::new();
    let serial = c
        .receiver
        .as_ref()
        .map_or("unknown".to_owned(), |i| i.serial.clone());
    let _ = write!(
        o,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>Commissioning certificate {}</title>\n<style>\n\
         body{{font-family:sans-serif;margin:2em;max-width:70em}}\
         table{{border-collapse:collapse;margin:0.5em 0 1.5em}}\
         td,th{{border:1px solid #999;padding:0.2em 0.5em;text-align:left}}\
         td.num{{text-align:right;font-family:monospace}}\
         .PASS{{color:#060;font-weight:bold}}.FAIL{{color:#b00;font-weight:bold}}\
         img{{max-width:100%;border:1px solid #ccc}}\n</style>\n</head>\n<body>\n",
        esc(&serial)
    );
    let _ = writeln!(
        o,
        "<h1>Commissioning certificate</h1>\n<p id=\"verdict\">Verdict: <span class=\"{0}\">{0}</span></p>",
        c.verdict
    );
    o.push_str("<h2>Device and receiver</h2>\n<table>\n");
    match &c.receiver {
        Some(i) => {
            kv(&mut o, "receiver serial", &i.serial);
            kv(
                &mut o,
                "receiver firmware",
                &format!("{}.{}.{}", i.firmware[0], i.firmware[1], i.firmware[2]),
            );
            kv(&mut o, "paired device id", &i.device_id.to_string());
        }
        None => kv(&mut o, "receiver", "no INFO packet in the run"),
    }
    o.push_str("</table>\n<h2>Profile</h2>\n<table>\n");
    kv(&mut o, "name", &c.profile_name);
    kv(&mut o, "named as", &c.profile);
    kv(&mut o, "found at", &c.profile_path);
    kv(&mut o, "sha256", &c.profile_sha256);
    o.push_str("</table>\n");
    if c.provenance.is_empty() {
        o.push_str("<p>No calibration provenance in the profile (nominal values).</p>\n");
    } else {
        o.push_str(
            "<table><tr><th>section</th><th>made</th><th>residual</th><th>value</th></tr>\n",
        );
        for (i, p) in c.provenance.iter().enumerate() {
            for (k, v) in &p.residuals {
                let _ = write!(
                    o,
                    "<tr><td>{}</td><td>{}</td><td>{}</td>",
                    esc(&p.section),
                    esc(&p.made_utc),
                    esc(k)
                );
                o.push_str(&cell(JSON_FILE, &format!("provenance.{i}"), k, Some(*v)));
                o.push_str("</tr>\n");
            }
        }
        o.push_str("</table>\n");
    }
    o.push_str("<h2>Run</h2>\n<table>\n");
    kv(
        &mut o,
        "capture",
        if c.capture.is_empty() {
            "none recorded"
        } else {
            &c.capture
        },
    );
    if !c.capture.is_empty() {
        kv(&mut o, "capture sha256", &c.capture_sha256);
        kv(&mut o, "capture bytes", &c.capture_bytes.to_string());
    }
    kv(
        &mut o,
        "software",
        &format!(
            "kneebench {} ({})",
            c.version.krate,
            c.version.commit.as_deref().unwrap_or("commit unknown")
        ),
    );
    kv(&mut o, "command", &c.command);
    kv(&mut o, "pose method", &c.method);
    let options: Vec<String> = c.options.iter().map(|(k, v)| format!("{k}={v}")).collect();
    kv(&mut o, "options", &options.join(" "));
    kv(&mut o, "started", &c.started_utc);
    o.push_str("</table>\n<table><tr><th>frames</th><th>total</th><th>ok</th><th>no_pose</th><th>bad_frame</th><th>under settings</th><th>posed under settings</th><th>posed %</th></tr>\n<tr><td></td>");
    for (col, v) in [
        ("total", c.frames.total),
        ("ok", c.frames.ok),
        ("no_pose", c.frames.no_pose),
        ("bad_frame", c.frames.bad_frame),
    ] {
        o.push_str(&cell(RUN_FILE, "frames", col, Some(v as f64)));
    }
    o.push_str(&cell(
        JSON_FILE,
        "frames",
        "under_settings",
        Some(c.under_settings as f64),
    ));
    o.push_str(&cell(
        JSON_FILE,
        "frames",
        "posed_under_settings",
        Some(c.posed_under_settings as f64),
    ));
    o.push_str(&cell(
        JSON_FILE,
        "frames",
        "posed_percent",
        Some(c.posed_percent),
    ));
    o.push_str("</tr></table>\n");

    o.push_str("<h2>Rig registration</h2>\n<p>The rig's constant offsets, fitted over the frames of every setting: its scales' zero offsets (measured − set) and its seat off the nominal one.</p>\n<table><tr><th>quantity</th><th>unit</th><th>estimate</th><th>σ</th><th>n</th></tr>\n");
    for r in &c.rig {
        let _ = write!(
            o,
            "<tr><td>{}</td><td>{}</td>",
            esc(&r.quantity),
            esc(&r.unit)
        );
        o.push_str(&cell(RIG_FILE, &r.quantity, "estimate", r.estimate));
        o.push_str(&cell(RIG_FILE, &r.quantity, "sigma", r.sigma));
        o.push_str(&cell(RIG_FILE, &r.quantity, "n", Some(r.n as f64)));
        o.push_str("</tr>\n");
    }
    o.push_str("</table>\n");

    o.push_str("<h2>Pose errors: Table 2 (max / mean |e|, mean, σ) and Table 1 (RMS, worst)</h2>\n<p>Estimate minus setting over the frames under settings; raw (summary.csv) and after removing the scales' zero offsets (registered.csv).</p>\n");
    error_table(&mut o, &c.errors);

    o.push_str("<h2>Contact agreement</h2>\n<p>Contact at the pose against contact at the setting's pose (summary.csv), and the force–contact cross-checks.</p>\n");
    error_table(&mut o, &c.contact);
    o.push_str("<table><tr><th>cross-checks</th><th>ok</th><th>disagree</th><th>unchecked</th><th>ok % of decided</th></tr>\n<tr><td></td>");
    for (col, v) in [
        ("ok", Some(c.cross_check.ok as f64)),
        ("disagree", Some(c.cross_check.disagree as f64)),
        ("unchecked", Some(c.cross_check.unchecked as f64)),
        ("ok_percent", c.cross_check.ok_percent),
    ] {
        o.push_str(&cell(JSON_FILE, "cross_check", col, v));
    }
    o.push_str("</tr></table>\n");

    o.push_str("<h2>Force agreement</h2>\n");
    if c.agreement.is_empty() {
        o.push_str("<p>No setting carried load-cell readings.</p>\n");
    } else {
        error_table(&mut o, &c.force);
        o.push_str("<p>Bland–Altman, spacer − load cell per compartment: bias, 95 % limits of agreement (bias ± 1.96 σ), proportional bias (slope of the difference against the mean).</p>\n<table><tr><th>compartment</th><th>n</th><th>bias (N)</th><th>σ (N)</th><th>lower limit (N)</th><th>upper limit (N)</th><th>slope</th><th>intercept (N)</th></tr>\n");
        for ba in &c.agreement {
            let k = ba.compartment;
            let _ = write!(o, "<tr><td>{k}</td>");
            for (col, v) in [
                ("n", Some(ba.n as f64)),
                ("bias", Some(ba.bias)),
                ("sd", ba.sd),
                ("loa_low", ba.loa_low),
                ("loa_high", ba.loa_high),
                ("slope", ba.slope),
                ("intercept", ba.intercept),
            ] {
                o.push_str(&cell(JSON_FILE, k, col, v));
            }
            o.push_str("</tr>\n");
        }
        o.push_str("</table>\n");
    }

    o.push_str("<h2>Acceptance</h2>\n<table><tr><th>line</th><th>value</th><th></th><th>limit</th><th>verdict</th></tr>\n");
    for j in &c.judged {
        let _ = write!(o, "<tr><td>{}</td>", esc(&j.what));
        o.push_str(&cell(&j.source[0], &j.source[1], &j.source[2], j.value));
        let _ = write!(
            o,
            "<td>{}</td>",
            if j.comparison == "<=" {
                "|·| ≤"
            } else {
                "≥"
            }
        );
        o.push_str(&cell(RUN_FILE, "acceptance", j.limit_key, Some(j.limit)));
        let _ = writeln!(o, "<td class=\"{0}\">{0}</td></tr>", j.verdict);
    }
    o.push_str("</table>\n<h2>Pictures</h2>\n");
    let b64 = base64::engine::general_purpose::STANDARD;
    for (name, png) in &made.pictures {
        let _ = writeln!(
            o,
            "<figure><img alt=\"{0}\" src=\"data:image/png;base64,{1}\"><figcaption>{0}</figcaption></figure>",
            esc(name),
            b64.encode(png)
        );
    }
    o.push_str("</body>\n</html>\n");
    o
}
