//! Property tests of the stream parser and the encoders (issue 2, "Tests").
//!
//! Case counts are modest so the suite stays fast in debug builds; `PROPTEST_CASES`
//! raises them for a longer run.

use kneebench::protocol::{
    Annotation, FrameHeader, FrameView, Info, MAX_PACKET, PacketType, Setting, Status, annotation,
    frame, packet,
    parser::{FEED_PIECE, ParseStats, StreamParser, parse_all},
};
use proptest::prelude::*;

/// A packet as the tests know it: its value, to compare with what the parser reads.
#[derive(Debug, Clone, PartialEq)]
enum Pkt {
    Frame {
        header: FrameHeader,
        line_valid: Vec<u8>,
        pixels: Vec<u8>,
    },
    Status(Status),
    Info(Info),
    Command(PacketType),
    HostTime(u64),
    Annotation(Annotation),
}

impl Pkt {
    fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Self::Frame {
                header,
                line_valid,
                pixels,
            } => {
                frame::encode(header, line_valid, pixels, out).unwrap();
            }
            Self::Status(s) => s.encode(out),
            Self::Info(i) => i.encode(out),
            Self::Command(t) => packet::encode_command(*t, out),
            Self::HostTime(t) => packet::encode_host_time(*t, out),
            Self::Annotation(a) => a.encode(out).unwrap(),
        }
    }

    fn bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        self.encode(&mut v);
        v
    }

    /// Decodes a delivered packet with the crate's decoders.
    fn decode(t: PacketType, payload: &[u8]) -> Self {
        match t {
            PacketType::Frame => {
                let v = FrameView::parse(payload).unwrap();
                Self::Frame {
                    header: v.header,
                    line_valid: v.line_valid.to_vec(),
                    pixels: v.pixels.to_vec(),
                }
            }
            PacketType::Status => Self::Status(Status::decode(payload).unwrap()),
            PacketType::Info => Self::Info(Info::decode(payload).unwrap()),
            PacketType::StartStream | PacketType::StopStream | PacketType::GetInfo => {
                assert!(payload.is_empty());
                Self::Command(t)
            }
            PacketType::HostTime => Self::HostTime(packet::decode_host_time(payload).unwrap()),
            PacketType::Annotation => Self::Annotation(Annotation::decode(payload).unwrap()),
        }
    }
}

/// Values that survive JSON exactly: multiples of 1/8 (binary fractions).
fn json_number() -> impl Strategy<Value = f64> {
    (-400_000i32..400_000).prop_map(|k| f64::from(k) / 8.0)
}

fn arb_annotation() -> impl Strategy<Value = Annotation> {
    let opt = || proptest::option::of(json_number());
    let setting = (
        (opt(), opt(), opt()),
        proptest::option::of(".{0,24}"),
        (opt(), opt()),
        proptest::option::of(proptest::array::uniform6(json_number())),
    )
        .prop_map(
            |((pitch_deg, yaw_deg, tx_mm), label, (medial_n, lateral_n), channel_n)| {
                Annotation::Setting(Setting {
                    pitch_deg,
                    yaw_deg,
                    tx_mm,
                    label,
                    medial_n,
                    lateral_n,
                    channel_n,
                })
            },
        );
    let moving = proptest::option::of(".{0,24}").prop_map(|label| Annotation::Moving { label });
    prop_oneof![setting, moving]
}

fn arb_frame(max_side: u16) -> impl Strategy<Value = Pkt> {
    (0..=max_side, 0..=max_side).prop_flat_map(|(w, h)| {
        let (wu, hu) = (usize::from(w), usize::from(h));
        (
            (
                any::<u32>(),
                any::<u64>(),
                any::<u8>(),
                any::<i8>(),
                any::<u16>(),
                any::<u16>(),
            ),
            proptest::collection::vec(any::<u8>(), frame::bitmap_len(hu)),
            proptest::collection::vec(any::<u8>(), wu * hu * 2),
        )
            .prop_map(move |((seq, t, pf, rssi, exp, rec), line_valid, pixels)| {
                Pkt::Frame {
                    header: FrameHeader {
                        frame_seq: seq,
                        device_time_us: t,
                        width: w,
                        height: h,
                        pixel_format: pf,
                        rssi_dbm: rssi,
                        radio_expected: exp,
                        radio_received: rec,
                    },
                    line_valid,
                    pixels,
                }
            })
    })
}

fn arb_status() -> impl Strategy<Value = Status> {
    (any::<(u64, i8, u8)>(), any::<(u32, u32, u32, u32, u32)>()).prop_map(
        |((receiver_time_us, rssi_dbm, battery_pct), (ok, fail, fwd, dropped, khz))| Status {
            receiver_time_us,
            rssi_dbm,
            battery_pct,
            radio_ok: ok,
            radio_crc_fail: fail,
            frames_forwarded: fwd,
            frames_dropped: dropped,
            carrier_khz: khz,
        },
    )
}

