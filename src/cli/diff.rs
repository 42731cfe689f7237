//! `kneebench diff RUN_A RUN_B [--tolerance-deg D] [--tolerance-mm M]`: what differs
//! between two runs (single or batch directories) — provenance, frames whose status
//! or pose changed beyond the tolerance, and `summary.csv` side by side.
//!
//! Exit status 0 when the runs agree within the tolerance, 1 when they do not, 2 when
//! they cannot be compared (different captures, or not runs at all).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;

use crate::report::diff::{self, FramesDiff, POSE_COLUMNS, RunDir, SETTING_COLUMNS, Tolerance};

/// Arguments of `diff`.
#[derive(Debug, Args)]
pub struct DiffArgs {
    /// The first run's directory (`replay --out`).
    pub run_a: PathBuf,
    /// The second run's directory.
    pub run_b: PathBuf,
    /// Largest change of pitch, yaw or roll that still agrees, °.
    #[arg(long, env = "KNEEBENCH_TOLERANCE_DEG", default_value_t = 0.01)]
    pub tolerance_deg: f64,
    /// Largest change of t_x, t_y or t_z that still agrees, mm.
    #[arg(long, env = "KNEEBENCH_TOLERANCE_MM", default_value_t = 0.01)]
    pub tolerance_mm: f64,
    /// Changed frames listed per run, worst first.
    #[arg(long, env = "KNEEBENCH_DIFF_WORST", default_value_t = 10)]
    pub worst: usize,
}

/// How a comparison came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Outcome {
    Agree,
    Differ,
    Incomparable,
}

impl Outcome {
    fn code(self) -> ExitCode {
        ExitCode::from(match self {
            Self::Agree => 0,
            Self::Differ => 1,
            Self::Incomparable => 2,
        })
    }
}

/// Compares the runs; errors exit 2 here (they mean the runs cannot be compared),
/// not 1 like other commands' errors.
pub fn run(args: &DiffArgs) -> ExitCode {
    for (name, t) in [
        ("--tolerance-deg", args.tolerance_deg),
        ("--tolerance-mm", args.tolerance_mm),
    ] {
        if !(t >= 0.0) || !t.is_finite() {
            eprintln!("kneebench: {name} {t}: must be a number ≥ 0");
            return Outcome::Incomparable.code();
        }
    }
    match compare(args) {
        Ok((text, outcome)) => {
            print!("{text}");
            outcome.code()
        }
        Err(e) => {
            eprintln!("kneebench: {}", super::one_line(&e));
            Outcome::Incomparable.code()
        }
    }
}

