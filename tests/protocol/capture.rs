//! Capture writer and reader (spec §5), as properties: a raw capture is the received
//! bytes with host packets spliced in at packet boundaries; zstd captures read like raw
//! ones; a zstd capture cut short keeps every packet before the cut; appending continues.

use std::path::Path;

use kneebench::capture::{CaptureReader, CaptureWriter, Compression, ReadReport};
use kneebench::protocol::{
    Annotation, FrameHeader, Info, PacketType, Status, frame, packet,
    parser::{ParseStats, StreamParser, parse_all},
};
use proptest::prelude::*;

/// What the receiver sends: FRAMEs (small), STATUS, INFO, noise.
fn arb_received_part() -> impl Strategy<Value = Vec<u8>> {
    let frame = (0u16..12, any::<u32>(), any::<u8>()).prop_map(|(side, seq, fill)| {
        let s = usize::from(side);
        let header = FrameHeader {
            frame_seq: seq,
            width: side,
            height: side,
            pixel_format: 1,
            ..FrameHeader::default()
        };
        let mut out = Vec::new();
        let px: Vec<u8> = (0..s * s * 2)
            .map(|i| (i as u8).wrapping_mul(fill))
            .collect();
        frame::encode(&header, &frame::bitmap_with_lost(s, []), &px, &mut out).unwrap();
        out
    });
    let status = any::<(u64, u32)>().prop_map(|(t, ok)| {
        let mut out = Vec::new();
        Status {
            receiver_time_us: t,
            radio_ok: ok,
            ..Status::default()
        }
        .encode(&mut out);
        out
    });
    let info = any::<u32>().prop_map(|device_id| {
        let mut out = Vec::new();
        Info {
            serial: "KBRX-1".into(),
            firmware: [1, 0, 0],
            device_id,
        }
        .encode(&mut out);
        out
    });
    // noise: random bytes rich in sync bytes, and a cut or damaged packet
    let noise = proptest::collection::vec(
        prop_oneof![2 => any::<u8>(), 1 => Just(0xA5u8), 1 => Just(0x5Au8)],
        1..40,
    );
    let cut = (any::<u64>(), 1usize..43).prop_map(|(t, n)| {
        let mut out = Vec::new();
        Status {
            receiver_time_us: t,
            ..Status::default()
        }
        .encode(&mut out);
        out.truncate(n);
        out
    });
    prop_oneof![3 => frame, 3 => status, 1 => info, 2 => noise, 1 => cut]
}

/// One thing the recorder does.
#[derive(Debug, Clone)]
enum Op {
    /// bytes read from the port, this many
    Receive(usize),
    HostTime(u64),
    Annotate(u8),
    /// the link was quiet: insert queued host packets if at a boundary
    FlushAtBoundary,
}

fn arb_ops() -> impl Strategy<Value = Vec<Op>> {
    proptest::collection::vec(
        prop_oneof![
            6 => (0usize..400).prop_map(Op::Receive),
            1 => (1usize..5000).prop_map(Op::Receive),
            2 => any::<u64>().prop_map(Op::HostTime),
            1 => any::<u8>().prop_map(Op::Annotate),
            1 => Just(Op::FlushAtBoundary),
        ],
        1..40,
    )
}

fn annotation(n: u8) -> Annotation {
    Annotation::Moving {
        label: Some(format!("move {n}")),
    }
}

/// Runs the recorder over `received` with `ops` (and receives what is left at the end),
/// and returns the capture the spec's rule predicts: the received bytes with each batch of
/// queued host packets spliced in before the next packet that completes, or where the
/// link is quiet at a boundary, or, at the end, after the last settled byte.
fn record(path: &Path, compression: Compression, received: &[u8], ops: &[Op]) -> Vec<u8> {
    let mut w = CaptureWriter::create(path, compression, false).unwrap();
    let mut model = StreamParser::new();
    let mut queued: Vec<u8> = Vec::new();
    let mut splices: Vec<(usize, Vec<u8>)> = Vec::new();
    let mut at = 0;
    let mut receive = |n: usize,
                       w: &mut CaptureWriter,
                       queued: &mut Vec<u8>,
                       splices: &mut Vec<(usize, Vec<u8>)>,
                       at: &mut usize| {
        let chunk = &received[*at..(*at + n).min(received.len())];
        w.received(chunk).unwrap();
        let mut first = None;
        model.feed(chunk, |p| {
            first.get_or_insert(p.offset as usize);
        });
        *at += chunk.len();
        if let Some(start) = first.filter(|_| !queued.is_empty()) {
            splices.push((start, std::mem::take(queued)));
        }
        model.consumed_offset() as usize
    };
    let mut consumed = 0;
    for op in ops {
        match op {
            Op::Receive(n) => consumed = receive(*n, &mut w, &mut queued, &mut splices, &mut at),
            Op::HostTime(t) => {
                w.host_time(*t);
                packet::encode_host_time(*t, &mut queued);
            }
            Op::Annotate(n) => {
                w.annotate(&annotation(*n));
                annotation(*n).encode(&mut queued).unwrap();
            }
            Op::FlushAtBoundary => {
                w.flush_at_boundary().unwrap();
                if consumed == at && !queued.is_empty() {
                    splices.push((at, std::mem::take(&mut queued)));
                }
            }
        }
    }
    let settled = receive(
        received.len() - at,
        &mut w,
        &mut queued,
        &mut splices,
        &mut at,
    );
    let written = w.finish().unwrap();
    // at the end, before the bytes still pending (a cut packet stays last)
    if !queued.is_empty() {
        splices.push((settled, queued));
    }
    let mut want = Vec::new();
    let mut from = 0;
    for (pos, bytes) in splices {
        want.extend_from_slice(&received[from..pos]);
        want.extend_from_slice(&bytes);
        from = pos;
    }
    want.extend_from_slice(&received[from..]);
    assert_eq!(
        written,
        want.len() as u64,
        "written() counts the uncompressed stream"
    );
    want
}

