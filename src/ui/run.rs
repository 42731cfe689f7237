//! The event loop: one channel fed by an input thread and a signal thread (bottom's
//! model), the live path's latest snapshot read each turn, and a redraw at least every
//! 100 ms and at most every 33 ms.
//!
//! Why not `tokio::select!` over crossterm's `EventStream`: [`Live::annotate`] and
//! [`Live::record`] send with `blocking_send`, which must not run inside an async
//! task, and a synchronous loop needs neither `futures` nor crossterm's
//! `event-stream` feature. The link never waits for the screen: the live path hands
//! over its state through a `watch` (the latest only), so a slow terminal only makes
//! the screen skip frames, which it counts.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use ratatui::crossterm::event::{self, Event};
use ratatui_image::picker::{Picker, ProtocolType};

use crate::capture::Compression;
use crate::link::{Connector, LinkState};
use crate::live::{Live, LiveOptions, Snapshot};
use crate::profile::Profile;

use super::app::{App, Effect};
use super::replay::ReplayControl;

/// Redraw at least this often (the issue asks ≥ 10 Hz).
const MAX_FRAME_GAP: Duration = Duration::from_millis(100);
/// And at most this often.
const MIN_FRAME_GAP: Duration = Duration::from_millis(33);

/// Why the console stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The terminal could not be set up or drawn on.
    #[error("terminal: {0}")]
    Terminal(#[from] std::io::Error),
    /// The live path failed.
    #[error(transparent)]
    Live(#[from] crate::live::Error),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// What the console runs on.
pub struct ConsoleOptions {
    /// the device
    pub profile: Profile,
    /// the source; `None` shows the "no receiver and no simulator" state
    pub connector: Option<Box<dyn Connector>>,
    /// what to tell about the source (e.g. that no receiver was found)
    pub source_note: Option<String>,
    /// the replay's controls, when the source is a capture
    pub replay: Option<Arc<ReplayControl>>,
    /// record from the start into this capture
    pub record: Option<PathBuf>,
    /// where `r` puts new captures
    pub record_dir: PathBuf,
    /// frames.csv and summary.csv into this directory
    pub log_dir: Option<PathBuf>,
    /// frames to capture per setting of a sweep
    pub frames_per_setting: u64,
    /// a link silent this long is lost
    pub silence_timeout: Duration,
}

impl std::fmt::Debug for ConsoleOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ConsoleOptions")
            .field("profile", &self.profile.name)
            .field("source_note", &self.source_note)
            .finish_non_exhaustive()
    }
}

/// What the loop waits on.
enum UiEvent {
    Input(Event),
    Terminate(&'static str),
}

/// The snapshot shown when there is nothing to connect to.
#[must_use]
pub fn idle_snapshot(source: &str) -> Snapshot {
    Snapshot::new(source.to_owned(), LinkState::Stopped)
}

/// A new capture's path under `dir`, named by the UNIX time.
fn new_capture_path(dir: &std::path::Path) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    dir.join(format!("kneebench-{secs}.kcap"))
}