fn arb_info() -> impl Strategy<Value = Info> {
    // the serial is ASCII without controls (a NUL ends it, controls decode as U+FFFD)
    ("[ -~]{0,16}", any::<[u8; 3]>(), any::<u32>()).prop_map(|(serial, firmware, device_id)| Info {
        serial,
        firmware,
        device_id,
    })
}

fn arb_packet() -> impl Strategy<Value = Pkt> {
    prop_oneof![
        3 => arb_frame(20),
        2 => arb_status().prop_map(Pkt::Status),
        1 => arb_info().prop_map(Pkt::Info),
        1 => prop_oneof![
            Just(PacketType::StartStream),
            Just(PacketType::StopStream),
            Just(PacketType::GetInfo)
        ]
        .prop_map(Pkt::Command),
        1 => any::<u64>().prop_map(Pkt::HostTime),
        2 => arb_annotation().prop_map(Pkt::Annotation),
    ]
}

/// Everything a parse delivered: offset, type and bytes of each packet.
type Delivered = Vec<(u64, PacketType, Vec<u8>)>;

fn parse_chunked(data: &[u8], sizes: &[usize]) -> (Delivered, ParseStats) {
    let mut got = Vec::new();
    let mut p = StreamParser::new();
    let mut rest = data;
    let mut i = 0;
    while !rest.is_empty() {
        let n = if sizes.is_empty() {
            rest.len()
        } else {
            sizes[i % sizes.len()].min(rest.len())
        };
        i += 1;
        p.feed(&rest[..n], |r| {
            got.push((r.offset, r.packet_type, r.bytes.to_vec()));
        });
        rest = &rest[n..];
        assert!(p.pending() <= MAX_PACKET + FEED_PIECE);
        if i > 2 * data.len() + 2 {
            p.feed(rest, |r| {
                got.push((r.offset, r.packet_type, r.bytes.to_vec()));
            });
            break;
        }
    }
    p.finish(|r| got.push((r.offset, r.packet_type, r.bytes.to_vec())));
    (got, *p.stats())
}

fn parse_whole(data: &[u8]) -> (Delivered, ParseStats) {
    let mut got = Vec::new();
    let st = parse_all(data, |r| {
        got.push((r.offset, r.packet_type, r.bytes.to_vec()));
    });
    (got, st)
}

