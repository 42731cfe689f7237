//! `kneebench record --port PATH | --usb … --out FILE`: headless recording for lab
//! scripts, with the live frames.csv alongside when `--log DIR` is given.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::bail;
use clap::Args;

use super::link_args::{Choice, LinkArgs};
use crate::capture::Compression;
use crate::link::{Connector, LinkState, Opened};
use crate::live::{Live, LiveOptions};
use crate::profile::Profile;

/// Arguments of `record`.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Which receiver.
    #[command(flatten)]
    pub link: LinkArgs,
    /// Capture file to write (`.zst` for zstd).
    #[arg(long, env = "KNEEBENCH_OUT")]
    pub out: PathBuf,
    /// Also write frames.csv and summary.csv into this directory, live.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Device profile (a path, or a name under profiles/).
    #[arg(long, env = "KNEEBENCH_PROFILE", default_value = "reference")]
    pub profile: String,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Stop after this many frames.
    #[arg(long)]
    pub frames: Option<u64>,
    /// Continue an existing capture (and frames.csv) instead of refusing to overwrite it.
    #[arg(long)]
    pub append: bool,
    /// Keep trying a receiver that cannot be opened (until --duration, --frames or
    /// Ctrl-C) instead of failing at once.
    #[arg(long, env = "KNEEBENCH_WAIT")]
    pub wait: bool,
}

/// Runs `record` until the duration or frame count is reached, or Ctrl-C.
pub fn run(args: &RecordArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::find(&args.profile)?;
    if args.out.exists() && !args.append {
        bail!("capture {:?} exists; use --append to continue it", args.out);
    }
    let mut connector = match args.link.choose()? {
        Choice::Connector(c) => c,
        Choice::None => bail!("no receiver found: give --port PATH or --usb"),
        Choice::Several(list) => bail!(
            "several receivers ({}): choose one with --port or --usb",
            list.join(", ")
        ),
    };
    // one attempt here, so a receiver that cannot be opened is named at once
    let connector: Box<dyn Connector> = match connector.connect() {
        Ok(first) => Box::new(Opened::new(first, connector)),
        Err(e) if args.wait => {
            eprintln!(
                "kneebench: {}; waiting for it (--wait)",
                open_failure(&connector.describe(), &e.to_string())
            );
            connector
        }
        Err(e) => bail!(
            "{} (--wait keeps trying)",
            open_failure(&connector.describe(), &e.to_string())
        ),
    };
    let existed = args.out.exists();
    let mut options = LiveOptions::new(profile);
    options.record = Some((args.out.clone(), Compression::for_path(&args.out)));
    options.log_dir.clone_from(&args.log);
    options.append = args.append;
    let live = Live::start(connector, options)?;
    let interrupted = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build();
            if let Ok(rt) = rt {
                if rt.block_on(tokio::signal::ctrl_c()).is_ok() {
                    flag.store(true, std::sync::atomic::Ordering::SeqCst);
                }
            }
        });
    }
    let start = Instant::now();
    let mut last_failure = None;
    loop {
        std::thread::sleep(Duration::from_millis(20));
        let snap = live.snapshot();
        if let LinkState::Reconnecting { reason, .. } = &snap.link_state {
            // a reason that changes while waiting is news (another error, the port back)
            if last_failure.as_ref() != Some(reason) {
                if last_failure.is_some() {
                    eprintln!("kneebench: {}", open_failure(&snap.source, reason));
                }
                last_failure = Some(reason.clone());
            }
        }
        let by_time = args
            .duration
            .is_some_and(|d| start.elapsed().as_secs_f64() >= d);
        let by_frames = args.frames.is_some_and(|n| snap.frames >= n);
        if by_time || by_frames || interrupted.load(std::sync::atomic::Ordering::SeqCst) {
            break;
        }
    }
    let snap = live.stop()?;
    if snap.link.parse.bytes == 0 {
        if !existed && std::fs::metadata(&args.out).is_ok_and(|m| m.len() == 0) {
            // an empty capture would read as a recording of nothing
            let _ = std::fs::remove_file(&args.out);
        }
        let why = last_failure.map_or_else(
            || "the link was open".to_owned(),
            |r| open_failure(&snap.source, &r),
        );
        bail!(
            "nothing received from {} in {:.1} s ({why}); no capture written",
            snap.source,
            start.elapsed().as_secs_f64(),
        );
    }
    println!(
        "recorded {:?}: {} frames, {} bytes, link {} lost {} times, {} damage events",
        args.out,
        snap.frames,
        snap.recorded_bytes,
        snap.source,
        snap.losses,
        snap.link.parse.damage_events()
    );
    Ok(ExitCode::SUCCESS)
}

/// Why a receiver could not be opened, naming it once: the error's text, after the
/// connector's name unless the text quotes the port already.
fn open_failure(what: &str, error: &str) -> String {
    let port = what.split_once(' ').map_or(what, |(_, p)| p);
    if error.contains(port) {
        error.to_owned()
    } else {
        format!("{what}: {error}")
    }
}
