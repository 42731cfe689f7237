//! The console's replay reads its capture as it plays: the peak resident set after
//! playing a capture ten times as long stays where the short one left it. A
//! measurement over 190 MB of captures, so ignored by default:
//!
//! `cargo test --test runs -- console_memory:: --ignored --nocapture`

use std::io::Write;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use kneebench::link::Connector;
use kneebench::ui::ReplayConnector;

/// Peak resident set of this process, KiB (Linux).
fn vm_hwm_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Plays `capture` to its end at the fastest speed; returns the bytes handed out.
fn play(capture: &Path) -> u64 {
    let mut c = ReplayConnector::new(capture, false);
    let control = c.control();
    control.set_speed(64.0);
    let mut source = c.connect().unwrap();
    let mut buf = vec![0u8; 64 * 1024];
    let mut bytes = 0u64;
    let end = Instant::now() + Duration::from_secs(600);
    while !control.finished() && Instant::now() < end {
        bytes += source.read(&mut buf).unwrap() as u64;
    }
    assert!(control.finished(), "played to the end in time");
    bytes
}

#[test]
#[ignore = "a measurement: reads 190 MB of captures"]
fn the_console_replay_memory_does_not_grow_with_the_capture() {
    let dir = tempfile::tempdir().unwrap();
    let short = dir.path().join("short.kcap");
    let st = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(["sim", "--plan", "grid", "--max-settings", "20"])
        .args(["--frames-per-setting", "4", "--out"])
        .arg(&short)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let one = std::fs::read(&short).unwrap();
    let long = dir.path().join("long.kcap");
    {
        let mut f = std::fs::File::create(&long).unwrap();
        for _ in 0..10 {
            f.write_all(&one).unwrap();
        }
    }
    let start = vm_hwm_kib().unwrap();
    let short_bytes = play(&short);
    let after_short = vm_hwm_kib().unwrap();
    let long_bytes = play(&long);
    let after_long = vm_hwm_kib().unwrap();
    eprintln!(
        "console replay: {} MB played, then {} MB; VmHWM KiB: start {start}, after the short \
         capture {after_short}, after the long one {after_long}",
        short_bytes / 1_000_000,
        long_bytes / 1_000_000
    );
    assert!(
        long_bytes > 9 * short_bytes,
        "the long capture played whole"
    );
    // the long capture is 157 MB longer; a replay that held it would grow by as much
    assert!(
        after_long.saturating_sub(after_short) < 16 * 1024,
        "VmHWM grew from {after_short} to {after_long} KiB"
    );
}
