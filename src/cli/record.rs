//! `kneebench record --port PATH | --usb … --out FILE`: headless recording for lab
//! scripts, with the live frames.csv alongside when `--log DIR` is given.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::bail;
use clap::Args;

use super::link_args::{Choice, LinkArgs};
use crate::capture::Compression;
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
}

/// Runs `record` until the duration or frame count is reached, or Ctrl-C.
pub fn run(args: &RecordArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::find(&args.profile)?;
    if args.out.exists() && !args.append {
        bail!("capture {:?} exists; use --append to continue it", args.out);
    }
    let connector = match args.link.choose()? {
        Choice::Connector(c) => c,
        Choice::None => bail!("no receiver found: give --port PATH or --usb"),
        Choice::Several(list) => bail!(
            "several receivers ({}): choose one with --port or --usb",
            list.join(", ")
        ),
    };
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
    loop {
        std::thread::sleep(Duration::from_millis(20));
        let snap = live.snapshot();
        let by_time = args
            .duration
            .is_some_and(|d| start.elapsed().as_secs_f64() >= d);
        let by_frames = args.frames.is_some_and(|n| snap.frames >= n);
        if by_time || by_frames || interrupted.load(std::sync::atomic::Ordering::SeqCst) {
            break;
        }
    }
    let snap = live.stop()?;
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
