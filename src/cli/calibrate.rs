//! `kneebench calibrate camera | force | views`: commissioning a new spacer.
//!
//! The work is in `crate::calibrate`; this layer reads the inputs (PNG files, captures,
//! a live link), prints the report, writes the chart and the profile, and says where
//! each input went wrong. Views or stretches that cannot be used are skipped with a
//! warning on stderr; only too few usable ones is an error.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use nalgebra::Vector2;

use super::link_args::{Choice, LinkArgs};
use crate::calibrate::corners::detect;
use crate::calibrate::force::{self as cforce, Collector};
use crate::calibrate::{self, Board, chart, provenance};
use crate::capture::{CaptureReader, CaptureWriter, Compression};
use crate::profile::{CameraModel, InputFile, Profile, Provenance};
use crate::protocol::frame::{FORCE_ROWS, FrameView};
use crate::protocol::{PacketType, StreamParser};
use crate::sim::Emitted;
use crate::sim::chessboard::{ChessboardLook, ChessboardRenderer, survey_views, test_camera};
use crate::vision::GrayImage;

/// `println!` that does not panic when stdout is a closed pipe (`… | head`): the
/// report is for reading, the profile is what matters, and it is written after.
macro_rules! say {
    ($($t:tt)*) => {{
        let _ = writeln!(std::io::stdout().lock(), $($t)*);
    }};
}

/// `kneebench calibrate` subcommands.
#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Camera intrinsics from chessboard views (PNG files or a capture's frames).
    Camera(CameraArgs),
    /// Force offsets and gains from known weights (a capture, the simulator, or guided
    /// over the live link).
    Force(ForceArgs),
    /// Render chessboard views through a known test camera into DIR (PNG), to try the
    /// camera calibration.
    Views(ViewsArgs),
}

/// The lens models on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelArg {
    /// OpenCV fisheye (the spacer's 140° lens)
    KannalaBrandt,
    /// OpenCV pinhole with radial and tangential distortion
    BrownConrady,
}

impl From<ModelArg> for CameraModel {
    fn from(m: ModelArg) -> Self {
        match m {
            ModelArg::KannalaBrandt => Self::KannalaBrandt,
            ModelArg::BrownConrady => Self::BrownConrady,
        }
    }
}

/// The profile a calibration starts from and the one it writes.
#[derive(Debug, Args)]
pub struct ProfileOut {
    /// Profile to start from (by name or path); its other sections are kept.
    #[arg(long, default_value = "reference", env = "KNEEBENCH_PROFILE")]
    pub profile: String,
    /// Where to write the calibrated profile (TOML).
    #[arg(long, env = "KNEEBENCH_OUT")]
    pub out: PathBuf,
    /// Name of the written profile (default: the starting profile's).
    #[arg(long, env = "KNEEBENCH_CALIBRATE_NAME")]
    pub name: Option<String>,
}

/// Options of `calibrate camera`.
#[derive(Debug, Args)]
pub struct CameraArgs {
    /// Directory of chessboard views (PNG, any bit depth; taken in name order).
    #[arg(
        long,
        env = "KNEEBENCH_CALIBRATE_IMAGES",
        required_unless_present = "capture",
        conflicts_with = "capture"
    )]
    pub images: Option<PathBuf>,
    /// A capture whose frames are chessboard views.
    #[arg(long, env = "KNEEBENCH_CALIBRATE_CAPTURE")]
    pub capture: Option<PathBuf>,
    /// With --capture: use every Nth frame.
    #[arg(long, default_value_t = 1, env = "KNEEBENCH_CALIBRATE_EVERY")]
    pub every: usize,
    /// Inner corners of the board, COLSxROWS (e.g. 9x6).
    #[arg(long, env = "KNEEBENCH_CALIBRATE_BOARD")]
    pub board: String,
    /// Side of a square, mm.
    #[arg(long, env = "KNEEBENCH_CALIBRATE_SQUARE_MM")]
    pub square_mm: f64,
    /// Lens model to fit.
    #[arg(long, value_enum, env = "KNEEBENCH_CALIBRATE_MODEL")]
    pub model: ModelArg,
    #[command(flatten)]
    pub target: ProfileOut,
    /// Per-view error bar chart (PNG); default: next to --out, `NAME-views.png`.
    #[arg(long, env = "KNEEBENCH_CALIBRATE_CHART")]
    pub chart: Option<PathBuf>,
}

