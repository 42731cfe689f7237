//! `kneebench replay CAPTURE… --profile P --out DIR [--jobs N]` (console-interface.md).
//!
//! One capture writes its logs into `DIR`; several write `DIR/<stem>/` each (the
//! file's name without `.zst` and `.kcap`), replayed in parallel by `N` workers. Each
//! capture is streamed through its own session in stream order, so its files are
//! those of a replay of it alone; every run also writes `run.json` (its provenance).

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::{Instant, SystemTime};

use anyhow::{Context, bail};
use clap::Args;

use crate::analysis::FrameStatus;
use crate::capture::CaptureReader;
use crate::profile::{Profile, ProfileSource};
use crate::report::run::{Damage, FrameCounts, RunInfo};
use crate::session::Session;

use super::sweep::PoseMethod;

/// Arguments of `replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Capture files (raw or .kcap.zst); with several, each gets `--out/<stem>/`.
    #[arg(required = true, num_args = 1..)]
    pub captures: Vec<PathBuf>,
    /// Device profile: a path, or a name under profiles/.
    #[arg(long, env = "KNEEBENCH_PROFILE", default_value = "reference")]
    pub profile: String,
    /// Output directory for frames.csv, summary.csv, … and run.json (created if missing).
    #[arg(long, env = "KNEEBENCH_OUT")]
    pub out: PathBuf,
    /// Pose solver.
    #[arg(long, value_enum, default_value_t = PoseMethod::Refined)]
    pub method: PoseMethod,
    /// Captures replayed at once (default: the machine's cores).
    #[arg(long, env = "KNEEBENCH_JOBS")]
    pub jobs: Option<NonZeroUsize>,
}

/// One capture of the batch and where its logs go.
#[derive(Debug)]
struct Job {
    capture: PathBuf,
    out: PathBuf,
}

/// The capture's name without `.zst` and `.kcap`: `runs/knee-3.kcap.zst` → `knee-3`.
fn stem(capture: &Path) -> String {
    let mut name = capture
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    for ext in [".zst", ".kcap"] {
        if name.len() > ext.len() && name.to_ascii_lowercase().ends_with(ext) {
            name.truncate(name.len() - ext.len());
        }
    }
    name
}

/// The whole batch's progress on stderr (hidden when it is not a terminal): the
/// captures' bytes read against their sizes, frames and captures done, the rate.
struct Progress {
    bar: indicatif::ProgressBar,
    frames: AtomicU64,
    done: AtomicUsize,
    captures: usize,
    start: Instant,
}

impl Progress {
    fn new(total_bytes: u64, captures: usize) -> Self {
        let bar = if std::io::stderr().is_terminal() {
            indicatif::ProgressBar::new(total_bytes)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} {elapsed_precise} [{wide_bar}] {msg}, {eta} left",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let p = Self {
            bar,
            frames: AtomicU64::new(0),
            done: AtomicUsize::new(0),
            captures,
            start: Instant::now(),
        };
        p.show();
        p
    }

    fn show(&self) {
        let frames = self.frames.load(Ordering::Relaxed);
        let rate = frames as f64 / self.start.elapsed().as_secs_f64().max(1e-3);
        self.bar.set_message(format!(
            "{frames} frames, {}/{} captures, {rate:.1} frames/s",
            self.done.load(Ordering::Relaxed),
            self.captures
        ));
    }

    fn frame(&self, bytes: u64) {
        self.frames.fetch_add(1, Ordering::Relaxed);
        self.bar.inc(bytes);
        self.show();
    }

    fn capture_done(&self, unread: u64) {
        self.done.fetch_add(1, Ordering::Relaxed);
        self.bar.inc(unread);
        self.show();
    }

    /// Prints a line on stdout or stderr without tearing the bar.
    fn println(&self, stdout: bool, line: &str) {
        self.bar.suspend(|| {
            if stdout {
                println!("{line}");
            } else {
                eprintln!("{line}");
            }
        });
    }
}

/// Replays the captures headless: every frame, in order, none skipped.
pub fn run(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    let (profile, source) = Profile::find_with_source(&args.profile)?;
    let jobs = plan(args);
    let total_bytes = jobs
        .iter()
        .filter_map(|j| j.as_ref().ok())
        .filter_map(|j| std::fs::metadata(&j.capture).ok())
        .map(|m| m.len())
        .sum();
    let progress = Progress::new(total_bytes, jobs.len());
    let workers = args
        .jobs
        .or_else(|| std::thread::available_parallelism().ok())
        .map_or(1, NonZeroUsize::get)
        .min(jobs.len())
        .max(1);
    let next = AtomicUsize::new(0);
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(job) = jobs.get(i) else { break };
                    let result = job
                        .as_ref()
                        .map_err(|e| anyhow::anyhow!("{e}"))
                        .and_then(|job| replay_one(job, args, &profile, &source, &progress));
                    match result {
                        Ok(line) => progress.println(true, &line),
                        Err(e) => {
                            if jobs.len() > 1 {
                                // named now; the batch goes on
                                let line = format!("kneebench: {}", super::one_line(&e));
                                progress.println(false, &line);
                            }
                            failures
                                .lock()
                                .unwrap_or_else(std::sync::PoisonError::into_inner)
                                .push(e);
                        }
                    }
                }
            });
        }
    });
    progress.bar.finish_and_clear();
    let mut failures = failures
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if jobs.len() == 1 {
        // a single replay fails as one line from the binary's edge
        if let Some(e) = failures.pop() {
            return Err(e);
        }
        return Ok(ExitCode::SUCCESS);
    }
    if failures.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        bail!(
            "{} of {} captures failed (named above); the others were replayed",
            failures.len(),
            jobs.len()
        )
    }
}

