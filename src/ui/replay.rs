//! A capture played back as if a receiver sent it: a [`Connector`] whose source hands
//! out the capture's packets paced by each FRAME's `device_time_us`, with pause, step
//! and speed under the console's control.
//!
//! It stands in for a receiver wherever the console needs one without hardware (and,
//! until the simulator is merged, for the simulator). HOST_TIME packets are left out
//! (the live path stamps arrival itself); ANNOTATION packets are kept, so a replayed
//! sweep keeps its ground truth. Damage in the capture is not reproduced: only whole
//! packets are replayed, so the parser counters start clean. The capture is read as
//! it plays, a piece at a time: its length does not matter to memory.

use std::collections::VecDeque;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::capture::{CaptureReader, PacketStream};
use crate::link::{Connector, LinkSource};
use crate::protocol::{FrameHeader, PacketType};

/// The console's handle on a replay: shared with the source.
#[derive(Debug)]
pub struct ReplayControl {
    paused: AtomicBool,
    steps: AtomicU32,
    /// playback speed × 1000
    speed_milli: AtomicU32,
    /// frames handed out so far (this pass)
    position: AtomicU64,
    /// frames in the capture
    total: AtomicU64,
    finished: AtomicBool,
    looping: bool,
}

impl ReplayControl {
    fn new(looping: bool) -> Self {
        Self {
            paused: AtomicBool::new(false),
            steps: AtomicU32::new(0),
            speed_milli: AtomicU32::new(1000),
            position: AtomicU64::new(0),
            total: AtomicU64::new(0),
            finished: AtomicBool::new(false),
            looping,
        }
    }

    /// Whether playback is paused.
    #[must_use]
    pub fn paused(&self) -> bool {
        self.paused.load(Ordering::SeqCst)
    }

    /// Pauses or resumes.
    pub fn set_paused(&self, paused: bool) {
        self.paused.store(paused, Ordering::SeqCst);
    }

    /// While paused, lets one more frame through.
    pub fn step(&self) {
        self.steps.fetch_add(1, Ordering::SeqCst);
    }

    /// Playback speed (1 = real time).
    #[must_use]
    pub fn speed(&self) -> f64 {
        f64::from(self.speed_milli.load(Ordering::SeqCst)) / 1000.0
    }

    /// Sets the speed, clamped to 1/8 … 64.
    pub fn set_speed(&self, speed: f64) {
        let s = (speed.clamp(0.125, 64.0) * 1000.0).round() as u32;
        self.speed_milli.store(s, Ordering::SeqCst);
    }

    /// Frames handed out and frames in the capture.
    #[must_use]
    pub fn progress(&self) -> (u64, u64) {
        (
            self.position.load(Ordering::SeqCst),
            self.total.load(Ordering::SeqCst),
        )
    }

    /// Whether the capture has been played to its end (never, when looping).
    #[must_use]
    pub fn finished(&self) -> bool {
        self.finished.load(Ordering::SeqCst)
    }

    /// Whether it starts over at the end.
    #[must_use]
    pub fn looping(&self) -> bool {
        self.looping
    }
}

/// One FRAME with the packets that came before it.
#[derive(Debug)]
struct Chunk {
    device_time_us: Option<u64>,
    bytes: Vec<u8>,
}

/// Replays a capture file; see the module documentation.
#[derive(Debug, Clone)]
pub struct ReplayConnector {
    path: PathBuf,
    control: Arc<ReplayControl>,
    /// whether the frames are being (or were) counted for [`ReplayControl::progress`]
    counting: Arc<AtomicBool>,
}

impl ReplayConnector {
    /// A replay of `path`, starting over at its end when `looping`.
    #[must_use]
    pub fn new(path: &Path, looping: bool) -> Self {
        Self {
            path: path.to_owned(),
            control: Arc::new(ReplayControl::new(looping)),
            counting: Arc::new(AtomicBool::new(false)),
        }
    }

    /// The handle to pause, step and change speed.
    #[must_use]
    pub fn control(&self) -> Arc<ReplayControl> {
        self.control.clone()
    }

    /// Counts the capture's frames on a thread of its own (a long capture takes a
    /// while, and the replay need not wait for it); the total appears when done.
    fn count_frames(&self) {
        if self.counting.swap(true, Ordering::SeqCst) {
            return;
        }
        let path = self.path.clone();
        let control = self.control.clone();
        let spawned = std::thread::Builder::new()
            .name("kneebench-replay-count".into())
            .spawn(move || {
                let mut frames = 0u64;
                let counted = CaptureReader::open(&path).and_then(|r| {
                    r.for_each(|p| frames += u64::from(p.packet_type == PacketType::Frame))
                });
                if counted.is_ok() {
                    control.total.store(frames, Ordering::SeqCst);
                }
            });
        if spawned.is_err() {
            self.counting.store(false, Ordering::SeqCst);
        }
    }
}

impl Connector for ReplayConnector {
    fn describe(&self) -> String {
        format!("replay {}", self.path.display())
    }

