//! Packet types and their encoders (spec §2, §5).
//!
//! A packet is `A5 5A | type | flags | len u32 | payload | crc32`, the CRC-32
//! over bytes 2 up to 8+N. The encoders append to a `Vec<u8>` so a caller can
//! assemble a whole stream in one buffer without intermediate allocations.

use super::{CRC_LEN, Error, HEADER_LEN, MAX_PAYLOAD, Result, SYNC, crc::crc32};

/// Every packet type of protocol version 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum PacketType {
    /// `0x01`, an image with its force block.
    Frame = 0x01,
    /// `0x02`, the receiver's once-a-second status.
    Status = 0x02,
    /// `0x03`, receiver identity.
    Info = 0x03,
    /// `0x10`, host asks for frames.
    StartStream = 0x10,
    /// `0x11`, host stops frames.
    StopStream = 0x11,
    /// `0x12`, host asks for INFO.
    GetInfo = 0x12,
    /// `0x80`, host clock inserted into a capture.
    HostTime = 0x80,
    /// `0x81`, ground-truth annotation inserted into a capture.
    Annotation = 0x81,
}

impl PacketType {
    /// All types, in code order.
    pub const ALL: [Self; 8] = [
        Self::Frame,
        Self::Status,
        Self::Info,
        Self::StartStream,
        Self::StopStream,
        Self::GetInfo,
        Self::HostTime,
        Self::Annotation,
    ];

    /// The type of a wire code, if it is one of version 1.
    #[must_use]
    pub const fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0x01 => Self::Frame,
            0x02 => Self::Status,
            0x03 => Self::Info,
            0x10 => Self::StartStream,
            0x11 => Self::StopStream,
            0x12 => Self::GetInfo,
            0x80 => Self::HostTime,
            0x81 => Self::Annotation,
            _ => return None,
        })
    }

    /// The wire code.
    #[must_use]
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// Index into per-type counters (0..8).
    #[must_use]
    pub const fn index(self) -> usize {
        match self {
            Self::Frame => 0,
            Self::Status => 1,
            Self::Info => 2,
            Self::StartStream => 3,
            Self::StopStream => 4,
            Self::GetInfo => 5,
            Self::HostTime => 6,
            Self::Annotation => 7,
        }
    }

    /// The spec's name of the type.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Frame => "FRAME",
            Self::Status => "STATUS",
            Self::Info => "INFO",
            Self::StartStream => "START_STREAM",
            Self::StopStream => "STOP_STREAM",
            Self::GetInfo => "GET_INFO",
            Self::HostTime => "HOST_TIME",
            Self::Annotation => "ANNOTATION",
        }
    }

    /// The shortest payload the type allows; a shorter one is a resync event.
    /// (A FRAME must match its dimensions exactly, checked in [`super::frame`].)
    #[must_use]
    pub const fn min_payload(self) -> usize {
        match self {
            Self::Frame | Self::Info => 24,
            Self::Status => Status::LEN,
            Self::HostTime => 8,
            Self::StartStream | Self::StopStream | Self::GetInfo | Self::Annotation => 0,
        }
    }

    /// Host packets (`0x80`–`0x8F`) are inserted by the host into captures, never sent
    /// by a receiver.
    #[must_use]
    pub const fn is_host_packet(self) -> bool {
        matches!(self, Self::HostTime | Self::Annotation)
    }
}

/// Appends one whole packet (sync, header, payload, CRC) to `out`.
///
/// `flags` is 0 in version 1; other values exist only to test readers.
pub fn encode_raw(code: u8, flags: u8, payload: &[u8], out: &mut Vec<u8>) -> Result<()> {
    if payload.len() > MAX_PAYLOAD {
        return Err(Error::PayloadTooLong(payload.len()));
    }
    out.reserve(HEADER_LEN + payload.len() + CRC_LEN);
    let start = out.len();
    out.extend_from_slice(&SYNC);
    out.push(code);
    out.push(flags);
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(payload);
    let crc = crc32(&out[start + 2..]);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(())
}

/// Appends a packet of a version-1 type with flags 0.
pub fn encode(kind: PacketType, payload: &[u8], out: &mut Vec<u8>) -> Result<()> {
    encode_raw(kind.code(), 0, payload, out)
}

/// Appends a payload-less host command (START_STREAM, STOP_STREAM, GET_INFO).
pub fn encode_command(kind: PacketType, out: &mut Vec<u8>) {
    debug_assert!(matches!(
        kind,
        PacketType::StartStream | PacketType::StopStream | PacketType::GetInfo
    ));
    encode_raw(kind.code(), 0, &[], out).expect("empty payload fits");
}

/// Appends a HOST_TIME packet (µs since the UNIX epoch).
pub fn encode_host_time(host_time_us: u64, out: &mut Vec<u8>) {
    encode_raw(
        PacketType::HostTime.code(),
        0,
        &host_time_us.to_le_bytes(),
        out,
    )
    .expect("8-byte payload fits");
}

/// Reads a HOST_TIME payload.
pub fn decode_host_time(payload: &[u8]) -> Result<u64> {
    let bytes: [u8; 8] =
        payload
            .get(..8)
            .and_then(|b| b.try_into().ok())
            .ok_or(Error::ShortPayload {
                kind: "HOST_TIME",
                len: payload.len(),
                need: 8,
            })?;
    Ok(u64::from_le_bytes(bytes))
}

fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn le_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// The receiver's STATUS packet (`0x02`), once a second.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct Status {
    /// receiver clock, µs
    pub receiver_time_us: u64,
    /// mean RSSI over the last second, dBm
    pub rssi_dbm: i8,
    /// the receiver's own battery, %
    pub battery_pct: u8,
    /// cumulative radio packets received with a good CRC
    pub radio_ok: u32,
    /// cumulative radio packets dropped for a bad CRC
    pub radio_crc_fail: u32,
    /// cumulative frames forwarded
    pub frames_forwarded: u32,
    /// cumulative frames the receiver could not forward
    pub frames_dropped: u32,
    /// radio carrier, kHz
    pub carrier_khz: u32,
}

impl Status {
    /// Payload length.
    pub const LEN: usize = 32;

    /// Decodes a STATUS payload (extra trailing bytes are ignored).
    pub fn decode(p: &[u8]) -> Result<Self> {
        if p.len() < Self::LEN {
            return Err(Error::ShortPayload {
                kind: "STATUS",
                len: p.len(),
                need: Self::LEN,
            });
        }
        Ok(Self {
            receiver_time_us: le_u64(p, 0),
            rssi_dbm: p[8] as i8,
            battery_pct: p[9],
            radio_ok: le_u32(p, 12),
            radio_crc_fail: le_u32(p, 16),
            frames_forwarded: le_u32(p, 20),
            frames_dropped: le_u32(p, 24),
            carrier_khz: le_u32(p, 28),
        })
    }

    /// The 32-byte payload.
    #[must_use]
    pub fn to_payload(&self) -> [u8; Self::LEN] {
        let mut p = [0u8; Self::LEN];
        p[0..8].copy_from_slice(&self.receiver_time_us.to_le_bytes());
        p[8] = self.rssi_dbm as u8;
        p[9] = self.battery_pct;
        p[12..16].copy_from_slice(&self.radio_ok.to_le_bytes());
        p[16..20].copy_from_slice(&self.radio_crc_fail.to_le_bytes());
        p[20..24].copy_from_slice(&self.frames_forwarded.to_le_bytes());
        p[24..28].copy_from_slice(&self.frames_dropped.to_le_bytes());
        p[28..32].copy_from_slice(&self.carrier_khz.to_le_bytes());
        p
    }

    /// Appends the whole STATUS packet.
    pub fn encode(&self, out: &mut Vec<u8>) {
        encode(PacketType::Status, &self.to_payload(), out).expect("fits");
    }
}

/// The receiver's INFO packet (`0x03`).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Info {
    /// serial number, ASCII (NUL padding removed)
    pub serial: String,
    /// firmware major, minor, patch
    pub firmware: [u8; 3],
    /// the paired sensing device
    pub device_id: u32,
}

impl Info {
    /// Payload length.
    pub const LEN: usize = 24;

    /// Decodes an INFO payload. Non-ASCII bytes of the serial are replaced, not fatal.
    pub fn decode(p: &[u8]) -> Result<Self> {
        if p.len() < Self::LEN {
            return Err(Error::ShortPayload {
                kind: "INFO",
                len: p.len(),
                need: Self::LEN,
            });
        }
        let raw = &p[..16];
        let end = raw.iter().position(|&b| b == 0).unwrap_or(16);
        let serial = raw[..end]
            .iter()
            .map(|&b| {
                if b.is_ascii() && !b.is_ascii_control() {
                    b as char
                } else {
                    '\u{FFFD}'
                }
            })
            .collect();
        Ok(Self {
            serial,
            firmware: [p[16], p[17], p[18]],
            device_id: le_u32(p, 20),
        })
    }

    /// The 24-byte payload; a serial longer than 16 bytes is cut.
    #[must_use]
    pub fn to_payload(&self) -> [u8; Self::LEN] {
        let mut p = [0u8; Self::LEN];
        let s = self.serial.as_bytes();
        let n = s.len().min(16);
        p[..n].copy_from_slice(&s[..n]);
        p[16..19].copy_from_slice(&self.firmware);
        p[20..24].copy_from_slice(&self.device_id.to_le_bytes());
        p
    }

    /// Appends the whole INFO packet.
    pub fn encode(&self, out: &mut Vec<u8>) {
        encode(PacketType::Info, &self.to_payload(), out).expect("fits");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_codes_round_trip() {
        for t in PacketType::ALL {
            assert_eq!(PacketType::from_code(t.code()), Some(t));
        }
        assert_eq!(PacketType::from_code(0x04), None);
        assert_eq!(PacketType::from_code(0x82), None);
    }

    #[test]
    fn status_round_trip() {
        let s = Status {
            receiver_time_us: 0x0102_0304_0506_0708,
            rssi_dbm: -71,
            battery_pct: 87,
            radio_ok: 1,
            radio_crc_fail: 2,
            frames_forwarded: 3,
            frames_dropped: 4,
            carrier_khz: 416_000,
        };
        assert_eq!(Status::decode(&s.to_payload()).unwrap(), s);
        assert!(Status::decode(&[0; 31]).is_err());
    }

    #[test]
    fn info_round_trip_and_padding() {
        let i = Info {
            serial: "KBRX-000123".into(),
            firmware: [1, 0, 3],
            device_id: 0x00C0_FFEE,
        };
        let p = i.to_payload();
        assert_eq!(&p[11..16], &[0; 5]);
        assert_eq!(Info::decode(&p).unwrap(), i);
    }

    #[test]
    fn oversize_payload_refused() {
        let big = vec![0u8; MAX_PAYLOAD + 1];
        let mut out = Vec::new();
        assert_eq!(
            encode_raw(0x81, 0, &big, &mut out),
            Err(Error::PayloadTooLong(MAX_PAYLOAD + 1))
        );
        assert!(out.is_empty());
    }
}
