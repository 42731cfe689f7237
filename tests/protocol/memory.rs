//! Memory stays flat over multi-gigabyte streams (issue 2, "Done when"). Slow, so ignored
//! by default; run once, in release:
//!
//! `cargo test --release --test protocol -- memory:: --ignored --nocapture`
//!
//! The streams are generated on the fly (nothing stored): 480² and 240² FRAMEs with a
//! STATUS after every eighth frame and, every 64 frames, a damaged FRAME (bad CRC) and
//! some garbage, so the resync paths run too. The peak resident set (`VmHWM`) may grow
//! by a few MiB (the parser's one-packet buffer), never with the stream's length.

use std::time::Instant;

use kneebench::capture::{CaptureReader, CaptureWriter, Compression};
use kneebench::protocol::{FrameHeader, PacketType, Status, StreamParser, frame};

/// Peak resident set of this process, KiB (Linux). The kernel folds per-thread RSS
/// counters in lazily, so two readings can differ by a few pages either way: compare with
/// `saturating_sub`.
fn vm_hwm_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Calls `sink` with the stream in 16 KiB pieces until `total` bytes went out; returns
/// how many whole FRAMEs were sent.
fn generate(side: u16, total: u64, mut sink: impl FnMut(&[u8])) -> u64 {
    let s = usize::from(side);
    let templates: Vec<Vec<u8>> = (0..4u8)
        .map(|k| {
            let px: Vec<u8> = (0..s * s * 2)
                .map(|i| (i as u8).wrapping_mul(k | 1))
                .collect();
            let header = FrameHeader {
                width: side,
                height: side,
                pixel_format: 1,
                ..FrameHeader::default()
            };
            let mut out = Vec::new();
            frame::encode(&header, &frame::bitmap_with_lost(s, [7]), &px, &mut out).unwrap();
            out
        })
        .collect();
    let mut status = Vec::new();
    Status::default().encode(&mut status);
    let mut damaged = templates[0].clone();
    damaged[100] ^= 0x40;
    let garbage = [0xA5, 0x5A, 0x01, 0x00, 0xFF, 0xA5, 0x00, 0x5A];
    let mut sent = 0u64;
    let mut frames = 0u64;
    let mut pending: Vec<u8> = Vec::with_capacity(1 << 20);
    let mut n = 0u64;
    while sent < total {
        let t = &templates[(n % 4) as usize];
        pending.extend_from_slice(t);
        frames += 1;
        if n % 8 == 7 {
            pending.extend_from_slice(&status);
        }
        if n % 64 == 63 {
            pending.extend_from_slice(&damaged);
            pending.extend_from_slice(&garbage);
        }
        n += 1;
        for piece in pending.chunks(16 * 1024) {
            sink(piece);
        }
        sent += pending.len() as u64;
        pending.clear();
    }
    frames
}

#[test]
#[ignore = "multi-gigabyte; run once in release (see the module doc)"]
fn multi_gigabyte_streams_keep_memory_flat() {
    let Some(start) = vm_hwm_kib() else {
        eprintln!("skipped: no /proc/self/status");
        return;
    };
    // 1. the parser alone, 4 GiB of 480² frames; "flat": the last 3.75 GiB add nothing
    // to the peak reached in the first 256 MiB
    let mut parser = StreamParser::new();
    let mut frames_seen = 0u64;
    let mut warm = None;
    let t0 = Instant::now();
    let sent = generate(480, 4 << 30, |piece| {
        parser.feed(piece, |p| {
            frames_seen += u64::from(p.packet_type == PacketType::Frame);
        });
        if warm.is_none() && parser.stats().bytes >= 256 << 20 {
            warm = vm_hwm_kib();
        }
    });
    parser.finish(|_| {});
    let secs = t0.elapsed().as_secs_f64();
    let st = *parser.stats();
    let (warm, end) = (warm.unwrap(), vm_hwm_kib().unwrap());
    eprintln!(
        "parser: {:.2} GiB in {secs:.1} s ({:.2} GB/s incl. generation), {frames_seen} \
         frames, bad_crc {}, garbage {} B; VmHWM KiB: start {start}, after 256 MiB {warm}, \
         end {end}",
        st.bytes as f64 / f64::from(1 << 30),
        st.bytes as f64 / secs / 1e9,
        st.bad_crc,
        st.garbage_bytes,
    );
    assert_eq!(frames_seen, sent);
    assert_eq!(st.bad_crc, sent / 64);
    assert!(
        end.saturating_sub(warm) < 1024,
        "peak grew by {} KiB after 256 MiB",
        end.saturating_sub(warm)
    );
    assert!(end - start < 8 * 1024, "peak grew by {} KiB", end - start);

    // 2. a 2 GiB session recorded zstd-compressed by the capture writer, read back
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.kcap.zst");
    let mut w = CaptureWriter::create(&path, Compression::Zstd(1), false).unwrap();
    let mut k = 0u64;
    let sent = generate(240, 2 << 30, |piece| {
        w.received(piece).unwrap();
        k += 1;
        if k % 4096 == 0 {
            w.host_time(k);
        }
    });
    let written = w.finish().unwrap();
    let after_write = vm_hwm_kib().unwrap();
    let file_len = std::fs::metadata(&path).unwrap().len();
    let t0 = Instant::now();
    let mut frames_read = 0u64;
    let mut warm = None;
    let report = CaptureReader::open(&path)
        .unwrap()
        .for_each(|p| {
            frames_read += u64::from(p.packet_type == PacketType::Frame);
            if warm.is_none() && p.offset >= 256 << 20 {
                warm = vm_hwm_kib();
            }
        })
        .unwrap();
    let secs = t0.elapsed().as_secs_f64();
    let (warm, end) = (warm.unwrap(), vm_hwm_kib().unwrap());
    eprintln!(
        "capture: {:.2} GiB stream in a {:.1} MB zstd file, read in {secs:.1} s; VmHWM KiB: \
         after writing {after_write}, after reading 256 MiB {warm}, end {end}",
        written as f64 / f64::from(1 << 30),
        file_len as f64 / 1e6,
    );
    assert_eq!(frames_read, sent);
    assert_eq!(report.parse.bytes, written);
    assert!(report.parse.count(PacketType::HostTime) > 0);
    assert!(
        end.saturating_sub(warm) < 1024,
        "peak grew by {} KiB after 256 MiB",
        end.saturating_sub(warm)
    );
    assert!(end - start < 16 * 1024, "peak grew by {} KiB", end - start);
}
