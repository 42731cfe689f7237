//! Golden vectors: bytes made by an independent implementation of the spec
//! (`tests/golden/make_golden.py`: Python, `zlib.crc32`, a hand-written CRC-16), compared
//! with the crate's encoders byte for byte and read back by its parser and decoders.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use kneebench::protocol::{
    Annotation, FrameView, Info, PacketType, Status,
    crc::{crc16_ccitt_false, crc32},
    force::{ForceBlock, ForceSample},
    frame::{self, FrameHeader},
    packet,
    parser::{ParseStats, RawPacket, StreamParser},
    rgb565,
};
use serde_json::Value;

/// Feeds `data` in pieces of `piece` bytes, then finishes.
fn parse_in_pieces(data: &[u8], piece: usize, mut on: impl FnMut(RawPacket<'_>)) -> ParseStats {
    let mut p = StreamParser::new();
    for c in data.chunks(piece) {
        p.feed(c, &mut on);
    }
    p.finish(&mut on);
    *p.stats()
}

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

fn manifest() -> Value {
    let text = std::fs::read_to_string(golden_dir().join("vectors.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn read_hex(name: &str) -> Vec<u8> {
    let text = std::fs::read_to_string(golden_dir().join(name)).unwrap();
    let digits: Vec<u8> = text.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
    digits
        .chunks(2)
        .map(|p| u8::from_str_radix(std::str::from_utf8(p).unwrap(), 16).unwrap())
        .collect()
}

fn u64_of(v: &Value, key: &str) -> u64 {
    v[key].as_u64().unwrap_or_else(|| panic!("{key} in {v}"))
}

fn i64_of(v: &Value, key: &str) -> i64 {
    v[key].as_i64().unwrap_or_else(|| panic!("{key} in {v}"))
}

fn samples_of(v: &Value) -> Vec<ForceSample> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|s| {
            let codes: Vec<i32> = s["codes"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| c.as_i64().unwrap() as i32)
                .collect();
            ForceSample {
                sample_seq: u64_of(s, "sample_seq") as u16,
                codes: codes.try_into().unwrap(),
            }
        })
        .collect()
}

fn frame_header_of(f: &Value) -> FrameHeader {
    FrameHeader {
        frame_seq: u64_of(f, "frame_seq") as u32,
        device_time_us: u64_of(f, "device_time_us"),
        width: u64_of(f, "width") as u16,
        height: u64_of(f, "height") as u16,
        pixel_format: u64_of(f, "pixel_format") as u8,
        rssi_dbm: i64_of(f, "rssi_dbm") as i8,
        radio_expected: u64_of(f, "radio_expected") as u16,
        radio_received: u64_of(f, "radio_received") as u16,
    }
}

/// The pixels of the manifest's `pixel_formula`, written here a second time on purpose.
fn formula_pixels(w: usize, h: usize, lost: &HashSet<usize>, samples: &[ForceSample]) -> Vec<u8> {
    let stride = 2 * w;
    let mut px = vec![0u8; stride * h];
    assert!(ForceBlock::encode_into(samples, &mut px[..4 * stride]));
    for y in 4..h {
        for x in 0..w {
            let v = ((x % 32) << 11 | ((x + y) % 64) << 5 | (y % 32)) as u16;
            px[y * stride + 2 * x..y * stride + 2 * x + 2].copy_from_slice(&v.to_be_bytes());
        }
    }
    for &y in lost {
        px[y * stride..(y + 1) * stride].fill(0);
    }
    px
}

/// What the crate's encoders make of a vector's fields.
fn encode_with_crate(t: PacketType, f: &Value) -> Vec<u8> {
    let mut out = Vec::new();
    match t {
        PacketType::Status => Status {
            receiver_time_us: u64_of(f, "receiver_time_us"),
            rssi_dbm: i64_of(f, "rssi_dbm") as i8,
            battery_pct: u64_of(f, "battery_pct") as u8,
            radio_ok: u64_of(f, "radio_ok") as u32,
            radio_crc_fail: u64_of(f, "radio_crc_fail") as u32,
            frames_forwarded: u64_of(f, "frames_forwarded") as u32,
            frames_dropped: u64_of(f, "frames_dropped") as u32,
            carrier_khz: u64_of(f, "carrier_khz") as u32,
        }
        .encode(&mut out),
        PacketType::Info => info_of(f).encode(&mut out),
        PacketType::StartStream | PacketType::StopStream | PacketType::GetInfo => {
            packet::encode_command(t, &mut out);
        }
        PacketType::HostTime => packet::encode_host_time(u64_of(f, "host_time_us"), &mut out),
        PacketType::Annotation => {
            let a: Annotation = serde_json::from_value(f["json"].clone()).unwrap();
            a.encode(&mut out).unwrap();
        }
        PacketType::Frame => {
            let h = frame_header_of(f);
            let lost = lost_rows_of(f);
            let (w, hh) = (usize::from(h.width), usize::from(h.height));
            let px = formula_pixels(w, hh, &lost, &samples_of(&f["force_samples"]));
            frame::encode(&h, &frame::bitmap_with_lost(hh, lost), &px, &mut out).unwrap();
        }
    }
    out
}

fn info_of(f: &Value) -> Info {
    let fw: Vec<u8> = f["firmware"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u8)
        .collect();
    Info {
        serial: f["serial"].as_str().unwrap().to_owned(),
        firmware: fw.try_into().unwrap(),
        device_id: u64_of(f, "device_id") as u32,
    }
}

fn lost_rows_of(f: &Value) -> HashSet<usize> {
    f["lost_rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_u64().unwrap() as usize)
        .collect()
}

/// Checks a delivered payload against the vector's fields with the crate's decoders.
fn check_decoded(name: &str, t: PacketType, f: &Value, payload: &[u8]) {
    match t {
        PacketType::Status => {
            let s = Status::decode(payload).unwrap();
            assert_eq!(s.receiver_time_us, u64_of(f, "receiver_time_us"), "{name}");
            assert_eq!(i64::from(s.rssi_dbm), i64_of(f, "rssi_dbm"), "{name}");
            assert_eq!(u64::from(s.battery_pct), u64_of(f, "battery_pct"), "{name}");
            assert_eq!(u64::from(s.radio_ok), u64_of(f, "radio_ok"), "{name}");
            assert_eq!(
                u64::from(s.radio_crc_fail),
                u64_of(f, "radio_crc_fail"),
                "{name}"
            );
            assert_eq!(
                u64::from(s.frames_forwarded),
                u64_of(f, "frames_forwarded"),
                "{name}"
            );
            assert_eq!(
                u64::from(s.frames_dropped),
                u64_of(f, "frames_dropped"),
                "{name}"
            );
            assert_eq!(u64::from(s.carrier_khz), u64_of(f, "carrier_khz"), "{name}");
        }
        PacketType::Info => assert_eq!(Info::decode(payload).unwrap(), info_of(f), "{name}"),
        PacketType::StartStream | PacketType::StopStream | PacketType::GetInfo => {
            assert!(payload.is_empty(), "{name}");
        }
        PacketType::HostTime => {
            assert_eq!(
                packet::decode_host_time(payload).unwrap(),
                u64_of(f, "host_time_us")
            );
        }
        PacketType::Annotation => {
            let got = Annotation::decode(payload).unwrap();
            let want: Annotation = serde_json::from_value(f["json"].clone()).unwrap();
            assert_eq!(got, want, "{name}");
            assert_eq!(got.label(), f["json"]["label"].as_str(), "{name}");
        }
        PacketType::Frame => check_frame(name, f, payload),
    }
}

fn check_frame(name: &str, f: &Value, payload: &[u8]) {
    let v = FrameView::parse(payload).unwrap();
    assert_eq!(v.header, frame_header_of(f), "{name}");
    let lost = lost_rows_of(f);
    for r in 0..v.height() {
        assert_eq!(v.row_valid(r), !lost.contains(&r), "{name} row {r}");
        if lost.contains(&r) {
            assert!(
                v.row(r).iter().all(|&b| b == 0),
                "{name}: lost row {r} is zeros"
            );
        }
    }
    assert_eq!(v.lost_rows(), lost.len(), "{name}");
    let block = ForceBlock::decode(v.force_rows(), v.width() * 2, |r| v.row_valid(r));
    match f["force_block"].as_str().unwrap() {
        "ok" => assert_eq!(
            block.unwrap().samples,
            samples_of(&f["force_samples"]),
            "{name}"
        ),
        code => assert_eq!(block.unwrap_err().code(), code, "{name}"),
    }
    // image pixels decode to the formula's fields
    for y in (4..v.height()).filter(|y| !lost.contains(y)) {
        for x in 0..v.width() {
            let px = &v.row(y)[2 * x..2 * x + 2];
            assert_eq!(
                rgb565::fields(px[0], px[1]),
                ((x % 32) as u8, ((x + y) % 64) as u8, (y % 32) as u8),
                "{name} pixel ({x}, {y})"
            );
        }
    }
}

#[test]
fn every_packet_type_has_a_vector() {
    let m = manifest();
    let types: HashSet<u8> = m["vectors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| u64_of(v, "type") as u8)
        .collect();
    for t in PacketType::ALL {
        assert!(
            types.contains(&t.code()),
            "no golden vector for {}",
            t.name()
        );
    }
}

#[test]
fn crate_encoders_match_the_independent_bytes() {
    for v in manifest()["vectors"].as_array().unwrap() {
        let name = v["name"].as_str().unwrap();
        let t = PacketType::from_code(u64_of(v, "type") as u8).unwrap();
        let ours = encode_with_crate(t, &v["fields"]);
        let golden = read_hex(v["file"].as_str().unwrap());
        assert_eq!(ours.len() as u64, u64_of(v, "length"), "{name}: length");
        if ours.len() == golden.len() {
            assert_eq!(ours, golden, "{name}: bytes differ");
        } else {
            // a big frame: headers and bitmap stored, the rest pinned by the CRC-32
            assert!(v["file"].as_str().unwrap().ends_with(".head.hex"), "{name}");
            assert_eq!(&ours[..golden.len()], &golden[..], "{name}: head differs");
        }
        let crc = u32::from_le_bytes(ours[ours.len() - 4..].try_into().unwrap());
        assert_eq!(u64::from(crc), u64_of(v, "crc32"), "{name}: crc-32");
        assert_eq!(crc32(&ours[2..ours.len() - 4]), crc, "{name}");
    }
}

#[test]
fn parser_decodes_every_vector_to_its_fields() {
    // all vectors in one stream, fed in odd-sized pieces, as a receiver and a host write them
    let m = manifest();
    let vectors = m["vectors"].as_array().unwrap();
    let mut stream = Vec::new();
    let mut starts = Vec::new();
    for v in vectors {
        starts.push(stream.len() as u64);
        let golden = read_hex(v["file"].as_str().unwrap());
        if golden.len() as u64 == u64_of(v, "length") {
            stream.extend_from_slice(&golden);
        } else {
            let t = PacketType::from_code(u64_of(v, "type") as u8).unwrap();
            stream.extend_from_slice(&encode_with_crate(t, &v["fields"]));
        }
    }
    let mut got = Vec::new();
    let stats = parse_in_pieces(&stream, 777, |p| {
        got.push((p.offset, p.packet_type, p.payload.to_vec()));
    });
    assert_eq!(got.len(), vectors.len());
    assert_eq!((stats.garbage_bytes, stats.damage_events()), (0, 0));
    for ((v, start), (offset, t, payload)) in vectors.iter().zip(&starts).zip(&got) {
        let name = v["name"].as_str().unwrap();
        assert_eq!(offset, start, "{name}");
        assert_eq!(u64::from(t.code()), u64_of(v, "type"), "{name}");
        check_decoded(name, *t, &v["fields"], payload);
    }
}

#[test]
fn force_block_vector() {
    let m = manifest();
    let fb = &m["force_block"];
    let golden = read_hex(fb["file"].as_str().unwrap());
    let samples = samples_of(&fb["samples"]);
    let mut rows = vec![0xEEu8; 4 * u64_of(fb, "row_bytes") as usize];
    assert!(ForceBlock::encode_into(&samples, &mut rows));
    assert_eq!(&rows[..golden.len()], &golden[..]);
    assert!(
        rows[golden.len()..].iter().all(|&b| b == 0),
        "the rest of rows 0-3 is zero"
    );
    let crc = crc16_ccitt_false(&golden[..golden.len() - 2]);
    assert_eq!(u64::from(crc), u64_of(fb, "crc16"));
    assert_eq!(
        &golden[golden.len() - 2..],
        &crc.to_be_bytes(),
        "stored big-endian"
    );
    let decoded = ForceBlock::decode(&rows, u64_of(fb, "row_bytes") as usize, |_| true).unwrap();
    assert_eq!(decoded.samples, samples);
}

#[test]
fn committed_vectors_are_what_the_script_makes() {
    // The files must come from the script as committed; skipped where python3 is absent.
    let out = tempfile::tempdir().unwrap();
    let script = golden_dir().join("make_golden.py");
    let run = Command::new("python3")
        .arg(&script)
        .arg("--out")
        .arg(out.path())
        .status();
    let Ok(status) = run else {
        eprintln!("skipped: python3 not found");
        return;
    };
    assert!(status.success(), "make_golden.py failed");
    let mut n = 0;
    for entry in std::fs::read_dir(out.path()).unwrap() {
        let entry = entry.unwrap();
        let committed = std::fs::read(golden_dir().join(entry.file_name())).unwrap();
        assert_eq!(
            std::fs::read(entry.path()).unwrap(),
            committed,
            "{:?}",
            entry.file_name()
        );
        n += 1;
    }
    assert!(n > 10, "only {n} files made");
}
