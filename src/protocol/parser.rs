//! The incremental stream parser (spec §2), shared by the live link and captures.
//!
//! Bytes arrive in arbitrary pieces; [`StreamParser::feed`] hands every whole, valid
//! packet to a callback as a zero-copy [`RawPacket`] and counts everything else.
//! The decision order, per candidate sync at offset `j`:
//!
//! 1. a declared length over 1 MiB: drop the first sync byte, count `too_long`, rescan;
//! 2. not yet all of it here: wait for more bytes (at the end of a capture,
//!    [`StreamParser::finish`] counts it `truncated` and rescans after its first byte);
//! 3. a bad CRC-32: drop the first sync byte, count `bad_crc`, rescan;
//! 4. a good CRC but non-zero flags: skip the whole packet, count `bad_flags`;
//! 5. an unknown type, or a payload too short for its type (a FRAME not exactly
//!    `24 + ⌈h/8⌉ + 2wh`): drop the first sync byte, count, rescan;
//! 6. otherwise the packet is delivered.
//!
//! Bytes between packets are garbage; every dropped sync byte counts as one. This is
//! the order of the independent checker (`shared/tools/kcap.py`), so both count alike.
//!
//! Memory: the parser copies input in pieces of at most [`FEED_PIECE`] bytes into one
//! buffer, which therefore never holds more than one largest packet plus one piece
//! (about 1.1 MiB) whatever is fed to it.

use super::{HEADER_LEN, MAX_PACKET, MAX_PAYLOAD, PacketType, SYNC, crc::crc32, frame};

/// Input is appended to the internal buffer in pieces of at most this many bytes.
pub const FEED_PIECE: usize = 64 * 1024;

/// A whole packet that passed every check, borrowed from the parser's buffer.
#[derive(Debug, Clone, Copy)]
pub struct RawPacket<'a> {
    /// offset of its first sync byte in the stream, counting every byte ever fed
    pub offset: u64,
    /// its type
    pub packet_type: PacketType,
    /// the payload
    pub payload: &'a [u8],
    /// the whole packet, sync to CRC, as it came
    pub bytes: &'a [u8],
}

/// Counters of everything the parser met. Plain data: the UI, `info` and the
/// reports all read this one struct.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ParseStats {
    /// bytes fed
    pub bytes: u64,
    /// packets delivered, by [`PacketType::index`]
    pub packets: [u64; 8],
    /// bytes outside any delivered or skipped packet, dropped sync bytes included
    pub garbage_bytes: u64,
    /// CRC-32 mismatches
    pub bad_crc: u64,
    /// declared lengths over 1 MiB
    pub too_long: u64,
    /// unknown types with a good CRC
    pub unknown_type: u64,
    /// payloads too short for their type, or FRAME lengths that disagree with the size
    pub short_payload: u64,
    /// good CRC but non-zero flags: skipped whole
    pub bad_flags: u64,
    /// headers at the end of a capture whose length ran past the end
    pub truncated: u64,
}

impl ParseStats {
    /// Packets of one type delivered.
    #[must_use]
    pub fn count(&self, t: PacketType) -> u64 {
        self.packets[t.index()]
    }

    /// All packets delivered.
    #[must_use]
    pub fn total_packets(&self) -> u64 {
        self.packets.iter().sum()
    }

    /// Every damage event (not counting garbage bytes).
    #[must_use]
    pub fn damage_events(&self) -> u64 {
        self.bad_crc
            + self.too_long
            + self.unknown_type
            + self.short_payload
            + self.bad_flags
            + self.truncated
    }
}

/// The incremental parser. See the module documentation for the rules.
#[derive(Debug, Default)]
pub struct StreamParser {
    buf: Vec<u8>,
    /// first unconsumed byte of `buf`
    start: usize,
    /// stream offset of `buf[0]`
    base: u64,
    stats: ParseStats,
}

enum Step {
    /// Consumed `n` bytes (garbage counted already); go on.
    Advance(usize),
    /// A valid packet of `len` bytes starts at the cursor.
    Packet(PacketType, usize),
    /// The bytes from the cursor might begin a packet: wait for more.
    NeedMore,
}

impl StreamParser {
    /// A parser at stream offset 0.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// What has been counted so far.
    #[must_use]
    pub fn stats(&self) -> &ParseStats {
        &self.stats
    }

