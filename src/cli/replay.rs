//! `kneebench replay CAPTURE --profile P --out DIR` (console-interface.md).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;

use crate::analysis::FrameStatus;
use crate::capture::CaptureReader;
use crate::profile::Profile;
use crate::session::Session;

use super::sweep::PoseMethod;

/// Arguments of `replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Capture file (raw or .kcap.zst).
    pub capture: PathBuf,
    /// Device profile: a path, or a name under profiles/.
    #[arg(long, env = "KNEEBENCH_PROFILE", default_value = "reference")]
    pub profile: String,
    /// Output directory for frames.csv and summary.csv (created if missing).
    #[arg(long, env = "KNEEBENCH_OUT")]
    pub out: PathBuf,
    /// Pose solver.
    #[arg(long, value_enum, default_value_t = PoseMethod::Refined)]
    pub method: PoseMethod,
}

/// Replays a capture headless: every frame, in order, none skipped.
pub fn run(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::find(&args.profile)?;
    let reader = CaptureReader::open(&args.capture)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("output directory {:?}", args.out))?;
    let mut session = Session::new(profile.clone(), None, Some(&args.out), false)?;
    // the same chain with the chosen pose solver (nothing was processed yet)
    *session.analyzer_mut() = crate::pipeline::analyzer_with(profile, args.method.method());
    let progress = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new_spinner();
        bar.set_message("replaying");
        bar
    });
    let mut counts = [0u64; 3];
    let mut frames = 0u64;
    let mut write_error = None;
    let report = reader.for_each(|raw| {
        if write_error.is_some() {
            return;
        }
        let result = session.packet(&raw, |record, _| {
            frames += 1;
            counts[match record.status() {
                FrameStatus::Ok => 0,
                FrameStatus::NoPose => 1,
                FrameStatus::BadFrame => 2,
            }] += 1;
            if let Some(bar) = &progress {
                bar.set_message(format!("{frames} frames"));
                bar.tick();
            }
        });
        if let Err(e) = result {
            write_error = Some(e);
        }
    })?;
    if let Some(e) = write_error {
        return Err(e.into());
    }
    if let Some(bar) = progress {
        bar.finish_and_clear();
    }
    let (analyzer, _) = session.finish()?;
    let p = &report.parse;
    let mut damage = format!(
        "{} damage events ({} bad crc, {} bad flags, {} too long, {} unknown type, {} short payload, {} truncated), {} garbage bytes",
        p.damage_events(),
        p.bad_crc,
        p.bad_flags,
        p.too_long,
        p.unknown_type,
        p.short_payload,
        p.truncated,
        p.garbage_bytes
    );
    if let Some(z) = &report.compression_damage {
        {
            use std::fmt::Write as _;
            let _ = write!(damage, ", compressed stream cut short ({z})");
        }
    }
    println!(
        "replayed {:?}: {} frames (ok {}, no_pose {}, bad_frame {}), {} force blocks rejected, {}; wrote {:?}",
        args.capture,
        frames,
        counts[0],
        counts[1],
        counts[2],
        analyzer.link.force_blocks_rejected,
        damage,
        args.out
    );
    Ok(ExitCode::SUCCESS)
}
