//! Batch replays and their provenance: several captures in parallel give the files
//! of single replays, a bad one among them is named and the others still run, and
//! `run.json` hashes what the run read. `kneebench diff` tells identical runs
//! (exit 0) from runs under another profile (1) and runs of other captures (2).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use sha2::{Digest, Sha256};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn capture(name: &str) -> PathBuf {
    root().join("captures").join(name)
}

fn kneebench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(args)
        .output()
        .expect("run kneebench")
}

fn replay(captures: &[&Path], out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["replay"];
    args.extend(captures.iter().map(|c| c.to_str().unwrap()));
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(extra);
    kneebench(&args)
}

fn sha256_file(p: &Path) -> String {
    // the test's own hex, not the crate's
    Sha256::digest(std::fs::read(p).unwrap())
        .iter()
        .fold(String::new(), |s, b| s + &format!("{b:02x}"))
}

fn run_json(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("run.json")).unwrap()).unwrap()
}

const LOGS: [&str; 4] = [
    "frames.csv",
    "summary.csv",
    "by_setting.csv",
    "trajectory.csv",
];

/// Short fixtures (1, 1 and 5 frames) so the debug build stays quick.
const FIXTURES: [&str; 3] = [
    "harsh-one-blob-pitch-beyond-a-knee-240.kcap.zst",
    "harsh-two-rounds-a-pair-off-240.kcap.zst",
    "harsh-cut-markers-240.kcap.zst",
];

