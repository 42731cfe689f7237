//! The live path over a real serial port: a receiver served on a pseudo-terminal,
//! opened by `kneebench record` through `serialport`; the serving side is killed and
//! restarted mid-stream (a new pseudo-terminal behind the same symlink, as an unplug
//! and replug gives a new port), the console reconnects and carries on, and replaying
//! the capture gives a `frames.csv` identical to the one written live.

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use kneebench::protocol::force::{ForceBlock, ForceSample};
use kneebench::protocol::frame::{self, FrameHeader, bitmap_with_lost};
use kneebench::protocol::parser::StreamParser;
use kneebench::protocol::{Info, PacketType, Status};
use serialport::{SerialPort, TTYPort};

fn frame_packet(seq: u32, out: &mut Vec<u8>) {
    let w = 240usize;
    let mut px: Vec<u8> = (0..w * w * 2)
        .map(|i| (i * 31 + seq as usize) as u8)
        .collect();
    let samples: Vec<ForceSample> = (0..4)
        .map(|k| ForceSample {
            sample_seq: (seq * 4 + k) as u16,
            codes: [
                10240 + 1_000_000,
                -8192,
                15360,
                4096,
                -2048,
                12288 + 500_000,
            ],
        })
        .collect();
    assert!(ForceBlock::encode_into(&samples, &mut px[..4 * w * 2]));
    let h = FrameHeader {
        frame_seq: seq,
        device_time_us: u64::from(seq) * 125_000,
        width: 240,
        height: 240,
        pixel_format: 1,
        rssi_dbm: -55,
        radio_expected: 480,
        radio_received: 480,
    };
    frame::encode(&h, &bitmap_with_lost(w, []), &px, out).unwrap();
}

/// Serves one "receiver session" on a new pseudo-terminal behind `link`: waits for
/// START_STREAM, answers INFO, streams frames `range` with a STATUS every 8, and with
/// `cut` ends in the middle of a frame, as an unplug does.
fn serve(link: &Path, range: std::ops::Range<u32>, cut: bool) -> Vec<u8> {
    let (mut master, slave) = TTYPort::pair().expect("pseudo-terminal");
    let slave_path = slave.name().unwrap();
    let tmp = link.with_extension("new");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(&slave_path, &tmp).unwrap();
    std::fs::rename(&tmp, link).unwrap();
    drop(slave);
    master.set_timeout(Duration::from_millis(50)).unwrap();
    // wait for START_STREAM from the console
    let mut parser = StreamParser::new();
    let mut started = false;
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut buf = [0u8; 256];
    while !started && Instant::now() < deadline {
        if let Ok(n) = master.read(&mut buf) {
            parser.feed(&buf[..n], |p| {
                started |= p.packet_type == PacketType::StartStream;
            });
        }
    }
    assert!(started, "console sent START_STREAM");
    let mut sent = Vec::new();
    Info {
        serial: "KBRX-PTY".into(),
        firmware: [1, 0, 3],
        device_id: 7,
    }
    .encode(&mut sent);
    for seq in range.clone() {
        if seq % 8 == 0 {
            Status {
                receiver_time_us: u64::from(seq) * 125_000,
                frames_forwarded: seq,
                ..Status::default()
            }
            .encode(&mut sent);
        }
        frame_packet(seq, &mut sent);
    }
    if cut {
        let mut half = Vec::new();
        frame_packet(range.end, &mut half);
        sent.extend_from_slice(&half[..half.len() / 2]);
    }
    for chunk in sent.chunks(4096) {
        master.write_all(chunk).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    master.flush().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    sent
}

#[test]
fn record_survives_a_restart_and_replays_identically() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("receiver");
    let cap = dir.path().join("live.kcap");
    let live_log = dir.path().join("live");
    // first session so the link exists before the console starts
    let link2 = link.clone();
    let server = std::thread::spawn(move || {
        let mut all = serve(&link2, 0..20, true);
        // the receiver is "unplugged": its pseudo-terminal is gone; replugged as a new one
        all.extend(serve(&link2, 100..130, false));
        all
    });
    while !link.exists() {
        std::thread::sleep(Duration::from_millis(10));
    }
    let child = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args([
            "record",
            "--port",
            link.to_str().unwrap(),
            "--out",
            cap.to_str().unwrap(),
        ])
        .args([
            "--log",
            live_log.to_str().unwrap(),
            "--frames",
            "50",
            "--duration",
            "60",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let sent = server.join().unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = String::from_utf8(out.stdout).unwrap();
    assert!(line.contains("50 frames"), "{line}");
    assert!(line.contains("lost 1 times"), "{line}");

    // the capture holds every byte sent, host packets spliced in at boundaries
    let captured = std::fs::read(&cap).unwrap();
    let mut received = Vec::new();
    let mut p = StreamParser::new();
    let mut host_packets = 0;
    p.feed(&captured, |pk| {
        if pk.packet_type.is_host_packet() {
            host_packets += 1;
        } else {
            received.extend_from_slice(pk.bytes);
        }
    });
    assert_eq!(host_packets, 50, "a HOST_TIME before every frame");
    let mut expected = Vec::new();
    StreamParser::new().feed(&sent, |pk| expected.extend_from_slice(pk.bytes));
    assert_eq!(
        received, expected,
        "every whole packet sent was recorded, in order"
    );
    assert_eq!(
        captured.len(),
        sent.len() + 50 * 20,
        "and the cut packet's bytes are kept too"
    );

    // replay gives the same frames.csv
    let replay_dir = dir.path().join("replay");
    let o = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args([
            "replay",
            cap.to_str().unwrap(),
            "--out",
            replay_dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let live_csv = std::fs::read_to_string(live_log.join("frames.csv")).unwrap();
    let replay_csv = std::fs::read_to_string(replay_dir.join("frames.csv")).unwrap();
    assert_eq!(live_csv.lines().count(), 51);
    assert_eq!(live_csv, replay_csv);
}
