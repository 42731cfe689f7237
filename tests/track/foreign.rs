//! The tracker on frames rendered by a second, independent image model
//! (`tests/scripts/foreign_render.py`: numpy ray casting from
//! `reference-device.md` alone, with its own lighting, texture, highlights, blur
//! and noise, encoded by `../shared/tools/kcap.py`): what captures made elsewhere
//! to the spec look like. A knee in free motion is posed on every frame within
//! bounds and within the σ it reports, with rows lost on the radio as without;
//! the seated bench's errors meet the profile's acceptance limits, and on dark,
//! noisy frames every setting reached through the platform's moves is posed.

use crate::support::logs;
use crate::support::sweeps;

use std::path::{Path, PathBuf};
use std::process::Command;

/// The renderer and what it needs (python3 with numpy, `../shared/tools/kcap.py`),
/// or why the test cannot run here.
fn renderer() -> Result<PathBuf, String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    if !root.join("../shared/tools/kcap.py").is_file() {
        return Err("../shared/tools/kcap.py is not beside the repository".into());
    }
    let numpy = Command::new("python3")
        .args(["-c", "import numpy"])
        .output()
        .map_err(|e| format!("no python3: {e}"))?;
    if !numpy.status.success() {
        return Err("python3 has no numpy (.ci/run installs it)".into());
    }
    Ok(root.join("tests/scripts/foreign_render.py"))
}

/// Renders a capture with `args` into `dir`, replays it, and returns the frames'
/// rows with their truths (the truth file's entries, by frame).
fn render_and_replay(
    dir: &Path,
    name: &str,
    args: &[&str],
) -> Option<Vec<(std::collections::HashMap<String, String>, serde_json::Value)>> {
    let script = match renderer() {
        Ok(s) => s,
        Err(why) => {
            eprintln!("skipped: {why}");
            return None;
        }
    };
    let cap = dir.join(format!("{name}.kcap"));
    let truth = dir.join(format!("{name}.json"));
    let o = Command::new("python3")
        .arg(&script)
        .arg(&cap)
        .arg(&truth)
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "foreign_render.py {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let out = dir.join(name);
    sweeps::replay(&cap, &out);
    let truth: serde_json::Value = serde_json::from_slice(&std::fs::read(&truth).unwrap()).unwrap();
    let truths = truth["frames"].as_array().unwrap().clone();
    let rows = logs::rows(&out.join("frames.csv"));
    assert_eq!(rows.len(), truths.len(), "a row per frame rendered");
    Some(rows.into_iter().zip(truths).collect())
}

/// A replay's `summary.csv` rows by quantity.
fn summary(
    out: &Path,
) -> std::collections::HashMap<String, std::collections::HashMap<String, String>> {
    logs::rows(&out.join("summary.csv"))
        .into_iter()
        .map(|r| (r["quantity"].clone(), r))
        .collect()
}

fn num(row: &std::collections::HashMap<String, String>, col: &str) -> f64 {
    row[col]
        .parse()
        .unwrap_or_else(|_| panic!("{col}: {:?} ({})", row[col], row["reason"]))
}

/// A knee in free motion rendered with `args`: every frame posed, each error within
/// its bound and within four of the σ the frame reports.
fn free_motion_is_posed_within_its_sigma(name: &str, args: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let Some(frames) = render_and_replay(dir.path(), name, args) else {
        return;
    };
    // (column, its σ's column, the largest error allowed)
    let quantities = [
        ("pitch_deg", "pitch_sd_deg", 0.5),
        ("yaw_deg", "yaw_sd_deg", 0.25),
        ("roll_deg", "roll_sd_deg", 0.5),
        ("tx_mm", "tx_sd_mm", 0.15),
        ("ty_mm", "ty_sd_mm", 0.25),
        ("tz_mm", "tz_sd_mm", 0.15),
    ];
    let true_value = |t: &serde_json::Value, col: &str| -> f64 {
        match col {
            "tx_mm" => t["t_mm"][0].as_f64(),
            "ty_mm" => t["t_mm"][1].as_f64(),
            "tz_mm" => t["t_mm"][2].as_f64(),
            angle => t[angle].as_f64(),
        }
        .unwrap()
    };
    let mut worst = [0.0f64; 6];
    for (row, truth) in &frames {
        let seq = &row["frame_seq"];
        assert_eq!(row["status"], "ok", "{name} frame {seq}: {}", row["reason"]);
        for (k, (col, sd, limit)) in quantities.iter().enumerate() {
            let e = num(row, col) - true_value(truth, col);
            let s = num(row, sd);
            worst[k] = worst[k].max(e.abs());
            assert!(
                e.abs() <= *limit,
                "{name} frame {seq} {col}: error {e:+.4} (limit {limit})"
            );
            assert!(
                e.abs() <= 4.0 * s,
                "{name} frame {seq} {col}: error {e:+.4} against its σ {s:.4}"
            );
        }
    }
    eprintln!("{name}: largest errors (pitch, yaw, roll °; t mm): {worst:.3?}");
}

