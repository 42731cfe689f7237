//! The live data path: receiver → parser → recorder, analyzer and logs → the state the
//! screen reads.
//!
//! ```text
//!  reader (tokio blocking task)        processor (dedicated thread)          screen
//!  connect, START_STREAM, GET_INFO     capture writer (every byte, flushed)
//!  read ──bytes + arrival time──▶ ch ─▶ parser ─▶ analyzer (vision + pose) ─▶ watch ─▶ draw
//!  silence / error → lost, backoff     frames.csv (every row, flushed)      (latest only)
//!  STOP_STREAM on stop
//! ```
//!
//! The channel between reader and processor is bounded and the reader waits on it, so
//! the recorder and the logs never skip a byte or a frame; the screen reads a `watch`
//! of the latest [`Snapshot`] and may skip frames when it is slow, which it counts.
//! A link that fails or falls silent is shown as lost and reopened with backoff; the
//! recording continues in the same capture (a packet cut by the unplug stays as it
//! came, and the parser resynchronises on the bytes after it).

use crate::contact::{ContactMap, ContactModel, FrameContact};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use tokio::sync::{mpsc, watch};

use crate::analysis::{
    FrameRecord, KineticVerdict, KineticWindow, LinkStats, PoseOutcome, SweepSummary,
};
use crate::capture::{CaptureWriter, Compression};
use crate::link::{Connector, LinkState};
use crate::profile::{ControlPointId, Profile};
use crate::protocol::{Annotation, FrameHeader, FrameView, Info, PacketType, packet};
use crate::session::Session;
use crate::vision::{GrayImage, PreprocessConfig, Preprocessed, Preprocessor};

/// How much of the recent trajectory the screen's verdict judges, s.
pub const KINETIC_SPAN_S: f64 = 30.0;
/// Focal-length factor of the screen's undistorted view: a little wider than the
/// camera's own, so the fisheye's edge stays in view.
pub const VIEW_ZOOM: f64 = 0.6;

/// Why the live path could not start or went wrong.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The capture or a log could not be written.
    #[error(transparent)]
    Session(#[from] crate::session::Error),
    /// The async runtime could not start.
    #[error("async runtime: {0}")]
    Runtime(std::io::Error),
    /// The processing thread panicked.
    #[error("the processing thread stopped unexpectedly")]
    ProcessorPanicked,
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// How to run the live path.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// the device
    pub profile: Profile,
    /// record the stream to this capture
    pub record: Option<(PathBuf, Compression)>,
    /// write frames.csv (and summary.csv at the end) into this directory
    pub log_dir: Option<PathBuf>,
    /// continue an existing capture and frames.csv instead of starting them anew
    pub append: bool,
    /// no byte for this long (STATUS comes once a second) means the link is lost
    pub silence_timeout: Duration,
    /// first and largest wait between reconnection attempts
    pub backoff: (Duration, Duration),
    /// the rig's seat as the frames of an earlier run measured it (a resumed
    /// sweep: [`crate::report::resume::seat_samples`])
    pub seat: Vec<[f64; 3]>,
    /// the last frame's pose as an earlier run logged it, where the track starts
    /// (a resumed sweep: [`crate::report::resume::last_pose`])
    pub last_pose: Option<crate::pipeline::LoggedPose>,
}

impl LiveOptions {
    /// Defaults: no recording, no logs, 3 s silence, backoff 100 ms to 2 s.
    #[must_use]
    pub fn new(profile: Profile) -> Self {
        Self {
            profile,
            record: None,
            log_dir: None,
            append: false,
            silence_timeout: Duration::from_secs(3),
            backoff: (Duration::from_millis(100), Duration::from_secs(2)),
            seat: Vec::new(),
            last_pose: None,
        }
    }
}

