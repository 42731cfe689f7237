//! Fuzz target: arbitrary bytes, fed to `StreamParser` in arbitrary chunk splits.
//!
//! Input layout: byte 0 = `k` (how many split bytes follow, `k % 16`), then `k` bytes of
//! chunk lengths used cyclically (0 = an empty feed, 255 = everything left), then the
//! stream itself. Invariants checked on every input:
//! - no panic, in `feed` or `finish`, nor in any decoder applied to a delivered packet;
//! - feeding in chunks gives exactly the packets (offsets, bytes) and stats of one feed;
//! - every delivered packet is the input's own bytes at its offset, with a sync, a length
//!   that matches and a CRC-32 that checks, and decodes with its type's decoder;
//! - accounting: delivered packet bytes + garbage + bytes of skipped bad-flag packets =
//!   bytes fed, exactly (the parser does not count bad-flag bytes: [`reference`] does, and
//!   each skipped packet is also checked to be 12 ..= 12 + 1 MiB bytes);
//! - the bytes held back never exceed one largest packet plus one feed piece;
//! - packets and counters equal those of [`reference`], a whole-buffer transcription of
//!   the independent checker's loop (`shared/tools/kcap.py`, `iter_packets`), written
//!   for clarity, not speed.
#![no_main]

use kneebench::protocol::{
    CRC_LEN, FrameView, HEADER_LEN, Info, MAX_PACKET, PacketType, Status, StreamParser,
    annotation::Annotation,
    crc::crc32,
    force::ForceBlock,
    packet::decode_host_time,
    parser::{FEED_PIECE, ParseStats},
};
use libfuzzer_sys::fuzz_target;

type Seen = Vec<(u64, PacketType, Vec<u8>)>;

fn run(data: &[u8], splits: &[u8]) -> (Seen, ParseStats) {
    let mut seen = Seen::new();
    let mut parser = StreamParser::new();
    let mut rest = data;
    let mut i = 0;
    while !rest.is_empty() {
        let n = match splits.get(i % splits.len().max(1)) {
            None | Some(255) => rest.len(),
            Some(&n) => usize::from(n).min(rest.len()),
        };
        i += 1;
        parser.feed(&rest[..n], |p| {
            seen.push((p.offset, p.packet_type, p.bytes.to_vec()))
        });
        rest = &rest[n..];
        assert!(
            parser.pending() <= MAX_PACKET + FEED_PIECE,
            "pending {}",
            parser.pending()
        );
        if i > 4 * data.len() + 8 {
            // only empty feeds left in the cycle: finish the rest at once
            parser.feed(rest, |p| {
                seen.push((p.offset, p.packet_type, p.bytes.to_vec()))
            });
            break;
        }
    }
    parser.finish(|p| seen.push((p.offset, p.packet_type, p.bytes.to_vec())));
    assert_eq!(parser.pending(), 0);
    assert_eq!(parser.consumed_offset(), data.len() as u64);
    (seen, *parser.stats())
}

fn check_packet(data: &[u8], offset: u64, t: PacketType, bytes: &[u8]) {
    let at = offset as usize;
    assert_eq!(
        &data[at..at + bytes.len()],
        bytes,
        "packet bytes differ from the input"
    );
    assert_eq!(&bytes[..2], &[0xA5, 0x5A]);
    assert_eq!(bytes[2], t.code());
    assert_eq!(bytes[3], 0, "a delivered packet has flags 0");
    let len = u32::from_le_bytes(bytes[4..8].try_into().unwrap()) as usize;
    assert_eq!(bytes.len(), HEADER_LEN + len + CRC_LEN);
    let crc = u32::from_le_bytes(bytes[bytes.len() - 4..].try_into().unwrap());
    assert_eq!(crc, crc32(&bytes[2..bytes.len() - 4]));
    let payload = &bytes[HEADER_LEN..bytes.len() - CRC_LEN];
    match t {
        PacketType::Frame => {
            let v = FrameView::parse(payload).expect("a delivered FRAME views");
            let _ = v.lost_rows();
            let row_bytes = v.width() * 2;
            let _ = ForceBlock::decode(v.force_rows(), row_bytes, |r| v.row_valid(r));
        }
        PacketType::Status => {
            Status::decode(payload).expect("a delivered STATUS decodes");
        }
        PacketType::Info => {
            Info::decode(payload).expect("a delivered INFO decodes");
        }
        PacketType::HostTime => {
            decode_host_time(payload).expect("a delivered HOST_TIME decodes");
        }
        // any payload is a valid ANNOTATION packet; its JSON may be refused, never panic
        PacketType::Annotation => {
            let _ = Annotation::decode(payload);
        }
        PacketType::StartStream | PacketType::StopStream | PacketType::GetInfo => {}
    }
}