#[test]
fn a_batch_gives_the_files_of_single_replays_and_names_the_bad_captures() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.kcap");
    let not_a_capture = dir.path().join("notes.kcap");
    std::fs::write(&not_a_capture, "bench notes, not a capture\n").unwrap();
    let caps: Vec<PathBuf> = FIXTURES.iter().map(|f| capture(f)).collect();

    let batch = dir.path().join("batch");
    let inputs: Vec<&Path> = vec![&caps[0], &missing, &caps[1], &not_a_capture, &caps[2]];
    let o = replay(&inputs, &batch, &["--jobs", "2"]);
    let stdout = String::from_utf8(o.stdout).unwrap();
    let stderr = String::from_utf8(o.stderr).unwrap();
    assert_eq!(o.status.code(), Some(1), "some failed: {stderr}");
    assert!(
        stderr
            .lines()
            .any(|l| l.contains("missing.kcap") && l.contains("os error 2")),
        "{stderr}"
    );
    assert!(
        stderr
            .lines()
            .any(|l| l.contains("notes.kcap") && l.contains("not a capture")),
        "{stderr}"
    );
    assert!(stderr.contains("2 of 5 captures failed"), "{stderr}");
    assert_eq!(
        stdout.lines().count(),
        3,
        "a line per replayed capture: {stdout}"
    );
    assert!(!batch.join("missing").exists() && !batch.join("notes").exists());

    for (fixture, cap) in FIXTURES.iter().zip(&caps) {
        let stem = fixture.trim_end_matches(".kcap.zst");
        assert!(
            stdout
                .lines()
                .any(|l| l.contains(fixture) && l.contains("replayed")),
            "{stdout}"
        );
        let single = dir.path().join(format!("single-{stem}"));
        let o = replay(&[cap.as_path()], &single, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for log in LOGS {
            let a = std::fs::read(single.join(log)).unwrap();
            let b = std::fs::read(batch.join(stem).join(log)).unwrap();
            assert!(a == b, "{stem}/{log} differs from the single replay's");
        }
        let info = run_json(&batch.join(stem));
        assert_eq!(info["capture_sha256"], sha256_file(cap), "{stem}");
        assert_eq!(info["capture_bytes"], std::fs::metadata(cap).unwrap().len());
        assert_eq!(info["capture_compressed"], true);
        assert_eq!(
            info["profile_sha256"],
            sha256_file(&root().join("profiles/reference.toml"))
        );
        assert_eq!(info["version"]["crate"], env!("CARGO_PKG_VERSION"));
        assert_eq!(info["method"], "refined");
        let rows = std::fs::read_to_string(single.join("frames.csv"))
            .unwrap()
            .lines()
            .count()
            - 1;
        let f = &info["frames"];
        assert_eq!(f["total"], rows as u64, "{stem}");
        assert_eq!(
            f["total"].as_u64(),
            Some(
                f["ok"].as_u64().unwrap()
                    + f["no_pose"].as_u64().unwrap()
                    + f["bad_frame"].as_u64().unwrap()
            )
        );
        assert_eq!(info["damage"]["events"], 0);
        let t = info["started_utc"].as_str().unwrap();
        assert!(
            t.len() == 20 && t.ends_with('Z') && t.as_bytes()[10] == b'T',
            "{t}"
        );
    }

    // every capture good: exit 0; a stem given twice is refused by name
    let again = dir.path().join("again");
    let o = replay(&[&caps[0], &caps[1]], &again, &["--jobs", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let copy = dir.path().join(FIXTURES[0]);
    std::fs::copy(&caps[0], &copy).unwrap();
    let o = replay(&[&caps[0], &copy], &dir.path().join("twice"), &[]);
    assert_eq!(o.status.code(), Some(1));
    let stderr = String::from_utf8(o.stderr).unwrap();
    assert!(stderr.contains("like those of"), "{stderr}");
}

#[test]
fn diff_exits_0_on_identical_runs_1_under_another_fx_and_2_on_other_captures() {
    let dir = tempfile::tempdir().unwrap();
    let cap = capture(FIXTURES[2]);
    let other = capture(FIXTURES[0]);
    let (a, b, c, d) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("fx"),
        dir.path().join("other"),
    );
    // a profile with fx 1 % larger at 240² (the reference's first calibration)
    let reference = std::fs::read_to_string(root().join("profiles/reference.toml")).unwrap();
    assert!(reference.contains("\nfx = 96.0\n"), "the fixture's premise");
    let fx = dir.path().join("fx.toml");
    std::fs::write(
        &fx,
        reference.replacen("\nfx = 96.0\n", "\nfx = 96.96\n", 1),
    )
    .unwrap();
    for (out, c, extra) in [
        (&a, &cap, vec![]),
        (&b, &cap, vec![]),
        (&c, &cap, vec!["--profile", fx.to_str().unwrap()]),
        (&d, &other, vec![]),
    ] {
        let o = replay(&[c.as_path()], out, &extra);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let diff = |x: &Path, y: &Path, extra: &[&str]| {
        let mut args = vec!["diff", x.to_str().unwrap(), y.to_str().unwrap()];
        args.extend(extra);
        let o = kneebench(&args);
        (
            o.status.code(),
            String::from_utf8(o.stdout).unwrap(),
            String::from_utf8(o.stderr).unwrap(),
        )
    };

    let (code, out, err) = diff(&a, &b, &[]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.contains("provenance: the same"), "{out}");
    assert!(out.contains("0 changed status, 0 changed pose"), "{out}");
    assert!(out.contains("summary.csv"), "{out}");

    let (code, out, err) = diff(&a, &c, &[]);
    assert_eq!(code, Some(1), "{out}{err}");
    assert!(
        out.contains("profile_sha256:"),
        "the provenance that differs: {out}"
    );
    let changed: u64 = out
        .split(" changed pose")
        .next()
        .and_then(|s| s.rsplit(", ").next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no count of changed poses: {out}"));
    assert!(changed > 0, "{out}");
    let listed = out
        .lines()
        .skip_while(|l| !l.starts_with("worst frames:"))
        .skip(2)
        .take_while(|l| l.starts_with("  ") && l.contains("ok | ok"))
        .count();
    assert_eq!(
        listed as u64,
        changed.min(10),
        "the worst frames listed: {out}"
    );
    // a tolerance wider than the change agrees again
    let (code, out, _) = diff(&a, &c, &["--tolerance-deg", "5", "--tolerance-mm", "5"]);
    assert_eq!(code, Some(0), "{out}");

    let (code, out, err) = diff(&a, &d, &[]);
    assert_eq!(code, Some(2), "{out}{err}");
    assert!(out.contains("capture_sha256"), "{out}");

    // batches: by capture; different sets of captures cannot be compared
    let (ba, bb) = (dir.path().join("ba"), dir.path().join("bb"));
    for out in [&ba, &bb] {
        let o = replay(&[&cap, &other], out, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (code, out, err) = diff(&ba, &bb, &[]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert_eq!(
        out.matches("\n== ").count() + usize::from(out.starts_with("== ")),
        2
    );
    let (code, _, err) = diff(&ba, &a, &[]);
    assert_eq!(code, Some(2), "{err}");
    std::fs::remove_dir_all(bb.join(FIXTURES[0].trim_end_matches(".kcap.zst"))).unwrap();
    let (code, _, err) = diff(&ba, &bb, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("different captures"), "{err}");
    let (code, _, err) = diff(&a, &dir.path().join("nowhere"), &[]);
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}