/// Options of `calibrate force`.
#[derive(Debug, Args)]
pub struct ForceArgs {
    /// Headless: a capture whose `setting` annotations carry the known loads
    /// (`channel_n`, N per sensor; all zero = unloaded, for the tare).
    #[arg(long, env = "KNEEBENCH_CALIBRATE_CAPTURE", conflicts_with = "simulate")]
    pub capture: Option<PathBuf>,
    /// Run the weight sequence on a simulated, deliberately miscalibrated device.
    #[arg(long)]
    pub simulate: bool,
    /// With --simulate: seed of the device's miscalibration.
    #[arg(long, default_value_t = 9, env = "KNEEBENCH_CALIBRATE_MISCALIBRATION")]
    pub miscalibration_seed: u64,
    /// Guided (without --capture / --simulate): the receiver to read.
    #[command(flatten)]
    pub link: LinkArgs,
    /// Weights of the sequence, N (each sensor goes up through them and back down).
    #[arg(
        long,
        default_value = "10,20,30,45",
        env = "KNEEBENCH_CALIBRATE_WEIGHTS"
    )]
    pub weights: String,
    /// Samples taken per step (30 Hz), guided or simulated.
    #[arg(long, default_value_t = 45, env = "KNEEBENCH_CALIBRATE_SAMPLES")]
    pub samples: usize,
    /// Samples left out after each change of load (settling).
    #[arg(long, default_value_t = 6, env = "KNEEBENCH_CALIBRATE_SETTLE")]
    pub settle_samples: usize,
    /// Also write what was read (guided or simulated) to this capture.
    #[arg(long, env = "KNEEBENCH_CALIBRATE_RECORD")]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub target: ProfileOut,
}

/// Options of `calibrate views`.
#[derive(Debug, Args)]
pub struct ViewsArgs {
    /// Directory to write `view-NN.png` into (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Lens model of the test camera.
    #[arg(long, value_enum, default_value = "kannala-brandt")]
    pub model: ModelArg,
    /// 240 or 480.
    #[arg(long, default_value_t = 240)]
    pub resolution: u32,
    /// Inner corners of the board, COLSxROWS.
    #[arg(long, default_value = "7x5")]
    pub board: String,
    /// Side of a square, mm.
    #[arg(long, default_value_t = 5.0)]
    pub square_mm: f64,
    /// Number of views.
    #[arg(long, default_value_t = 10)]
    pub views: usize,
    /// Seed of the view poses and the noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Blur, vignetting and noise as on a bench (else clean renders).
    #[arg(long)]
    pub bench_look: bool,
}

/// Runs a `calibrate` subcommand.
pub fn run(cmd: &CalibrateCommand) -> Result<ExitCode> {
    match cmd {
        CalibrateCommand::Camera(a) => camera(a),
        CalibrateCommand::Force(a) => force(a),
        CalibrateCommand::Views(a) => views(a),
    }
}

fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

fn warn(message: &str) {
    eprintln!("kneebench: warning: {message}");
}

/// The provenance of a calibration of `section` made now by this command line.
fn made_now(
    section: String,
    input: Vec<InputFile>,
    residuals: std::collections::BTreeMap<String, f64>,
) -> Provenance {
    Provenance {
        section,
        made_utc: provenance::rfc3339_utc(SystemTime::now()),
        command: command_line(),
        input,
        residuals,
    }
}

/// Records `made` in the profile, names it `name` (if given) and writes it with a
/// header comment, after reading it back as any profile is read.
fn write_profile(
    mut profile: Profile,
    made: Provenance,
    name: Option<&str>,
    out: &Path,
    what: &str,
) -> Result<()> {
    provenance::record(&mut profile, made);
    if let Some(n) = name {
        n.clone_into(&mut profile.name);
    }
    let body = toml::to_string(&profile).context("profile does not serialise")?;
    let text = format!(
        "# kneebench device profile, {what} by `kneebench calibrate` ({}); see [[provenance]].\n{body}",
        provenance::rfc3339_utc(SystemTime::now())
    );
    // read back as any profile is read before it replaces anything on disk
    Profile::from_toml(&text, out)
        .with_context(|| format!("the profile for {out:?} does not read back"))?;
    std::fs::write(out, text).with_context(|| format!("profile {out:?}"))?;
    Ok(())
}