type Packets = Vec<(PacketType, Vec<u8>)>;

fn read(path: &Path) -> (Packets, ReadReport) {
    let mut got = Vec::new();
    let report = CaptureReader::open(path)
        .unwrap()
        .for_each(|p| got.push((p.packet_type, p.bytes.to_vec())))
        .unwrap();
    (got, report)
}

fn parse(data: &[u8]) -> (Packets, ParseStats) {
    let mut got = Vec::new();
    let st = parse_all(data, |p| got.push((p.packet_type, p.bytes.to_vec())));
    (got, st)
}

/// Records `received` into a zstd capture at `path`, `chunk` bytes at a time as a
/// link delivers them; after each, the file's length and how many packets the
/// stream had completed (from `(0, 0)` on).
fn record_zstd(path: &std::path::Path, received: &[u8], chunk: usize) -> Vec<(u64, usize)> {
    let mut w = CaptureWriter::create(path, Compression::Zstd(1), false).unwrap();
    let mut flushed = vec![(0u64, 0usize)];
    let mut model = StreamParser::new();
    let mut complete = 0;
    for piece in received.chunks(chunk) {
        w.received(piece).unwrap();
        model.feed(piece, |_| complete += 1);
        flushed.push((std::fs::metadata(path).unwrap().len(), complete));
    }
    w.finish().unwrap();
    flushed
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The raw capture is exactly the received bytes with the host packets spliced in at
    /// packet boundaries; reading it gives the received packets, the host packets, and
    /// the same damage counters as the received stream.
    #[test]
    fn raw_capture_is_received_bytes_plus_host_packets(
        parts in proptest::collection::vec(arb_received_part(), 0..12),
        ops in arb_ops(),
    ) {
        let received = parts.concat();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.kcap");
        let want = record(&path, Compression::Raw, &received, &ops);
        let file = std::fs::read(&path).unwrap();
        prop_assert_eq!(&file, &want);

        let (got, report) = read(&path);
        prop_assert!(!report.compressed);
        let (rx, rx_stats) = parse(&received);
        let not_host: Packets = got.iter().filter(|p| !p.0.is_host_packet()).cloned().collect();
        prop_assert_eq!(&not_host, &rx);
        let hosts = got.len() - rx.len();
        // The garbage is the same bytes, and each sync in it is one damage event either
        // way; only the kind can change, as a header in the garbage just before a spliced
        // host packet reads its length from the host packet's bytes instead.
        prop_assert_eq!(report.parse.garbage_bytes, rx_stats.garbage_bytes);
        prop_assert_eq!(report.parse.damage_events(), rx_stats.damage_events());
        prop_assert_eq!(report.parse.total_packets(), rx_stats.total_packets() + hosts as u64);
        let queued = ops.iter().filter(|o| matches!(o, Op::HostTime(_) | Op::Annotate(_))).count();
        prop_assert_eq!(hosts, queued);
    }

    /// A zstd capture reads exactly like the raw one of the same session.
    #[test]
    fn zstd_capture_reads_like_raw(
        parts in proptest::collection::vec(arb_received_part(), 0..12),
        ops in arb_ops(),
    ) {
        let received = parts.concat();
        let dir = tempfile::tempdir().unwrap();
        let (raw, zst) = (dir.path().join("c.kcap"), dir.path().join("c.kcap.zst"));
        let want = record(&raw, Compression::Raw, &received, &ops);
        let want_z = record(&zst, Compression::for_path(&zst), &received, &ops);
        prop_assert_eq!(&want, &want_z);
        let z = std::fs::read(&zst).unwrap();
        prop_assert_eq!(&z[..4], &kneebench::capture::ZSTD_MAGIC[..]);
        prop_assert_eq!(zstd::decode_all(&z[..]).unwrap(), want);
        let (a, ra) = read(&raw);
        let (b, rb) = read(&zst);
        prop_assert_eq!(a, b);
        prop_assert_eq!(ra.parse, rb.parse);
        prop_assert!(rb.compressed && rb.compression_damage.is_none());
    }
}