/// The jobs in the order given: a second capture with the stem of an earlier one is
/// refused (their logs would share a directory).
fn plan(args: &ReplayArgs) -> Vec<Result<Job, String>> {
    if let [one] = args.captures.as_slice() {
        return vec![Ok(Job {
            capture: one.clone(),
            out: args.out.clone(),
        })];
    }
    let mut seen: BTreeMap<String, &Path> = BTreeMap::new();
    args.captures
        .iter()
        .map(|c| {
            let s = stem(c);
            if s.is_empty() {
                return Err(format!("capture {c:?} has no file name"));
            }
            if let Some(first) = seen.get(&s) {
                return Err(format!(
                    "capture {c:?}: its logs would go to {:?} like those of {first:?}",
                    args.out.join(&s)
                ));
            }
            seen.insert(s.clone(), c);
            Ok(Job {
                capture: c.clone(),
                out: args.out.join(s),
            })
        })
        .collect()
}

/// Replays one capture into its directory; returns its summary line.
fn replay_one(
    job: &Job,
    args: &ReplayArgs,
    profile: &Profile,
    source: &ProfileSource,
    progress: &Progress,
) -> anyhow::Result<String> {
    let started = SystemTime::now();
    let clock = Instant::now();
    let reader = CaptureReader::open_hashed(&job.capture)?;
    let created = !job.out.exists();
    std::fs::create_dir_all(&job.out).with_context(|| format!("output directory {:?}", job.out))?;
    let result = replay_into(job, reader, args, profile, source, progress, started, clock);
    if result.is_err() && created {
        // a directory of a capture that failed would read as a run of it
        let _ = std::fs::remove_dir_all(&job.out);
    }
    result
}

/// [`replay_one`] once the capture is open and its directory made.
#[allow(clippy::too_many_arguments)] // the pieces of one job, passed on once
fn replay_into(
    job: &Job,
    reader: CaptureReader,
    args: &ReplayArgs,
    profile: &Profile,
    source: &ProfileSource,
    progress: &Progress,
    started: SystemTime,
    clock: Instant,
) -> anyhow::Result<String> {
    let read = reader.bytes_read();
    let file_bytes = reader.file_bytes();
    let mut session = Session::new(profile.clone(), None, Some(&job.out), false)?;
    // the same chain with the chosen pose solver (nothing was processed yet)
    *session.analyzer_mut() = crate::pipeline::analyzer_with(profile.clone(), args.method.method());
    let mut counts = FrameCounts::default();
    let mut write_error = None;
    let mut shown = 0u64;
    let report = reader.for_each(|raw| {
        if write_error.is_some() {
            return;
        }
        let result = session.packet(&raw, |record, _| {
            counts.total += 1;
            match record.status() {
                FrameStatus::Ok => counts.ok += 1,
                FrameStatus::NoPose => counts.no_pose += 1,
                FrameStatus::BadFrame => counts.bad_frame += 1,
            }
            let now = read.load(Ordering::Relaxed);
            progress.frame(now.saturating_sub(shown));
            shown = now;
        });
        if let Err(e) = result {
            write_error = Some(e);
        }
    });
    progress.capture_done(file_bytes.saturating_sub(shown));
    let report = report?;
    if let Some(e) = write_error {
        return Err(e.into());
    }
    if report.file_bytes > 0 && report.parse.total_packets() == 0 {
        bail!(
            "capture {:?}: no packet in its {} bytes, not a capture",
            job.capture,
            report.file_bytes
        );
    }
    let (analyzer, _) = session.finish()?;
    let damage = Damage::new(&report, analyzer.link.force_blocks_rejected);
    let info = RunInfo {
        capture: job.capture.display().to_string(),
        capture_sha256: report.sha256.clone().unwrap_or_default(),
        capture_bytes: report.file_bytes,
        capture_compressed: report.compressed,
        receiver: analyzer.info.clone(),
        started_utc: crate::calibrate::provenance::rfc3339_utc(started),
        elapsed_s: clock.elapsed().as_secs_f64(),
        frames: counts,
        damage,
        ..RunInfo::new("replay", &args.profile, profile, source, args.method.name())
    };
    crate::report::rig::write(&job.out, profile.platform.seated_height_mm)?;
    info.write(&job.out)?;
    Ok(summary_line(&job.capture, &job.out, &info))
}

/// The one line a replayed capture gets on stdout.
fn summary_line(capture: &Path, out: &Path, info: &RunInfo) -> String {
    use std::fmt::Write as _;
    let d = &info.damage;
    let f = &info.frames;
    let mut damage = format!(
        "{} damage events ({} bad crc, {} bad flags, {} too long, {} unknown type, {} short payload, {} truncated), {} garbage bytes",
        d.events,
        d.bad_crc,
        d.bad_flags,
        d.too_long,
        d.unknown_type,
        d.short_payload,
        d.truncated,
        d.garbage_bytes
    );
    if let Some(z) = &d.compressed_stream_cut {
        let _ = write!(damage, ", compressed stream cut short ({z})");
    }
    format!(
        "replayed {capture:?}: {} frames (ok {}, no_pose {}, bad_frame {}), {} force blocks rejected, {damage}; wrote {out:?}",
        f.total, f.ok, f.no_pose, f.bad_frame, d.force_blocks_rejected,
    )
}

#[cfg(test)]
mod tests {
    use super::stem;
    use std::path::Path;

    #[test]
    fn the_stem_drops_the_capture_extensions() {
        assert_eq!(stem(Path::new("runs/knee-3.kcap.zst")), "knee-3");
        assert_eq!(stem(Path::new("a.KCAP")), "a");
        assert_eq!(stem(Path::new("dump.bin")), "dump.bin");
        assert_eq!(stem(Path::new(".kcap")), ".kcap");
    }
}
