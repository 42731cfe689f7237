//! `kneebench sim --pty`: a live receiver on a pseudo-terminal, answering the host's
//! commands as the receiver firmware does.

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use kneebench::protocol::{PacketType, StreamParser, packet};

/// Reads from the port for `wall` and returns the packet types seen.
fn read_for(
    port: &mut dyn serialport::SerialPort,
    parser: &mut StreamParser,
    wall: Duration,
) -> Vec<PacketType> {
    let mut seen = Vec::new();
    let mut buf = vec![0u8; 64 * 1024];
    let end = Instant::now() + wall;
    while Instant::now() < end {
        match port.read(&mut buf) {
            Ok(n) => parser.feed(&buf[..n], |p| seen.push(p.packet_type)),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("reading the pty: {e}"),
        }
    }
    seen
}

fn count(v: &[PacketType], t: PacketType) -> usize {
    v.iter().filter(|&&k| k == t).count()
}

#[test]
fn a_live_receiver_on_a_pty_answers_the_host() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args([
            "sim",
            "--pty",
            "--speed",
            "2",
            "--duration-s",
            "30",
            "--plan",
            "list",
            "--settings",
            "20,0,0;40,5,5",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let path = line.trim().to_owned();
    assert!(path.starts_with("/dev/"), "printed {path:?}");
    let mut port = serialport::new(&path, 115_200)
        .timeout(Duration::from_millis(50))
        .open()
        .unwrap();
    let mut parser = StreamParser::new();
    // before START_STREAM: STATUS only (2 simulated seconds a second)
    let before = read_for(port.as_mut(), &mut parser, Duration::from_millis(1200));
    assert_eq!(count(&before, PacketType::Frame), 0, "{before:?}");
    assert!(count(&before, PacketType::Status) >= 2, "{before:?}");
    let mut cmd = Vec::new();
    packet::encode_command(PacketType::GetInfo, &mut cmd);
    packet::encode_command(PacketType::StartStream, &mut cmd);
    port.write_all(&cmd).unwrap();
    let streaming = read_for(port.as_mut(), &mut parser, Duration::from_millis(1500));
    assert_eq!(
        count(&streaming, PacketType::Info),
        2,
        "GET_INFO and START_STREAM answered: {streaming:?}"
    );
    assert!(count(&streaming, PacketType::Frame) >= 4, "{streaming:?}");
    let mut stop = Vec::new();
    packet::encode_command(PacketType::StopStream, &mut stop);
    port.write_all(&stop).unwrap();
    read_for(port.as_mut(), &mut parser, Duration::from_millis(300)); // frames in flight
    let stopped = read_for(port.as_mut(), &mut parser, Duration::from_millis(1200));
    assert_eq!(count(&stopped, PacketType::Frame), 0, "{stopped:?}");
    assert!(count(&stopped, PacketType::Status) >= 2, "{stopped:?}");
    assert_eq!(
        parser.stats().damage_events() + parser.stats().garbage_bytes,
        0,
        "{:?}",
        parser.stats()
    );
    child.kill().ok();
    child.wait().ok();
}
