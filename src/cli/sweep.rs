//! `kneebench sweep`: the bench sweep, end to end.
//!
//! `--simulate` runs the plan against the built-in simulator (spacer, receiver and
//! test platform) unattended, as fast as the machine allows; otherwise the console
//! streams from a receiver while a platform driver (`--platform manual` for the
//! engineer at the bench, `--platform stage:PORT` for a motorised stage) sets each
//! setting and reads its scales. Either way every setting gets a `moving` annotation
//! while the platform moves and a `setting` one with the values read, and K frames are
//! taken under it. Logs go to `--out DIR` (frames.csv, by_setting.csv, summary.csv),
//! flushed row by row; running the same command again resumes where it stopped. At
//! the end the rig is registered over frames.csv (rig.csv, registered.csv) and the
//! run's provenance written (run.json).

use std::collections::HashSet;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};

use super::link_args::{Choice, LinkArgs};
use crate::analysis::SweepSummary;
use crate::capture::Compression;
use crate::live::{Live, LiveOptions};
use crate::profile::Profile;
use crate::protocol::Annotation;
use crate::report::run::{Damage, RunInfo, sha256_file};
use crate::report::{resume, write_summary};
use crate::session::Session;
use crate::sim::force::Loads;
use crate::sim::{Emitted, Preset, SimConfig};
use crate::sweep::sim_platform::SimPlatform;
use crate::sweep::stage::{ManualPlatform, PlatformDriver, Reading, StagePlatform};
use crate::sweep::{SweepPlan, finished_labels};

/// The pose solver of a headless run (`--method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum PoseMethod {
    /// the paper's analytic P4P on the biggest rectangle alone (its instant pose)
    PaperP4p,
    /// Levenberg-Marquardt over every identified point (what the console shows)
    #[default]
    Refined,
}

impl PoseMethod {
    /// The core's method.
    #[must_use]
    pub fn method(self) -> crate::pose::Method {
        match self {
            Self::PaperP4p => crate::pose::Method::PaperP4p,
            Self::Refined => crate::pose::Method::Refined,
        }
    }

    /// The word on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::PaperP4p => "paper-p4p",
            Self::Refined => "refined",
        }
    }
}

/// On or off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Switch {
    /// on
    On,
    /// off
    Off,
}

/// Arguments of `sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Run against the built-in simulator (device, receiver and platform).
    #[arg(long)]
    pub simulate: bool,
    /// Plan file (CSV or TOML); the profile's grid when absent.
    #[arg(long)]
    pub plan: Option<PathBuf>,
    /// Frames taken per setting after settling.
    #[arg(long, short = 'k', default_value_t = 4)]
    pub frames_per_setting: u32,
    /// Output directory for the logs; an existing one is resumed.
    #[arg(long, env = "KNEEBENCH_OUT")]
    pub out: PathBuf,
    /// Also record the stream to this capture (appended on resume).
    #[arg(long)]
    pub capture: Option<PathBuf>,
    /// Device profile (a path, or a name under profiles/).
    #[arg(long, env = "KNEEBENCH_PROFILE", default_value = "reference")]
    pub profile: String,
    /// Simulator preset (`clean`, `bench`, `harsh`).
    #[arg(long, default_value = "bench")]
    pub preset: String,
    /// Simulator resolution (240 or 480).
    #[arg(long, default_value_t = 240)]
    pub resolution: u32,
    /// Simulator seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Pose solver (with --simulate; a receiver's sweep always refines).
    #[arg(long, value_enum, default_value_t = PoseMethod::Refined)]
    pub method: PoseMethod,
    /// Platform driver with a real receiver: `manual` or `stage:PORT`.
    #[arg(long, default_value = "manual")]
    pub platform: String,
    /// Whether a setting's frames are posed under the bench platform's prior (its
    /// seat as measured); `off` gives every frame its free pose.
    #[arg(long, value_enum, default_value_t = Switch::On)]
    pub bench_prior: Switch,
    /// With --simulate: the rig's true seat off the nominal one, "roll,ty,tz"
    /// (°, mm, mm).
    #[arg(long, value_parser = super::sim::parse_rig_offset, allow_hyphen_values = true)]
    pub rig_offset: Option<[f64; 3]>,
    /// With --simulate: the zero offsets of the rig's pitch, yaw and translation
    /// scales, "pitch,yaw,tx" (°, °, mm): the true setting minus the scale's reading.
    #[arg(long, value_parser = super::sim::parse_scale_offset, allow_hyphen_values = true)]
    pub scale_offset: Option<[f64; 3]>,
    /// With --simulate: two force channels' sensors wired the wrong way round, "A,B"
    #[arg(long, value_parser = super::sim::parse_swap_wires)]
    pub swap_wires: Option<(usize, usize)>,
    /// The receiver, without --simulate.
    #[command(flatten)]
    pub link: LinkArgs,
}