/// What the screen and the headless commands read: one consistent picture.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// the link's condition
    pub link_state: LinkState,
    /// what we connect to
    pub source: String,
    /// link statistics (parser counters included)
    pub link: LinkStats,
    /// the latest frame
    pub last_frame: Option<Arc<FrameRecord>>,
    /// the error summary so far
    pub summary: SweepSummary,
    /// the rig as registered by the frames under settings so far
    pub rig: crate::pose::seat::Rig,
    /// the receiver's identity
    pub info: Option<Info>,
    /// bytes written to the capture
    pub recorded_bytes: u64,
    /// times the link was lost
    pub losses: u32,
    /// frames processed
    pub frames: u64,
    /// when the latest frame's last byte was read (for latency measurements)
    pub last_frame_read_at: Option<Instant>,
    /// the latest supported frame as the screen shows it (raw and pre-processed),
    /// rendered when the screen asks ([`Live::snapshot`]), so it may lag
    /// [`Snapshot::last_frame`] by the frames the screen would skip anyway
    pub image: Option<Arc<FrameImage>>,
    /// the trajectory checks over the current kinetic segment, judged with the image
    pub kinetic: Option<Arc<KineticVerdict>>,
    /// the stream carries ANNOTATIONs of its own (a simulator driving its platform, a
    /// replayed capture): they own the ground truth, and [`Live::annotate`] is refused
    pub source_annotates: bool,
    /// operator annotations refused because the source annotates
    pub annotations_refused: u64,
    /// the capture [`Live::record`] is writing, if any
    pub recording: Option<PathBuf>,
    /// why the last [`Live::record`] failed
    pub record_error: Option<String>,
}

/// One frame's image rows for the screen: the G channel as received (lost rows filled
/// from their neighbours) and after the pre-processing of [`crate::vision`]: denoising
/// and the Multi-Scale Retinex (equations (1)–(4)), and that remapped to an undistorted
/// perspective view; each a [`GrayImage`], with what the screen draws over them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameImage {
    /// the frame it came from
    pub frame_seq: u32,
    /// the G channel, its image rows (the frame's height less the force block)
    pub green: GrayImage,
    /// after denoising and the Multi-Scale Retinex, same layout; `None` if it failed
    pub enhanced: Option<GrayImage>,
    /// the enhanced image as an undistorted perspective view ([`VIEW_ZOOM`]), same
    /// layout; `None` without a camera model for the resolution
    pub undistorted: Option<GrayImage>,
    /// the control points the frame's pose used, full-frame px
    pub points: Vec<(ControlPointId, f64, f64)>,
    /// the same points in the undistorted view's pixels
    pub undistorted_points: Vec<(ControlPointId, f64, f64)>,
    /// why the pre-processing failed, if it did
    pub preprocess_error: Option<String>,
    /// why the frame has no pose (and so no points drawn), if it has none
    pub no_pose: Option<String>,
    /// the gap maps of both compartments at the frame's pose (`contact.md` §2)
    pub contact_map: Option<ContactMap>,
    /// the frame's contact quantities, centres of pressure and cross-check
    pub contact: FrameContact,
}

impl Snapshot {
    /// The picture before anything arrived.
    #[must_use]
    pub fn new(source: String, link_state: LinkState) -> Self {
        Self {
            link_state,
            source,
            link: LinkStats::default(),
            last_frame: None,
            summary: SweepSummary::default(),
            rig: crate::pose::seat::RigEstimate::default().rig(),
            info: None,
            recorded_bytes: 0,
            losses: 0,
            frames: 0,
            last_frame_read_at: None,
            image: None,
            kinetic: None,
            source_annotates: false,
            annotations_refused: 0,
            recording: None,
            record_error: None,
        }
    }
}

enum LinkEvent {
    Bytes {
        data: Vec<u8>,
        host_time_us: u64,
        read_at: Instant,
    },
    State(LinkState),
    Annotate(Annotation),
    Record(Option<(PathBuf, Compression)>),
    /// the screen is about to read: render the latest frame's image and verdict
    Render,
}

/// A running live path.
pub struct Live {
    /// `None` once stopped
    runtime: Option<tokio::runtime::Runtime>,
    stop: Arc<AtomicBool>,
    snapshot: watch::Receiver<Arc<Snapshot>>,
    /// `None` once stopped
    commands: Option<mpsc::Sender<LinkEvent>>,
    processor: Option<std::thread::JoinHandle<Result<Snapshot>>>,
}

impl std::fmt::Debug for Live {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Live").finish_non_exhaustive()
    }
}

/// Microseconds since the UNIX epoch.
#[must_use]
pub fn host_now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

