//! The capture writer: received bytes pass through as they came, host packets go in
//! only at packet boundaries, and every whole packet is flushed to the file at once,
//! so a crash or an unplug leaves a capture valid up to its last whole packet.

use std::fs::{File, OpenOptions};
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::Path;

use crate::protocol::{Annotation, StreamParser, packet};

use super::{Error, Result};

/// How the file is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// the plain byte stream (a raw dump)
    #[default]
    Raw,
    /// zstd, at this level (1 is fast enough for 480² at 3 fps on one core)
    Zstd(i32),
}

/// Opens `path` to write, created if missing: appended to when `append`, else
/// emptied.
pub fn open_to_write(path: &Path, append: bool) -> std::io::Result<File> {
    OpenOptions::new()
        .create(true)
        .write(true)
        .append(append)
        .truncate(!append)
        .open(path)
}

impl Compression {
    /// `Zstd(3)` for paths ending in `.zst`, else `Raw`.
    #[must_use]
    pub fn for_path(path: &Path) -> Self {
        if path.extension().is_some_and(|e| e == "zst") {
            Self::Zstd(3)
        } else {
            Self::Raw
        }
    }
}

enum Sink {
    Raw(BufWriter<File>),
    Zstd(zstd::stream::write::Encoder<'static, BufWriter<File>>),
}

impl Sink {
    fn out(&mut self) -> &mut dyn Write {
        match self {
            Self::Raw(w) => w,
            Self::Zstd(w) => w,
        }
    }
}

/// Writes a capture. Feed it every byte read from the receiver with
/// [`Self::received`]; queue host packets with [`Self::host_time`] and
/// [`Self::annotate`]: they are written before the next packet that completes.
pub struct CaptureWriter {
    path: std::path::PathBuf,
    sink: Sink,
    parser: StreamParser,
    /// received bytes not yet written (garbage or the start of a packet)
    pending: Vec<u8>,
    /// stream offset of `pending[0]` in the received stream
    pending_base: u64,
    /// host packets to insert at the next boundary
    queued: Vec<u8>,
    written: u64,
}

impl std::fmt::Debug for CaptureWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CaptureWriter")
            .field("path", &self.path)
            .field("written", &self.written)
            .finish_non_exhaustive()
    }
}

impl CaptureWriter {
    /// Creates (or, with `append`, continues) a capture file.
    ///
    /// Appending to a raw capture is safe whatever state it was left in; appending to a
    /// zstd one adds a new zstd frame, which readers take as the continuation (a frame left
    /// unfinished by a crash is first closed after its last whole block).
    pub fn create(path: &Path, compression: Compression, append: bool) -> Result<Self> {
        let io = |source| Error::Io {
            path: path.to_owned(),
            source,
        };
        if append && matches!(compression, Compression::Zstd(_)) && path.exists() {
            finish_cut_zstd_frame(path).map_err(io)?;
        }
        let file = open_to_write(path, append).map_err(io)?;
        let buf = BufWriter::with_capacity(1 << 20, file);
        let sink = match compression {
            Compression::Raw => Sink::Raw(buf),
            Compression::Zstd(level) => {
                Sink::Zstd(zstd::stream::write::Encoder::new(buf, level).map_err(io)?)
            }
        };
        Ok(Self {
            path: path.to_owned(),
            sink,
            parser: StreamParser::new(),
            pending: Vec::new(),
            pending_base: 0,
            queued: Vec::new(),
            written: 0,
        })
    }

    /// Queues a HOST_TIME packet for the next boundary.
    pub fn host_time(&mut self, host_time_us: u64) {
        packet::encode_host_time(host_time_us, &mut self.queued);
    }

    /// Queues an ANNOTATION packet for the next boundary.
    pub fn annotate(&mut self, annotation: &Annotation) {
        annotation
            .encode(&mut self.queued)
            .expect("annotations are small");
    }

