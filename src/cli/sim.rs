//! `kneebench sim`: the simulated spacer, receiver and platform, written to a capture
//! or served live on a pseudo-terminal or a serial port.
//!
//! Live, the simulator is paced by the wall clock and answers START_STREAM,
//! STOP_STREAM and GET_INFO as the receiver firmware does; ANNOTATION and HOST_TIME
//! packets are host packets, which a receiver never sends, so they are only written
//! live when `--live-annotations` asks for them (a bench whose platform reports over
//! the same link).

use std::io::{Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};

use crate::capture::{CaptureWriter, Compression};
use crate::profile::Profile;
use crate::sim::damage::Damage;
use crate::sim::platform::{Fit, Plan, parse_loads};
use crate::sim::{Emitted, Preset, SimConfig, Simulator};

/// The platform plans on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlanKind {
    /// the profile's sweep grid (see --every, --max-settings)
    Grid,
    /// flexion 0→110→0° at 30°/s in free motion, well fitted
    KineticGood,
    /// flexion 0→110→0°, ill fitted: rocking, sliding, lift-off (Figure 18b)
    KineticBad,
    /// the settings given with --settings
    List,
}

/// Options of `kneebench sim`.
// command-line switches are bools by nature
#[allow(clippy::struct_excessive_bools)]
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Device profile, by name or path.
    #[arg(long, default_value = "reference", env = "KNEEBENCH_PROFILE")]
    pub profile: String,
    /// Image and radio preset: clean, bench or harsh.
    #[arg(long, default_value = "bench", env = "KNEEBENCH_SIM_PRESET")]
    pub preset: String,
    /// Image width and height, px: 240 or 480.
    #[arg(long, default_value_t = 240, env = "KNEEBENCH_SIM_RESOLUTION")]
    pub resolution: u32,
    /// Device frames per second (up to 8 at 240², 3 at 480²).
    #[arg(long, env = "KNEEBENCH_SIM_FPS")]
    pub fps: Option<f64>,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 1, env = "KNEEBENCH_SIM_SEED")]
    pub seed: u64,
    /// What the test platform does.
    #[arg(long, value_enum, default_value = "grid", env = "KNEEBENCH_SIM_PLAN")]
    pub plan: PlanKind,
    /// Settings for `--plan list`: "pitch,yaw,tx;pitch,yaw,tx;…" (°, °, mm).
    #[arg(long, env = "KNEEBENCH_SIM_SETTINGS")]
    pub settings: Option<String>,
    /// With `--plan grid`: take every Nth setting of the grid.
    #[arg(long, default_value_t = 1, env = "KNEEBENCH_SIM_EVERY")]
    pub every: usize,
    /// Stop after this many settings.
    #[arg(long, env = "KNEEBENCH_SIM_MAX_SETTINGS")]
    pub max_settings: Option<usize>,
    /// Frames held at each setting.
    #[arg(long, default_value_t = 3, env = "KNEEBENCH_SIM_FRAMES_PER_SETTING")]
    pub frames_per_setting: u32,
    /// Compartment loads, N: "medial,lateral", or a schedule "m,l;m,l;…" cycled over
    /// the settings.
    #[arg(long, default_value = "40,35", env = "KNEEBENCH_SIM_LOADS")]
    pub loads: String,
    /// Force noise σ, N (default: the preset's).
    #[arg(long, env = "KNEEBENCH_SIM_FORCE_NOISE")]
    pub force_noise: Option<f64>,
    /// Image: sensor read noise σ, in 8-bit levels (default: the preset's).
    #[arg(long, env = "KNEEBENCH_SIM_NOISE")]
    pub noise: Option<f32>,
    /// Image: defocus blur σ, px at 240² (default: the preset's).
    #[arg(long, env = "KNEEBENCH_SIM_DEFOCUS")]
    pub defocus: Option<f32>,
    /// Image: vignetting, the brightness lost at the image circle's edge, 0–1.
    #[arg(long, env = "KNEEBENCH_SIM_VIGNETTING")]
    pub vignetting: Option<f32>,
    /// Image: strength of the specular highlight on the metal, 0–2.
    #[arg(long, env = "KNEEBENCH_SIM_HIGHLIGHT")]
    pub highlight: Option<f32>,
    /// Image: LED exposure, 0.05–2.
    #[arg(long, env = "KNEEBENCH_SIM_EXPOSURE")]
    pub exposure: Option<f32>,
    /// Radio: mean RSSI, dBm (lower loses more rows; default: the preset's).
    #[arg(long, env = "KNEEBENCH_SIM_RSSI", allow_negative_numbers = true)]
    pub rssi: Option<f64>,
    /// Older receiver firmware: frames from power-up without START_STREAM.
    #[arg(long, env = "KNEEBENCH_SIM_OLD_FIRMWARE")]
    pub old_firmware: bool,
    /// Damage: probability per packet of garbage bytes before it.
    #[arg(long, default_value_t = 0.0, env = "KNEEBENCH_SIM_GARBAGE")]
    pub garbage: f64,
    /// Damage: probability per packet of a flipped byte (bad CRC).
    #[arg(long, default_value_t = 0.0, env = "KNEEBENCH_SIM_BAD_CRC")]
    pub bad_crc: f64,
    /// Damage: end the capture in the middle of a packet.
    #[arg(long, env = "KNEEBENCH_SIM_TRUNCATE")]
    pub truncate: bool,
    /// The rig's true seat off the nominal one its settings stand for:
    /// "roll,ty,tz" (°, mm, mm)
    #[arg(long, env = "KNEEBENCH_SIM_RIG_OFFSET", value_parser = parse_rig_offset, allow_hyphen_values = true)]
    pub rig_offset: Option<[f64; 3]>,
    /// The zero offsets of the platform's pitch, yaw and translation scales: the
    /// true setting minus the scale's reading, "pitch,yaw,tx" (°, °, mm).
    #[arg(long, env = "KNEEBENCH_SIM_SCALE_OFFSET", value_parser = parse_scale_offset, allow_hyphen_values = true)]
    pub scale_offset: Option<[f64; 3]>,
    /// The platform's load cells in the load path, with this σ, N: the settings
    /// carry what each compartment bears at the setting's pose (without: the loads
    /// applied).
    #[arg(long, env = "KNEEBENCH_SIM_LOAD_CELL_NOISE")]
    pub load_cell_noise: Option<f64>,
    /// A wiring fault: two force channels' sensors swapped, "A,B" (0–5)
    #[arg(long, env = "KNEEBENCH_SIM_SWAP_WIRES", value_parser = parse_swap_wires)]
    pub swap_wires: Option<(usize, usize)>,
    /// Write a capture here (`.zst`: zstd-compressed) instead of serving live.
    #[arg(long, env = "KNEEBENCH_SIM_OUT")]
    pub out: Option<PathBuf>,
    /// Serve live on a new pseudo-terminal (its path is printed).
    #[arg(long, conflicts_with_all = ["out", "port"])]
    pub pty: bool,
    /// Serve live on this serial port.
    #[arg(long, conflicts_with = "out", env = "KNEEBENCH_SIM_PORT")]
    pub port: Option<String>,
    /// Live: send ANNOTATION and HOST_TIME packets too.
    #[arg(long)]
    pub live_annotations: bool,
    /// Live: simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Live: stop after this many wall-clock seconds (default: run until killed).
    #[arg(long)]
    pub duration_s: Option<f64>,
}

