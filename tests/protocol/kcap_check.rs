//! Our parser's counters against the independent checker, `shared/tools/kcap-check`
//! (Python, written from the spec alone), on damaged streams: garbage, bad CRC, bad flags,
//! an unknown type, short payloads, a length over the limit, and a truncated end.
//! Skipped, with a message, where python3 or the checker is absent (a clone without
//! `../shared`).

use std::path::{Path, PathBuf};
use std::process::Command;

use kneebench::protocol::{
    FrameHeader, FrameView, Info, PacketType, Status,
    force::{ForceBlock, ForceSample},
    frame, packet,
    parser::{ParseStats, parse_all},
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

fn checker() -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/tools/kcap-check");
    if !path.exists() {
        eprintln!("skipped: {} not found", path.display());
        return None;
    }
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("skipped: python3 not found");
        return None;
    }
    Some(path)
}

/// Runs kcap-check on `data`; its last line is the JSON summary.
fn kcap_check(checker: &Path, data: &[u8]) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("damaged.kcap");
    std::fs::write(&file, data).unwrap();
    let out = Command::new("python3")
        .arg(checker)
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "kcap-check: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    serde_json::from_str(text.lines().last().unwrap()).unwrap()
}

/// Our counters, and how many FRAMEs had their force block rejected.
fn ours(data: &[u8]) -> (ParseStats, u64) {
    let mut rejected = 0;
    let st = parse_all(data, |p| {
        if p.packet_type == PacketType::Frame {
            let v = FrameView::parse(p.payload).unwrap();
            let ok = ForceBlock::decode(v.force_rows(), v.width() * 2, |r| v.row_valid(r)).is_ok();
            rejected += u64::from(!ok);
        }
    });
    (st, rejected)
}

fn assert_same_counts(data: &[u8], theirs: &Value) {
    let (st, rejected) = ours(data);
    let n = |k: &str| {
        theirs[k]
            .as_u64()
            .unwrap_or_else(|| panic!("{k} in {theirs}"))
    };
    assert_eq!(st.garbage_bytes, n("garbage_bytes"), "garbage_bytes");
    assert_eq!(st.bad_crc, n("bad_crc"), "bad_crc");
    assert_eq!(st.too_long, n("too_long"), "too_long");
    assert_eq!(st.unknown_type, n("unknown_type"), "unknown_type");
    assert_eq!(st.short_payload, n("short_payload"), "short_payload");
    assert_eq!(st.bad_flags, n("bad_flags"), "bad_flags");
    assert_eq!(st.truncated, n("truncated"), "truncated");
    for t in PacketType::ALL {
        let key = format!("{:#x}", t.code());
        let theirs = theirs["packets"][&key].as_u64().unwrap_or(0);
        assert_eq!(st.count(t), theirs, "packets of {}", t.name());
    }
    assert_eq!(st.count(PacketType::Frame), n("frames"));
    assert_eq!(rejected, n("force_block_rejected"), "force blocks rejected");
}

fn small_frame(seq: u32, side: u16, lost: &[usize], samples: &[ForceSample]) -> Vec<u8> {
    let s = usize::from(side);
    let header = FrameHeader {
        frame_seq: seq,
        device_time_us: u64::from(seq) * 125_000,
        width: side,
        height: side,
        pixel_format: 1,
        rssi_dbm: -60,
        radio_expected: 4,
        radio_received: 4,
    };
    let mut px = vec![0x33u8; s * s * 2];
    let force_rows = (4 * s * 2).min(px.len());
    ForceBlock::encode_into(samples, &mut px[..force_rows]); // false (no block) if too small
    for &r in lost {
        px[r * 2 * s..(r + 1) * 2 * s].fill(0);
    }
    let mut out = Vec::new();
    frame::encode(
        &header,
        &frame::bitmap_with_lost(s, lost.iter().copied()),
        &px,
        &mut out,
    )
    .unwrap();
    out
}

fn sample(seq: u16) -> ForceSample {
    ForceSample {
        sample_seq: seq,
        codes: [10240, -8192, 15360, 4096, -2048, i32::from(seq)],
    }
}

