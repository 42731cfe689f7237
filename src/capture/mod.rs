//! Captures (spec §5): the receiver's byte stream as the host received it, with host
//! packets (HOST_TIME, ANNOTATION) inserted only at packet boundaries.
//!
//! A raw dump of the port is a valid capture. Long recordings may be written
//! zstd-compressed (`.kcap.zst`); [`CaptureReader`] detects the zstd magic and streams
//! either kind through the same [`StreamParser`] as the live link, in constant memory.
//! A zstd capture cut short by a crash yields everything up to its last whole block.

mod writer;

pub use writer::{CaptureWriter, Compression};

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use crate::protocol::{ParseStats, RawPacket, StreamParser};

/// The four bytes that open a zstd frame.
pub const ZSTD_MAGIC: [u8; 4] = [0x28, 0xB5, 0x2F, 0xFD];
/// Bytes read from the file per parser feed.
const READ_CHUNK: usize = 256 * 1024;

/// Why a capture could not be read.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Opening or reading the file failed.
    #[error("capture {path:?}: {source}")]
    Io {
        /// the file
        path: PathBuf,
        /// what the OS said
        source: std::io::Error,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// How a capture ended, besides what the parser counted.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReadReport {
    /// the parser's counters
    pub parse: ParseStats,
    /// whether the file was zstd-compressed
    pub compressed: bool,
    /// a compressed capture whose zstd stream ended early or was damaged (a crash
    /// while recording): everything before was read
    pub compression_damage: Option<String>,
    /// bytes of the file
    pub file_bytes: u64,
}

/// Streams a capture file through the protocol parser.
pub struct CaptureReader {
    path: PathBuf,
    source: Box<dyn Read + Send>,
    compressed: bool,
    file_bytes: u64,
}

impl std::fmt::Debug for CaptureReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CaptureReader")
            .field("path", &self.path)
            .field("compressed", &self.compressed)
            .finish_non_exhaustive()
    }
}

impl CaptureReader {
    /// Opens a raw or zstd-compressed capture, telling them apart by the magic.
    pub fn open(path: &Path) -> Result<Self> {
        let io = |source| Error::Io {
            path: path.to_owned(),
            source,
        };
        let mut file = File::open(path).map_err(io)?;
        let file_bytes = file.metadata().map_err(io)?.len();
        let mut magic = [0u8; 4];
        let mut got = 0;
        while got < 4 {
            match file.read(&mut magic[got..]).map_err(io)? {
                0 => break,
                n => got += n,
            }
        }
        let head = std::io::Cursor::new(magic[..got].to_vec());
        let compressed = got == 4 && magic == ZSTD_MAGIC;
        let chained = head.chain(file);
        let source: Box<dyn Read + Send> = if compressed {
            Box::new(
                zstd::stream::read::Decoder::with_buffer(BufReader::with_capacity(
                    READ_CHUNK, chained,
                ))
                .map_err(io)?,
            )
        } else {
            Box::new(chained)
        };
        Ok(Self {
            path: path.to_owned(),
            source,
            compressed,
            file_bytes,
        })
    }

    /// Reads the whole capture, calling `on_packet` for every valid packet in order.
    ///
    /// Damage inside the stream is counted in the report, never fatal; an I/O error on
    /// a raw file is an error, while a damaged zstd stream ends the capture there
    /// (reported in [`ReadReport::compression_damage`]).
    pub fn for_each(mut self, mut on_packet: impl FnMut(RawPacket<'_>)) -> Result<ReadReport> {
        let mut parser = StreamParser::new();
        let mut buf = vec![0u8; READ_CHUNK];
        let mut compression_damage = None;
        loop {
            match self.source.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => parser.feed(&buf[..n], &mut on_packet),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if self.compressed => {
                    compression_damage = Some(e.to_string());
                    // The failing read decoded the good blocks before the damage too, but
                    // returns none of it (zstd reports the error for the whole call): up to
                    // a read's worth of packets, or all of a short capture, were lost.
                    // Decode once more, in small reads, and take what lies past the bytes
                    // already fed: at most one small read is lost now.
                    let fed = parser.stats().bytes;
                    recover_before_damage(&self.path, fed, |b| parser.feed(b, &mut on_packet));
                    break;
                }
                Err(source) => {
                    return Err(Error::Io {
                        path: self.path,
                        source,
                    });
                }
            }
        }
        parser.finish(&mut on_packet);
        Ok(ReadReport {
            parse: *parser.stats(),
            compressed: self.compressed,
            compression_damage,
            file_bytes: self.file_bytes,
        })
    }
}

/// Decodes a damaged zstd capture again from the start in 1 KiB reads, handing on
/// everything past the first `skip` bytes until the damage.
fn recover_before_damage(path: &Path, skip: u64, mut feed: impl FnMut(&[u8])) {
    let Ok(file) = File::open(path) else { return };
    let Ok(mut decoder) = zstd::stream::read::Decoder::new(file) else {
        return;
    };
    let mut buf = [0u8; 1024];
    let mut at = 0u64;
    while let Ok(n) = decoder.read(&mut buf) {
        if n == 0 {
            break;
        }
        let from = skip.saturating_sub(at).min(n as u64) as usize;
        at += n as u64;
        if from < n {
            feed(&buf[from..n]);
        }
    }
}

#[cfg(test)]
mod tests;