fn camera(args: &CameraArgs) -> Result<ExitCode> {
    let board = Board::parse(&args.board, args.square_mm)?;
    let mut profile = Profile::find(&args.target.profile)?;
    let mut names = Vec::new();
    let mut corners: Vec<Vec<Vector2<f64>>> = Vec::new();
    let mut inputs = Vec::new();
    let mut size: Option<(u32, u32)> = None;
    let mut skipped = 0usize;
    // a capture may hold many frames without a whole board: name the first few only
    let mut warned = 0usize;
    let warn_limit = if args.capture.is_some() {
        5
    } else {
        usize::MAX
    };
    let mut take = |name: String,
                    image: &GrayImage,
                    size: &mut Option<(u32, u32)>|
     -> Result<bool> {
        let (w, h) = (image.width as u32, (image.height + image.origin_row) as u32);
        match size {
            None => *size = Some((w, h)),
            Some(s) if *s != (w, h) => bail!(
                "calibrate: {name} is {w}x{h}, the views before it {}x{}: one resolution per calibration",
                s.0,
                s.1
            ),
            Some(_) => {}
        }
        match detect(image, &board, &name) {
            Ok(c) => {
                names.push(name);
                corners.push(c);
                Ok(true)
            }
            Err(e) => {
                warned += 1;
                if warned <= warn_limit {
                    warn(&format!("{e}, view skipped"));
                }
                Ok(false)
            }
        }
    };
    if let Some(dir) = &args.images {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("calibrate: images {dir:?}"))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        files.sort();
        if files.is_empty() {
            bail!("calibrate: no PNG files in {dir:?}");
        }
        for f in &files {
            let img = image::open(f)
                .with_context(|| format!("calibrate: {f:?} is not a readable PNG"))?
                .to_luma8();
            let (w, h) = img.dimensions();
            let name = f.file_name().map_or_else(
                || f.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            let image = GrayImage::from_gray8(w as usize, h as usize, img.as_raw())
                .with_context(|| format!("calibrate: {f:?}"))?;
            if take(name, &image, &mut size)? {
                inputs
                    .push(provenance::input_file(f).with_context(|| format!("calibrate: {f:?}"))?);
            } else {
                skipped += 1;
            }
        }
    } else if let Some(cap) = &args.capture {
        let every = args.every.max(1);
        let mut frame_no = 0usize;
        let mut lossy = 0usize;
        let mut failure: Option<anyhow::Error> = None;
        CaptureReader::open(cap)?.for_each(|p| {
            if p.packet_type != PacketType::Frame || failure.is_some() {
                return;
            }
            let Ok(view) = FrameView::parse(p.payload) else {
                return;
            };
            let k = frame_no;
            frame_no += 1;
            if k % every != 0 {
                return;
            }
            if view.lost_rows() > 0 {
                lossy += 1;
                return;
            }
            let image = match GrayImage::from_frame(&view) {
                Ok(image) => image,
                Err(e) => {
                    failure = Some(anyhow::anyhow!(
                        "calibrate: frame {}: {e}",
                        view.header.frame_seq
                    ));
                    return;
                }
            };
            match take(
                format!("frame {}", view.header.frame_seq),
                &image,
                &mut size,
            ) {
                Ok(true) => {}
                Ok(false) => skipped += 1,
                Err(e) => failure = Some(e),
            }
        })?;
        if let Some(e) = failure {
            return Err(e);
        }
        if skipped > 5 {
            warn(&format!(
                "{} more frames without a whole board skipped",
                skipped - 5
            ));
        }
        if lossy > 0 {
            warn(&format!("{lossy} frames with radio-lost rows skipped"));
        }
        inputs.push(provenance::input_file(cap).with_context(|| format!("calibrate: {cap:?}"))?);
    }
    let (w, h) = size.context("calibrate: no views")?;
    let model: CameraModel = args.model.into();
    let solution = calibrate::calibrate_camera(model, w, h, &board, &corners)
        .with_context(|| format!("calibrate: {} views used, {skipped} skipped", corners.len()))?;
    let flagged = chart::flagged_views(&solution.view_rms_px);
    say!(
        "camera {w}x{h} {}: {} views ({skipped} skipped), {} corners each, RMS reprojection {:.4} px, {} LM iterations",
        match model {
            CameraModel::KannalaBrandt => "kannala-brandt",
            CameraModel::BrownConrady => "brown-conrady",
        },
        corners.len(),
        board.len(),
        solution.rms_px,
        solution.iterations
    );
    let c = &solution.camera;
    let values = {
        let mut v = vec![c.fx, c.fy, c.cx, c.cy];
        match c.distortion {
            crate::camera::Distortion::KannalaBrandt(k) => v.extend(k),
            crate::camera::Distortion::BrownConrady { k1, k2, p1, p2, k3 } => {
                v.extend([k1, k2, p1, p2, k3]);
            }
        }
        v
    };
    for ((name, sd), v) in solution.std_dev.iter().zip(&values) {
        say!("  {name:>3} = {v:>12.6} ± {sd:.6}");
    }
    for (k, (n, e)) in names.iter().zip(&solution.view_rms_px).enumerate() {
        let flag = if flagged.contains(&k) {
            "  <- more than 3x the median: retake or drop"
        } else {
            ""
        };
        say!("  view {k:>3} {n}: {e:.4} px{flag}");
    }
    let chart_path = args.chart.clone().unwrap_or_else(|| {
        let stem = args
            .target
            .out
            .file_stem()
            .map_or_else(|| "profile".into(), |s| s.to_string_lossy().into_owned());
        args.target.out.with_file_name(format!("{stem}-views.png"))
    });
    chart::view_errors_png(&names, &solution.view_rms_px, solution.rms_px, &chart_path)?;
    calibrate::apply_camera(&mut profile, c);
    let mut residuals = std::collections::BTreeMap::new();
    residuals.insert("rms-px".to_owned(), solution.rms_px);
    residuals.insert(
        "worst-view-rms-px".to_owned(),
        solution.view_rms_px.iter().copied().fold(0.0, f64::max),
    );
    residuals.insert("views".to_owned(), corners.len() as f64);
    residuals.insert("views-skipped".to_owned(), skipped as f64);
    for (name, sd) in &solution.std_dev {
        residuals.insert(format!("sd-{name}"), *sd);
    }
    let made = made_now(format!("camera {w}x{h}"), inputs, residuals);
    write_profile(
        profile,
        made,
        args.target.name.as_deref(),
        &args.target.out,
        "camera calibrated",
    )?;
    say!("wrote {:?} and {:?}", args.target.out, chart_path);
    Ok(ExitCode::SUCCESS)
}

