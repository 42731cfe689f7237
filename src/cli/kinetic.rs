//! `kneebench accuracy --kinetic --out DIR`: the tracker in free motion. The
//! simulator's kinetic plans (well and ill fitted: flexion 0° → 110° → 0° with
//! rocking, sliding and lift-off, `crate::sim::platform::KineticMotion`) run
//! through the console's chain (the same [`Session`] as `kneebench replay`), and
//! every frame's six pose parameters are compared with the simulator's truth.
//!
//! The statistics are over the frames that show at least two pairs whole
//! (`reference-device.md` §3, [`crate::sim::truth`]), with no bench prior (no
//! setting is in force during the motion). A pose whose pitch is off by more than
//! half a pair spacing is a *wrong pair*. Per run `DIR/kinetic-RES-METHOD-FIT.csv`
//! holds every frame (truth, estimate, whole pairs); `DIR/kinetic.md` the table
//! (also printed) and `DIR/kinetic.csv` the numbers at full precision.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, bail};

use super::accuracy::AccuracyArgs;
use super::sweep::PoseMethod;
use crate::analysis::{FrameRecord, PoseOutcome};
use crate::geometry::Pose;
use crate::profile::Profile;
use crate::session::Session;
use crate::sim::platform::{Fit, Plan};
use crate::sim::{Emitted, Preset, SimConfig, Simulator};
use crate::stats::ErrorStats;

/// The six pose quantities, in `frames.csv`'s order and units.
const QUANTITIES: [(&str, &str); 6] = [
    ("pitch", "°"),
    ("yaw", "°"),
    ("roll", "°"),
    ("tx", "mm"),
    ("ty", "mm"),
    ("tz", "mm"),
];

/// A pose whose pitch is this far off took the wrong pair (half a spacing).
const WRONG_PAIR_DEG: f64 = 15.0;

/// One kinetic run's outcome.
#[derive(Debug, Clone)]
pub struct KineticRun {
    /// 240 or 480
    pub resolution: u32,
    /// the pose solver
    pub method: PoseMethod,
    /// well or ill fitted
    pub fit: Fit,
    /// frames of the kinetic motion
    pub frames: usize,
    /// of those, the frames showing two pairs or more whole
    pub viewable: usize,
    /// of those, the frames with a pose
    pub posed: usize,
    /// poses a pair off
    pub wrong_pairs: usize,
    /// per quantity, the errors of the viewable frames' poses (wrong pairs left out)
    pub errors: [ErrorStats; 6],
    /// per quantity, RMS of error / reported σ
    pub sigma_ratio: [f64; 6],
    /// per quantity, the sum of (error / σ)², over `ratios` frames
    ratio_sums: [f64; 6],
    ratios: usize,
}

/// What one kinetic run is of.
#[derive(Debug, Clone, Copy)]
struct Case {
    preset: Preset,
    resolution: u32,
    method: PoseMethod,
    fit: Fit,
}

fn fit_name(fit: Fit) -> &'static str {
    match fit {
        Fit::Good => "good",
        Fit::Bad => "bad",
    }
}

/// The six pose parameters of a pose, degrees and mm.
fn params(p: &Pose) -> [f64; 6] {
    let e = p.euler();
    let t = p.translation;
    [e.pitch, e.yaw, e.roll, t.x, t.y, t.z]
}

/// Runs one kinetic plan through the chain, once per seed, and compares with the
/// truth.
pub fn kinetic_run(
    profile: &Profile,
    preset: Preset,
    resolution: u32,
    method: PoseMethod,
    fit: Fit,
    seeds: &[u64],
    rows: Option<&Path>,
) -> anyhow::Result<KineticRun> {
    let mut run = KineticRun {
        resolution,
        method,
        fit,
        frames: 0,
        viewable: 0,
        posed: 0,
        wrong_pairs: 0,
        errors: Default::default(),
        sigma_ratio: [0.0; 6],
        ratio_sums: [0.0; 6],
        ratios: 0,
    };
    let case = Case {
        preset,
        resolution,
        method,
        fit,
    };
    let mut csv = match rows {
        Some(p) => Some(csv::Writer::from_path(p).with_context(|| format!("writing {p:?}"))?),
        None => None,
    };
    if let Some(w) = csv.as_mut() {
        let mut head = vec![
            "seed".to_owned(),
            "frame_seq".to_owned(),
            "whole_pairs".to_owned(),
            "status".to_owned(),
        ];
        for (q, _) in QUANTITIES {
            head.push(format!("true_{q}"));
            head.push(format!("est_{q}"));
        }
        w.write_record(&head)?;
    }
    for &seed in seeds {
        one_seed(profile, case, seed, &mut csv, &mut run)?;
    }
    if let Some(w) = csv.as_mut() {
        w.flush()?;
    }
    if run.ratios > 0 {
        let n = run.ratios as f64;
        run.sigma_ratio = run.ratio_sums.map(|s| (s / n).sqrt());
    }
    Ok(run)
}