impl Live {
    /// Starts reading from `connector` (retrying until it opens) and processing.
    pub fn start(connector: Box<dyn Connector>, options: LiveOptions) -> Result<Self> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("kneebench-link")
            .enable_all()
            .build()
            .map_err(Error::Runtime)?;
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel::<LinkEvent>(256);
        let source = connector.describe();
        let initial = Snapshot::new(source, LinkState::Connecting);
        let (snap_tx, snap_rx) = watch::channel(Arc::new(initial.clone()));
        let processor = Processor::new(&options, initial)?;
        let handle = std::thread::Builder::new()
            .name("kneebench-process".into())
            .spawn(move || processor.run(rx, &snap_tx))
            .map_err(Error::Runtime)?;
        let reader_tx = tx.clone();
        let reader_stop = stop.clone();
        runtime.spawn_blocking(move || read_loop(connector, &options, &reader_tx, &reader_stop));
        Ok(Self {
            runtime: Some(runtime),
            stop,
            snapshot: snap_rx,
            commands: Some(tx),
            processor: Some(handle),
        })
    }

    /// The latest snapshot. Reading it asks the processor to render the newest
    /// frame's image and trajectory verdict (at once, or with the next frame): they
    /// cost a millisecond or two, so they are made at the screen's rate, not the link's.
    #[must_use]
    pub fn snapshot(&self) -> Arc<Snapshot> {
        if let Some(c) = &self.commands {
            // full: frames are queued, and the next one renders anyway
            let _ = c.try_send(LinkEvent::Render);
        }
        self.snapshot.borrow().clone()
    }

    /// A receiver of snapshots, to wait for changes.
    #[must_use]
    pub fn watch(&self) -> watch::Receiver<Arc<Snapshot>> {
        self.snapshot.clone()
    }

    /// Sets the ground truth from the next packet on, and records it in the capture;
    /// refused (and counted in [`Snapshot::annotations_refused`]) while the source
    /// annotates the stream itself ([`Snapshot::source_annotates`]).
    pub fn annotate(&self, annotation: Annotation) {
        // blocking_send is fine: called from the UI thread, never from the runtime
        if let Some(c) = &self.commands {
            let _ = c.blocking_send(LinkEvent::Annotate(annotation));
        }
    }

    /// Starts recording to a new capture (finishing the one [`Live::record`] was
    /// writing, if any), or with `None` stops. Separate from [`LiveOptions::record`],
    /// which runs from start to stop; a failure shows in [`Snapshot::record_error`].
    pub fn record(&self, to: Option<(PathBuf, Compression)>) {
        if let Some(c) = &self.commands {
            let _ = c.blocking_send(LinkEvent::Record(to));
        }
    }

    /// Stops: STOP_STREAM to the receiver, then everything received is processed,
    /// written and flushed. Returns the final snapshot.
    pub fn stop(mut self) -> Result<Snapshot> {
        self.stop.store(true, Ordering::SeqCst);
        self.commands = None;
        let handle = self.processor.take().expect("joined once");
        let out = handle.join().map_err(|_| Error::ProcessorPanicked);
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(Duration::from_secs(2));
        }
        out?
    }
}

/// Dropped without [`Live::stop`] (an error or a panic on the way out): the reader is
/// told to stop, so dropping never waits forever on it; the processor ends on its own
/// when the reader has gone.
impl Drop for Live {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.commands = None;
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(Duration::from_secs(2));
        }
    }
}

