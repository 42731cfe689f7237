//! Issue 7 acceptance: `kneebench record` from a pseudo-terminal served by
//! `kneebench sim`, then `kneebench replay` of that file, gives a `frames.csv`
//! identical to the one written live (poses solved, annotations from the simulated
//! platform included).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

#[test]
fn record_from_kneebench_sim_replays_identically() {
    let bin = env!("CARGO_BIN_EXE_kneebench");
    let dir = tempfile::tempdir().unwrap();
    let mut sim = Command::new(bin)
        .args([
            "sim",
            "--pty",
            "--live-annotations",
            "--speed",
            "4",
            "--plan",
            "list",
            "--settings",
            "30,0,0;40,-5,5;50,5,-5",
        ])
        .args(["--frames-per-setting", "3", "--seed", "3"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(sim.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let path = line
        .split_whitespace()
        .find(|w| w.starts_with("/dev/"))
        .unwrap_or_else(|| panic!("no device path in {line:?}"))
        .to_owned();
    let cap = dir.path().join("live.kcap");
    let live = dir.path().join("live");
    let o = Command::new(bin)
        .args([
            "record",
            "--port",
            &path,
            "--out",
            cap.to_str().unwrap(),
            "--log",
            live.to_str().unwrap(),
            "--frames",
            "24",
            "--duration",
            "60",
        ])
        .output()
        .unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let replay = dir.path().join("replay");
    let r = Command::new(bin)
        .args([
            "replay",
            cap.to_str().unwrap(),
            "--out",
            replay.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let a = std::fs::read_to_string(live.join("frames.csv")).unwrap();
    let b = std::fs::read_to_string(replay.join("frames.csv")).unwrap();
    assert!(
        a.lines().count() >= 25,
        "24 frames recorded: {}",
        a.lines().count()
    );
    assert_eq!(a, b, "frames.csv written live equals the replay's");
    assert!(
        a.contains(",setting,"),
        "the simulated platform's settings are in the stream"
    );
}