fn config(args: &SimArgs, profile: &Profile, live: bool) -> Result<SimConfig> {
    let preset: Preset = args.preset.parse()?;
    let plan = match args.plan {
        PlanKind::Grid => {
            if args.every == 0 {
                bail!("--every 0: needs 1 or more");
            }
            let grid: Vec<_> = profile
                .sweep_grid()
                .into_iter()
                .step_by(args.every)
                .collect();
            Plan::settings(&grid)
        }
        PlanKind::KineticGood => Plan::Kinetic(Fit::Good),
        PlanKind::KineticBad => Plan::Kinetic(Fit::Bad),
        PlanKind::List => {
            let text = args
                .settings
                .as_deref()
                .context("--plan list needs --settings \"pitch,yaw,tx;…\"")?;
            Plan::parse_list(text)?
        }
    };
    let plan = match (plan, args.max_settings) {
        (Plan::Settings(mut v), Some(n)) => {
            v.truncate(n);
            Plan::Settings(v)
        }
        (p, _) => p,
    };
    let mut appearance = preset.appearance();
    let ranged = |what: &str, v: Option<f32>, lo: f32, hi: f32| -> Result<Option<f32>> {
        match v {
            Some(x) if !(x.is_finite() && (lo..=hi).contains(&x)) => {
                bail!("--{what} '{x}': needs {lo} to {hi}")
            }
            v => Ok(v),
        }
    };
    if let Some(n) = ranged("noise", args.noise, 0.0, 64.0)? {
        appearance.noise_sigma = n / 255.0;
    }
    if let Some(d) = ranged("defocus", args.defocus, 0.0, 10.0)? {
        appearance.defocus_px = d;
    }
    if let Some(v) = ranged("vignetting", args.vignetting, 0.0, 1.0)? {
        appearance.vignetting = v;
    }
    if let Some(h) = ranged("highlight", args.highlight, 0.0, 2.0)? {
        appearance.highlight = h;
    }
    if let Some(e) = ranged("exposure", args.exposure, 0.05, 2.0)? {
        appearance.exposure = e;
    }
    let mut radio = preset.radio();
    if let Some(r) = args.rssi {
        if !(r.is_finite() && (-120.0..=0.0).contains(&r)) {
            bail!("--rssi '{r}': needs -120 to 0 dBm");
        }
        radio.rssi_dbm = r;
        radio.lossy = true;
    }
    let fps = args
        .fps
        .unwrap_or(if args.resolution == 480 { 3.0 } else { 8.0 });
    Ok(SimConfig {
        preset,
        resolution: args.resolution,
        fps,
        seed: args.seed,
        plan,
        frames_per_setting: args.frames_per_setting,
        loads: parse_loads(&args.loads)?,
        force_noise_n: args.force_noise,
        appearance: Some(appearance),
        radio: Some(radio),
        old_firmware: args.old_firmware,
        auto_start: !live,
        repeat: live,
        damage: Damage {
            garbage_rate: args.garbage,
            bad_crc_rate: args.bad_crc,
            truncate: args.truncate,
        },
        rig_offset: args.rig_offset.unwrap_or_default(),
        scale_offset: args.scale_offset.unwrap_or_default(),
        load_cell_noise_n: args.load_cell_noise,
        swap_wires: args.swap_wires,
    })
}

