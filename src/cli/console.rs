//! `kneebench` (no command) or `kneebench console`: the live dashboard over a
//! receiver, a replayed capture, or — with no receiver found — the simulator.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Args, Parser};

use super::link_args::{Choice, LinkArgs};
use crate::link::Connector;
use crate::link::sim_source::SimConnector;
use crate::profile::Profile;
use crate::ui::{self, ConsoleOptions, ReplayConnector};

/// Arguments of the console.
#[derive(Debug, Args, Clone)]
pub struct ConsoleArgs {
    /// Which receiver (default: the only one plugged in, else the simulator).
    #[command(flatten)]
    pub link: LinkArgs,
    /// Device profile (a path, or a name under profiles/).
    #[arg(long, env = "KNEEBENCH_PROFILE", default_value = "reference")]
    pub profile: String,
    /// Record the stream from the start into this capture (`.zst` for zstd).
    #[arg(long, env = "KNEEBENCH_RECORD")]
    pub record: Option<PathBuf>,
    /// Where `r` writes new captures.
    #[arg(long, env = "KNEEBENCH_CAPTURES", default_value = "captures")]
    pub captures: PathBuf,
    /// Replay a capture at its own pace instead of a receiver (space pauses, . steps);
    /// wins over --port and --usb (which may come from the environment).
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// Start the replay over at its end.
    #[arg(long = "loop", requires = "replay")]
    pub looping: bool,
    /// Also write frames.csv and summary.csv into this directory, live.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Frames to capture per setting of a sweep.
    #[arg(long, default_value_t = 100)]
    pub frames_per_setting: u64,
    /// The console's own log (the screen owns stdout, so tracing goes here).
    #[arg(long, env = "KNEEBENCH_TRACE")]
    pub trace_file: Option<PathBuf>,
}

#[derive(Debug, Parser)]
#[command(name = "kneebench")]
struct Bare {
    #[command(flatten)]
    args: ConsoleArgs,
}

impl ConsoleArgs {
    /// The arguments of a bare `kneebench` (defaults and environment).
    #[must_use]
    pub fn from_env() -> Self {
        Bare::parse_from(["kneebench"]).args
    }
}

/// The seam for the simulator: what the console opens when no receiver is found (the
/// reference sweep on a live-like simulated receiver, looping, in real time). Were it
/// `None` (a build without one), the console would replay a capture from `captures/`.
#[allow(clippy::unnecessary_wraps)] // the seam keeps the fallback's shape
fn simulator_connector(profile: &Profile) -> Option<Box<dyn Connector>> {
    Some(Box::new(SimConnector::live(profile.clone())))
}

/// The first capture file under `dir`, by name.
fn first_capture(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let ext = |p: &Path, e: &str| p.extension().is_some_and(|x| x.eq_ignore_ascii_case(e));
            p.is_file() && (ext(p, "kcap") || (ext(p, "zst") && ext(&p.with_extension(""), "kcap")))
        })
        .collect();
    found.sort();
    found.into_iter().next()
}

/// Runs the console.
pub fn run(args: &ConsoleArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::find(&args.profile)?;
    let trace_path = args
        .trace_file
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join("kneebench-console.log"));
    let _guard = start_tracing(&trace_path)?;
    let mut note = None;
    let mut replay = None;
    let mut silence = Duration::from_secs(3);
    let connector: Option<Box<dyn Connector>> = if let Some(path) = &args.replay {
        if !path.is_file() {
            bail!("capture {path:?} not found");
        }
        let c = ReplayConnector::new(path, args.looping);
        replay = Some(c.control());
        Some(Box::new(c))
    } else {
        match args.link.choose()? {
            Choice::Connector(c) => Some(c),
            Choice::Several(list) => match super::link_args::ask(&list) {
                Some(c) => Some(c),
                None => bail!(
                    "several receivers ({}): choose one with --port or --usb",
                    list.join(", ")
                ),
            },
            Choice::None => {
                if let Some(sim) = simulator_connector(&profile) {
                    note = Some("no receiver found: running the built-in simulator".to_owned());
                    Some(sim)
                } else if let Some(cap) = first_capture(&args.captures) {
                    // the source line names the capture
                    note = Some("no receiver found, no simulator in this build".to_owned());
                    let c = ReplayConnector::new(&cap, true);
                    replay = Some(c.control());
                    Some(Box::new(c))
                } else {
                    note = Some(format!(
                        "no receiver, no simulator in this build, no capture in {}",
                        args.captures.display()
                    ));
                    None
                }
            }
        }
    };
    if replay.is_some() {
        // a paused replay is silent on purpose: it is not a lost link
        silence = Duration::from_secs(24 * 3600);
    }
    ui::run(ConsoleOptions {
        profile,
        connector,
        source_note: note,
        replay,
        record: args.record.clone(),
        record_dir: args.captures.clone(),
        log_dir: args.log.clone(),
        frames_per_setting: args.frames_per_setting,
        silence_timeout: silence,
    })?;
    Ok(ExitCode::SUCCESS)
}

fn start_tracing(path: &Path) -> anyhow::Result<tracing_appender::non_blocking::WorkerGuard> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .with_context(|| format!("trace file {path:?} has no file name"))?;
    std::fs::create_dir_all(dir).with_context(|| format!("trace file {path:?}"))?;
    let appender = tracing_appender::rolling::never(dir, name);
    let (writer, guard) = tracing_appender::non_blocking(appender);
    let filter = tracing_subscriber::EnvFilter::try_from_env("KNEEBENCH_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // a subscriber set already (tests) is fine: keep it
    let _ = tracing_subscriber::fmt()
        .with_writer(writer)
        .with_ansi(false)
        .with_env_filter(filter)
        .try_init();
    Ok(guard)
}