/// A session of `n` STATUS packets with noise between them, as the receiver sent it.
fn session(n: u64, seed: u8) -> Vec<u8> {
    let mut out = Vec::new();
    for i in 0..n {
        Status {
            receiver_time_us: i * 1_000_000,
            radio_ok: u32::from(seed),
            ..Status::default()
        }
        .encode(&mut out);
        if i % 7 == 3 {
            out.extend_from_slice(&[0xA5, seed, 0x5A, 0xA5]);
        }
    }
    out
}

#[test]
fn zstd_capture_cut_mid_file_keeps_every_packet_before_the_cut() {
    // The recorder flushes after every packet; a crash leaves the file cut anywhere. Every
    // packet whose flush reached the file before the cut must be read back, and no other.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crash.kcap.zst");
    let received = session(300, 9);
    let flushed = record_zstd(&path, &received, 97);
    let whole = std::fs::read(&path).unwrap();
    let (all, _) = parse(&received);
    assert_eq!(all.len(), 300);
    let mut cuts: Vec<usize> = (1..24).map(|k| whole.len() * k / 24).collect();
    cuts.extend([whole.len() - 1, 5, 20]);
    for cut in cuts {
        let cut_path = dir.path().join(format!("cut{cut}.kcap.zst"));
        std::fs::write(&cut_path, &whole[..cut]).unwrap();
        let (got, report) = read(&cut_path);
        let safe = flushed
            .iter()
            .filter(|(len, _)| *len <= cut as u64)
            .map(|f| f.1)
            .max();
        assert!(
            got.len() >= safe.unwrap(),
            "cut at {cut}: {} of {safe:?} packets",
            got.len()
        );
        assert_eq!(&all[..got.len()], &got[..], "cut at {cut}: not a prefix");
        assert!(report.compressed);
        assert!(
            report.compression_damage.is_some(),
            "cut at {cut}: damage not reported"
        );
    }
}

#[test]
fn a_cut_packet_at_the_end_stays_last_and_truncated() {
    // An unplug cuts the last packet; a HOST_TIME queued after it goes before the cut bytes,
    // so a reader counts the cut packet `truncated`, as in the received stream (after it,
    // the cut header would read its length from the host packet: `bad_crc`).
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("unplug.kcap");
    let mut rx = session(3, 5);
    let whole = rx.len();
    Status {
        receiver_time_us: 99,
        ..Status::default()
    }
    .encode(&mut rx);
    rx.truncate(rx.len() - 3);
    let mut w = CaptureWriter::create(&path, Compression::Raw, false).unwrap();
    w.received(&rx).unwrap();
    w.host_time(1_765_700_000_000_000);
    w.finish().unwrap();
    let mut h = Vec::new();
    packet::encode_host_time(1_765_700_000_000_000, &mut h);
    assert_eq!(
        std::fs::read(&path).unwrap(),
        [&rx[..whole], &h, &rx[whole..]].concat()
    );
    let (got, report) = read(&path);
    assert_eq!(got.len(), 4);
    assert_eq!((report.parse.truncated, report.parse.bad_crc), (1, 0));
    assert_eq!(report.parse.truncated, parse(&rx).1.truncated);
}

#[test]
fn appending_continues_a_capture() {
    let dir = tempfile::tempdir().unwrap();
    let first = session(40, 1);
    let second = session(30, 2);
    let (all, _) = parse(&[first.clone(), second.clone()].concat());
    for name in ["a.kcap", "a.kcap.zst"] {
        let path = dir.path().join(name);
        let compression = Compression::for_path(&path);
        let mut w = CaptureWriter::create(&path, compression, false).unwrap();
        w.received(&first).unwrap();
        w.finish().unwrap();
        let mut w = CaptureWriter::create(&path, compression, true).unwrap();
        w.host_time(77);
        w.received(&second).unwrap();
        w.finish().unwrap();
        let (got, report) = read(&path);
        let rx: Packets = got
            .iter()
            .filter(|p| !p.0.is_host_packet())
            .cloned()
            .collect();
        assert_eq!(rx, all, "{name}");
        assert_eq!(report.parse.count(PacketType::HostTime), 1, "{name}");
        // the host packet sits at the boundary between the sessions
        assert_eq!(got[40].0, PacketType::HostTime, "{name}");
        assert!(report.compression_damage.is_none(), "{name}");
    }
}