/// `--swap-wires A,B`: two different force channels, 0–5.
pub fn parse_swap_wires(text: &str) -> std::result::Result<(usize, usize), String> {
    let v: Vec<usize> = text
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<usize>()
                .map_err(|_| format!("{:?} is not a channel number", t.trim()))
        })
        .collect::<std::result::Result<_, _>>()?;
    match v[..] {
        [a, b] if a < 6 && b < 6 && a != b => Ok((a, b)),
        _ => Err(format!(
            "{text:?}: expected two different channels A,B of 0–5"
        )),
    }
}

/// `--rig-offset roll,ty,tz`: degrees and mm, each within what a rig can be off.
pub fn parse_rig_offset(text: &str) -> std::result::Result<[f64; 3], String> {
    parse_three(text, "roll,ty,tz (°, mm, mm)", [10.0, 5.0, 5.0])
}

/// `--scale-offset pitch,yaw,tx`: the zero offsets of the platform's scales,
/// degrees, degrees and mm.
pub fn parse_scale_offset(text: &str) -> std::result::Result<[f64; 3], String> {
    parse_three(text, "pitch,yaw,tx (°, °, mm)", [5.0, 5.0, 5.0])
}

/// Three comma-separated numbers, each within `±limit`.
fn parse_three(text: &str, form: &str, limit: [f64; 3]) -> std::result::Result<[f64; 3], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| format!("{:?} is not a number", t.trim()))
        })
        .collect::<std::result::Result<_, _>>()?;
    let [a, b, c] = v[..] else {
        return Err(format!("{text:?}: expected {form}"));
    };
    if !(a.abs() <= limit[0] && b.abs() <= limit[1] && c.abs() <= limit[2]) {
        return Err(format!(
            "{text:?}: a rig is off by at most {}, {}, {} in {form}",
            limit[0], limit[1], limit[2]
        ));
    }
    Ok([a, b, c])
}

/// Runs `kneebench sim`.
pub fn run(args: &SimArgs) -> Result<std::process::ExitCode> {
    let profile = Profile::find(&args.profile)?;
    if let Some(path) = &args.out {
        let mut sim = Simulator::new(&profile, &config(args, &profile, false)?)?;
        let mut writer = CaptureWriter::create(path, Compression::for_path(path), false)?;
        let mut failure = None;
        sim.run(|e| {
            if failure.is_some() {
                return;
            }
            let r = match e {
                Emitted::Annotation(a) => {
                    writer.annotate(&a);
                    Ok(())
                }
                Emitted::HostTime(t) => {
                    writer.host_time(t);
                    Ok(())
                }
                Emitted::Receiver(b) => writer.received(&b),
            };
            if let Err(e) = r {
                failure = Some(e);
            }
        });
        if let Some(e) = failure {
            return Err(e.into());
        }
        let written = writer.finish()?;
        let s = sim.stats();
        eprintln!(
            "kneebench sim: wrote {} ({written} bytes): {} frames sent of {}, {} STATUS, {} rows lost",
            path.display(),
            s.frames_sent,
            s.device_frames,
            s.status_sent,
            s.lost_rows
        );
        return Ok(std::process::ExitCode::SUCCESS);
    }
    if !(args.speed.is_finite() && args.speed > 0.0 && args.speed <= 1000.0) {
        bail!(
            "--speed '{}': needs a number above 0 and at most 1000",
            args.speed
        );
    }
    let sim = Simulator::new(&profile, &config(args, &profile, true)?)?;
    if args.pty {
        serve_pty(sim, args)
    } else if let Some(port) = &args.port {
        let link = serialport::new(port, 115_200)
            .timeout(Duration::from_millis(10))
            .open()
            .with_context(|| format!("cannot open serial port {port:?}"))?;
        serve(sim, link, args, None)
    } else {
        bail!("say where to: --out FILE, --pty or --port PATH");
    }
}

