//! Issue 6: a simulated sweep killed at a random point and resumed ends with the same
//! logs as one run straight through; its summary is the statistics of its frames.csv.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn sweep(plan: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_kneebench"));
    c.args([
        "sweep",
        "--simulate",
        "--plan",
        plan.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "-k",
        "3",
        "--seed",
        "7",
    ]);
    c
}

#[test]
fn killed_and_resumed_sweep_equals_straight_run() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.csv");
    std::fs::write(&plan, "pitch_deg,yaw_deg,tx_mm,medial_n,lateral_n\n0,0,0,,\n20,0,5,,\n40,-5,5,,\n60,5,-5,,\n80,0,0,,\n").unwrap();
    let straight = dir.path().join("straight");
    let t = Instant::now();
    let o = sweep(&plan, &straight).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let full = t.elapsed();
    // kill points spread over the run (a pseudo-random fraction each, reproducible)
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    for round in 0..3 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let frac = 0.15 + 0.7 * ((x % 1000) as f64 / 1000.0);
        let resumed = dir.path().join(format!("resumed{round}"));
        let mut child = sweep(&plan, &resumed).spawn().unwrap();
        std::thread::sleep(Duration::from_secs_f64(full.as_secs_f64() * frac));
        let _ = child.kill(); // SIGKILL: no chance to tidy up
        let _ = child.wait();
        let o = sweep(&plan, &resumed).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for f in [
            "frames.csv",
            "by_setting.csv",
            "summary.csv",
            "rig.csv",
            "registered.csv",
        ] {
            let a = std::fs::read_to_string(straight.join(f)).unwrap();
            let b = std::fs::read_to_string(resumed.join(f)).unwrap();
            assert!(
                a == b,
                "round {round} (killed at {frac:.2} of the run): {f} differs"
            );
        }
    }
    let by_setting = std::fs::read_to_string(straight.join("by_setting.csv")).unwrap();
    assert_eq!(by_setting.lines().count(), 6, "a row per setting");
    let frames = std::fs::read_to_string(straight.join("frames.csv")).unwrap();
    assert!(
        frames.lines().filter(|l| l.contains(",setting,")).count() == 15,
        "3 frames under each of 5 settings"
    );
    // the summary agrees with an independent recomputation from frames.csv
    if Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        let check = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/summary_check.py");
        let o = Command::new("python3")
            .arg(check)
            .arg(&straight)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    }
}