    /// Writes queued host packets now if the stream is at a packet boundary (no
    /// received bytes pending), as between two reads of a quiet link.
    pub fn flush_at_boundary(&mut self) -> Result<()> {
        if self.pending.is_empty() && !self.queued.is_empty() {
            let q = std::mem::take(&mut self.queued);
            self.write_all(&q)?;
            self.flush()?;
        }
        Ok(())
    }

    /// Records bytes as received. Every packet they complete is written (after the
    /// garbage before it and any queued host packets) and flushed.
    pub fn received(&mut self, data: &[u8]) -> Result<()> {
        self.received_at(data, None)
    }

    /// As [`Self::received`], and with `host_time_us` a HOST_TIME packet (the host clock
    /// when these bytes arrived) goes right before every FRAME they complete, so a
    /// replay knows each frame's arrival time as the live console did.
    pub fn received_at(&mut self, data: &[u8], host_time_us: Option<u64>) -> Result<()> {
        self.pending.extend_from_slice(data);
        let mut ends = Vec::new();
        self.parser.feed(data, |p| {
            ends.push((p.offset, p.offset + p.bytes.len() as u64, p.packet_type));
        });
        // One pass with a cursor: cutting the buffer after every packet copied the rest
        // each time, quadratic in a read holding many packets (3 MB/s on 256 KiB pieces
        // of STATUS packets, bench `record_capture`).
        let mut chunk = std::mem::take(&mut self.pending);
        let mut done = 0;
        for (start, end, kind) in ends {
            if let (Some(t), crate::protocol::PacketType::Frame) = (host_time_us, kind) {
                packet::encode_host_time(t, &mut self.queued);
            }
            let s = (start - self.pending_base) as usize;
            let e = (end - self.pending_base) as usize;
            // garbage before the packet, then host packets, then the packet itself
            self.write_all(&chunk[done..s])?;
            if !self.queued.is_empty() {
                let q = std::mem::take(&mut self.queued);
                self.write_all(&q)?;
            }
            self.write_all(&chunk[s..e])?;
            done = e;
            self.flush()?;
        }
        // Garbage the parser has given up on can go out now; a possible packet start
        // stays pending so nothing is inserted inside it.
        let settled = ((self.parser.consumed_offset() - self.pending_base) as usize).max(done);
        self.write_all(&chunk[done..settled])?;
        if settled > 0 {
            chunk.drain(..settled);
        }
        self.pending = chunk;
        self.pending_base += settled as u64;
        Ok(())
    }

    /// Writes the queued host packets, then what is pending (a cut packet stays as it
    /// came, at the very end), and closes the file (finishing the zstd frame).
    ///
    /// The host packets go before the pending bytes: those start at the last boundary the
    /// parser settled, whereas after them a cut packet's header would read its length
    /// over the host packets, and a reader would count a different kind of damage
    /// (`too_long` or `bad_crc` instead of `truncated`) than the received stream had.
    pub fn finish(mut self) -> Result<u64> {
        let q = std::mem::take(&mut self.queued);
        self.write_all(&q)?;
        let p = std::mem::take(&mut self.pending);
        self.write_all(&p)?;
        let io = |path: &Path, source| Error::Io {
            path: path.to_owned(),
            source,
        };
        match self.sink {
            Sink::Raw(mut w) => w.flush().map_err(|e| io(&self.path, e))?,
            Sink::Zstd(w) => {
                let mut inner = w.finish().map_err(|e| io(&self.path, e))?;
                inner.flush().map_err(|e| io(&self.path, e))?;
            }
        }
        Ok(self.written)
    }

    /// Bytes written to the (uncompressed) stream so far.
    #[must_use]
    pub fn written(&self) -> u64 {
        self.written
    }

    fn write_all(&mut self, b: &[u8]) -> Result<()> {
        if b.is_empty() {
            return Ok(());
        }
        self.sink.out().write_all(b).map_err(|source| Error::Io {
            path: self.path.clone(),
            source,
        })?;
        self.written += b.len() as u64;
        Ok(())
    }

    /// Pushes everything written so far to the OS (and, compressed, closes the current
    /// zstd block so it is decodable after a crash).
    pub fn flush(&mut self) -> Result<()> {
        self.sink.out().flush().map_err(|source| Error::Io {
            path: self.path.clone(),
            source,
        })
    }
}