/// Runs the sweep.
pub fn run(args: &SweepArgs) -> anyhow::Result<ExitCode> {
    let (_, line) = sweep(args)?;
    println!("{line}");
    Ok(ExitCode::SUCCESS)
}

/// Runs the sweep (or resumes it) and writes `summary.csv`: the summary, computed from
/// `frames.csv`, and the one line `run` prints.
pub fn sweep(args: &SweepArgs) -> anyhow::Result<(SweepSummary, String)> {
    let (profile, source) = Profile::find_with_source(&args.profile)?;
    let started = std::time::SystemTime::now();
    let plan = match &args.plan {
        Some(p) => SweepPlan::load(p)?,
        None => SweepPlan::grid(&profile),
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("output directory {:?}", args.out))?;
    let by_setting = args.out.join("by_setting.csv");
    resume::drop_torn_tail(&by_setting)?;
    let done = finished_labels(&by_setting)?;
    let frames_csv = args.out.join("frames.csv");
    let kept = resume::truncate_frames(&frames_csv, &done)?;
    let resuming = frames_csv.exists() || by_setting.exists();
    let start = Instant::now();
    let ran = if args.simulate {
        simulate(args, &profile, &plan, &done, resuming)?
    } else if args.method != PoseMethod::Refined {
        bail!(
            "--method {} needs --simulate: a receiver's sweep runs the console's refined pose (replay its capture with --method instead)",
            args.method.name()
        );
    } else {
        live(args, &profile, &plan, &done, resuming)?
    };
    let summary = resume::summary_from_frames(&frames_csv, profile.platform.seated_height_mm)?;
    write_summary(&args.out.join("summary.csv"), &summary)?;
    crate::report::rig::write(&args.out, profile.platform.seated_height_mm)?;
    run_info(args, &profile, &source, &ran, started, start)?.write(&args.out)?;
    let taken = ran.frames;
    let pitch = summary.get(crate::analysis::Quantity::Pitch).summary();
    let line = format!(
        "sweep {:?}: {} settings ({} done before, {} frames kept), {} frames now, {} without pose, max |pitch error| {}, in {:.1} s",
        args.out,
        plan.settings.len(),
        done.len(),
        kept,
        taken,
        summary.no_pose,
        pitch.map_or_else(|| "-".to_owned(), |p| format!("{:.3}°", p.max_abs)),
        start.elapsed().as_secs_f64()
    );
    Ok((summary, line))
}

/// What a sweep's stream told besides its logs.
struct Ran {
    /// frames taken now
    frames: u64,
    /// the receiver's identity, from its INFO
    receiver: Option<crate::protocol::Info>,
    /// the stream's damage
    damage: Damage,
}

/// The sweep's `run.json`: its provenance (the capture it recorded, if any, hashed
/// as it lies on disk) and the counts of its `frames.csv`.
fn run_info(
    args: &SweepArgs,
    profile: &Profile,
    source: &crate::profile::ProfileSource,
    ran: &Ran,
    started: std::time::SystemTime,
    clock: Instant,
) -> anyhow::Result<RunInfo> {
    let mut info = RunInfo::new("sweep", &args.profile, profile, source, args.method.name());
    if let Some(c) = &args.capture {
        info.capture = c.display().to_string();
        info.capture_sha256 = sha256_file(c)?;
        info.capture_bytes = std::fs::metadata(c)
            .with_context(|| format!("capture {c:?}"))?
            .len();
        info.capture_compressed = matches!(Compression::for_path(c), Compression::Zstd(_));
    }
    let mut options = vec![
        (
            "bench_prior",
            format!("{:?}", args.bench_prior).to_lowercase(),
        ),
        ("frames_per_setting", args.frames_per_setting.to_string()),
        ("simulate", args.simulate.to_string()),
    ];
    if args.simulate {
        let three = |v: Option<[f64; 3]>| {
            let v = v.unwrap_or_default();
            format!("{},{},{}", v[0], v[1], v[2])
        };
        options.extend([
            ("preset", args.preset.clone()),
            ("resolution", args.resolution.to_string()),
            ("seed", args.seed.to_string()),
            ("rig_offset", three(args.rig_offset)),
            ("scale_offset", three(args.scale_offset)),
        ]);
    }
    info.options
        .extend(options.into_iter().map(|(k, v)| (k.to_owned(), v)));
    info.receiver.clone_from(&ran.receiver);
    info.damage = ran.damage.clone();
    info.frames = resume::frame_counts(&args.out.join("frames.csv"))?;
    info.started_utc = crate::calibrate::provenance::rfc3339_utc(started);
    info.elapsed_s = clock.elapsed().as_secs_f64();
    Ok(info)
}