/// The checker's algorithm on a whole buffer: find a sync, then decide in the spec's
/// order (length limit, truncation, CRC, flags, type, payload size).
/// Also returns the bytes of the packets skipped for their flags, which the parser does
/// not count, to close the byte accounting exactly.
fn reference(buf: &[u8]) -> (Vec<(u64, PacketType, usize)>, ParseStats, u64) {
    let mut st = ParseStats {
        bytes: buf.len() as u64,
        ..ParseStats::default()
    };
    let mut out = Vec::new();
    let mut skipped = 0u64;
    let n = buf.len();
    let mut i = 0;
    while i < n {
        let Some(j) = buf[i..]
            .windows(2)
            .position(|w| w == [0xA5, 0x5A])
            .map(|p| p + i)
        else {
            st.garbage_bytes += (n - i) as u64;
            break;
        };
        st.garbage_bytes += (j - i) as u64;
        if j + 8 > n {
            st.truncated += 1;
            st.garbage_bytes += (n - j) as u64;
            break;
        }
        let (code, flags) = (buf[j + 2], buf[j + 3]);
        let plen = u32::from_le_bytes(buf[j + 4..j + 8].try_into().unwrap()) as usize;
        if plen > 1_048_576 {
            st.too_long += 1;
            st.garbage_bytes += 1;
            i = j + 1;
            continue;
        }
        let end = j + 8 + plen + 4;
        if end > n {
            st.truncated += 1;
            st.garbage_bytes += 1;
            i = j + 1;
            continue;
        }
        let crc = u32::from_le_bytes(buf[end - 4..end].try_into().unwrap());
        if crc != crc32(&buf[j + 2..end - 4]) {
            st.bad_crc += 1;
            st.garbage_bytes += 1;
            i = j + 1;
            continue;
        }
        if flags != 0 {
            st.bad_flags += 1;
            skipped += (end - j) as u64;
            i = end;
            continue;
        }
        let Some(t) = PacketType::from_code(code) else {
            st.unknown_type += 1;
            st.garbage_bytes += 1;
            i = j + 1;
            continue;
        };
        let payload = &buf[j + 8..end - 4];
        let min = match t {
            PacketType::Frame | PacketType::Info => 24,
            PacketType::Status => 32,
            PacketType::HostTime => 8,
            _ => 0,
        };
        let ok = payload.len() >= min
            && (t != PacketType::Frame || {
                let w = usize::from(u16::from_le_bytes([payload[12], payload[13]]));
                let h = usize::from(u16::from_le_bytes([payload[14], payload[15]]));
                payload.len() == 24 + h.div_ceil(8) + w * h * 2
            });
        if !ok {
            st.short_payload += 1;
            st.garbage_bytes += 1;
            i = j + 1;
            continue;
        }
        st.packets[t.index()] += 1;
        out.push((j as u64, t, end - j));
        i = end;
    }
    (out, st, skipped)
}

fuzz_target!(|input: &[u8]| {
    let Some((&k, rest)) = input.split_first() else {
        return;
    };
    let k = usize::from(k % 16).min(rest.len());
    let (splits, data) = rest.split_at(k);

    let (chunked, stats) = run(data, splits);
    let (whole, whole_stats) = run(data, &[]);
    assert_eq!(chunked, whole, "chunked feeding changed the packets");
    assert_eq!(stats, whole_stats, "chunked feeding changed the stats");
    assert_eq!(stats.bytes, data.len() as u64);
    assert_eq!(stats.total_packets(), chunked.len() as u64);

    let (ref_packets, ref_stats, ref_skipped) = reference(data);
    let ours: Vec<_> = chunked.iter().map(|(o, t, b)| (*o, *t, b.len())).collect();
    assert_eq!(
        ours, ref_packets,
        "packets differ from the reference algorithm"
    );
    assert_eq!(
        stats, ref_stats,
        "stats differ from the reference algorithm"
    );

    let mut delivered = 0u64;
    let mut end = 0u64;
    for (offset, t, bytes) in &chunked {
        assert!(*offset >= end, "packets overlap or go backwards");
        end = offset + bytes.len() as u64;
        delivered += bytes.len() as u64;
        check_packet(data, *offset, *t, bytes);
    }
    let accounted = delivered + stats.garbage_bytes;
    assert!(
        accounted <= stats.bytes,
        "{accounted} accounted of {} fed",
        stats.bytes
    );
    let skipped = stats.bytes - accounted;
    assert_eq!(
        skipped, ref_skipped,
        "bytes fed = packets + garbage + bad-flag packets"
    );
    let min_skipped = stats.bad_flags * (HEADER_LEN + CRC_LEN) as u64;
    let max_skipped = stats.bad_flags * MAX_PACKET as u64;
    assert!(
        (min_skipped..=max_skipped).contains(&skipped),
        "{skipped} bytes unaccounted with {} bad-flag packets",
        stats.bad_flags
    );
});