fn read_loop(
    mut connector: Box<dyn Connector>,
    options: &LiveOptions,
    tx: &mpsc::Sender<LinkEvent>,
    stop: &AtomicBool,
) {
    let send_state = |s: LinkState| {
        let _ = tx.blocking_send(LinkEvent::State(s));
    };
    let mut attempt = 0u32;
    let mut backoff = options.backoff.0;
    let mut buf = vec![0u8; 64 * 1024];
    while !stop.load(Ordering::SeqCst) {
        let mut source = match connector.connect() {
            Ok(s) => s,
            Err(e) => {
                attempt += 1;
                send_state(LinkState::Reconnecting {
                    attempt,
                    reason: e.to_string(),
                });
                sleep_unless_stopped(backoff, stop);
                backoff = (backoff * 2).min(options.backoff.1);
                continue;
            }
        };
        let mut hello = Vec::new();
        packet::encode_command(PacketType::StartStream, &mut hello);
        packet::encode_command(PacketType::GetInfo, &mut hello);
        if let Err(e) = source.send(&hello) {
            send_state(LinkState::Lost(format!("{}: {e}", source.describe())));
            continue;
        }
        send_state(LinkState::Streaming);
        attempt = 0;
        backoff = options.backoff.0;
        let mut last_byte = Instant::now();
        loop {
            if stop.load(Ordering::SeqCst) {
                let mut bye = Vec::new();
                packet::encode_command(PacketType::StopStream, &mut bye);
                let _ = source.send(&bye);
                // what the receiver sent meanwhile is still part of the stream
                let deadline = Instant::now() + Duration::from_millis(200);
                while Instant::now() < deadline {
                    match source.read(&mut buf) {
                        Ok(n) if n > 0 => {
                            let ev = LinkEvent::Bytes {
                                data: buf[..n].to_vec(),
                                host_time_us: host_now_us(),
                                read_at: Instant::now(),
                            };
                            if tx.blocking_send(ev).is_err() {
                                break;
                            }
                        }
                        _ => break,
                    }
                }
                send_state(LinkState::Stopped);
                return;
            }
            match source.read(&mut buf) {
                Ok(0) => {
                    if last_byte.elapsed() > options.silence_timeout {
                        send_state(LinkState::Lost(format!(
                            "no bytes for {:.1} s",
                            options.silence_timeout.as_secs_f64()
                        )));
                        break;
                    }
                }
                Ok(n) => {
                    last_byte = Instant::now();
                    let ev = LinkEvent::Bytes {
                        data: buf[..n].to_vec(),
                        host_time_us: host_now_us(),
                        read_at: last_byte,
                    };
                    if tx.blocking_send(ev).is_err() {
                        return;
                    }
                }
                Err(e) => {
                    send_state(LinkState::Lost(format!("{}: {e}", source.describe())));
                    break;
                }
            }
        }
        sleep_unless_stopped(backoff, stop);
    }
    send_state(LinkState::Stopped);
}

fn sleep_unless_stopped(d: Duration, stop: &AtomicBool) {
    let end = Instant::now() + d;
    while Instant::now() < end && !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(10).min(end - Instant::now()));
    }
}

/// The newest supported frame, kept (copied) but not yet rendered for the screen.
struct PendingFrame {
    header: FrameHeader,
    points: Vec<(ControlPointId, f64, f64)>,
    no_pose: Option<String>,
    pose: Option<crate::geometry::Pose>,
    contact: FrameContact,
}

/// What the screen shows of the frames: made only when asked ([`LinkEvent::Render`]).
struct Display {
    pre: Preprocessor,
    out: Preprocessed,
    pending: Option<PendingFrame>,
    /// the pending frame's line-valid bitmap and pixels (reused buffers: a copy per
    /// frame is all the frames the screen never shows cost)
    line_valid: Vec<u8>,
    pixels: Vec<u8>,
    /// asked while nothing was pending: render the next frame at once
    wanted: bool,
    kinetic: KineticWindow,
    kinetic_dirty: bool,
    /// the device's contact model, for the gap maps
    contact: Option<ContactModel>,
}

impl Display {
    fn new(profile: &Profile) -> Self {
        let config = PreprocessConfig {
            undistorted_view: true,
            view_zoom: VIEW_ZOOM,
            ..PreprocessConfig::default()
        };
        Self {
            pre: Preprocessor::new(config).expect("the default pre-processing is valid"),
            out: Preprocessed::default(),
            pending: None,
            line_valid: Vec::new(),
            pixels: Vec::new(),
            wanted: true,
            kinetic: KineticWindow::new(profile.trajectory, KINETIC_SPAN_S),
            kinetic_dirty: false,
            contact: ContactModel::new(profile).ok(),
        }
    }

