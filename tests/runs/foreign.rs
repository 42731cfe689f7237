//! Acceptance of issue 2: a capture made by another implementation of the spec
//! (`../shared/tools/kcap.py`, driven by `tests/scripts/foreign_capture.py`) replays:
//! every FRAME has its row, forces within 0.01 N of the encoded loads, damage counted,
//! and `kneebench info --json` agrees with the independent checker `kcap-check`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn shared_tools() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/tools");
    p.join("kcap.py").is_file().then_some(p)
}

fn python() -> Option<&'static str> {
    Command::new("python3")
        .arg("--version")
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|_| "python3")
}

fn kneebench(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(args)
        .output()
        .expect("run kneebench")
}

#[test]
fn foreign_capture_replays_and_counts_match_the_checker() {
    let (Some(py), Some(tools)) = (python(), shared_tools()) else {
        eprintln!("skipped: python3 or ../shared/tools/kcap.py not available");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("foreign.kcap");
    let expect_path = dir.path().join("expect.json");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/foreign_capture.py");
    let st = Command::new(py)
        .arg(&script)
        .arg(&cap)
        .arg(&expect_path)
        .arg(&tools)
        .status()
        .unwrap();
    assert!(st.success());
    let expect: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&expect_path).unwrap()).unwrap();

    let out = dir.path().join("out");
    let o = kneebench(&[
        "replay",
        cap.to_str().unwrap(),
        "--profile",
        "reference",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = String::from_utf8(o.stdout).unwrap();
    assert_eq!(line.lines().count(), 1, "one-line summary: {line}");
    assert!(
        o.stderr.is_empty(),
        "no progress when stderr is not a terminal"
    );

    let mut rdr = csv::Reader::from_path(out.join("frames.csv")).unwrap();
    let headers = rdr.headers().unwrap().clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("column {name}"))
    };
    let rows: Vec<csv::StringRecord> = rdr.records().map(Result::unwrap).collect();
    let frames = expect["frames"].as_array().unwrap();
    assert_eq!(rows.len(), frames.len(), "one row per accepted FRAME");
    for (row, want) in rows.iter().zip(frames) {
        assert_eq!(row[col("frame_seq")], want["frame_seq"].to_string());
        match want["loads_n"].as_array() {
            Some(loads) => {
                for (i, l) in loads.iter().enumerate() {
                    let got: f64 = row[col(&format!("f{i}_n"))].parse().unwrap();
                    assert!(
                        (got - l.as_f64().unwrap()).abs() <= 0.01,
                        "frame {} ch {i}: {got} vs {l}",
                        want["frame_seq"]
                    );
                }
                let m: f64 = row[col("medial_n")].parse().unwrap();
                let l: f64 = row[col("lateral_n")].parse().unwrap();
                let imb: f64 = row[col("imbalance_n")].parse().unwrap();
                assert!((m - l - imb).abs() < 1e-5);
            }
            None => assert_eq!(&row[col("f0_n")], "", "a rejected block has no forces"),
        }
        let kind = want["kind"].as_str().unwrap();
        assert_eq!(&row[col("gt_label")], want["label"].as_str().unwrap_or(""));
        if kind == "moving" {
            assert_eq!(&row[col("gt_pitch_deg")], "", "numbers empty under moving");
        } else {
            assert!(!row[col("gt_pitch_deg")].is_empty());
        }
        assert!(["ok", "no_pose", "bad_frame"].contains(&&row[col("status")]));
    }

    // summary.csv: the quantities, and no_pose counting frames under settings only
    let mut s = csv::Reader::from_path(out.join("summary.csv")).unwrap();
    assert_eq!(
        s.headers().unwrap().iter().collect::<Vec<_>>(),
        [
            "quantity", "unit", "n", "max_abs", "mean_abs", "mean", "std", "rms", "worst"
        ]
    );
    let srows: Vec<csv::StringRecord> = s.records().map(Result::unwrap).collect();
    let q: Vec<&str> = srows.iter().map(|r| &r[0]).collect();
    for want in [
        "pitch",
        "yaw",
        "tx",
        "medial",
        "lateral",
        "imbalance",
        "no_pose",
    ] {
        assert!(q.contains(&want), "{want} in {q:?}");
    }
    let under_settings = frames.iter().filter(|f| f["kind"] == "setting").count();
    assert_eq!(
        &srows.last().unwrap()[2],
        under_settings.to_string().as_str()
    );
    let medial = srows.iter().find(|r| &r[0] == "medial").unwrap();
    let with_loads_and_forces = frames
        .iter()
        .filter(|f| f["label"] == "p30 y-5 t10" && !f["loads_n"].is_null())
        .count();
    assert_eq!(&medial[2], with_loads_and_forces.to_string().as_str());

    // the summary is the statistics of frames.csv, recomputed independently
    let check = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/summary_check.py");
    let o = Command::new(py).arg(&check).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));

    // by_setting.csv: one row per setting stretch, with its frame count
    let mut b = csv::Reader::from_path(out.join("by_setting.csv")).unwrap();
    let brows: Vec<csv::StringRecord> = b.records().map(Result::unwrap).collect();
    assert_eq!(brows.len(), 2, "two settings, the moving stretch is none");
    assert_eq!(&brows[0][1], "p30 y-5 t10");
    assert_eq!(&brows[0][7], "4");

    // info --json against kcap-check
    let o = kneebench(&["info", cap.to_str().unwrap(), "--json"]);
    assert!(o.status.success());
    let ours: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let theirs = Command::new(py)
        .arg(tools.join("kcap-check"))
        .arg(&cap)
        .output()
        .unwrap();
    let theirs: serde_json::Value = serde_json::from_slice(&theirs.stdout).unwrap();
    for k in [
        "garbage_bytes",
        "bad_crc",
        "too_long",
        "unknown_type",
        "short_payload",
        "bad_flags",
        "truncated",
    ] {
        assert_eq!(ours["parse"][k], theirs[k], "{k}");
    }
    assert_eq!(ours["link"]["frames"], theirs["frames"]);
    assert_eq!(
        ours["link"]["force_blocks_rejected"],
        theirs["force_block_rejected"]
    );
    for (code, name) in [
        ("0x1", "FRAME"),
        ("0x2", "STATUS"),
        ("0x3", "INFO"),
        ("0x80", "HOST_TIME"),
        ("0x81", "ANNOTATION"),
        ("0x10", "START_STREAM"),
    ] {
        assert_eq!(ours["packets"][name], theirs["packets"][code], "{name}");
    }
    assert_eq!(ours["receiver"]["serial"], "KBRX-FOREIGN");
}

/// Replays `capture` with `profile` into `out`, which must fail with one line on
/// standard error; that line.
fn replay_fails(capture: &str, profile: &str, out: &std::path::Path) -> String {
    let o = kneebench(&[
        "replay",
        capture,
        "--profile",
        profile,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8(o.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    err
}

#[test]
fn unusable_input_fails_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let err = replay_fails("/no/such/capture.kcap", "reference", &out);
    assert!(err.contains("/no/such/capture.kcap"), "{err}");
    assert_eq!(
        err.matches("os error 2").count(),
        1,
        "the cause once: {err}"
    );
    let cap = dir.path().join("empty.kcap");
    std::fs::write(&cap, b"").unwrap();
    let err = replay_fails(cap.to_str().unwrap(), "no-such-profile", &out);
    assert!(err.contains("\"no-such-profile\" not found"), "{err}");
    // an empty capture is a valid, empty replay
    let o = kneebench(&[
        "replay",
        cap.to_str().unwrap(),
        "--profile",
        "reference",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let frames = std::fs::read_to_string(out.join("frames.csv")).unwrap();
    assert_eq!(frames.lines().count(), 1, "header only");
}