/// One seed of [`kinetic_run`], added to `run`.
fn one_seed(
    profile: &Profile,
    case: Case,
    seed: u64,
    csv: &mut Option<csv::Writer<std::fs::File>>,
    run: &mut KineticRun,
) -> anyhow::Result<()> {
    let Case {
        preset,
        resolution,
        method,
        fit,
    } = case;
    let camera = profile
        .camera(resolution, resolution)
        .with_context(|| format!("profile {:?} has no camera for {resolution}²", profile.name))?;
    let config = SimConfig {
        preset,
        resolution,
        fps: if resolution >= 480 { 3.0 } else { 8.0 },
        seed,
        plan: Plan::Kinetic(fit),
        frames_per_setting: 2,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(profile, &config)?;
    let mut session = Session::new(profile.clone(), None, None, false)?;
    *session.analyzer_mut() = crate::pipeline::analyzer_with(profile.clone(), method.method());
    let mut truth: HashMap<u32, (Pose, bool)> = HashMap::new();
    let mut records: Vec<FrameRecord> = Vec::new();
    let mut out = Vec::new();
    let mut host_time = None;
    while !sim.finished() {
        sim.step(&mut out);
        if let Some(f) = sim.last_frame() {
            let kinetic = matches!(f.annotation, crate::protocol::Annotation::Moving { .. });
            truth.entry(f.frame_seq).or_insert((f.pose, kinetic));
        }
        for e in out.drain(..) {
            match e {
                Emitted::HostTime(t) => host_time = Some(t),
                Emitted::Annotation(a) => session.annotate(a),
                Emitted::Receiver(bytes) => {
                    session.bytes(&bytes, host_time.take(), |r, _| records.push(r.clone()))?;
                }
            }
        }
    }
    session.finish()?;
    for r in &records {
        let Some(&(pose, kinetic)) = truth.get(&r.header.frame_seq) else {
            continue;
        };
        if !kinetic {
            continue;
        }
        run.frames += 1;
        let whole = crate::sim::truth::ground_truth(profile, &camera, &pose).pairs_shown_whole;
        let viewable = whole.len() >= 2;
        let t = params(&pose);
        let est = match &r.outcome {
            PoseOutcome::Pose(p) => Some((p.components(), p.sigma)),
            _ => None,
        };
        if let Some(w) = csv.as_mut() {
            let mut row = vec![
                seed.to_string(),
                r.header.frame_seq.to_string(),
                whole
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join("-"),
                r.status().as_str().to_owned(),
            ];
            for k in 0..6 {
                row.push(crate::report::num(t[k]));
                row.push(
                    est.map(|(e, _)| crate::report::num(e[k]))
                        .unwrap_or_default(),
                );
            }
            w.write_record(&row)?;
        }
        if !viewable {
            continue;
        }
        run.viewable += 1;
        let Some((e, sigma)) = est else { continue };
        run.posed += 1;
        if (e[0] - t[0]).abs() > WRONG_PAIR_DEG {
            run.wrong_pairs += 1;
            continue;
        }
        for k in 0..6 {
            run.errors[k].push(e[k] - t[k]);
        }
        if let Some(s) = sigma {
            run.ratios += 1;
            for k in 0..6 {
                run.ratio_sums[k] += ((e[k] - t[k]) / s[k].max(1e-9)).powi(2);
            }
        }
    }
    Ok(())
}

/// Runs every resolution × method × fit and writes the table.
pub fn run(args: &AccuracyArgs) -> anyhow::Result<ExitCode> {
    let profile = Profile::find(&args.profile)?;
    let preset: Preset = args.preset.parse().map_err(anyhow::Error::msg)?;
    if args.plan.is_some() {
        bail!("accuracy --kinetic runs the kinetic plans: --plan is for the sweep");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("output directory {:?}", args.out))?;
    let todo: Vec<(u32, PoseMethod, Fit)> = args
        .resolution
        .iter()
        .flat_map(|&r| {
            args.method
                .iter()
                .flat_map(move |&m| [Fit::Good, Fit::Bad].map(|f| (r, m, f)))
        })
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: std::sync::Mutex<Vec<Option<anyhow::Result<KineticRun>>>> =
        std::sync::Mutex::new(todo.iter().map(|_| None).collect());
    let work = || {
        loop {
            let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let Some(&(resolution, method, fit)) = todo.get(i) else {
                break;
            };
            let rows = args.out.join(format!(
                "kinetic-{resolution}-{}-{}.csv",
                method.name(),
                fit_name(fit)
            ));
            let seeds: Vec<u64> = (args.seed..args.seed + args.seeds.max(1)).collect();
            let r = kinetic_run(
                &profile,
                preset,
                resolution,
                method,
                fit,
                &seeds,
                Some(&rows),
            );
            if let Ok(mut v) = results.lock() {
                v[i] = Some(r);
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 1..args.jobs.clamp(1, todo.len()) {
            s.spawn(work);
        }
        work();
    });
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("accuracy: a kinetic run's thread panicked"))?;
    let mut runs = Vec::new();
    for r in results {
        runs.push(r.ok_or_else(|| anyhow::anyhow!("accuracy: a kinetic run did not run"))??);
    }
    let table = markdown(args, &runs);
    let md = args.out.join("kinetic.md");
    std::fs::write(&md, &table).with_context(|| format!("writing {md:?}"))?;
    write_csv(&args.out.join("kinetic.csv"), &runs)?;
    print!("{table}");
    Ok(ExitCode::SUCCESS)
}

fn markdown(args: &AccuracyArgs, runs: &[KineticRun]) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "Pose errors (estimate − truth) in free motion: the simulator's kinetic plans (flexion 0° → 110° → 0° \
         with rocking, sliding and lift-off), preset `{}`, seeds {}, no bench prior; over the frames showing two \
         pairs or more whole (`kneebench accuracy --kinetic`).\n",
        args.preset,
        if args.seeds > 1 {
            format!("{} to {}", args.seed, args.seed + args.seeds - 1)
        } else {
            args.seed.to_string()
        }
    );
    t.push_str(
        "| resolution | method | fit | frames | ≥ 2 pairs whole | with a pose | wrong pair |",
    );
    for (q, u) in QUANTITIES {
        let _ = write!(t, " max \\|{q}\\| ({u}) |");
    }
    t.push_str("\n| --- | --- | --- | ---: | ---: | ---: | ---: |");
    t.push_str(&" ---: |".repeat(6));
    t.push('\n');
    for r in runs {
        let pct = if r.viewable > 0 {
            100.0 * r.posed as f64 / r.viewable as f64
        } else {
            0.0
        };
        let _ = write!(
            t,
            "| {}² | {} | {} | {} | {} | {} ({pct:.1} %) | {} |",
            r.resolution,
            r.method.name(),
            fit_name(r.fit),
            r.frames,
            r.viewable,
            r.posed,
            r.wrong_pairs
        );
        for e in &r.errors {
            let _ = write!(
                t,
                " {} |",
                e.summary()
                    .map_or_else(|| "–".to_owned(), |s| format!("{:.3}", s.max_abs))
            );
        }
        t.push('\n');
    }
    t.push_str("\nRMS error, and RMS of error / reported σ (1 is calibrated):\n\n| resolution | method | fit |");
    for (q, _) in QUANTITIES {
        let _ = write!(t, " {q} |");
    }
    t.push_str("\n| --- | --- | --- |");
    t.push_str(&" ---: |".repeat(6));
    t.push('\n');
    for r in runs {
        let _ = write!(
            t,
            "| {}² | {} | {} |",
            r.resolution,
            r.method.name(),
            fit_name(r.fit)
        );
        for (e, ratio) in r.errors.iter().zip(r.sigma_ratio) {
            let _ = write!(
                t,
                " {} |",
                e.summary()
                    .map_or_else(|| "–".to_owned(), |s| format!("{:.3} ({ratio:.2})", s.rms))
            );
        }
        t.push('\n');
    }
    t
}

fn write_csv(path: &Path, runs: &[KineticRun]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("writing {path:?}"))?;
    w.write_record([
        "resolution",
        "method",
        "fit",
        "quantity",
        "unit",
        "frames",
        "viewable",
        "posed",
        "wrong_pairs",
        "n",
        "max_abs",
        "mean",
        "rms",
        "sigma_ratio",
    ])?;
    for r in runs {
        for (k, (q, u)) in QUANTITIES.iter().enumerate() {
            let s = r.errors[k].summary();
            let f = |v: Option<f64>| v.map(crate::report::num).unwrap_or_default();
            w.write_record([
                r.resolution.to_string(),
                r.method.name().to_owned(),
                fit_name(r.fit).to_owned(),
                (*q).to_owned(),
                (*u).to_owned(),
                r.frames.to_string(),
                r.viewable.to_string(),
                r.posed.to_string(),
                r.wrong_pairs.to_string(),
                s.map_or(0, |s| s.n).to_string(),
                f(s.map(|s| s.max_abs)),
                f(s.map(|s| s.mean)),
                f(s.map(|s| s.rms)),
                crate::report::num(r.sigma_ratio[k]),
            ])?;
        }
    }
    w.flush()?;
    Ok(())
}