    fn connect(&mut self) -> io::Result<Box<dyn LinkSource>> {
        let mut source = ReplaySource {
            name: self.describe(),
            path: self.path.clone(),
            packets: Packets::open(&self.path)?,
            control: self.control.clone(),
            out: Vec::new(),
            out_pos: 0,
            anchor: None,
            prev_t: None,
        };
        // read ahead to the first frame: a capture without one is refused
        while !source
            .packets
            .queue
            .iter()
            .any(|c| c.device_time_us.is_some())
        {
            if !source.packets.fill()? {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidData,
                    format!("capture {:?} holds no frame", self.path),
                ));
            }
        }
        self.count_frames();
        Ok(Box::new(source))
    }
}

/// The capture's chunks, read from the file as they are needed: a read of the file
/// and the chunks it completed in memory, never the whole capture.
struct Packets {
    stream: PacketStream,
    queue: VecDeque<Chunk>,
    /// packets since the last FRAME
    pending: Vec<u8>,
    ended: bool,
}

impl Packets {
    fn open(path: &Path) -> io::Result<Self> {
        Ok(Self {
            stream: CaptureReader::open(path)
                .map_err(io::Error::other)?
                .stream(),
            queue: VecDeque::new(),
            pending: Vec::new(),
            ended: false,
        })
    }

    /// Reads once more into the queue; `false` when the capture has ended.
    fn fill(&mut self) -> io::Result<bool> {
        if self.ended {
            return Ok(false);
        }
        let Self {
            stream,
            queue,
            pending,
            ..
        } = self;
        let more = stream
            .next_read(|p| match p.packet_type {
                PacketType::HostTime => {}
                PacketType::Frame => {
                    pending.extend_from_slice(p.bytes);
                    let t = FrameHeader::decode(p.payload)
                        .ok()
                        .map(|h| h.device_time_us);
                    queue.push_back(Chunk {
                        device_time_us: t,
                        bytes: std::mem::take(pending),
                    });
                }
                _ => pending.extend_from_slice(p.bytes),
            })
            .map_err(io::Error::other)?;
        if !more {
            self.ended = true;
            if !self.pending.is_empty() {
                self.queue.push_back(Chunk {
                    device_time_us: None,
                    bytes: std::mem::take(&mut self.pending),
                });
            }
        }
        Ok(true)
    }

    /// The next chunk, reading the file as needed; `None` at the end.
    fn front(&mut self) -> io::Result<Option<&Chunk>> {
        while self.queue.is_empty() {
            if !self.fill()? {
                return Ok(None);
            }
        }
        Ok(self.queue.front())
    }
}

struct ReplaySource {
    name: String,
    path: PathBuf,
    packets: Packets,
    control: Arc<ReplayControl>,
    out: Vec<u8>,
    out_pos: usize,
    /// wall clock, device clock and speed that pace the next frame
    anchor: Option<(Instant, u64, u32)>,
    /// device time of the last frame handed out
    prev_t: Option<u64>,
}

/// Longest gap in device time played as it is; a longer one (a device restart, a
/// pause in the recording) is played as no gap.
const MAX_GAP_US: u64 = 2_000_000;

impl ReplaySource {
    /// Whether the next chunk may go now; otherwise how long to wait.
    fn due(&mut self, device_time_us: Option<u64>) -> Result<(), Duration> {
        let ctl = &self.control;
        if ctl.paused() {
            // stepping releases one frame at a time, at once
            if device_time_us.is_none() {
                return Ok(());
            }
            return match ctl
                .steps
                .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |s| s.checked_sub(1))
            {
                Ok(_) => {
                    self.anchor = None;
                    Ok(())
                }
                Err(_) => Err(Duration::from_millis(20)),
            };
        }
        let Some(t) = device_time_us else {
            return Ok(());
        };
        let speed = ctl.speed_milli.load(Ordering::SeqCst);
        let now = Instant::now();
        let (wall, dev, s) = *self.anchor.get_or_insert((now, t, speed));
        let jumped = self.prev_t.is_some_and(|p| t < p || t - p > MAX_GAP_US);
        if s != speed || t < dev || jumped {
            self.anchor = Some((now, t, speed));
            return Ok(());
        }
        let wait = Duration::from_micros((t - dev) * 1000 / u64::from(speed.max(1)));
        let at = wall + wait;
        if at <= now { Ok(()) } else { Err(at - now) }
    }
}