#[cfg(unix)]
fn serve_pty(sim: Simulator, args: &SimArgs) -> Result<std::process::ExitCode> {
    let (master, slave) = serialport::TTYPort::pair().context("cannot open a pseudo-terminal")?;
    let name = serialport::SerialPort::name(&slave).unwrap_or_else(|| "<unnamed pty>".into());
    println!("{name}");
    std::io::stdout().flush().ok();
    // the slave stays open here so the master never reads EIO while no host is
    // connected
    serve(sim, Box::new(master), args, Some(Box::new(slave)))
}

#[cfg(not(unix))]
fn serve_pty(_sim: Simulator, _args: &SimArgs) -> Result<std::process::ExitCode> {
    bail!(
        "--pty needs a Unix pseudo-terminal; on this system use --port with a virtual COM port pair"
    )
}

/// The live loop: paced by the wall clock, reading host commands between events.
fn serve(
    mut sim: Simulator,
    mut link: Box<dyn serialport::SerialPort>,
    args: &SimArgs,
    _keep_open: Option<Box<dyn serialport::SerialPort>>,
) -> Result<std::process::ExitCode> {
    let start = Instant::now();
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let mut stalled = false;
    loop {
        let elapsed = start.elapsed();
        if args.duration_s.is_some_and(|d| elapsed.as_secs_f64() >= d) {
            return Ok(std::process::ExitCode::SUCCESS);
        }
        let sim_now_us = (elapsed.as_secs_f64() * args.speed * 1e6) as u64;
        // Host commands are read before anything else, so they act at once even
        // while the simulation is catching up with the wall clock.
        let due = sim.next_event_us() <= sim_now_us;
        let waiting = link.bytes_to_read().unwrap_or(0) > 0;
        if waiting || !due {
            let wait_us = if due || waiting {
                1_000
            } else {
                ((sim.next_event_us() - sim_now_us) as f64 / args.speed) as u64
            };
            link.set_timeout(Duration::from_micros(wait_us.clamp(1_000, 20_000)))?;
            match link.read(&mut buf) {
                Ok(n) if n > 0 => sim.host_bytes(&buf[..n], &mut out),
                Ok(_) => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                    ) => {}
                Err(e) => return Err(e).context("reading host commands"),
            }
        }
        if due {
            sim.step(&mut out);
        }
        for e in out.drain(..) {
            let bytes = match e {
                Emitted::Receiver(b) => b,
                Emitted::Annotation(a) if args.live_annotations => a.to_packet(),
                Emitted::HostTime(t) if args.live_annotations => host_time_packet(t),
                _ => continue,
            };
            // A host that reads gets every packet whole (a frame is 115 kB, far more
            // than a pty's buffer, so a write waits for the reader). A host that stops
            // reading stalls the link: then, as a receiver's USB buffer overflows,
            // packets are dropped (or cut) after a short wait, until one goes through.
            link.set_timeout(if stalled {
                Duration::from_millis(10)
            } else {
                Duration::from_secs(1)
            })?;
            match link.write_all(&bytes) {
                Ok(()) => stalled = false,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                    ) =>
                {
                    stalled = true;
                }
                Err(e) => return Err(e).context("writing to the host"),
            }
        }
    }
}

fn host_time_packet(t: u64) -> Vec<u8> {
    let mut b = Vec::new();
    crate::protocol::packet::encode_host_time(t, &mut b);
    b
}

/// Bytes of an annotation packet.
trait ToPacket {
    fn to_packet(&self) -> Vec<u8>;
}

impl ToPacket for crate::protocol::Annotation {
    fn to_packet(&self) -> Vec<u8> {
        let mut b = Vec::new();
        self.encode(&mut b).expect("annotations are small");
        b
    }
}