/// The simulated platform's loads, cycled over the settings: each compartment
/// between 20 and 45 N (within what one sensor can carry alone), so the force
/// agreement spans a range and its slope is determined.
const BENCH_LOADS: [(f64, f64); 5] = [
    (35.0, 30.0),
    (45.0, 20.0),
    (20.0, 40.0),
    (30.0, 45.0),
    (25.0, 25.0),
];
/// σ of the simulated platform's load cells (in the load path), N.
const LOAD_CELL_NOISE_N: f64 = 0.1;

fn progress_bar(len: usize, done: usize) -> Option<indicatif::ProgressBar> {
    std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(len as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} settings {msg} ({eta})")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_position(done as u64);
        bar
    })
}

/// The simulated sweep, driving the simulator's platform through [`PlatformDriver`].
fn simulate(
    args: &SweepArgs,
    profile: &Profile,
    plan: &SweepPlan,
    done: &HashSet<String>,
    resuming: bool,
) -> anyhow::Result<Ran> {
    let preset: Preset = args.preset.parse().map_err(anyhow::Error::msg)?;
    let list: Vec<(f64, f64, f64)> = plan
        .settings
        .iter()
        .map(|s| (s.pitch_deg, s.yaw_deg, s.tx_mm))
        .collect();
    let config = SimConfig {
        preset,
        resolution: args.resolution,
        fps: if args.resolution >= 480 { 3.0 } else { 8.0 },
        seed: args.seed,
        plan: crate::sim::platform::Plan::settings(&list),
        frames_per_setting: args.frames_per_setting,
        rig_offset: args.rig_offset.unwrap_or_default(),
        scale_offset: args.scale_offset.unwrap_or_default(),
        loads: BENCH_LOADS
            .iter()
            .map(|&(medial_n, lateral_n)| Loads {
                medial_n,
                lateral_n,
            })
            .collect(),
        load_cell_noise_n: Some(LOAD_CELL_NOISE_N),
        swap_wires: args.swap_wires,
        ..SimConfig::default()
    };
    let mut platform = SimPlatform::new(profile, &config)?;
    let record = args
        .capture
        .as_ref()
        .map(|p| (p.as_path(), Compression::for_path(p)));
    let mut session = Session::new(profile.clone(), record, Some(&args.out), resuming)?;
    // the same chain with the chosen pose solver (nothing was processed yet)
    let mut stage = crate::pipeline::VisionPose::new(args.method.method());
    if args.bench_prior == Switch::Off {
        stage = stage.without_bench_prior();
    }
    // the seat as the frames logged before measured it
    stage.seed_seat(resume::seat_samples(&args.out.join("frames.csv"))?);
    stage.seed_last_pose(resume::last_pose(&args.out.join("frames.csv"))?);
    *session.analyzer_mut() = crate::pipeline::analyzer_of(profile.clone(), stage);
    session
        .analyzer_mut()
        .continue_settings_from(done.len() as u64);
    let bar = progress_bar(plan.settings.len(), done.len());
    // The simulation always runs from the start of the plan, so every setting's frames
    // are the same whether the sweep ran straight through or was resumed; a finished
    // setting's stretch (its move and its frames) is run but not processed.
    let mut frames = 0u64;
    let mut host_time = None;
    let mut feed = |events: &mut dyn Iterator<Item = Emitted>,
                    processing: bool,
                    session: &mut Session|
     -> anyhow::Result<()> {
        for e in events {
            match e {
                Emitted::HostTime(t) => host_time = Some(t),
                Emitted::Annotation(a) if processing => session.annotate(a),
                Emitted::Annotation(_) => {}
                Emitted::Receiver(bytes) => {
                    let t = host_time.take();
                    if processing {
                        session.bytes(&bytes, t, |_, _| frames += 1)?;
                    }
                }
            }
        }
        Ok(())
    };
    for (i, planned) in plan.settings.iter().enumerate() {
        let processing = !done.contains(&sim_label(planned));
        if let Reading::Abort = platform.set(planned)? {
            break;
        }
        platform.hold();
        feed(&mut platform.drain(), processing, &mut session)?;
        if let Some(bar) = &bar {
            bar.set_position((i + 1) as u64);
        }
    }
    platform.finish();
    feed(&mut platform.drain(), true, &mut session)?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    let (analyzer, _) = session.finish()?;
    Ok(Ran {
        frames,
        receiver: analyzer.info.clone(),
        damage: Damage::of_stream(&analyzer.link.parse, analyzer.link.force_blocks_rejected),
    })
}