fn parse_weights(text: &str) -> Result<Vec<f64>> {
    let w: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .ok()
        .filter(|w: &Vec<f64>| !w.is_empty() && w.iter().all(|x| x.is_finite() && *x > 0.0))
        .with_context(|| {
            format!(
                "calibrate: --weights {text:?} is not a list of positive newtons, e.g. 10,20,45"
            )
        })?;
    Ok(w)
}

fn force(args: &ForceArgs) -> Result<ExitCode> {
    let mut profile = Profile::find(&args.target.profile)?;
    let mut inputs = Vec::new();
    let mut collector = Collector::new(args.settle_samples);
    if let Some(cap) = &args.capture {
        let reader = CaptureReader::open(cap)?;
        reader.for_each(|p| collector.packet(&p))?;
        inputs.push(provenance::input_file(cap).with_context(|| format!("calibrate: {cap:?}"))?);
    } else if args.simulate {
        let weights = parse_weights(&args.weights)?;
        let session = crate::sim::weights::WeightSession {
            sequence: cforce::standard_sequence(&weights),
            seconds_per_step: (args.samples + args.settle_samples) as f64 / 30.0 + 0.5,
            seed: 1,
            miscalibration: Some(args.miscalibration_seed),
            noise_n: 0.05,
        };
        let mut writer = match &args.record {
            Some(p) => Some(CaptureWriter::create(p, Compression::for_path(p), false)?),
            None => None,
        };
        let mut parser = StreamParser::new();
        let mut failure = None;
        let truth = crate::sim::weights::run(&profile, &session, |e| {
            // what a capturing host would do: host packets at boundaries, then parse
            let mut bytes = Vec::new();
            match &e {
                Emitted::Annotation(a) => {
                    let _ = a.encode(&mut bytes);
                    if let Some(w) = &mut writer {
                        w.annotate(a);
                    }
                }
                Emitted::HostTime(t) => {
                    if let Some(w) = &mut writer {
                        w.host_time(*t);
                    }
                }
                Emitted::Receiver(b) => {
                    bytes.clone_from(b);
                    if let Some(w) = &mut writer
                        && let Err(err) = w.received(b)
                    {
                        failure = Some(err);
                    }
                }
            }
            parser.feed(&bytes, |p| collector.packet(&p));
        })?;
        if let Some(e) = failure {
            return Err(e.into());
        }
        if let Some(w) = writer {
            w.finish()?;
        }
        eprintln!(
            "simulated device: true offsets {:?}, gains {:?}",
            truth.offsets(),
            truth.gains().map(|g| format!("{g:.4e}"))
        );
        if let Some(p) = &args.record {
            inputs.push(provenance::input_file(p)?);
        }
    } else {
        guided(args, &mut collector, &mut inputs)?;
    }
    if collector.bad_blocks > 0 {
        warn(&format!(
            "{} frames with a damaged force block skipped",
            collector.bad_blocks
        ));
    }
    let stretches = collector.finish();
    let fit = cforce::fit(&stretches, profile.force.range_n)?;
    say!(
        "force: {} stretches, range {} N",
        stretches.len(),
        profile.force.range_n
    );
    say!("  ch      offset     gain N/code   noise N  linearity N (%FS)  hysteresis N (%FS)");
    for (c, f) in fit.channels.iter().enumerate() {
        let hyst = match (f.hysteresis_n, fit.hysteresis_percent(c)) {
            (Some(h), Some(p)) => format!("{h:.3} ({p:.2} %)"),
            _ => "n/a (no load visited both ways)".into(),
        };
        say!(
            "  {c}  {:>12.1}  {:.5e}  {:>8.3}  {:.3} ({:.2} %)  {hyst}",
            f.offset,
            f.gain_n_per_code,
            f.noise_n,
            f.linearity_n,
            fit.linearity_percent(c)
        );
    }
    calibrate::apply_force(&mut profile, &fit);
    let mut residuals = std::collections::BTreeMap::new();
    residuals.insert("stretches".to_owned(), stretches.len() as f64);
    for (c, f) in fit.channels.iter().enumerate() {
        residuals.insert(format!("ch{c}-linearity-n"), f.linearity_n);
        residuals.insert(format!("ch{c}-noise-n"), f.noise_n);
        if let Some(h) = f.hysteresis_n {
            residuals.insert(format!("ch{c}-hysteresis-n"), h);
        }
    }
    let made = made_now("force".into(), inputs, residuals);
    write_profile(
        profile,
        made,
        args.target.name.as_deref(),
        &args.target.out,
        "force calibrated",
    )?;
    say!("wrote {:?}", args.target.out);
    Ok(ExitCode::SUCCESS)
}