/// Runs the console until quit, SIGTERM or SIGHUP; the terminal is restored on every
/// way out, a panic included (ratatui's panic hook).
pub fn run(options: ConsoleOptions) -> Result<()> {
    let ConsoleOptions {
        profile,
        connector,
        source_note,
        replay,
        record,
        record_dir,
        log_dir,
        frames_per_setting,
        silence_timeout,
    } = options;
    let live = match connector {
        Some(c) => {
            let mut lo = LiveOptions::new(profile.clone());
            lo.log_dir = log_dir;
            lo.silence_timeout = silence_timeout;
            let live = Live::start(c, lo)?;
            // through Live::record, not LiveOptions::record, so `r` can stop it
            if let Some(p) = record {
                let c = Compression::for_path(&p);
                live.record(Some((p, c)));
            }
            Some(live)
        }
        None => None,
    };
    let snap = live
        .as_ref()
        .map_or_else(|| Arc::new(idle_snapshot("no source")), Live::snapshot);
    let mut app = App::new(profile, snap, frames_per_setting);
    app.source_note = source_note;
    app.replay = replay;
    tracing::info!(source = %app.snap.source, "console starting");
    let graphics = super::graphics::detect(&super::graphics::ProcessEnvironment);
    let mut terminal = ratatui::try_init()?;
    // a terminal whose environment names a graphics protocol is asked for it and
    // its font size, before the input thread reads the replies away (others are not
    // asked: the query waits for replies that never come, and would swallow keys
    // typed meanwhile); the pictures go through the protocol it confirms
    if graphics != super::graphics::Protocol::HalfBlocks {
        app.picker = Picker::from_query_stdio()
            .ok()
            .filter(|p| p.protocol_type() != ProtocolType::Halfblocks);
    }
    tracing::info!(
        environment = graphics.name(),
        queried = ?app.picker.as_ref().map(Picker::protocol_type),
        "terminal graphics"
    );
    let (tx, rx) = mpsc::channel::<UiEvent>();
    let stop = Arc::new(AtomicBool::new(false));
    let input = spawn_input(tx.clone(), stop.clone());
    spawn_signals(tx);
    let mut failure: Option<std::io::Error> = None;
    let mut last_draw: Option<Instant> = None;
    let mut dirty = true;
    'ui: loop {
        let mut effects = Vec::new();
        match rx.recv_timeout(MIN_FRAME_GAP) {
            Ok(UiEvent::Input(ev)) => {
                dirty = true;
                effects.extend(app.on_event(&ev));
            }
            Ok(UiEvent::Terminate(why)) => {
                tracing::info!("{why}: leaving");
                break 'ui;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break 'ui,
        }
        if let Some(l) = &live {
            let s = l.snapshot();
            if !Arc::ptr_eq(&s, &app.snap) {
                dirty = true;
                effects.extend(app.on_snapshot(s));
            }
        }
        for e in effects {
            match e {
                Effect::Quit => break 'ui,
                Effect::Annotate(a) => match &live {
                    Some(l) => {
                        tracing::info!(annotation = ?a, "annotate");
                        l.annotate(a);
                    }
                    None => app.message = Some("no link to annotate".into()),
                },
                Effect::StartRecording => match &live {
                    Some(l) => {
                        let _ = std::fs::create_dir_all(&record_dir);
                        let p = new_capture_path(&record_dir);
                        tracing::info!(path = ?p, "recording");
                        app.message = Some(format!("recording to {}", p.display()));
                        l.record(Some((p, Compression::Raw)));
                    }
                    None => app.message = Some("no link to record".into()),
                },
                Effect::StopRecording => {
                    if let Some(l) = &live {
                        l.record(None);
                        app.message = Some("recording stopped".into());
                    }
                }
            }
        }
        let due = last_draw.is_none_or(|t| {
            let e = t.elapsed();
            e >= MAX_FRAME_GAP || (dirty && e >= MIN_FRAME_GAP)
        });
        if due {
            if let Err(e) = terminal.draw(|f| super::draw(f, &app)) {
                failure = Some(e);
                break 'ui;
            }
            last_draw = Some(Instant::now());
            dirty = false;
        }
    }
    stop.store(true, Ordering::SeqCst);
    let _ = input.join();
    ratatui::try_restore()?;
    if let Some(l) = live {
        let last = l.stop()?;
        tracing::info!(
            frames = last.frames,
            bytes = last.recorded_bytes,
            "console stopped"
        );
    }
    if let Some(e) = failure {
        return Err(e.into());
    }
    Ok(())
}

fn spawn_input(tx: mpsc::Sender<UiEvent>, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        while !stop.load(Ordering::SeqCst) {
            match event::poll(Duration::from_millis(50)) {
                Ok(true) => match event::read() {
                    Ok(ev) => {
                        if tx.send(UiEvent::Input(ev)).is_err() {
                            return;
                        }
                    }
                    Err(e) => {
                        tracing::warn!("terminal input: {e}");
                        let _ = tx.send(UiEvent::Terminate("terminal input failed"));
                        return;
                    }
                },
                Ok(false) => {}
                Err(e) => {
                    tracing::warn!("terminal input: {e}");
                    let _ = tx.send(UiEvent::Terminate("terminal input failed"));
                    return;
                }
            }
        }
    })
}

/// SIGTERM and SIGHUP end the loop like `q` does, so the terminal is restored and the
/// recording finished.
fn spawn_signals(tx: mpsc::Sender<UiEvent>) {
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
        else {
            return;
        };
        rt.block_on(async move {
            use tokio::signal::unix::{SignalKind, signal};
            let (Ok(mut term), Ok(mut hup)) = (
                signal(SignalKind::terminate()),
                signal(SignalKind::hangup()),
            ) else {
                return;
            };
            let why = tokio::select! {
                _ = term.recv() => "SIGTERM",
                _ = hup.recv() => "SIGHUP",
            };
            let _ = tx.send(UiEvent::Terminate(why));
        });
    });
}