/// Makes a zstd capture cut short by a crash appendable: a frame the recorder never
/// finished is cut after its last whole block and closed with an empty last block.
///
/// Without this, a reader decodes the appended frame's bytes as the next block of the
/// unfinished one, fails there and loses the whole appended session. The recorder flushes
/// a block per packet, so only the packet being written at the crash is lost (the parser
/// counts it as damage). Frames are walked by their headers (RFC 8878 §3.1.1); a frame
/// with a declared content size or a content checksum cannot be closed this way (the
/// recorder writes neither) and is left as it is, as is anything that is not zstd.
fn finish_cut_zstd_frame(path: &Path) -> std::io::Result<()> {
    fn read_at(
        r: &mut BufReader<&mut File>,
        len: u64,
        at: u64,
        buf: &mut [u8],
    ) -> std::io::Result<bool> {
        if at + buf.len() as u64 > len {
            return Ok(false);
        }
        r.seek(SeekFrom::Start(at))?;
        r.read_exact(buf)?;
        Ok(true)
    }
    let mut file = OpenOptions::new().read(true).write(true).open(path)?;
    let len = file.metadata()?.len();
    let mut r = BufReader::new(&mut file);
    let mut pos = 0u64;
    // where to cut, and whether to close the frame there with an empty last block
    let (cut, close) = 'frames: loop {
        if pos == len {
            return Ok(()); // every frame is whole
        }
        let mut word = [0u8; 4];
        if !read_at(&mut r, len, pos, &mut word)? {
            break (pos, false); // cut inside a magic number: drop the stub
        }
        if u32::from_le_bytes(word) & 0xFFFF_FFF0 == 0x184D_2A50 {
            // a skippable frame, its size next
            if !read_at(&mut r, len, pos + 4, &mut word)? {
                break (pos, false);
            }
            pos += 8 + u64::from(u32::from_le_bytes(word));
            if pos > len {
                return Ok(());
            }
            continue;
        }
        if word != super::ZSTD_MAGIC {
            return Ok(());
        }
        let mut fhd = [0u8; 1];
        if !read_at(&mut r, len, pos + 4, &mut fhd)? {
            break (pos, false);
        }
        let single_segment = fhd[0] & 0x20 != 0;
        let checksum = fhd[0] & 0x04 != 0;
        let fcs_len = match fhd[0] >> 6 {
            0 => u64::from(single_segment),
            1 => 2,
            2 => 4,
            _ => 8,
        };
        let did_len = [0, 1, 2, 4][usize::from(fhd[0] & 3)];
        let header_len = 5 + u64::from(!single_segment) + did_len + fcs_len;
        if pos + header_len > len {
            break (pos, false); // cut inside the frame header: drop the stub
        }
        let closable = fcs_len == 0 && !checksum;
        pos += header_len;
        loop {
            let mut bh = [0u8; 3];
            let whole_header = read_at(&mut r, len, pos, &mut bh)?;
            let h = u32::from(bh[0]) | u32::from(bh[1]) << 8 | u32::from(bh[2]) << 16;
            let content = match (h >> 1) & 3 {
                0 | 2 => u64::from(h >> 3), // raw, compressed
                1 => 1,                     // RLE
                _ => return Ok(()),         // reserved: not a frame we understand
            };
            if !whole_header || pos + 3 + content > len {
                if !closable {
                    return Ok(());
                }
                break 'frames (pos, true);
            }
            pos += 3 + content;
            if h & 1 == 1 {
                // the last block, then the checksum if any
                pos += if checksum { 4 } else { 0 };
                if pos > len {
                    return Ok(());
                }
                break;
            }
        }
    };
    drop(r);
    file.set_len(cut)?;
    if close {
        file.seek(SeekFrom::End(0))?;
        // Last_Block = 1, Block_Type = raw, Block_Size = 0 (RFC 8878 §3.1.1.2.1)
        file.write_all(&[0x01, 0x00, 0x00])?;
    }
    file.flush()
}
