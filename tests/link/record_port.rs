//! A receiver that cannot be opened: `record` says so at once with the reason and
//! exits non-zero without writing a capture; with `--wait` it keeps trying, and
//! exits non-zero when nothing arrived. The console's header names the reason.

use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use kneebench::link::LinkState;
use kneebench::link::serial::SerialConnector;
use kneebench::live::{Live, LiveOptions};
use kneebench::profile::Profile;
use kneebench::ui::App;
use ratatui::Terminal;
use ratatui::backend::TestBackend;

const PORT: &str = "/dev/kneebench-no-such-port";

fn record(extra: &[&str], out: &std::path::Path) -> std::process::Output {
    let mut args = vec!["record", "--port", PORT, "--out", out.to_str().unwrap()];
    args.extend(extra);
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(&args)
        .env_remove("KNEEBENCH_WAIT")
        .output()
        .expect("run kneebench")
}

#[test]
fn record_names_a_port_that_cannot_be_opened() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.kcap");
    let o = record(&["--duration", "30"], &out);
    let err = String::from_utf8(o.stderr).unwrap();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains(PORT) && err.contains("No such file or directory"),
        "{err}"
    );
    assert!(!out.exists(), "no capture of nothing");

    let o = record(&["--duration", "0.5", "--wait"], &out);
    let err = String::from_utf8(o.stderr).unwrap();
    assert_eq!(o.status.code(), Some(1), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert!(
        lines[0].contains(PORT) && lines[0].contains("waiting for it"),
        "reported at once: {err}"
    );
    assert!(
        lines.last().unwrap().contains("nothing received")
            && lines.last().unwrap().contains("No such file or directory"),
        "{err}"
    );
    assert!(!out.exists(), "no capture of nothing");
}

#[test]
fn the_console_header_says_why_the_port_is_not_connected() {
    let live = Live::start(
        Box::new(SerialConnector {
            path: PORT.to_owned(),
        }),
        LiveOptions::new(Profile::reference()),
    )
    .unwrap();
    let end = Instant::now() + Duration::from_secs(10);
    let snap = loop {
        let s = live.snapshot();
        if matches!(s.link_state, LinkState::Reconnecting { .. }) || Instant::now() > end {
            break s;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let app = App::new(Profile::reference(), Arc::clone(&snap), 10);
    // the compact screen (80×24) and the wide one both show the reason
    for (w, h) in [(80, 24), (160, 48)] {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| kneebench::ui::draw(f, &app)).unwrap();
        let text = t.backend().to_string();
        let head: String = text.lines().take(4).collect::<Vec<_>>().join("\n");
        assert!(
            head.contains("reconnecting") && head.contains(PORT) && head.contains("No such file"),
            "{w}×{h}:\n{head}"
        );
    }
    live.stop().unwrap();
}
