//! The real binary under a pseudo-terminal: `kneebench` with no command and no receiver
//! starts the dashboard on the built-in simulator, shows frames, and leaves cleanly —
//! terminal restored — on `q` and on SIGTERM; `kneebench console --replay` records and
//! annotates through the real binary.

use crate::support::ui as ui_support;

use std::fs::File;
use std::io::{Read, Write};
use std::num::NonZero;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

/// Leaves the alternate screen: the terminal was restored.
const LEAVE_ALT_SCREEN: &str = "\x1b[?1049l";

struct Session {
    child: Child,
    master: TTYPort,
    output: Arc<Mutex<(Vec<u8>, vt100::Parser)>>,
    dir: tempfile::TempDir,
}

impl Session {
    fn start(cols: u16, rows: u16, args: &[&str]) -> Self {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("captures")).unwrap();
        // a plain receiver dump: the operator gives its ground truth (the README's rule)
        ui_support::write_capture_with(&dir.path().join("captures/demo.kcap"), 200, false);
        let (master, slave) = TTYPort::pair().expect("pseudo-terminal");
        let slave_path = slave.name().unwrap();
        let st = Command::new("stty")
            .args([
                "-F",
                &slave_path,
                "cols",
                &cols.to_string(),
                "rows",
                &rows.to_string(),
            ])
            .status()
            .unwrap();
        assert!(st.success(), "stty sets the window size");
        let open = || {
            File::options()
                .read(true)
                .write(true)
                .open(&slave_path)
                .unwrap()
        };
        let child = Command::new(env!("CARGO_BIN_EXE_kneebench"))
            .args(args)
            .current_dir(dir.path())
            .env_remove("KNEEBENCH_PORT")
            .env_remove("KNEEBENCH_USB")
            .env("KNEEBENCH_TRACE", dir.path().join("console.log"))
            .env("TERM", "xterm-256color")
            .stdin(Stdio::from(open()))
            .stdout(Stdio::from(open()))
            .stderr(Stdio::from(open()))
            .spawn()
            .unwrap();
        drop(slave);
        let output = Arc::new(Mutex::new((
            Vec::new(),
            vt100::Parser::new(NonZero::new(rows).unwrap(), NonZero::new(cols).unwrap(), 0),
        )));
        let mut reader = master.try_clone_native().unwrap();
        reader.set_timeout(Duration::from_millis(50)).unwrap();
        let out = output.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 8192];
            loop {
                match reader.read(&mut buf) {
                    Ok(0) => return,
                    Ok(n) => {
                        let mut o = out.lock().unwrap();
                        o.0.extend_from_slice(&buf[..n]);
                        o.1.process(&buf[..n]);
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                    Err(_) => return,
                }
            }
        });
        Self {
            child,
            master,
            output,
            dir,
        }
    }

    /// Everything the console wrote, escapes included.
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.output.lock().unwrap().0).into_owned()
    }

    /// What the screen shows now.
    fn screen(&self) -> String {
        self.output.lock().unwrap().1.screen().contents()
    }

    /// The number after `frame` in the pose panel.
    fn frame_shown(&self) -> Option<u64> {
        let s = self.screen();
        let at = s.find("frame ")?;
        s[at + 6..].split_whitespace().next()?.parse().ok()
    }

    fn wait_for(&self, needle: &str) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while !self.screen().contains(needle) {
            assert!(
                Instant::now() < deadline,
                "{needle:?} never appeared; screen:\n{}",
                self.screen()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn wait_exit(&mut self) -> std::process::ExitStatus {
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("the console did not exit; screen:\n{}", self.screen());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Session {
    /// Waits until the pose panel's frame number moves on.
    fn frames_move(&self) {
        let deadline = Instant::now() + Duration::from_secs(30);
        let first = loop {
            if let Some(f) = self.frame_shown() {
                break f;
            }
            assert!(
                Instant::now() < deadline,
                "no frame number:\n{}",
                self.screen()
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        while self.frame_shown() == Some(first) {
            assert!(Instant::now() < deadline, "frame {first} stays on screen");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

#[test]
fn starts_on_the_simulator_shows_frames_and_quits_on_q() {
    let mut s = Session::start(160, 48, &[]);
    s.wait_for("no receiver found: running the built-in simulator");
    s.wait_for("● streaming");
    s.wait_for("camera MSR   240×240");
    s.wait_for("verdict ");
    s.frames_move();
    // the simulator's platform annotates its own stream: the sweep keys are refused
    s.master.write_all(b"s").unwrap();
    s.wait_for("the source annotates its own stream");
    s.master.write_all(b"q").unwrap();
    let status = s.wait_exit();
    assert!(status.success(), "{status:?}");
    std::thread::sleep(Duration::from_millis(100));
    assert!(s.text().contains(LEAVE_ALT_SCREEN), "terminal restored");
    let trace = std::fs::read_to_string(s.dir.path().join("console.log")).unwrap();
    assert!(trace.contains("console starting"), "{trace}");
}

#[test]
fn a_replay_records_and_annotates_then_quit_asks() {
    let mut s = Session::start(
        160,
        48,
        &["console", "--replay", "captures/demo.kcap", "--loop"],
    );
    s.wait_for("replay captures/demo.kcap");
    s.wait_for("KBRX-TEST");
    s.wait_for("camera MSR   240×240");
    s.wait_for("no_pose");
    s.frames_move();
    // record, and annotate the first setting of the plan into the recording
    s.master.write_all(b"r").unwrap();
    s.wait_for("● REC kneebench-");
    s.master.write_all(b"s").unwrap();
    s.wait_for("Enter annotate");
    s.master.write_all(b"\r").unwrap();
    s.wait_for("capturing p0 y-15 t-15");
    // frames are counted under the setting once the annotation is in the stream
    s.wait_for("/100 frames p0 y-15 t-15");
    s.master.write_all(b"q").unwrap();
    s.wait_for("quit? y = yes");
    s.master.write_all(b"y").unwrap();
    let status = s.wait_exit();
    assert!(status.success(), "{status:?}");
    std::thread::sleep(Duration::from_millis(100));
    let text = s.text();
    assert!(text.contains(LEAVE_ALT_SCREEN), "terminal restored");
    // the recording holds frames and the setting
    let rec = std::fs::read_dir(s.dir.path().join("captures"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("kneebench-")
        })
        .expect("a new capture");
    let (mut frames, mut settings) = (0, 0);
    kneebench::capture::CaptureReader::open(&rec)
        .unwrap()
        .for_each(|p| match p.packet_type {
            kneebench::protocol::PacketType::Frame => frames += 1,
            kneebench::protocol::PacketType::Annotation => {
                if let Ok(kneebench::protocol::Annotation::Setting(st)) =
                    kneebench::protocol::Annotation::decode(p.payload)
                {
                    if st.label.as_deref() == Some("p0 y-15 t-15") {
                        settings += 1;
                    }
                }
            }
            _ => {}
        })
        .unwrap();
    assert!(frames > 0, "frames recorded");
    // tracing went to the file, never to the screen
    let trace = std::fs::read_to_string(s.dir.path().join("console.log")).unwrap();
    assert!(trace.contains("console starting"), "{trace}");
    assert!(trace.contains("annotate"), "{trace}");
    assert!(!s.screen().contains("console starting"));
    assert_eq!(settings, 1, "the setting is in the recording");
}

#[test]
fn compact_and_sigterm() {
    let mut s = Session::start(80, 24, &[]);
    s.wait_for("● streaming");
    s.wait_for("forces 0–45 N");
    let pid = s.child.id().to_string();
    // the shell's own kill: no procps needed
    let st = Command::new("sh")
        .args(["-c", &format!("kill -TERM {pid}")])
        .status()
        .unwrap();
    assert!(st.success());
    let status = s.wait_exit();
    assert!(
        status.success(),
        "SIGTERM ends the console cleanly: {status:?}"
    );
    std::thread::sleep(Duration::from_millis(100));
    assert!(s.text().contains(LEAVE_ALT_SCREEN), "terminal restored");
}