/// Bytes that are "noise" between packets: random bytes rich in sync bytes, cut packets,
/// packets with a flipped bit, fake headers. None of them can be a whole valid packet
/// (a cut packet lacks its last byte, a flipped bit breaks the CRC-32); a bit flip in the
/// type, flags or length may, with a good CRC, never happen: the CRC covers them.
fn arb_garbage() -> impl Strategy<Value = Vec<u8>> {
    let piece = prop_oneof![
        4 => proptest::collection::vec(
            prop_oneof![any::<u8>(), Just(0xA5u8), Just(0x5Au8)], 1..24),
        1 => Just(vec![0xA5, 0x5A]),
        1 => Just(vec![0xA5]),
        2 => (arb_packet(), any::<prop::sample::Index>()).prop_map(|(p, cut)| {
            let b = p.bytes();
            b[..=cut.index(b.len() - 1)].to_vec() // 1 ..= len-1 bytes
        }),
        2 => (arb_packet(), any::<prop::sample::Index>(), 0..8u8).prop_map(|(p, at, bit)| {
            let mut b = p.bytes();
            let i = 2 + at.index(b.len() - 2); // never the sync, so it stays a candidate
            b[i] ^= 1 << bit;
            b
        }),
        1 => (any::<u8>(), any::<u8>(), any::<u32>()).prop_map(|(t, f, len)| {
            let mut b = vec![0xA5, 0x5A, t, f];
            b.extend_from_slice(&len.to_le_bytes());
            b
        }),
    ];
    proptest::collection::vec(piece, 1..4).prop_map(|v| v.concat())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Every packet type, with random field values, encodes and decodes to itself,
    /// alone and in a stream with the others, at the offsets it was written at.
    #[test]
    fn encode_decode_round_trip(pkts in proptest::collection::vec(arb_packet(), 1..12)) {
        let mut stream = Vec::new();
        let mut offsets = Vec::new();
        for p in &pkts {
            offsets.push(stream.len() as u64);
            p.encode(&mut stream);
        }
        let mut got = Vec::new();
        let st = parse_all(&stream, |r| got.push((r.offset, Pkt::decode(r.packet_type, r.payload))));
        let want: Vec<_> = offsets.into_iter().zip(pkts.iter().cloned()).collect();
        prop_assert_eq!(got, want);
        prop_assert_eq!(st.garbage_bytes + st.damage_events(), 0);
        prop_assert_eq!(st.total_packets(), pkts.len() as u64);
        prop_assert_eq!(st.bytes, stream.len() as u64);
    }

    /// Any bytes, fed at once or in pieces, never panic; every byte is accounted for.
    #[test]
    fn any_bytes_never_panic(
        data in proptest::collection::vec(
            prop_oneof![4 => any::<u8>(), 1 => Just(0xA5u8), 1 => Just(0x5Au8)], 0..3000),
        sizes in proptest::collection::vec(0usize..300, 1..8),
    ) {
        let (whole, st) = parse_whole(&data);
        let (chunked, st2) = parse_chunked(&data, &sizes);
        prop_assert_eq!(&whole, &chunked);
        prop_assert_eq!(st, st2);
        let delivered: u64 = whole.iter().map(|p| p.2.len() as u64).sum();
        prop_assert!(delivered + st.garbage_bytes <= st.bytes);
        if st.bad_flags == 0 {
            prop_assert_eq!(delivered + st.garbage_bytes, st.bytes);
        }
    }

    /// Garbage inserted at any packet boundary (start and end too) never costs a packet;
    /// the only extra packets allowed lie wholly inside the garbage.
    #[test]
    fn garbage_anywhere_keeps_every_packet(
        pkts in proptest::collection::vec(arb_packet(), 1..8),
        garbage in proptest::collection::vec(proptest::option::of(arb_garbage()), 9),
        sizes in proptest::collection::vec(1usize..2000, 1..6),
    ) {
        let mut stream = Vec::new();
        let mut want = Vec::new(); // (offset, bytes) of every real packet
        let mut noise = Vec::new(); // byte ranges of garbage
        for (i, p) in pkts.iter().enumerate() {
            if let Some(g) = &garbage[i] {
                noise.push(stream.len()..stream.len() + g.len());
                stream.extend_from_slice(g);
            }
            let b = p.bytes();
            want.push((stream.len() as u64, b.clone()));
            stream.extend_from_slice(&b);
        }
        if let Some(g) = &garbage[8] {
            noise.push(stream.len()..stream.len() + g.len());
            stream.extend_from_slice(g);
        }
        let (got, st) = parse_chunked(&stream, &sizes);
        let mut real = got.iter().filter(|(o, _, b)| {
            let r = *o as usize..*o as usize + b.len();
            let extra = noise.iter().any(|n| n.start <= r.start && r.end <= n.end);
            !extra
        });
        for (offset, bytes) in &want {
            let found = real.next();
            prop_assert!(found.is_some(), "packet at {} lost", offset);
            let (o, _, b) = found.unwrap();
            prop_assert_eq!((o, b), (offset, bytes));
        }
        prop_assert!(real.next().is_none(), "a packet across the garbage");
        // and the counters equal those of one feed
        prop_assert_eq!(parse_whole(&stream).1, st);
    }

    /// Feeding in random chunk sizes (0 included: an empty USB transfer) gives exactly
    /// the packets, offsets and counters of one feed.
    #[test]
    fn chunking_changes_nothing(
        parts in proptest::collection::vec(
            prop_oneof![3 => arb_packet().prop_map(|p| p.bytes()), 1 => arb_garbage()], 1..10),
        sizes in proptest::collection::vec(
            prop_oneof![4 => 0usize..64, 2 => 64usize..4096, 1 => Just(1usize)], 1..10),
    ) {
        let stream = parts.concat();
        let (whole, st) = parse_whole(&stream);
        let (chunked, st2) = parse_chunked(&stream, &sizes);
        prop_assert_eq!(whole, chunked);
        prop_assert_eq!(st, st2);
    }
}

#[test]
fn json_numbers_survive_the_round_trip() {
    // the annotation strategy relies on this: binary fractions print and parse exactly
    let a = Annotation::Setting(Setting {
        pitch_deg: Some(-49_999.875),
        ..Setting::default()
    });
    assert_eq!(annotation::Annotation::decode(&a.to_payload()).unwrap(), a);
}

#[test]
fn a_zero_sized_frame_is_a_valid_packet() {
    // 0x0: payload of 24 header bytes only; the parser takes any w x h with its length
    let header = FrameHeader {
        width: 0,
        height: 0,
        ..FrameHeader::default()
    };
    let p = Pkt::Frame {
        header,
        line_valid: vec![],
        pixels: vec![],
    };
    let (got, st) = parse_whole(&p.bytes());
    assert_eq!(got.len(), 1);
    assert_eq!(st.short_payload, 0);
}
