//! Streaming parse throughput on clean streams (issue 2: ≥ 1 GB/s).
//!
//! A stream of 240² or 480² FRAMEs with a STATUS every eighth frame, as the receiver sends
//! it, fed to [`StreamParser`] in 16 KiB pieces (a USB bulk transfer) and 256 KiB pieces
//! (a capture file read). For a ratio within one run on a shared machine, the same bytes
//! through CRC-32 alone (the work no parser can skip) and a plain copy are measured too.
//!
//! `cargo bench --bench protocol`

use divan::counter::BytesCount;
use divan::{Bencher, black_box};
use kneebench::protocol::{FrameHeader, PacketType, Status, StreamParser, crc::crc32, frame};

fn main() {
    divan::main();
}

/// About 8 MB of stream: whole FRAMEs of `side`², a STATUS after every eighth.
fn clean_stream(side: u16) -> Vec<u8> {
    let s = usize::from(side);
    let frames = 8_000_000 / frame::payload_len(s, s);
    let mut out = Vec::new();
    let mut pixels = vec![0u8; s * s * 2];
    for (i, p) in pixels.iter_mut().enumerate() {
        *p = (i * 31 % 251) as u8;
    }
    let bitmap = frame::bitmap_with_lost(s, []);
    for seq in 0..frames as u32 {
        let header = FrameHeader {
            frame_seq: seq,
            device_time_us: u64::from(seq) * 125_000,
            width: side,
            height: side,
            pixel_format: 1,
            rssi_dbm: -60,
            radio_expected: 481,
            radio_received: 481,
        };
        pixels[0] = seq as u8;
        frame::encode(&header, &bitmap, &pixels, &mut out).unwrap();
        if seq % 8 == 7 {
            Status {
                receiver_time_us: u64::from(seq) * 125_000,
                ..Status::default()
            }
            .encode(&mut out);
        }
    }
    out
}

#[divan::bench(args = [(240, 16), (240, 256), (480, 16), (480, 256)])]
fn parse_clean_stream(bencher: Bencher, (side, chunk_kib): (u16, usize)) {
    let stream = clean_stream(side);
    let chunk = chunk_kib * 1024;
    bencher.counter(BytesCount::of_slice(&stream)).bench(|| {
        let mut parser = StreamParser::new();
        let mut frames = 0u64;
        for piece in stream.chunks(chunk) {
            parser.feed(black_box(piece), |p| {
                frames += u64::from(p.packet_type == PacketType::Frame);
                black_box(p.payload);
            });
        }
        parser.finish(|_| {});
        assert_eq!(parser.stats().garbage_bytes, 0);
        frames
    });
}

/// The floor: CRC-32 over the same bytes, as the parser computes it once per packet.
#[divan::bench(args = [240, 480])]
fn crc32_alone(bencher: Bencher, side: u16) {
    let stream = clean_stream(side);
    bencher
        .counter(BytesCount::of_slice(&stream))
        .bench(|| crc32(black_box(&stream)));
}

/// A plain copy of the same bytes in 16 KiB pieces into a reused buffer.
#[divan::bench(args = [240, 480])]
fn copy_alone(bencher: Bencher, side: u16) {
    let stream = clean_stream(side);
    // about the parser's own buffer: one 240² packet and a feed piece
    let mut buf = Vec::with_capacity(256 * 1024);
    bencher
        .counter(BytesCount::of_slice(&stream))
        .bench_local(|| {
            for piece in stream.chunks(16 * 1024) {
                if buf.len() + piece.len() > buf.capacity() {
                    buf.clear();
                }
                buf.extend_from_slice(black_box(piece));
            }
            black_box(buf.len())
        });
}

/// The capture writer on the same stream, as the recorder feeds it: 16 KiB reads of the
/// 240² stream, and 256 KiB pieces of a STATUS-only stream (many packets per piece).
#[divan::bench(args = ["frames_16k", "status_256k"], sample_count = 20)]
fn record_capture(bencher: Bencher, kind: &str) {
    use kneebench::capture::{CaptureWriter, Compression};
    let (stream, chunk) = if kind == "frames_16k" {
        (clean_stream(240), 16 * 1024)
    } else {
        let mut s = Vec::new();
        for t in 0..8_000_000 / 44 {
            Status {
                receiver_time_us: t,
                ..Status::default()
            }
            .encode(&mut s);
        }
        (s, 256 * 1024)
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.kcap");
    bencher
        .counter(BytesCount::of_slice(&stream))
        .bench_local(|| {
            let mut w = CaptureWriter::create(&path, Compression::Raw, false).unwrap();
            for piece in stream.chunks(chunk) {
                w.received(piece).unwrap();
            }
            w.finish().unwrap()
        });
}