#[test]
fn a_knee_in_free_motion_rendered_elsewhere_is_posed_on_every_frame_within_its_sigma() {
    free_motion_is_posed_within_its_sigma(
        "free",
        &[
            "--motion",
            "free",
            "--frames",
            "40",
            "--noise",
            "4",
            "--defocus",
            "0.7",
            "--seed",
            "1",
        ],
    );
}

#[test]
fn rows_lost_on_the_radio_leave_every_frame_of_free_motion_rendered_elsewhere_posed() {
    // a tenth of the rows lost, in runs of one to three (about 19 a frame)
    free_motion_is_posed_within_its_sigma(
        "lossy",
        &[
            "--motion", "free", "--frames", "40", "--noise", "4", "--loss", "0.1", "--seed", "3",
        ],
    );
}

#[test]
fn the_seated_bench_rendered_elsewhere_meets_the_acceptance_limits() {
    let dir = tempfile::tempdir().unwrap();
    let Some(frames) = render_and_replay(
        dir.path(),
        "bench",
        &[
            "--motion", "bench", "--frames", "40", "--noise", "4", "--seed", "4",
        ],
    ) else {
        return;
    };
    assert!(
        frames.iter().all(|(r, _)| r["status"] == "ok"),
        "every frame under a setting posed"
    );
    let summary = summary(&dir.path().join("bench"));
    // the reference profile's `[acceptance]` limits: RMS and largest error
    for (q, rms, max) in [("pitch", 0.25, 0.5), ("yaw", 0.25, 0.5), ("tx", 0.1, 0.25)] {
        let (r, m) = (num(&summary[q], "rms"), num(&summary[q], "max_abs"));
        eprintln!("{q}: RMS {r}, max {m}");
        assert!(
            r <= rms && m <= max,
            "{q}: RMS {r} (limit {rms}), max {m} (limit {max})"
        );
        assert_eq!(num(&summary[q], "n") as usize, frames.len());
    }
}

#[test]
fn on_a_dark_noisy_bench_the_frames_tracked_through_the_platforms_moves_are_all_posed() {
    // σ 8/255 and a defocus of 1 px on frames a third darker than the simulator's
    // `harsh`: at `t_x` = 15 mm the far condyle lies dim at the image circle's edge,
    // and the outline alone (or the pitch scan of the few markers in view) can lead a
    // tracked start astray
    let dir = tempfile::tempdir().unwrap();
    let Some(frames) = render_and_replay(
        dir.path(),
        "dark",
        &[
            "--motion",
            "bench",
            "--frames",
            "40",
            "--moves",
            "4",
            "--noise",
            "8",
            "--defocus",
            "1.0",
            "--exposure",
            "0.6",
            "--seed",
            "6",
        ],
    ) else {
        return;
    };
    let settings: Vec<_> = frames
        .iter()
        .filter(|(r, _)| r["gt_kind"] == "setting")
        .collect();
    assert_eq!(settings.len(), 26);
    for (r, _) in &settings {
        assert_eq!(
            r["status"], "ok",
            "frame {} ({}): {}",
            r["frame_seq"], r["gt_label"], r["reason"]
        );
    }
    let summary = summary(&dir.path().join("dark"));
    for (q, rms) in [("pitch", 0.25), ("yaw", 0.25), ("tx", 0.1)] {
        let r = num(&summary[q], "rms");
        eprintln!("dark bench {q}: RMS {r}");
        assert!(r <= rms, "{q}: RMS {r} (limit {rms})");
    }
}