impl LinkSource for ReplaySource {
    fn describe(&self) -> String {
        self.name.clone()
    }

    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.out_pos >= self.out.len() {
            let mut next = self.packets.front()?.map(|c| c.device_time_us);
            if next.is_none() {
                if self.control.looping {
                    self.packets = Packets::open(&self.path)?;
                    self.anchor = None;
                    self.prev_t = None;
                    self.control.position.store(0, Ordering::SeqCst);
                    next = self.packets.front()?.map(|c| c.device_time_us);
                }
                if next.is_none() {
                    self.control.finished.store(true, Ordering::SeqCst);
                    std::thread::sleep(Duration::from_millis(50));
                    return Ok(0);
                }
            }
            let t = next.flatten();
            if let Err(wait) = self.due(t) {
                std::thread::sleep(wait.min(Duration::from_millis(50)));
                return Ok(0);
            }
            let Some(c) = self.packets.queue.pop_front() else {
                return Ok(0);
            };
            self.out = c.bytes;
            self.out_pos = 0;
            if t.is_some() {
                self.prev_t = t;
                self.control.position.fetch_add(1, Ordering::SeqCst);
            }
        }
        let n = buf.len().min(self.out.len() - self.out_pos);
        buf[..n].copy_from_slice(&self.out[self.out_pos..self.out_pos + n]);
        self.out_pos += n;
        Ok(n)
    }

    fn send(&mut self, _bytes: &[u8]) -> io::Result<()> {
        // START_STREAM, STOP_STREAM and GET_INFO mean nothing to a file
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::{CaptureWriter, Compression};
    use crate::protocol::frame::{self, bitmap_with_lost};
    use crate::protocol::{Info, StreamParser};

    fn frame_bytes(seq: u32, t: u64) -> Vec<u8> {
        let h = FrameHeader {
            frame_seq: seq,
            device_time_us: t,
            width: 240,
            height: 240,
            pixel_format: 1,
            rssi_dbm: -50,
            radio_expected: 1,
            radio_received: 1,
        };
        let mut out = Vec::new();
        frame::encode(
            &h,
            &bitmap_with_lost(240, []),
            &vec![0u8; 240 * 240 * 2],
            &mut out,
        )
        .unwrap();
        out
    }

    fn capture(dir: &Path, frames: u32) -> PathBuf {
        let p = dir.join("c.kcap");
        let mut w = CaptureWriter::create(&p, Compression::Raw, false).unwrap();
        let mut info = Vec::new();
        Info::default().encode(&mut info);
        w.received(&info).unwrap();
        for i in 0..frames {
            w.received_at(&frame_bytes(i, u64::from(i) * 1_000_000), Some(7))
                .unwrap();
        }
        w.finish().unwrap();
        p
    }

    /// Reads until `n` whole packets came out (or 3 s passed), returning their types.
    fn packets(src: &mut dyn LinkSource, n: usize) -> Vec<PacketType> {
        let mut parser = StreamParser::new();
        let mut out = Vec::new();
        let mut buf = vec![0u8; 64 * 1024];
        let end = Instant::now() + Duration::from_secs(3);
        while out.len() < n && Instant::now() < end {
            let k = src.read(&mut buf).unwrap();
            parser.feed(&buf[..k], |p| out.push(p.packet_type));
        }
        out
    }

    #[test]
    fn steps_one_frame_at_a_time_without_host_time() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = ReplayConnector::new(&capture(dir.path(), 3), false);
        let ctl = c.control();
        ctl.set_paused(true);
        let mut src = c.connect().unwrap();
        // the frames are counted on a thread of their own
        let end = Instant::now() + Duration::from_secs(3);
        while ctl.progress().1 == 0 && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(ctl.progress(), (0, 3));
        // paused: nothing comes
        let mut buf = vec![0u8; 1024];
        let end = Instant::now() + Duration::from_millis(100);
        while Instant::now() < end {
            assert_eq!(src.read(&mut buf).unwrap(), 0, "paused: nothing comes");
        }
        ctl.step();
        let got = packets(src.as_mut(), 2);
        assert_eq!(
            got,
            vec![PacketType::Info, PacketType::Frame],
            "no HOST_TIME"
        );
        assert_eq!(ctl.progress(), (1, 3));
        std::thread::sleep(Duration::from_millis(60));
        assert_eq!(src.read(&mut buf).unwrap(), 0, "one step, one frame");
        // 1 s of device time between frames; at 64× that is about 16 ms each
        ctl.set_speed(64.0);
        ctl.set_paused(false);
        assert_eq!(packets(src.as_mut(), 2), vec![PacketType::Frame; 2]);
        assert_eq!(src.read(&mut buf).unwrap(), 0);
        assert!(ctl.finished());
    }

    #[test]
    fn loops_when_asked() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = ReplayConnector::new(&capture(dir.path(), 2), true);
        c.control().set_speed(64.0);
        let mut src = c.connect().unwrap();
        let got = packets(src.as_mut(), 6);
        assert_eq!(got.iter().filter(|t| **t == PacketType::Frame).count(), 4);
        assert!(!c.control().finished());
    }

    #[test]
    fn a_capture_without_frames_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = capture(dir.path(), 0);
        let err = ReplayConnector::new(&p, false).connect().err().unwrap();
        assert!(err.to_string().contains("holds no frame"), "{err}");
        let missing = dir.path().join("missing.kcap");
        let err = ReplayConnector::new(&missing, false)
            .connect()
            .err()
            .unwrap();
        assert!(err.to_string().contains("missing.kcap"), "{err}");
    }
}