/// The label the simulated platform gives a setting.
fn sim_label(s: &crate::sweep::PlannedSetting) -> String {
    crate::sim::platform::setting_label(&crate::sim::platform::SettingSpec {
        pitch_deg: s.pitch_deg,
        yaw_deg: s.yaw_deg,
        tx_mm: s.tx_mm,
        loads: None,
    })
}

/// The sweep with a real receiver and a platform driver.
fn live(
    args: &SweepArgs,
    profile: &Profile,
    plan: &SweepPlan,
    done: &HashSet<String>,
    resuming: bool,
) -> anyhow::Result<Ran> {
    let connector = match args.link.choose()? {
        Choice::Connector(c) => c,
        Choice::None => bail!("no receiver found: give --port or --usb, or --simulate"),
        Choice::Several(list) => bail!(
            "several receivers ({}): choose one with --port or --usb",
            list.join(", ")
        ),
    };
    let mut driver: Box<dyn PlatformDriver> = match args.platform.split_once(':') {
        None if args.platform == "manual" => Box::new(ManualPlatform::new(
            std::io::stdin().lock(),
            std::io::stderr(),
        )),
        Some(("stage", port)) => {
            let p = serialport::new(port, 115_200)
                .timeout(Duration::from_millis(100))
                .open()
                .with_context(|| format!("stage port {port:?}"))?;
            Box::new(StagePlatform::new(p))
        }
        _ => bail!(
            "platform {:?}: expected manual or stage:PORT",
            args.platform
        ),
    };
    let mut options = LiveOptions::new(profile.clone());
    options.log_dir = Some(args.out.clone());
    options.append = resuming;
    options.seat = resume::seat_samples(&args.out.join("frames.csv"))?;
    options.last_pose = resume::last_pose(&args.out.join("frames.csv"))?;
    options.record = args
        .capture
        .as_ref()
        .map(|p| (p.clone(), Compression::for_path(p)));
    let live = Live::start(connector, options)?;
    let mut taken = 0;
    for planned in plan.remaining(done) {
        live.annotate(Annotation::Moving {
            label: Some("platform moving".into()),
        });
        let reading = driver.set(&planned)?;
        let values = match reading {
            Reading::Values(v) => v,
            Reading::Skip => continue,
            Reading::Abort => break,
        };
        let before = live.snapshot().summary.frames_under_settings;
        let mut setting = values.to_setting();
        setting.label = Some(planned.label());
        live.annotate(Annotation::Setting(setting));
        let deadline = Instant::now() + Duration::from_secs(60);
        while live.snapshot().summary.frames_under_settings
            < before + u64::from(args.frames_per_setting)
        {
            if Instant::now() > deadline {
                bail!(
                    "no frames from the receiver for 60 s at setting {:?}",
                    planned.label()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        taken += u64::from(args.frames_per_setting);
    }
    live.annotate(Annotation::Moving {
        label: Some("sweep finished".into()),
    });
    let last = live.stop()?;
    Ok(Ran {
        frames: taken,
        receiver: last.info.clone(),
        damage: Damage::of_stream(&last.link.parse, last.link.force_blocks_rejected),
    })
}
