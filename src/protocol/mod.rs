//! The receiver's byte stream, version 1 (`receiver-protocol.md`).
//!
//! Everything here is pure: byte slices in, typed views and counters out. The
//! [`parser::StreamParser`] is fed bytes in arbitrary chunks, exactly as a USB
//! transfer or a capture file delivers them, and the encoders in [`packet`] and
//! [`frame`] write the same bytes the receiver firmware does.
//!
//! ```
//! use kneebench::protocol::{packet, parser::StreamParser, PacketType};
//! let mut bytes = Vec::new();
//! packet::encode_host_time(1_700_000_000_000_000, &mut bytes);
//! let mut parser = StreamParser::new();
//! let mut seen = Vec::new();
//! parser.feed(&bytes[..5], |p| seen.push(p.packet_type));
//! parser.feed(&bytes[5..], |p| seen.push(p.packet_type));
//! assert_eq!(seen, [PacketType::HostTime]);
//! ```

pub mod annotation;
pub mod crc;
pub mod force;
pub mod frame;
pub mod packet;
pub mod parser;
pub mod rgb565;

pub use annotation::{Annotation, Setting};
pub use force::{ForceBlock, ForceBlockError, ForceSample, ForceSampleTracker};
pub use frame::{FrameHeader, FrameView};
pub use packet::{Info, PacketType, Status};
pub use parser::{ParseStats, RawPacket, StreamParser};

/// The two sync bytes that open every packet.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// Sync, type, flags and the u32 payload length.
pub const HEADER_LEN: usize = 8;
/// The trailing CRC-32.
pub const CRC_LEN: usize = 4;
/// The largest payload a packet may declare (spec §2).
pub const MAX_PAYLOAD: usize = 1_048_576;
/// The largest whole packet on the wire.
pub const MAX_PACKET: usize = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;

/// What can go wrong decoding a single packet's payload.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum Error {
    /// The payload is shorter than its type needs.
    #[error("{kind} payload of {len} bytes is too short (needs {need})")]
    ShortPayload {
        /// packet type name
        kind: &'static str,
        /// bytes present
        len: usize,
        /// bytes needed
        need: usize,
    },
    /// A FRAME whose payload length disagrees with its width and height.
    #[error("frame of {width}x{height} needs a payload of {need} bytes, found {len}")]
    FrameLength {
        /// declared width
        width: u16,
        /// declared height
        height: u16,
        /// bytes present
        len: usize,
        /// bytes the dimensions need
        need: usize,
    },
    /// An encoder was asked for a payload over [`MAX_PAYLOAD`].
    #[error("payload of {0} bytes is over the 1048576-byte limit")]
    PayloadTooLong(usize),
    /// Pixels handed to the frame encoder do not match the dimensions.
    #[error("frame of {width}x{height} needs {need} pixel bytes, got {len}")]
    PixelLength {
        /// width
        width: u16,
        /// height
        height: u16,
        /// bytes given
        len: usize,
        /// bytes needed
        need: usize,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;