/// One of each kind of damage, between good packets of every type.
fn damaged_stream() -> Vec<u8> {
    let mut s = vec![0x00, 0x13, 0xA5, 0x00, 0x5A]; // garbage, with lone sync bytes
    s.extend(small_frame(1, 16, &[9], &[sample(1), sample(2)]));
    Status {
        receiver_time_us: 1,
        radio_ok: 7,
        ..Status::default()
    }
    .encode(&mut s);
    Info {
        serial: "KBRX-9".into(),
        firmware: [1, 2, 3],
        device_id: 5,
    }
    .encode(&mut s);
    for t in [
        PacketType::StartStream,
        PacketType::StopStream,
        PacketType::GetInfo,
    ] {
        packet::encode_command(t, &mut s);
    }
    packet::encode_host_time(1_765_700_000_000_000, &mut s);
    packet::encode(PacketType::Annotation, br#"{"kind":"moving"}"#, &mut s).unwrap();
    // bad CRC
    let mut bad = small_frame(2, 16, &[], &[sample(3)]);
    bad[40] ^= 0x01;
    s.extend(bad);
    // bad flags, good CRC: skipped whole
    packet::encode_raw(PacketType::Status.code(), 0x02, &[0; 32], &mut s).unwrap();
    // unknown type
    packet::encode_raw(0x04, 0, b"??", &mut s).unwrap();
    // short payloads: STATUS of 31 bytes, a FRAME one byte short of its size
    packet::encode_raw(PacketType::Status.code(), 0, &[0; 31], &mut s).unwrap();
    let f = small_frame(3, 8, &[], &[]);
    packet::encode_raw(PacketType::Frame.code(), 0, &f[8..f.len() - 5], &mut s).unwrap();
    // a length over the limit
    s.extend([0xA5, 0x5A, 0x01, 0x00, 0x01, 0x00, 0x10, 0x00]);
    // a force block in a lost row (rejected), and a 240² frame with a good one
    s.extend(small_frame(4, 16, &[1], &[sample(4), sample(5)]));
    s.extend(small_frame(
        5,
        240,
        &[7, 100],
        &[sample(6), sample(7), sample(8), sample(9)],
    ));
    // the end: a packet cut short (truncated)
    let mut last = Vec::new();
    Status::default().encode(&mut last);
    s.extend(&last[..30]);
    s
}

#[test]
fn counters_match_kcap_check_on_a_damaged_stream() {
    let Some(checker) = checker() else { return };
    let data = damaged_stream();
    let theirs = kcap_check(&checker, &data);
    assert_same_counts(&data, &theirs);
    // and each kind of damage really is in the stream
    let (st, rejected) = ours(&data);
    assert!(st.garbage_bytes > 0 && st.bad_crc >= 1 && st.bad_flags == 1);
    assert!(st.unknown_type == 1 && st.short_payload == 2 && st.too_long == 1);
    assert!(st.truncated >= 1 && rejected == 1);
    assert!(PacketType::ALL.iter().all(|&t| st.count(t) >= 1));
}

#[test]
fn counters_match_kcap_check_on_random_damage() {
    // good packets cut, bit-flipped, re-flagged and shuffled with noise, seeded
    let Some(checker) = checker() else { return };
    let good = damaged_stream();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for round in 0..6 {
        let mut data = Vec::new();
        for _ in 0..40 {
            let mut piece = match rng.random_range(0..5) {
                0 => small_frame(
                    rng.random(),
                    rng.random_range(4..20),
                    &[2],
                    &[sample(rng.random())],
                ),
                1 => {
                    let mut v = Vec::new();
                    Status {
                        receiver_time_us: rng.random(),
                        ..Status::default()
                    }
                    .encode(&mut v);
                    v
                }
                2 => {
                    let at = rng.random_range(0..good.len() - 64);
                    good[at..at + rng.random_range(1..64)].to_vec()
                }
                3 => {
                    // a packet of random type, flags and short length, valid CRC: bad
                    // flags, unknown type, short payload or a good packet
                    let mut v = Vec::new();
                    let code = [0x01, 0x02, 0x03, 0x10, 0x80, 0x05, 0x8F][rng.random_range(0..7)];
                    let flags = [0, 0, 1, 0x80][rng.random_range(0..4)];
                    let payload: Vec<u8> =
                        (0..rng.random_range(0..40)).map(|_| rng.random()).collect();
                    packet::encode_raw(code, flags, &payload, &mut v).unwrap();
                    v
                }
                _ => (0..rng.random_range(1..16))
                    .map(|_| [0xA5, 0x5A, rng.random()][rng.random_range(0..3)])
                    .collect(),
            };
            match rng.random_range(0..8) {
                0 if piece.len() > 3 => {
                    let i = rng.random_range(2..piece.len());
                    piece[i] ^= 1 << rng.random_range(0..8);
                }
                1 if piece.len() > 3 => piece.truncate(rng.random_range(1..piece.len())),
                _ => {}
            }
            data.extend(piece);
        }
        let theirs = kcap_check(&checker, &data);
        eprintln!("round {round}: {theirs}");
        assert_same_counts(&data, &theirs);
    }
}
