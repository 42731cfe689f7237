//! `kneebench accuracy --out DIR`: the pose accuracy table, in the format of the paper's
//! Table 2 (maximum and mean absolute error, mean error, σ) plus n, RMS and the worst
//! signed error, for the paper's analytic P4P alone and for the refined pose, on the
//! simulated reference sweep at each resolution.
//!
//! Each (resolution, method) is one ordinary simulated sweep (`kneebench sweep
//! --simulate --method M --resolution R`) into `DIR/R-M/` with its frames.csv,
//! by_setting.csv and summary.csv; the simulator is deterministic, so every method sees
//! the same frames and the same detections, and only the pose differs. The table is
//! made from those summaries (which are computed from frames.csv) and written to
//! `DIR/accuracy.md` (also printed) and `DIR/accuracy.csv` (full precision: the
//! summary.csv rows with the resolution and method in front). Running the same command
//! again resumes the sweeps.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::Args;

use super::link_args::LinkArgs;
use super::sweep::{PoseMethod, SweepArgs, Switch, sweep};
use crate::analysis::{Quantity, SweepSummary};
use crate::report::summary_rows;

/// Arguments of `accuracy`.
#[derive(Debug, Args)]
pub struct AccuracyArgs {
    /// Output directory: a sweep per resolution and method in DIR/RES-METHOD/, the table
    /// in DIR/accuracy.md and DIR/accuracy.csv; an existing one is resumed.
    #[arg(long, env = "KNEEBENCH_OUT")]
    pub out: PathBuf,
    /// Frames taken per setting after settling.
    #[arg(long, short = 'k', default_value_t = 4)]
    pub frames_per_setting: u32,
    /// Simulator resolutions, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [240, 480])]
    pub resolution: Vec<u32>,
    /// Pose solvers, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [PoseMethod::PaperP4p, PoseMethod::Refined])]
    pub method: Vec<PoseMethod>,
    /// Plan file (CSV or TOML); the profile's grid (the reference sweep) when absent.
    #[arg(long)]
    pub plan: Option<PathBuf>,
    /// Device profile (a path, or a name under profiles/).
    #[arg(long, env = "KNEEBENCH_PROFILE", default_value = "reference")]
    pub profile: String,
    /// Simulator preset (`clean`, `bench`, `harsh`).
    #[arg(long, default_value = "bench")]
    pub preset: String,
    /// Simulator seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Sweeps run at the same time (each on one thread).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Also record each sweep's stream to DIR/RES-METHOD/capture.kcap, for
    /// `kneebench replay` to look at a frame again (about 460 KB a 480² frame).
    #[arg(long)]
    pub keep_capture: bool,
    /// Whether a setting's frames are posed under the bench platform's prior (its
    /// seat as measured); `off` gives every frame its free pose.
    #[arg(long, value_enum, default_value_t = Switch::On)]
    pub bench_prior: Switch,
    /// The simulated rig's true seat off the nominal one, "roll,ty,tz" (°, mm, mm).
    #[arg(long, value_parser = super::sim::parse_rig_offset, allow_hyphen_values = true)]
    pub rig_offset: Option<[f64; 3]>,
    /// The kinetic plans (well and ill fitted) instead of the sweep: every frame's
    /// six pose parameters against the simulator's truth (DIR/kinetic.md).
    #[arg(long)]
    pub kinetic: bool,
    /// With --kinetic: run each plan with this many seeds, from --seed on.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
}

/// The quantities of the paper's Table 2.
const TABLE_QUANTITIES: [Quantity; 3] = [Quantity::Pitch, Quantity::Yaw, Quantity::Tx];

/// Runs every sweep (or resumes it) and writes the table.
pub fn run(args: &AccuracyArgs) -> anyhow::Result<ExitCode> {
    if args.resolution.is_empty() || args.method.is_empty() {
        bail!("accuracy: give at least one --resolution and one --method");
    }
    if args.kinetic {
        return super::kinetic::run(args);
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("output directory {:?}", args.out))?;
    check_same_parameters(args)?;
    let todo: Vec<(u32, PoseMethod)> = args
        .resolution
        .iter()
        .flat_map(|&r| args.method.iter().map(move |&m| (r, m)))
        .collect();
    // a shared queue of the sweeps; each worker takes the next one
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: std::sync::Mutex<Vec<Option<anyhow::Result<SweepSummary>>>> =
        std::sync::Mutex::new(todo.iter().map(|_| None).collect());
    let work = || {
        loop {
            let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let Some(&(resolution, method)) = todo.get(i) else {
                break;
            };
            let result = one_sweep(args, resolution, method);
            if let Ok(mut r) = results.lock() {
                r[i] = Some(result);
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 1..args.jobs.clamp(1, todo.len()) {
            s.spawn(work);
        }
        work();
    });
    let mut runs: Vec<(u32, PoseMethod, SweepSummary)> = Vec::new();
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("accuracy: a sweep thread panicked"))?;
    for ((resolution, method), result) in todo.into_iter().zip(results) {
        let summary = result
            .ok_or_else(|| {
                anyhow::anyhow!("accuracy: sweep {resolution}-{} did not run", method.name())
            })?
            .with_context(|| format!("sweep {resolution}² {}", method.name()))?;
        runs.push((resolution, method, summary));
    }
    let table = markdown(args, &runs);
    let md = args.out.join("accuracy.md");
    std::fs::write(&md, &table).with_context(|| format!("writing {md:?}"))?;
    write_csv(&args.out.join("accuracy.csv"), &runs)?;
    print!("{table}");
    Ok(ExitCode::SUCCESS)
}