    /// Bytes held back waiting for the rest of a packet.
    #[must_use]
    pub fn pending(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Stream offset of the first byte not yet consumed (the end of the last
    /// packet or garbage run dealt with).
    #[must_use]
    pub fn consumed_offset(&self) -> u64 {
        self.base + self.start as u64
    }

    /// Feeds bytes; `on_packet` is called once per whole, valid packet, in order.
    pub fn feed(&mut self, mut data: &[u8], mut on_packet: impl FnMut(RawPacket<'_>)) {
        self.stats.bytes += data.len() as u64;
        while !data.is_empty() {
            let n = data.len().min(FEED_PIECE);
            self.compact(n);
            self.buf.extend_from_slice(&data[..n]);
            data = &data[n..];
            self.scan(false, &mut on_packet);
        }
    }

    /// Declares the end of the stream (the end of a capture): a header whose length
    /// runs past the end is counted `truncated` and the bytes after its first sync byte
    /// are scanned again for whole packets; what remains is garbage.
    pub fn finish(&mut self, mut on_packet: impl FnMut(RawPacket<'_>)) {
        self.scan(true, &mut on_packet);
        self.buf.clear();
        self.base += self.start as u64;
        self.start = 0;
    }

    /// Makes room for `incoming` bytes, moving the pending tail to the front when the
    /// consumed part is at least as large (amortised O(1) per byte), or when needed to
    /// keep the buffer within one packet plus one piece.
    fn compact(&mut self, incoming: usize) {
        let pending = self.pending();
        if self.start > 0
            && (self.start >= pending || self.buf.len() + incoming > MAX_PACKET + FEED_PIECE)
        {
            self.buf.copy_within(self.start.., 0);
            self.buf.truncate(pending);
            self.base += self.start as u64;
            self.start = 0;
        }
    }

    fn scan(&mut self, at_end: bool, on_packet: &mut impl FnMut(RawPacket<'_>)) {
        loop {
            match self.step(at_end) {
                Step::Advance(n) => self.start += n,
                Step::Packet(t, len) => {
                    let bytes = &self.buf[self.start..self.start + len];
                    self.stats.packets[t.index()] += 1;
                    on_packet(RawPacket {
                        offset: self.base + self.start as u64,
                        packet_type: t,
                        payload: &bytes[HEADER_LEN..len - 4],
                        bytes,
                    });
                    self.start += len;
                }
                Step::NeedMore => return,
            }
        }
    }

    fn step(&mut self, at_end: bool) -> Step {
        let b = &self.buf[self.start..];
        if b.is_empty() {
            return Step::NeedMore;
        }
        let Some(j) = find_sync(b) else {
            // A trailing 0xA5 may be the first half of a sync split across reads.
            let keep = usize::from(!at_end && b[b.len() - 1] == SYNC[0]);
            let n = b.len() - keep;
            self.stats.garbage_bytes += n as u64;
            return if n == 0 {
                Step::NeedMore
            } else {
                Step::Advance(n)
            };
        };
        if j > 0 {
            self.stats.garbage_bytes += j as u64;
            return Step::Advance(j);
        }
        // A sync at the cursor.
        if b.len() < HEADER_LEN {
            if !at_end {
                return Step::NeedMore;
            }
            self.stats.truncated += 1;
            self.stats.garbage_bytes += b.len() as u64;
            return Step::Advance(b.len());
        }
        let code = b[2];
        let flags = b[3];
        let len = u32::from_le_bytes([b[4], b[5], b[6], b[7]]) as usize;
        if len > MAX_PAYLOAD {
            self.stats.too_long += 1;
            return self.drop_sync_byte();
        }
        let total = HEADER_LEN + len + 4;
        if b.len() < total {
            if !at_end {
                return Step::NeedMore;
            }
            self.stats.truncated += 1;
            return self.drop_sync_byte();
        }
        let stored = u32::from_le_bytes([b[total - 4], b[total - 3], b[total - 2], b[total - 1]]);
        if stored != crc32(&b[2..total - 4]) {
            self.stats.bad_crc += 1;
            return self.drop_sync_byte();
        }
        if flags != 0 {
            self.stats.bad_flags += 1;
            return Step::Advance(total);
        }
        let Some(t) = PacketType::from_code(code) else {
            self.stats.unknown_type += 1;
            return self.drop_sync_byte();
        };
        if !payload_fits(t, &b[HEADER_LEN..total - 4]) {
            self.stats.short_payload += 1;
            return self.drop_sync_byte();
        }
        Step::Packet(t, total)
    }

    fn drop_sync_byte(&mut self) -> Step {
        self.stats.garbage_bytes += 1;
        Step::Advance(1)
    }
}

/// Whether a payload is long enough for its type (a FRAME must match its size exactly).
fn payload_fits(t: PacketType, payload: &[u8]) -> bool {
    if payload.len() < t.min_payload() {
        return false;
    }
    if t == PacketType::Frame {
        let w = usize::from(u16::from_le_bytes([payload[12], payload[13]]));
        let h = usize::from(u16::from_le_bytes([payload[14], payload[15]]));
        return payload.len() == frame::payload_len(w, h);
    }
    true
}

/// Position of the first `A5 5A` in `b`.
fn find_sync(b: &[u8]) -> Option<usize> {
    let mut from = 0;
    while let Some(i) = memchr::memchr(SYNC[0], &b[from..]) {
        let at = from + i;
        match b.get(at + 1) {
            Some(&x) if x == SYNC[1] => return Some(at),
            Some(_) => from = at + 1,
            None => return None,
        }
    }
    None
}

/// Parses a whole byte string as a finished stream; a convenience for tests and tools.
pub fn parse_all(data: &[u8], mut on_packet: impl FnMut(RawPacket<'_>)) -> ParseStats {
    let mut p = StreamParser::new();
    p.feed(data, &mut on_packet);
    p.finish(&mut on_packet);
    p.stats
}

#[cfg(test)]
mod tests {
    use super::super::packet::{encode_host_time, encode_raw};
    use super::*;

    fn host_time(us: u64) -> Vec<u8> {
        let mut v = Vec::new();
        encode_host_time(us, &mut v);
        v
    }

    fn types(data: &[u8]) -> (Vec<(u64, PacketType)>, ParseStats) {
        let mut got = Vec::new();
        let st = parse_all(data, |p| got.push((p.offset, p.packet_type)));
        (got, st)
    }

    #[test]
    fn literal_host_time_packet() {
        // A5 5A | 80 | 00 | 08 00 00 00 | 7B 00.. | crc32 of bytes 2..16 (zlib)
        let p = host_time(123);
        assert_eq!(&p[..8], &[0xA5, 0x5A, 0x80, 0x00, 0x08, 0, 0, 0]);
        assert_eq!(&p[8..16], &[123, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(p.len(), 20);
        let (got, st) = types(&p);
        assert_eq!(got, vec![(0, PacketType::HostTime)]);
        assert_eq!(st.garbage_bytes, 0);
    }

    #[test]
    fn the_checkers_self_test_cases() {
        // the fake header and the cut packet are both truncated; the whole one survives
        let pkt = host_time(123);
        let mut junk = vec![0x00, 0xA5, 0x5A, 0x01, 0x00, 0xFF, 0xFF, 0x00, 0x00];
        junk.extend_from_slice(&pkt);
        junk.extend_from_slice(&pkt[..pkt.len() - 1]);
        let (got, st) = types(&junk);
        assert_eq!(got.len(), 1);
        assert_eq!((st.truncated, st.bad_crc), (2, 0));
        // flags != 0 with a good CRC: skipped whole even for an unknown type
        let mut odd = Vec::new();
        encode_raw(0x42, 1, b"abc", &mut odd).unwrap();
        odd.extend_from_slice(&pkt);
        let (got, st) = types(&odd);
        assert_eq!(got.len(), 1);
        assert_eq!((st.bad_flags, st.unknown_type, st.garbage_bytes), (1, 0, 0));
        // a truncated header at the end hides a whole packet: found on the rescan
        let mut fake = vec![0xA5, 0x5A, 0x01, 0x00];
        fake.extend_from_slice(&115_230u32.to_le_bytes());
        fake.extend_from_slice(&pkt);
        let (got, st) = types(&fake);
        assert_eq!(got.len(), 1);
        assert_eq!(st.truncated, 1);
    }

    #[test]
    fn each_resync_kind_is_counted() {
        let good = host_time(5);
        let mut s = Vec::new();
        // too long
        s.extend_from_slice(&[0xA5, 0x5A, 0x01, 0x00, 0x01, 0x00, 0x10, 0x00]);
        // bad crc
        let mut bad = host_time(6);
        bad[10] ^= 0xFF;
        s.extend_from_slice(&bad);
        // unknown type
        encode_raw(0x04, 0, b"", &mut s).unwrap();
        // short STATUS
        encode_raw(0x02, 0, &[0; 31], &mut s).unwrap();
        s.extend_from_slice(&good);
        let (got, st) = types(&s);
        assert_eq!(got, vec![(s.len() as u64 - 20, PacketType::HostTime)]);
        assert_eq!(
            (st.too_long, st.bad_crc, st.unknown_type, st.short_payload),
            (1, 1, 1, 1)
        );
        assert_eq!(st.garbage_bytes, s.len() as u64 - 20);
    }

    #[test]
    fn sync_split_across_feeds() {
        let mut s = vec![0x11, 0x22];
        s.extend_from_slice(&host_time(9));
        let mut p = StreamParser::new();
        let mut n = 0;
        p.feed(&s[..3], |_| n += 1); // ends on the 0xA5
        assert_eq!(p.stats().garbage_bytes, 2);
        p.feed(&s[3..], |_| n += 1);
        assert_eq!(n, 1);
        assert_eq!(p.stats().garbage_bytes, 2);
    }

    #[test]
    fn buffer_stays_bounded() {
        // Headers declaring the largest length, each followed by 1.5 MiB of filler, fed
        // at once: the buffer never grows past one packet and one piece (and the
        // doubling of a growing Vec).
        let mut s = Vec::new();
        for _ in 0..3 {
            s.extend_from_slice(&[0xA5, 0x5A, 0x81, 0x00]);
            s.extend_from_slice(&(MAX_PAYLOAD as u32).to_le_bytes());
            s.resize(s.len() + (3 << 19), 0x00);
        }
        let mut p = StreamParser::new();
        p.feed(&s, |_| {});
        assert!(p.buf.capacity() <= 2 * (MAX_PACKET + FEED_PIECE));
        p.finish(|_| {});
        assert_eq!(p.stats().bad_crc, 3);
        assert_eq!(p.stats().garbage_bytes, s.len() as u64);
    }
}