#[test]
fn appending_after_a_raw_capture_was_cut_mid_packet() {
    // an unplug in the middle of a packet, then recording resumes into the same file: the
    // cut packet is counted as damage, every whole packet of both sessions is read
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("unplug.kcap");
    let first = session(10, 3);
    let second = session(10, 4);
    let cut = first.len() - 5;
    let mut w = CaptureWriter::create(&path, Compression::Raw, false).unwrap();
    w.received(&first[..cut]).unwrap();
    w.finish().unwrap();
    let mut w = CaptureWriter::create(&path, Compression::Raw, true).unwrap();
    w.received(&second).unwrap();
    w.finish().unwrap();
    let (got, report) = read(&path);
    assert_eq!(
        std::fs::read(&path).unwrap(),
        [&first[..cut], &second[..]].concat()
    );
    let (a, _) = parse(&first[..cut]);
    let (b, _) = parse(&second);
    assert_eq!(got, [a, b].concat());
    assert_eq!(report.parse.bad_crc + report.parse.truncated, 1);
}

#[test]
fn appending_after_a_zstd_capture_was_cut_keeps_both_sessions() {
    // A crash leaves the zstd frame unfinished and cut anywhere; recording resumes into the
    // same file. Every packet whose block reached the disk and every packet after are read
    // (the writer closes the cut frame before appending; without that, the reader failed at
    // the seam and lost both the last blocks and the whole appended session).
    let dir = tempfile::tempdir().unwrap();
    let first = session(200, 6);
    let second = session(50, 7);
    let (a, _) = parse(&first);
    let (b, _) = parse(&second);
    let path = dir.path().join("whole.kcap.zst");
    let mut w = CaptureWriter::create(&path, Compression::Zstd(1), false).unwrap();
    let mut flushed = vec![(0u64, 0usize)]; // (file length, packets complete)
    let mut model = StreamParser::new();
    let mut complete = 0;
    for chunk in first.chunks(150) {
        w.received(chunk).unwrap();
        model.feed(chunk, |_| complete += 1);
        flushed.push((std::fs::metadata(&path).unwrap().len(), complete));
    }
    drop(w); // a crash: the frame is never finished
    let crashed = std::fs::read(&path).unwrap();
    for cut in [
        crashed.len(),
        crashed.len() - 1,
        crashed.len() - 3,
        crashed.len() / 2,
        700,
        13,
        6,
        5,
        2,
    ] {
        let path = dir.path().join(format!("crash{cut}.kcap.zst"));
        std::fs::write(&path, &crashed[..cut]).unwrap();
        let mut w = CaptureWriter::create(&path, Compression::Zstd(1), true).unwrap();
        w.received(&second).unwrap();
        w.finish().unwrap();
        let (got, report) = read(&path);
        assert!(
            report.compression_damage.is_none(),
            "cut {cut}: {:?}",
            report.compression_damage
        );
        assert!(got.len() >= b.len(), "cut {cut}");
        let (before, after) = got.split_at(got.len() - b.len());
        assert_eq!(after, &b[..], "cut {cut}: the appended session");
        assert_eq!(before, &a[..before.len()], "cut {cut}: not a prefix");
        let safe = flushed
            .iter()
            .filter(|f| f.0 <= cut as u64)
            .map(|f| f.1)
            .max()
            .unwrap();
        assert!(
            before.len() >= safe,
            "cut {cut}: {} of {safe} packets",
            before.len()
        );
    }
}

#[test]
fn a_damaged_zstd_capture_keeps_the_packets_before_the_damage() {
    // A flipped byte inside a zstd capture: zstd fails the whole read it was found in,
    // which held every packet of a short capture; the reader decodes again to keep them.
    // At most 1 KiB of stream (here 24 STATUS packets) before the damage may be lost.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.kcap.zst");
    let received = session(3000, 8);
    let flushed = record_zstd(&path, &received, 1000);
    let whole = std::fs::read(&path).unwrap();
    let (all, _) = parse(&received);
    let mut detected = 0;
    for k in 1..12 {
        let at = whole.len() * k / 12;
        let mut bad = whole.clone();
        bad[at] ^= 0x55;
        std::fs::write(&path, &bad).unwrap();
        let (got, report) = read(&path);
        // intact packets only, in order (an undetected bit error garbles some bytes)
        let mut rest = all.iter();
        assert!(
            got.iter().all(|g| rest.any(|a| a == g)),
            "flip at {at}: not a subsequence"
        );
        if report.compression_damage.is_some() {
            detected += 1;
            let safe = flushed
                .iter()
                .filter(|f| f.0 <= at as u64)
                .map(|f| f.1)
                .max()
                .unwrap();
            assert!(
                got.len() + 24 >= safe,
                "flip at {at}: {} of {safe} packets",
                got.len()
            );
        }
    }
    assert!(detected >= 3, "only {detected} flips detected");
}
