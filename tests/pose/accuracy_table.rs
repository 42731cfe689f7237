//! Issue 5: `kneebench accuracy` on a handful of settings: both methods' rows are in the
//! table, the two methods saw the same frames but solved them differently, and every
//! number of the table is the run's summary.csv, which `tests/scripts/summary_check.py`
//! recomputes independently from its frames.csv.

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

fn csv_rows(path: &Path) -> Vec<HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let headers = r.headers().unwrap().clone();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            headers
                .iter()
                .zip(rec.iter())
                .map(|(h, v)| (h.to_owned(), v.to_owned()))
                .collect()
        })
        .collect()
}

/// `kneebench accuracy --out OUT --plan PLAN` with the whitespace-separated
/// `extra` arguments.
fn accuracy(out: &Path, plan: &Path, extra: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(["accuracy", "--out", out.to_str().unwrap(), "--plan"])
        .arg(plan)
        .args(extra.split_whitespace())
        .output()
        .unwrap()
}

#[test]
fn table_has_both_methods_and_equals_the_frames_statistics() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.csv");
    std::fs::write(
        &plan,
        "pitch_deg,yaw_deg,tx_mm\n0,0,0\n30,5,5\n60,-5,-5\n85,10,10\n",
    )
    .unwrap();
    let out = dir.path().join("acc");
    let run = || accuracy(&out, &plan, "-k 2 --resolution 240 --seed 3 --jobs 2");
    let o = run();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8(o.stdout).unwrap();
    let md = std::fs::read_to_string(out.join("accuracy.md")).unwrap();
    assert_eq!(stdout, md, "the table printed is the one written");

    let table = csv_rows(&out.join("accuracy.csv"));
    for method in ["paper-p4p", "refined"] {
        let run_dir = out.join(format!("240-{method}"));
        // accuracy.csv holds the run's summary.csv, row for row
        let summary = csv_rows(&run_dir.join("summary.csv"));
        let mine: Vec<_> = table
            .iter()
            .filter(|r| r["resolution"] == "240" && r["method"] == method)
            .map(|r| {
                let mut r = r.clone();
                r.remove("resolution");
                r.remove("method");
                r
            })
            .collect();
        assert_eq!(mine, summary, "{method}: accuracy.csv vs summary.csv");
        // and the markdown rows are those numbers rounded
        for q in ["pitch", "yaw", "tx"] {
            let s = summary.iter().find(|r| r["quantity"] == q).unwrap();
            let line = md
                .lines()
                .find(|l| l.starts_with(&format!("| 240² | {method} | {q} |")))
                .unwrap_or_else(|| panic!("no {method} {q} row in\n{md}"));
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            assert_eq!(cells[4], s["n"], "{line}");
            if s["n"] != "0" {
                for (cell, col) in cells[5..11]
                    .iter()
                    .zip(["max_abs", "mean_abs", "mean", "std", "rms", "worst"])
                {
                    if *cell == "–" {
                        assert_eq!(s[col], "", "{method} {q} {col}: {line}");
                        continue;
                    }
                    let shown: f64 = cell.trim_end_matches(['°', 'm', ' ']).parse().unwrap();
                    let full: f64 = s[col].parse().unwrap();
                    assert!((shown - full).abs() <= 5.1e-4, "{method} {q} {col}: {line}");
                }
            }
        }
        let no_pose = &summary.iter().find(|r| r["quantity"] == "no_pose").unwrap()["n"];
        let frames = csv_rows(&run_dir.join("frames.csv"));
        let under = frames.iter().filter(|r| r["gt_kind"] == "setting").count();
        assert_eq!(under, 8, "{method}: 2 frames under each of 4 settings");
        let with_pose = under - no_pose.parse::<usize>().unwrap();
        assert!(
            md.contains(&format!(
                "| 240² | {method} | {under} | {with_pose} | {no_pose} |"
            )),
            "{method}: no-pose row in\n{md}"
        );
        // the σ calibration row: RMS of (error / reported σ) over frames.csv
        let line = md
            .lines()
            .rfind(|l| l.starts_with(&format!("| 240² | {method} |")))
            .unwrap();
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        for (cell, (q, gt, sd)) in cells[3..6].iter().zip([
            ("pitch_deg", "gt_pitch_deg", "pitch_sd_deg"),
            ("yaw_deg", "gt_yaw_deg", "yaw_sd_deg"),
            ("tx_mm", "gt_tx_mm", "tx_sd_mm"),
        ]) {
            let z: Vec<f64> = frames
                .iter()
                .filter(|r| r["gt_kind"] == "setting" && r["status"] == "ok" && !r[sd].is_empty())
                .map(|r| {
                    let f = |c: &str| r[c].parse::<f64>().unwrap();
                    (f(q) - f(gt)) / f(sd)
                })
                .collect();
            if z.is_empty() {
                assert_eq!(*cell, "–", "{method} {q}: {line}");
                continue;
            }
            let rms = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
            let shown: f64 = cell
                .parse()
                .unwrap_or_else(|_| panic!("{method} {q}: {line}"));
            // frames.csv rounds σ to 6 significant digits
            assert!(
                (shown - rms).abs() <= 0.0051,
                "{method} {q}: {shown} vs {rms:.4}: {line}"
            );
        }
        // the independent recomputation of summary.csv from frames.csv
        if Command::new("python3")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
        {
            let check =
                Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/summary_check.py");
            let o = Command::new("python3")
                .arg(check)
                .arg(&run_dir)
                .output()
                .unwrap();
            assert!(
                o.status.success(),
                "{method}: {}",
                String::from_utf8_lossy(&o.stdout)
            );
        } else {
            eprintln!("python3 missing: summary_check.py skipped");
        }
    }

    // same frames (the simulator is deterministic), different solvers
    let p4p = csv_rows(&out.join("240-paper-p4p/frames.csv"));
    let refined = csv_rows(&out.join("240-refined/frames.csv"));
    assert_eq!(p4p.len(), refined.len());
    for (a, b) in p4p.iter().zip(&refined) {
        assert_eq!(a["device_time_us"], b["device_time_us"]);
        assert_eq!(a["gt_label"], b["gt_label"]);
    }
    let differ = p4p
        .iter()
        .zip(&refined)
        .filter(|(a, b)| a["status"] == "ok" && b["status"] == "ok")
        .filter(|(a, b)| a["pitch_deg"] != b["pitch_deg"])
        .count();
    assert!(differ > 0, "the two methods gave identical poses");

    // run again: resumed, the same table; other parameters are refused
    let o = run();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(out.join("accuracy.md")).unwrap(),
        md
    );
    let o = accuracy(&out, &plan, "-k 3 --resolution 240 --seed 3");
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("k=2"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn replay_with_a_method_gives_the_sweeps_rows() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.csv");
    std::fs::write(&plan, "pitch_deg,yaw_deg,tx_mm\n20,0,0\n50,5,-5\n").unwrap();
    let capture = dir.path().join("sweep.kcap");
    let (swept, replayed) = (dir.path().join("swept"), dir.path().join("replayed"));
    let o = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args([
            "sweep",
            "--simulate",
            "--method",
            "paper-p4p",
            "-k",
            "2",
            "--plan",
        ])
        .arg(&plan)
        .arg("--capture")
        .arg(&capture)
        .arg("--out")
        .arg(&swept)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for (method, out) in [
        ("paper-p4p", replayed.clone()),
        ("refined", dir.path().join("r2")),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_kneebench"))
            .arg("replay")
            .arg(&capture)
            .args(["--method", method, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let a = std::fs::read_to_string(swept.join("frames.csv")).unwrap();
    let b = std::fs::read_to_string(replayed.join("frames.csv")).unwrap();
    assert!(a == b, "replayed with the sweep's method: the same rows");
    let c = std::fs::read_to_string(dir.path().join("r2/frames.csv")).unwrap();
    assert_eq!(a.lines().count(), c.lines().count());
    assert!(a != c, "replayed with the other method: other poses");
    // a receiver's sweep has no --method
    let o = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args([
            "sweep",
            "--method",
            "paper-p4p",
            "--port",
            "/nonexistent",
            "--out",
        ])
        .arg(dir.path().join("live"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("needs --simulate"));
}

/// `--keep-capture` records each sweep's stream beside its frames.csv, and
/// `kneebench replay` of that capture solves every frame to the same pose.
#[test]
fn a_kept_capture_replays_to_the_same_poses() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.csv");
    std::fs::write(&plan, "pitch_deg,yaw_deg,tx_mm\n20,5,5\n50,-5,-10\n").unwrap();
    let out = dir.path().join("acc");
    let o = accuracy(
        &out,
        &plan,
        "-k 2 --resolution 240 --method refined --keep-capture",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run_dir = out.join("240-refined");
    let capture = run_dir.join("capture.kcap");
    assert!(capture.is_file(), "no {capture:?}");
    let again = dir.path().join("replay");
    let o = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .arg("replay")
        .arg(&capture)
        .args(["--out", again.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let pose_of = |path: &Path| -> Vec<(String, String, String, String)> {
        csv_rows(path)
            .into_iter()
            .map(|r| {
                (
                    r["frame_seq"].clone(),
                    r["pitch_deg"].clone(),
                    r["yaw_deg"].clone(),
                    r["tx_mm"].clone(),
                )
            })
            .collect()
    };
    let swept = pose_of(&run_dir.join("frames.csv"));
    let replayed = pose_of(&again.join("frames.csv"));
    let with_pose = swept.iter().filter(|r| !r.1.is_empty()).count();
    assert!(with_pose >= 4, "{with_pose} frames with a pose");
    assert_eq!(swept, replayed, "the sweep's poses against the replay's");
}
