//! Captures (spec §5): the receiver's byte stream as the host received it, with host
//! packets (HOST_TIME, ANNOTATION) inserted only at packet boundaries.
//!
//! A raw dump of the port is a valid capture. Long recordings may be written
//! zstd-compressed (`.kcap.zst`); [`CaptureReader`] detects the zstd magic and streams
//! either kind through the same [`StreamParser`] as the live link, in constant memory.
//! A zstd capture cut short by a crash yields everything up to its last whole block.
//!
//! [`CaptureReader::for_each`] pushes every packet to a callback; [`PacketStream`]
//! hands them out a read at a time, for a consumer that sets its own pace (the
//! console's replay). Either can hash the file as it is read (SHA-256 of the bytes
//! on disk, compressed or not) and counts the file's bytes read, for progress.

mod writer;

pub use writer::{CaptureWriter, Compression, open_to_write};

use std::fs::File;
use std::io::{BufReader, Read, Seek};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use sha2::{Digest, Sha256};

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
    /// SHA-256 of the file as it lies on disk, lowercase hex, when the reader was
    /// opened with [`CaptureReader::open_hashed`]
    pub sha256: Option<String>,
}

/// The file under the decoder: counts the bytes read (progress) and, when asked,
/// hashes them in order.
struct Tap {
    file: File,
    read: Arc<AtomicU64>,
    hasher: Option<Arc<Mutex<Sha256>>>,
}

impl Read for Tap {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.file.read(buf)?;
        if let Some(h) = &self.hasher {
            h.lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .update(&buf[..n]);
        }
        self.read.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

/// Streams a capture file through the protocol parser.
pub struct CaptureReader {
    path: PathBuf,
    source: Box<dyn Read + Send>,
    compressed: bool,
    file_bytes: u64,
    read: Arc<AtomicU64>,
    hasher: Option<Arc<Mutex<Sha256>>>,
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
        Self::open_with(path, false)
    }

    /// Opens a capture like [`CaptureReader::open`] and hashes the file while it is
    /// read ([`ReadReport::sha256`]).
    pub fn open_hashed(path: &Path) -> Result<Self> {
        Self::open_with(path, true)
    }

    fn open_with(path: &Path, hash: bool) -> Result<Self> {
        let io = |source| Error::Io {
            path: path.to_owned(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let meta = file.metadata().map_err(io)?;
        if meta.is_dir() {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::IsADirectory,
                "is a directory",
            )));
        }
        let file_bytes = meta.len();
        let read = Arc::new(AtomicU64::new(0));
        let hasher = hash.then(|| Arc::new(Mutex::new(Sha256::new())));
        let mut file = Tap {
            file,
            read: read.clone(),
            hasher: hasher.clone(),
        };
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
            read,
            hasher,
        })
    }

    /// The bytes of the file read so far, shared: it goes on counting while the
    /// capture is read on another thread.
    #[must_use]
    pub fn bytes_read(&self) -> Arc<AtomicU64> {
        self.read.clone()
    }

    /// Bytes of the file.
    #[must_use]
    pub fn file_bytes(&self) -> u64 {
        self.file_bytes
    }

    /// The packets a read at a time instead of all at once.
    #[must_use]
    pub fn stream(self) -> PacketStream {
        PacketStream {
            reader: self,
            parser: StreamParser::new(),
            buf: vec![0u8; READ_CHUNK],
            compression_damage: None,
            done: false,
        }
    }

    /// Reads the whole capture, calling `on_packet` for every valid packet in order.
    ///
    /// Damage inside the stream is counted in the report, never fatal; an I/O error on
    /// a raw file is an error, while a damaged zstd stream ends the capture there
    /// (reported in [`ReadReport::compression_damage`]).
    pub fn for_each(self, mut on_packet: impl FnMut(RawPacket<'_>)) -> Result<ReadReport> {
        let mut stream = self.stream();
        while stream.next_read(&mut on_packet)? {}
        Ok(stream.report())
    }
}

/// A capture's packets handed out a read at a time ([`CaptureReader::stream`]); the
/// parser keeps a packet split between two reads, so memory stays one read and one
/// packet at most.
pub struct PacketStream {
    reader: CaptureReader,
    parser: StreamParser,
    buf: Vec<u8>,
    compression_damage: Option<String>,
    done: bool,
}

impl std::fmt::Debug for PacketStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PacketStream")
            .field("reader", &self.reader)
            .field("done", &self.done)
            .finish_non_exhaustive()
    }
}

impl PacketStream {
    /// Reads once and calls `on_packet` for every packet completed by it, in order;
    /// `false` once the capture has ended (the parser's end handled too).
    ///
    /// Damage inside the stream is counted, never fatal; an I/O error on a raw file
    /// is an error, while a damaged zstd stream ends the capture there
    /// ([`ReadReport::compression_damage`]).
    pub fn next_read(&mut self, mut on_packet: impl FnMut(RawPacket<'_>)) -> Result<bool> {
        if self.done {
            return Ok(false);
        }
        loop {
            match self.reader.source.read(&mut self.buf) {
                Ok(0) => break,
                Ok(n) => {
                    self.parser.feed(&self.buf[..n], &mut on_packet);
                    return Ok(true);
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if self.reader.compressed => {
                    self.compression_damage = Some(e.to_string());
                    // The failing read decoded the good blocks before the damage too, but
                    // returns none of it (zstd reports the error for the whole call): up to
                    // a read's worth of packets, or all of a short capture, were lost.
                    // Decode once more, in small reads, and take what lies past the bytes
                    // already fed: at most one small read is lost now.
                    let fed = self.parser.stats().bytes;
                    let parser = &mut self.parser;
                    recover_before_damage(&self.reader.path, fed, |b| {
                        parser.feed(b, &mut on_packet);
                    });
                    break;
                }
                Err(source) => {
                    self.done = true;
                    return Err(Error::Io {
                        path: self.reader.path.clone(),
                        source,
                    });
                }
            }
        }
        self.done = true;
        self.parser.finish(&mut on_packet);
        Ok(false)
    }

    /// The parser's counters so far.
    #[must_use]
    pub fn stats(&self) -> &ParseStats {
        self.parser.stats()
    }

    /// How the capture ended; the hash covers the whole file, also the bytes past
    /// the end of a zstd stream that the decoder left unread.
    #[must_use]
    pub fn report(&self) -> ReadReport {
        let sha256 = self.reader.hasher.as_ref().and_then(|h| {
            let mut h = h
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .clone();
            let hashed = self.reader.read.load(Ordering::Relaxed);
            hash_rest(&self.reader.path, hashed, &mut h).ok()?;
            Some(hex(&h.finalize()))
        });
        ReadReport {
            parse: *self.parser.stats(),
            compressed: self.reader.compressed,
            compression_damage: self.compression_damage.clone(),
            file_bytes: self.reader.file_bytes,
            sha256,
        }
    }
}

/// Feeds the file's bytes from `from` on into `h`.
fn hash_rest(path: &Path, from: u64, h: &mut Sha256) -> std::io::Result<()> {
    let mut f = File::open(path)?;
    f.seek(std::io::SeekFrom::Start(from))?;
    let mut buf = vec![0u8; 1 << 16];
    loop {
        match f.read(&mut buf)? {
            0 => return Ok(()),
            n => h.update(&buf[..n]),
        }
    }
}

/// Lowercase hex of bytes.
#[must_use]
pub fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    bytes.iter().fold(String::new(), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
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
