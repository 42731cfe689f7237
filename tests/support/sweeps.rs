//! Running the binary for the tests that check what it writes: simulated sweeps over
//! a spread of the reference grid, and replays.

// each test file uses a part of these
#![allow(dead_code)]

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `kneebench ARGS` and asserts it succeeded.
pub fn kneebench(args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "kneebench {args:?}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Every `step`-th setting of the reference grid (pitch 0°–90°, yaw ±15°, `t_x` ±15
/// mm), from the `step / 2`-th on, as `dir/plan.csv`.
pub fn grid_plan(dir: &Path, step: usize) -> PathBuf {
    let mut text = String::from("pitch_deg,yaw_deg,tx_mm\n");
    let mut k = 0;
    for p in (0..=90).step_by(10) {
        for y in (-15..=15).step_by(5) {
            for t in (-15..=15).step_by(5) {
                if k % step == step / 2 {
                    writeln!(text, "{p},{y},{t}").unwrap();
                }
                k += 1;
            }
        }
    }
    let path = dir.join("plan.csv");
    std::fs::write(&path, text).unwrap();
    path
}

/// A simulated sweep of `plan`, `k` frames a setting, into `out`, with `extra`
/// options.
pub fn sweep(plan: &Path, k: u32, out: &Path, extra: &[&str]) -> Output {
    let k = k.to_string();
    let mut args = vec![
        "sweep",
        "--simulate",
        "--plan",
        plan.to_str().unwrap(),
        "-k",
        &k,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    kneebench(&args)
}

/// A replay of `capture` with the reference profile into `out`.
pub fn replay(capture: &Path, out: &Path) -> Output {
    kneebench(&[
        "replay",
        capture.to_str().unwrap(),
        "--profile",
        "reference",
        "--out",
        out.to_str().unwrap(),
    ])
}