/// One simulated sweep into `DIR/RES-METHOD/`.
fn one_sweep(
    args: &AccuracyArgs,
    resolution: u32,
    method: PoseMethod,
) -> anyhow::Result<SweepSummary> {
    let out = run_dir(&args.out, resolution, method);
    let sweep_args = SweepArgs {
        simulate: true,
        plan: args.plan.clone(),
        frames_per_setting: args.frames_per_setting,
        capture: args.keep_capture.then(|| out.join("capture.kcap")),
        out,
        profile: args.profile.clone(),
        preset: args.preset.clone(),
        resolution,
        seed: args.seed,
        method,
        platform: "manual".to_owned(),
        bench_prior: args.bench_prior,
        rig_offset: args.rig_offset,
        scale_offset: None,
        swap_wires: None,
        link: LinkArgs {
            port: None,
            usb: None,
        },
    };
    let (summary, line) = sweep(&sweep_args)?;
    eprintln!("{line}");
    Ok(summary)
}

/// `DIR/240-paper-p4p` and so on.
#[must_use]
pub fn run_dir(out: &Path, resolution: u32, method: PoseMethod) -> PathBuf {
    out.join(format!("{resolution}-{}", method.name()))
}

/// A resumed directory must have been made with the same frames per setting, plan,
/// preset, seed and profile, or its sweeps would mix two experiments.
fn check_same_parameters(args: &AccuracyArgs) -> anyhow::Result<()> {
    let path = args.out.join("accuracy-parameters.txt");
    let want = format!(
        "k={} plan={} profile={} preset={} seed={} bench-prior={:?} rig-offset={:?}\n",
        args.frames_per_setting,
        args.plan
            .as_ref()
            .map_or_else(|| "grid".to_owned(), |p| format!("{p:?}")),
        args.profile,
        args.preset,
        args.seed,
        args.bench_prior,
        args.rig_offset.unwrap_or_default(),
    );
    match std::fs::read_to_string(&path) {
        Ok(have) if have != want => bail!(
            "accuracy: {:?} holds sweeps made with {:?}, not {:?}: choose another --out",
            args.out,
            have.trim(),
            want.trim()
        ),
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::write(&path, want).with_context(|| format!("writing {path:?}"))
        }
        Err(e) => Err(e).with_context(|| format!("reading {path:?}")),
    }
}

fn markdown(args: &AccuracyArgs, runs: &[(u32, PoseMethod, SweepSummary)]) -> String {
    let mut t = String::new();
    let plan = args.plan.as_ref().map_or_else(
        || "the reference sweep".to_owned(),
        |p| format!("plan {p:?}"),
    );
    let _ = writeln!(
        t,
        "Pose errors (estimate − setting) on {plan}, simulated, preset `{}`, seed {}, K = {} frames per setting; \
         statistics over the frames under settings that have a pose (`kneebench accuracy`).\n",
        args.preset, args.seed, args.frames_per_setting
    );
    t.push_str(
        "| resolution | method | quantity | n | max abs | mean abs | mean | σ | RMS | worst |\n",
    );
    t.push_str("| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n");
    for (resolution, method, summary) in runs {
        for q in TABLE_QUANTITIES {
            let unit = if q.unit() == "deg" { "°" } else { " mm" };
            let _ = write!(t, "| {resolution}² | {} | {} | ", method.name(), q.name());
            match summary.get(q).summary() {
                Some(s) => {
                    let f = |v: f64| format!("{v:.3}{unit}");
                    let _ = writeln!(
                        t,
                        "{} | {} | {} | {} | {} | {} | {} |",
                        s.n,
                        f(s.max_abs),
                        f(s.mean_abs),
                        f(s.mean),
                        s.std.map_or_else(|| "–".to_owned(), f),
                        f(s.rms),
                        f(s.worst)
                    );
                }
                None => t.push_str("0 | – | – | – | – | – | – |\n"),
            }
        }
    }
    t.push_str("\n| resolution | method | frames under settings | with a pose | no pose |\n");
    t.push_str("| --- | --- | ---: | ---: | ---: |\n");
    for (resolution, method, summary) in runs {
        let _ = writeln!(
            t,
            "| {resolution}² | {} | {} | {} | {} |",
            method.name(),
            summary.frames_under_settings,
            summary.frames_under_settings - summary.no_pose,
            summary.no_pose
        );
    }
    t.push_str(
        "\nCalibration of the reported σ: RMS over the frames of (error / reported σ); \
         1 is calibrated.\n\n| resolution | method | pitch | yaw | tx |\n| --- | --- | ---: | ---: | ---: |\n",
    );
    for (resolution, method, summary) in runs {
        let _ = write!(t, "| {resolution}² | {} |", method.name());
        for q in TABLE_QUANTITIES {
            let _ = write!(
                t,
                " {} |",
                summary
                    .sigma_calibration(q)
                    .map_or_else(|| "–".to_owned(), |v| format!("{v:.2}"))
            );
        }
        t.push('\n');
    }
    t
}

/// `resolution,method` and then the columns of summary.csv, one block per run.
fn write_csv(path: &Path, runs: &[(u32, PoseMethod, SweepSummary)]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("writing {path:?}"))?;
    for (k, (resolution, method, summary)) in runs.iter().enumerate() {
        for (i, row) in summary_rows(summary).into_iter().enumerate() {
            if i == 0 && k > 0 {
                continue; // one header
            }
            let head = if i == 0 {
                ["resolution".to_owned(), "method".to_owned()]
            } else {
                [resolution.to_string(), method.name().to_owned()]
            };
            w.write_record(head.iter().chain(&row))
                .with_context(|| format!("writing {path:?}"))?;
        }
    }
    w.flush().with_context(|| format!("writing {path:?}"))?;
    Ok(())
}