    /// Every frame: the trajectory window moves on, and a supported frame is kept to
    /// be rendered if the screen asks.
    fn on_frame(&mut self, record: &FrameRecord, view: &FrameView<'_>) {
        self.kinetic.push(record);
        self.kinetic_dirty = true;
        if !view.header.is_supported() {
            return;
        }
        self.line_valid.clear();
        self.line_valid.extend_from_slice(view.line_valid);
        self.pixels.clear();
        self.pixels.extend_from_slice(view.pixels);
        self.pending = Some(PendingFrame {
            header: view.header,
            points: record.pose().map(|p| p.points.clone()).unwrap_or_default(),
            no_pose: match &record.outcome {
                PoseOutcome::Pose(_) => None,
                PoseOutcome::NoPose(why) | PoseOutcome::BadFrame(why) => Some(why.clone()),
            },
            pose: record.solved_pose(),
            contact: record.contact,
        });
    }

    /// Renders what is pending into `snap`; false when there was nothing new.
    fn render(&mut self, profile: &Profile, snap: &mut Snapshot) -> bool {
        let mut changed = false;
        if self.kinetic_dirty {
            snap.kinetic = Some(Arc::new(self.kinetic.verdict()));
            self.kinetic_dirty = false;
            changed = true;
        }
        if let Some(f) = self.pending.take() {
            let view = FrameView {
                header: f.header,
                line_valid: &self.line_valid,
                pixels: &self.pixels,
            };
            // a supported frame always has image rows; kept for safety
            if let Ok(gray) = GrayImage::from_frame(&view) {
                snap.image = Some(Arc::new(self.image(profile, gray, f)));
                changed = true;
            }
        }
        changed
    }

    fn image(&mut self, profile: &Profile, gray: GrayImage, f: PendingFrame) -> FrameImage {
        let camera = profile.camera(u32::from(f.header.width), u32::from(f.header.height));
        let mut img = FrameImage {
            frame_seq: f.header.frame_seq,
            green: gray,
            ..FrameImage::default()
        };
        match self.pre.run(&img.green, camera.as_ref(), &mut self.out) {
            Ok(()) => {
                img.enhanced = Some(self.out.enhanced.clone());
                img.undistorted.clone_from(&self.out.undistorted);
            }
            Err(e) => img.preprocess_error = Some(e.to_string()),
        }
        if let Some(cam) = &camera {
            let view = crate::vision::Perspective::for_camera(cam, VIEW_ZOOM);
            let uv: Vec<(f64, f64)> = f.points.iter().map(|(_, u, v)| (*u, *v)).collect();
            img.undistorted_points =
                crate::vision::undistort::undistort_points_to_view(cam, &view, &uv)
                    .into_iter()
                    .zip(&f.points)
                    .filter_map(|(p, (id, _, _))| p.map(|(u, v)| (*id, u, v)))
                    .collect();
        }
        img.points = f.points;
        img.no_pose = f.no_pose;
        img.contact_map = self
            .contact
            .as_ref()
            .zip(f.pose)
            .map(|(m, pose)| m.map(&pose));
        img.contact = f.contact;
        img
    }
}

struct Processor {
    session: Session,
    snap: Snapshot,
    /// the capture started and stopped by [`Live::record`] (the console's `r`)
    recording: Option<CaptureWriter>,
    display: Display,
    profile: Profile,
    /// annotations sent by [`Live::annotate`] and passed on
    operator_annotations: u64,
}

impl Processor {
    fn new(options: &LiveOptions, snap: Snapshot) -> Result<Self> {
        let record = options.record.as_ref().map(|(p, c)| (p.as_path(), *c));
        let mut session = Session::new(
            options.profile.clone(),
            record,
            options.log_dir.as_deref(),
            options.append,
        )?;
        if !options.seat.is_empty() || options.last_pose.is_some() {
            let mut stage = crate::pipeline::VisionPose::new(crate::pose::Method::Refined);
            stage.seed_seat(options.seat.iter().copied());
            stage.seed_last_pose(options.last_pose);
            *session.analyzer_mut() = crate::pipeline::analyzer_of(options.profile.clone(), stage);
        }
        Ok(Self {
            session,
            snap,
            recording: None,
            display: Display::new(&options.profile),
            profile: options.profile.clone(),
            operator_annotations: 0,
        })
    }