/// The engineer places each weight when asked; the link's force samples are read for
/// each step. Line-based: prompts on stderr, Enter on stdin.
fn guided(
    args: &ForceArgs,
    collector: &mut Collector,
    inputs: &mut Vec<crate::profile::InputFile>,
) -> Result<()> {
    let weights = parse_weights(&args.weights)?;
    let mut connector = match args.link.choose()? {
        Choice::Connector(c) => c,
        Choice::None => bail!(
            "calibrate force: no receiver found (give --capture, --simulate, --port or --usb)"
        ),
        Choice::Several(list) => bail!(
            "calibrate force: several receivers ({}): choose with --port or --usb",
            list.join(", ")
        ),
    };
    let mut link = connector.connect()?;
    let mut start = Vec::new();
    crate::protocol::packet::encode_command(PacketType::StartStream, &mut start);
    link.send(&start)?;
    let mut writer = match &args.record {
        Some(p) => Some(CaptureWriter::create(p, Compression::for_path(p), false)?),
        None => None,
    };
    let mut parser = StreamParser::new();
    let mut buf = vec![0u8; 64 * 1024];
    let stdin = std::io::stdin();
    for (k, loads) in cforce::standard_sequence(&weights).iter().enumerate() {
        let what = match loads.iter().position(|&f| f > 0.0) {
            None => "take every weight off".to_owned(),
            Some(c) => format!("place {} N on sensor {c}", loads[c]),
        };
        eprint!("step {k}: {what}, then press Enter ");
        std::io::stderr().flush()?;
        let mut line = String::new();
        if stdin.lock().read_line(&mut line)? == 0 {
            bail!("calibrate force: input ended at step {k}");
        }
        let annotation = crate::sim::weights::step_annotation(k, loads);
        if let Some(w) = &mut writer {
            w.annotate(&annotation);
        }
        let (label, channel_n) = match &annotation {
            crate::protocol::annotation::Annotation::Setting(s) => (s.label.clone(), s.channel_n),
            crate::protocol::annotation::Annotation::Moving { .. } => (None, None),
        };
        collector.known_loads(channel_n, label);
        let need = args.samples + args.settle_samples;
        let mut got = 0usize;
        let deadline = Instant::now() + Duration::from_secs_f64(need as f64 / 30.0 * 3.0 + 5.0);
        let mut last = None;
        while got < need {
            if Instant::now() > deadline {
                bail!(
                    "calibrate force: step {k}: {got} of {need} force samples within the time allowed (is the spacer streaming?)"
                );
            }
            let n = link.read(&mut buf)?;
            if let Some(w) = &mut writer {
                w.received(&buf[..n])?;
            }
            parser.feed(&buf[..n], |p| {
                if p.packet_type == PacketType::Frame
                    && let Ok(v) = FrameView::parse(p.payload)
                {
                    let row_bytes = v.width() * 2;
                    if let Ok(b) = crate::protocol::force::ForceBlock::decode(
                        &v.pixels[..FORCE_ROWS * row_bytes],
                        row_bytes,
                        |r| v.row_valid(r),
                    ) {
                        for s in b.samples {
                            if last != Some(s.sample_seq) {
                                got += 1;
                                last = Some(s.sample_seq);
                            }
                            collector.sample(s.sample_seq, s.codes);
                        }
                    }
                }
            });
        }
        eprintln!("{got} samples");
    }
    collector.known_loads(None, None);
    let mut stop = Vec::new();
    crate::protocol::packet::encode_command(PacketType::StopStream, &mut stop);
    let _ = link.send(&stop);
    if let Some(w) = writer {
        w.finish()?;
        if let Some(p) = &args.record {
            inputs.push(provenance::input_file(p)?);
        }
    }
    Ok(())
}