fn compare(args: &DiffArgs) -> anyhow::Result<(String, Outcome)> {
    let tolerance = Tolerance {
        deg: args.tolerance_deg,
        mm: args.tolerance_mm,
    };
    let a = RunDir::open(&args.run_a)?;
    let b = RunDir::open(&args.run_b)?;
    let mut out = String::new();
    let outcome = match (&a, &b) {
        (RunDir::Single(x), RunDir::Single(y)) => one(x, y, tolerance, args.worst, &mut out)?,
        (RunDir::Batch(xs), RunDir::Batch(ys)) => {
            let names = |v: &[(String, PathBuf)]| v.iter().map(|(n, _)| n.clone()).collect();
            let (na, nb): (Vec<String>, Vec<String>) = (names(xs), names(ys));
            if na != nb {
                let only = |p: &[String], q: &[String]| {
                    p.iter()
                        .filter(|n| !q.contains(n))
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                anyhow::bail!(
                    "the batches hold different captures: only in {:?}: [{}]; only in {:?}: [{}]",
                    args.run_a,
                    only(&na, &nb),
                    args.run_b,
                    only(&nb, &na)
                );
            }
            let mut worst = Outcome::Agree;
            for ((name, x), (_, y)) in xs.iter().zip(ys) {
                let _ = writeln!(out, "== {name}");
                worst = worst.max(one(x, y, tolerance, args.worst, &mut out)?);
                out.push('\n');
            }
            worst
        }
        _ => anyhow::bail!(
            "{:?} and {:?}: one is a single run, the other a batch",
            args.run_a,
            args.run_b
        ),
    };
    let _ = writeln!(
        out,
        "{}",
        match outcome {
            Outcome::Agree => "the runs agree within the tolerance",
            Outcome::Differ => "the runs differ",
            Outcome::Incomparable => "the runs cannot be compared: different captures",
        }
    );
    Ok((out, outcome))
}

/// One pair of runs into `out`.
fn one(
    a: &Path,
    b: &Path,
    tolerance: Tolerance,
    keep: usize,
    out: &mut String,
) -> anyhow::Result<Outcome> {
    let (ia, ib) = (diff::run_info(a)?, diff::run_info(b)?);
    let provenance = diff::provenance_differences(&ia, &ib);
    let _ = writeln!(out, "A {}\nB {}", a.display(), b.display());
    if provenance.is_empty() {
        let _ = writeln!(out, "provenance: the same");
    } else {
        let _ = writeln!(out, "provenance that differs:");
        for (key, x, y) in &provenance {
            let _ = writeln!(out, "  {key}: {x} | {y}");
        }
    }
    if provenance.iter().any(|(k, _, _)| k == "capture_sha256") {
        let _ = writeln!(out, "different captures: frames not compared");
        return Ok(Outcome::Incomparable);
    }
    let d = diff::frames(a, b, tolerance, keep)?;
    frames_text(&d, tolerance, out);
    summary_text(&diff::summary(a)?, &diff::summary(b)?, out);
    Ok(if d.agree() {
        Outcome::Agree
    } else {
        Outcome::Differ
    })
}

fn frames_text(d: &FramesDiff, tolerance: Tolerance, out: &mut String) {
    let _ = writeln!(
        out,
        "frames: {} compared ({} | {} rows), {} changed status, {} changed pose beyond {}° / {} mm, {} unmatched",
        d.compared,
        d.rows.0,
        d.rows.1,
        d.status_changed,
        d.pose_changed,
        tolerance.deg,
        tolerance.mm,
        d.unmatched
    );
    let deltas: Vec<String> = POSE_COLUMNS
        .iter()
        .zip(d.max_delta)
        .map(|((name, _), v)| format!("{name} {}", crate::report::num(v)))
        .collect();
    let _ = writeln!(out, "largest change: {}", deltas.join(", "));
    if d.worst.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        "worst frames:\n  {:>6} {:>10} {:>19} {:>10} {:>12} {:>12} {:>10}  setting",
        "row", "frame_seq", "status A | B", "column", "A", "B", "|Δ|"
    );
    for c in &d.worst {
        let (column, x, y, delta) = match c.worst {
            Some((name, x, y)) => (
                name,
                crate::report::num(x),
                crate::report::num(y),
                crate::report::num((x - y).abs()),
            ),
            None => ("status", String::new(), String::new(), String::new()),
        };
        let setting = setting_text(&c.setting);
        let _ = writeln!(
            out,
            "  {:>6} {:>10} {:>19} {column:>10} {x:>12} {y:>12} {delta:>10}  {setting}",
            c.row,
            c.frame_seq,
            format!("{} | {}", c.status.0, c.status.1),
        );
    }
}

/// A frame's setting ([`SETTING_COLUMNS`]): the label, then the numbers it has.
fn setting_text(cells: &[String]) -> String {
    let mut parts = Vec::new();
    for (name, v) in SETTING_COLUMNS.iter().zip(cells) {
        if v.is_empty() {
            continue;
        }
        parts.push(if *name == "gt_label" {
            format!("{v:?}")
        } else {
            format!("{}={v}", name.trim_start_matches("gt_"))
        });
    }
    if parts.is_empty() {
        "none".to_owned()
    } else {
        parts.join(" ")
    }
}

/// `summary.csv` of both, a row per quantity with A's and B's value in each column.
fn summary_text(a: &[Vec<String>], b: &[Vec<String>], out: &mut String) {
    let _ = writeln!(out, "summary.csv (A | B):");
    let header = a.first().or(b.first()).cloned().unwrap_or_default();
    let mut quantities: Vec<&str> = a
        .iter()
        .skip(1)
        .filter_map(|r| r.first())
        .map(String::as_str)
        .collect();
    for r in b.iter().skip(1) {
        if let Some(q) = r.first() {
            if !quantities.contains(&q.as_str()) {
                quantities.push(q);
            }
        }
    }
    let find = |rows: &[Vec<String>], q: &str| {
        rows.iter()
            .skip(1)
            .find(|r| r.first().is_some_and(|x| x == q))
            .cloned()
            .unwrap_or_default()
    };
    let mut table = vec![header.clone()];
    for q in quantities {
        let (ra, rb) = (find(a, q), find(b, q));
        let mut row = vec![q.to_owned()];
        for i in 1..header.len() {
            let x = ra.get(i).map_or("", String::as_str);
            let y = rb.get(i).map_or("", String::as_str);
            row.push(if x == y || i == 1 {
                x.to_owned()
            } else {
                format!("{x} | {y}")
            });
        }
        table.push(row);
    }
    let widths: Vec<usize> = (0..header.len())
        .map(|i| {
            table
                .iter()
                .map(|r| r.get(i).map_or(0, |c| c.chars().count()))
                .max()
                .unwrap_or(0)
        })
        .collect();
    for r in &table {
        let cells: Vec<String> = r
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c:>w$}"))
            .collect();
        let _ = writeln!(out, "  {}", cells.join("  ").trim_end());
    }
}