    fn run(
        mut self,
        mut rx: mpsc::Receiver<LinkEvent>,
        out: &watch::Sender<Arc<Snapshot>>,
    ) -> Result<Snapshot> {
        while let Some(ev) = rx.blocking_recv() {
            match ev {
                LinkEvent::Bytes {
                    data,
                    host_time_us,
                    read_at,
                } => {
                    self.bytes(&data, host_time_us, read_at)?;
                    if std::mem::take(&mut self.display.wanted) {
                        // the frame's numbers go out first: the picture never delays them
                        out.send_replace(Arc::new(self.snap.clone()));
                        self.display.render(&self.profile, &mut self.snap);
                    }
                }
                LinkEvent::State(s) => {
                    if matches!(s, LinkState::Lost(_)) {
                        self.snap.losses += 1;
                    }
                    self.snap.link_state = s;
                }
                LinkEvent::Annotate(a) => self.annotate(a),
                LinkEvent::Record(to) => self.record(to)?,
                LinkEvent::Render => {
                    // with bytes queued, the frame to show is probably among them: a
                    // picture of the older one would only delay them
                    if !rx.is_empty() || !self.display.render(&self.profile, &mut self.snap) {
                        // nothing new: the next frame is rendered as it comes
                        self.display.wanted = true;
                        continue;
                    }
                }
            }
            out.send_replace(Arc::new(self.snap.clone()));
        }
        self.finish()
    }

    /// The ground truth has one owner: a source that annotates its own stream (the
    /// simulator's platform, a replayed capture) keeps it, and the operator's
    /// annotations are refused rather than mixed into its ground truth.
    fn annotate(&mut self, a: Annotation) {
        if self.snap.source_annotates {
            self.snap.annotations_refused += 1;
            return;
        }
        self.operator_annotations += 1;
        if let Some(w) = self.recording.as_mut() {
            w.annotate(&a);
        }
        self.session.annotate(a);
    }

    fn record(&mut self, to: Option<(PathBuf, Compression)>) -> Result<()> {
        if let Some(w) = self.recording.take() {
            w.finish().map_err(crate::session::Error::from)?;
        }
        self.snap.recording = None;
        self.snap.record_error = None;
        if let Some((path, compression)) = to {
            match CaptureWriter::create(&path, compression, false) {
                Ok(w) => {
                    self.recording = Some(w);
                    self.snap.recording = Some(path);
                }
                Err(e) => self.snap.record_error = Some(e.to_string()),
            }
        }
        Ok(())
    }

    fn bytes(&mut self, data: &[u8], host_time_us: u64, read_at: Instant) -> Result<()> {
        if let Some(w) = self.recording.as_mut() {
            w.received_at(data, Some(host_time_us))
                .map_err(crate::session::Error::from)?;
        }
        let (snap, display) = (&mut self.snap, &mut self.display);
        self.session
            .bytes(data, Some(host_time_us), |record, view| {
                display.on_frame(record, view);
                snap.frames += 1;
                snap.last_frame = Some(Arc::new(record.clone()));
                snap.last_frame_read_at = Some(read_at);
            })?;
        let a = self.session.analyzer();
        // every annotation the analyzer saw beyond the operator's came in the stream
        // (the operator's are applied before the next packet, so never overcounted)
        self.snap.source_annotates |= a.annotations() > self.operator_annotations;
        self.snap.link = a.link.clone();
        self.snap.summary = a.summary.clone();
        self.snap.rig = a.rig.rig();
        self.snap.info.clone_from(&a.info);
        self.snap.recorded_bytes = self.session.recorded_bytes()
            + self.recording.as_ref().map_or(0, CaptureWriter::written);
        Ok(())
    }

    fn finish(mut self) -> Result<Snapshot> {
        if let Some(w) = self.recording.take() {
            w.finish().map_err(crate::session::Error::from)?;
        }
        self.display.render(&self.profile, &mut self.snap);
        let (analyzer, recorded) = self.session.finish()?;
        self.snap.recorded_bytes = recorded;
        self.snap.link = analyzer.link.clone();
        self.snap.summary = analyzer.summary.clone();
        self.snap.rig = analyzer.rig.rig();
        Ok(self.snap)
    }
}