fn views(args: &ViewsArgs) -> Result<ExitCode> {
    let board = Board::parse(&args.board, args.square_mm)?;
    if args.resolution != 240 && args.resolution != 480 {
        bail!(
            "calibrate views: --resolution '{}' must be 240 or 480",
            args.resolution
        );
    }
    let camera = test_camera(args.model == ModelArg::KannalaBrandt, args.resolution);
    let poses = survey_views(&camera, &board, args.views, args.seed);
    if poses.len() < args.views {
        warn(&format!(
            "only {} of {} views fit the {} board in the image",
            poses.len(),
            args.views,
            args.board
        ));
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("calibrate views: {:?}", args.out))?;
    let renderer = ChessboardRenderer::new(&camera, 5);
    let mut look = if args.bench_look {
        ChessboardLook::bench()
    } else {
        ChessboardLook::clean()
    };
    for (k, pose) in poses.iter().enumerate() {
        look.seed = args.seed.wrapping_mul(1000).wrapping_add(k as u64);
        let pixels = renderer.render(&board, pose, &look);
        let path = args.out.join(format!("view-{k:02}.png"));
        image::GrayImage::from_raw(camera.width, camera.height, pixels)
            .context("image size")?
            .save(&path)
            .with_context(|| format!("calibrate views: {path:?}"))?;
    }
    let truth = args.out.join("camera.txt");
    std::fs::write(&truth, format!("{camera:?}\n"))
        .with_context(|| format!("calibrate views: {truth:?}"))?;
    say!(
        "wrote {} views to {:?}; the true camera is in {truth:?}",
        poses.len(),
        args.out
    );
    Ok(ExitCode::SUCCESS)
}
