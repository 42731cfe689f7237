//! The spacer, the receiver and the platform on one clock.
//!
//! Simulated time starts at the receiver's power-up (`receiver_time_us = 0`). The
//! device exposes a frame every `1/fps` seconds (from 50 ms on) and its ADC samples
//! the forces at 30 Hz; each frame's force block carries the samples taken since the
//! previous frame. The device clock runs from its own origin with a small drift
//! against the receiver's (20 ppm). STATUS goes out at every whole second of the
//! receiver's clock. A capturing host stamps HOST_TIME before each FRAME and STATUS
//! it receives ([`Emitted::HostTime`]: 2026-01-01T00:00:00Z plus receiver time, plus,
//! for a frame, the time its rows take on the radio, 80 % of the fastest frame
//! period at that resolution).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::appearance::{Appearance, Preset, Radio};
use super::damage::{Damage, Damager};
use super::force::{ForceModel, Loads};
use super::platform::{Plan, Platform, PlatformConfig};
use super::receiver::{Receiver, ReceiverConfig};
use super::render::Renderer;
use super::{Error, Result};
use crate::profile::Profile;
use crate::protocol::annotation::Annotation;
use crate::protocol::force::{ForceBlock, ForceSample, MAX_SAMPLES};
use crate::protocol::frame::FORCE_ROWS;
use crate::protocol::{PacketType, packet};

/// 2026-01-01T00:00:00Z, µs since the UNIX epoch.
pub const HOST_EPOCH_US: u64 = 1_767_225_600_000_000;
const FIRST_FRAME_US: u64 = 50_000;
const DEVICE_CLOCK_ORIGIN_US: u64 = 3_600_000_000;
const DEVICE_DRIFT_PPM: f64 = 20.0;

/// Everything a simulation run is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// image and radio preset
    pub preset: Preset,
    /// overrides the preset's appearance
    pub appearance: Option<Appearance>,
    /// overrides the preset's radio
    pub radio: Option<Radio>,
    /// 240 or 480
    pub resolution: u32,
    /// device frames per second
    pub fps: f64,
    /// seed of every random stream
    pub seed: u64,
    /// what the platform does
    pub plan: Plan,
    /// frames held per setting
    pub frames_per_setting: u32,
    /// loads, cycled over the settings
    pub loads: Vec<Loads>,
    /// force noise σ, N (else the preset's: 0, 0.05, 0.2)
    pub force_noise_n: Option<f64>,
    /// older receiver firmware: frames from power-up
    pub old_firmware: bool,
    /// act as a host that sends START_STREAM at power-up (a capture), else wait for
    /// commands from [`Simulator::host_bytes`]
    pub auto_start: bool,
    /// start the plan again when it ends (a live receiver), else finish
    pub repeat: bool,
    /// USB-side damage for test captures
    pub damage: Damage,
    /// the rig's true seat off the nominal: roll φ (degrees), `t_y`, `t_z` (mm)
    pub rig_offset: [f64; 3],
    /// the zero offsets of the platform's pitch, yaw (degrees) and `t_x` (mm) scales
    pub scale_offset: [f64; 3],
    /// the platform's load cells in the load path, with this σ, N
    /// ([`super::platform::PlatformConfig::load_cell_noise_n`]); `None`: the
    /// settings carry the loads applied
    pub load_cell_noise_n: Option<f64>,
    /// two force channels whose sensors' wires are swapped (a fault the
    /// force–vision cross-check must catch)
    pub swap_wires: Option<(usize, usize)>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            preset: Preset::Bench,
            appearance: None,
            radio: None,
            resolution: 240,
            fps: 8.0,
            seed: 1,
            plan: Plan::Settings(Vec::new()),
            frames_per_setting: 3,
            loads: vec![Loads {
                medial_n: 40.0,
                lateral_n: 35.0,
            }],
            force_noise_n: None,
            old_firmware: false,
            auto_start: true,
            repeat: false,
            damage: Damage::default(),
            rig_offset: [0.0; 3],
            scale_offset: [0.0; 3],
            load_cell_noise_n: None,
            swap_wires: None,
        }
    }
}

/// One thing the simulation produced, in stream order.
#[derive(Debug, Clone, PartialEq)]
pub enum Emitted {
    /// bytes the receiver sent (one whole packet, or damaged bytes)
    Receiver(Vec<u8>),
    /// ground truth a capturing host inserts before the next packet
    Annotation(Annotation),
    /// host clock a capturing host stamps before the next packet, µs since the epoch
    HostTime(u64),
}

/// The truth about the latest device frame, for accuracy tests that follow a run
/// step by step ([`Simulator::last_frame`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTruth {
    /// its `frame_seq`
    pub frame_seq: u32,
    /// its `device_time_us`
    pub device_time_us: u64,
    /// the true pose
    pub pose: crate::geometry::Pose,
    /// the loads on the compartments
    pub loads: Loads,
    /// the annotation it falls under
    pub annotation: Annotation,
    /// whether a FRAME packet went out for it
    pub forwarded: bool,
}

/// Counts of a run so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimStats {
    /// device frames exposed
    pub device_frames: u64,
    /// FRAME packets sent
    pub frames_sent: u64,
    /// STATUS packets sent
    pub status_sent: u64,
    /// rows lost in sent frames
    pub lost_rows: u64,
    /// force samples taken
    pub force_samples: u64,
}

/// The whole simulation.
#[derive(Debug)]
pub struct Simulator {
    renderer: Renderer,
    force: ForceModel,
    platform: Platform,
    receiver: Receiver,
    damager: Damager,
    width: u16,
    fps: f64,
    repeat: bool,
    frame_index: u64,
    status_index: u64,
    sample_index: u64,
    now_us: u64,
    last_segment: Option<(u64, usize)>,
    render_rng: ChaCha8Rng,
    force_rng: ChaCha8Rng,
    pixels: Vec<u8>,
    last_frame_packet: Vec<u8>,
    finished: bool,
    stats: SimStats,
    /// packets of the start-up (INFO answering the host's START_STREAM)
    startup: Vec<Vec<u8>>,
    last_frame: Option<FrameTruth>,
    /// weights placed on the sensors one by one (force calibration), instead of the
    /// platform's compartment loads
    weights: Option<[f64; 6]>,
}

impl Simulator {
    /// Sets up a run; errors name the bad setting.
    pub fn new(profile: &Profile, config: &SimConfig) -> Result<Self> {
        let (min, max) = match config.resolution {
            240 => (2.0, 8.0),
            480 => (2.0, 3.0),
            r => return Err(Error::Resolution(r)),
        };
        if !(config.fps.is_finite() && (min..=max).contains(&config.fps)) {
            return Err(Error::FrameRate {
                fps: config.fps,
                width: config.resolution,
                min,
                max,
            });
        }
        let camera = profile
            .camera(config.resolution, config.resolution)
            .ok_or_else(|| Error::NoCalibration {
                profile: profile.name.clone(),
                width: config.resolution,
                height: config.resolution,
            })?;
        for (what, v) in [
            ("garbage rate", config.damage.garbage_rate),
            ("bad-crc rate", config.damage.bad_crc_rate),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::OutOfRange {
                    what,
                    value: v,
                    allowed: "0 to 1",
                });
            }
        }
        let noise = config.force_noise_n.unwrap_or(match config.preset {
            Preset::Clean => 0.0,
            Preset::Bench => 0.05,
            Preset::Harsh => 0.2,
        });
        if !(noise.is_finite() && (0.0..=10.0).contains(&noise)) {
            return Err(Error::OutOfRange {
                what: "force noise",
                value: noise,
                allowed: "0 to 10 N",
            });
        }
        let appearance = config
            .appearance
            .unwrap_or_else(|| config.preset.appearance());
        let radio = config.radio.unwrap_or_else(|| config.preset.radio());
        let platform = Platform::new(
            profile,
            &config.plan,
            &PlatformConfig {
                frames_per_setting: config.frames_per_setting,
                fps: config.fps,
                loads: config.loads.clone(),
                seed: config.seed,
                rig_offset: config.rig_offset,
                scale_offset: config.scale_offset,
                load_cell_noise_n: config.load_cell_noise_n,
                ..PlatformConfig::default()
            },
        )?;
        let stream = |k: u64| {
            let mut r = ChaCha8Rng::seed_from_u64(config.seed);
            r.set_stream(k);
            r
        };
        let mut receiver = Receiver::new(
            ReceiverConfig::simulated(config.old_firmware),
            radio,
            config.seed,
        );
        let mut pending = Vec::new();
        if config.auto_start {
            receiver.command(PacketType::StartStream, &mut pending);
        }
        let w = config.resolution as usize;
        let sim = Self {
            renderer: Renderer::new(profile, &camera, appearance),
            force: match config.swap_wires {
                Some((a, b)) => ForceModel::new(profile, noise).swap_wires(a, b),
                None => ForceModel::new(profile, noise),
            },
            platform,
            receiver,
            damager: Damager::new(config.damage, config.seed),
            width: config.resolution as u16,
            fps: config.fps,
            repeat: config.repeat,
            frame_index: 0,
            status_index: 0,
            sample_index: 0,
            now_us: 0,
            last_segment: None,
            render_rng: stream(1),
            force_rng: stream(2),
            pixels: vec![0; w * w * 2],
            last_frame_packet: Vec::new(),
            finished: false,
            stats: SimStats::default(),
            startup: pending,
            last_frame: None,
            weights: None,
        };
        Ok(sim)
    }

    /// Plays a device whose true force offsets and gains differ from the profile's
    /// ([`ForceModel::miscalibrated`]), for the force calibration.
    pub fn miscalibrate_force(&mut self, seed: u64) {
        self.force = self.force.clone().miscalibrated(seed);
    }

    /// The device's force sensors as they truly are.
    #[must_use]
    pub fn force_model(&self) -> &ForceModel {
        &self.force
    }

    /// Known weights on the six sensors, N, from the next force sample on; `None`
    /// returns to the platform's loads.
    pub fn place_weights(&mut self, weights: Option<[f64; 6]>) {
        self.weights = weights;
    }

    /// Simulated receiver time, µs since power-up.
    #[must_use]
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// Counts so far.
    #[must_use]
    pub fn stats(&self) -> SimStats {
        self.stats
    }

    /// The platform's laid-out plan.
    #[must_use]
    pub fn platform(&self) -> &Platform {
        &self.platform
    }

    /// The truth about the latest device frame (after a [`Self::step`] that made one).
    #[must_use]
    pub fn last_frame(&self) -> Option<&FrameTruth> {
        self.last_frame.as_ref()
    }

    /// Whether the plan has ended (never, with `repeat`).
    #[must_use]
    pub fn finished(&self) -> bool {
        self.finished
    }

    fn frame_time_us(&self, k: u64) -> u64 {
        FIRST_FRAME_US + (k as f64 * 1e6 / self.fps).round() as u64
    }

    fn sample_time_us(k: u64) -> u64 {
        (k as f64 * 1e6 / 30.0).round() as u64
    }

    /// When the next event (a frame or a STATUS) happens, µs since power-up.
    #[must_use]
    pub fn next_event_us(&self) -> u64 {
        self.frame_time_us(self.frame_index)
            .min((self.status_index + 1) * 1_000_000)
    }

    /// Bytes from the host; answers are appended to `out` at the current time.
    pub fn host_bytes(&mut self, data: &[u8], out: &mut Vec<Emitted>) {
        let mut packets = Vec::new();
        self.receiver.host_bytes(data, &mut packets);
        self.emit_packets(packets, out);
    }

    fn emit_packets(&mut self, packets: Vec<Vec<u8>>, out: &mut Vec<Emitted>) {
        for mut p in packets {
            self.damager.packet(&mut p);
            out.push(Emitted::Receiver(p));
        }
    }

    /// Runs the next event and appends what it produced.
    pub fn step(&mut self, out: &mut Vec<Emitted>) {
        if self.finished {
            return;
        }
        if !self.startup.is_empty() {
            let p = std::mem::take(&mut self.startup);
            self.emit_packets(p, out);
        }
        let t_frame = self.frame_time_us(self.frame_index);
        let t_status = (self.status_index + 1) * 1_000_000;
        if t_status <= t_frame {
            self.now_us = t_status;
            self.status_index += 1;
            out.push(Emitted::HostTime(HOST_EPOCH_US + t_status));
            let s = self.receiver.status(t_status);
            self.stats.status_sent += 1;
            self.emit_packets(vec![s], out);
            return;
        }
        self.now_us = t_frame;
        let plan_len = self.platform.len() as u64;
        let k = if self.repeat {
            self.frame_index % plan_len
        } else {
            self.frame_index
        };
        let Some(state) = self.platform.frame(k as usize).cloned() else {
            self.finish(out);
            return;
        };
        let lap = self.frame_index / plan_len;
        if self.last_segment != Some((lap, state.segment)) {
            self.last_segment = Some((lap, state.segment));
            out.push(Emitted::Annotation(
                self.platform.annotation(state.segment).clone(),
            ));
        }
        // force samples taken since the previous frame
        let prev = if self.frame_index == 0 {
            0
        } else {
            self.frame_time_us(self.frame_index - 1) + 1
        };
        let mut samples: Vec<ForceSample> = Vec::new();
        // the pose holds through the frame: its sensors' forces once
        let forces = self.force.channel_forces(state.loads, &state.pose);
        while Self::sample_time_us(self.sample_index) <= t_frame {
            if Self::sample_time_us(self.sample_index) >= prev {
                let seq = (self.sample_index & 0xFFFF) as u16;
                samples.push(match self.weights {
                    Some(w) => self.force.sample_forces(seq, w, &mut self.force_rng),
                    None => self.force.sample_forces(seq, forces, &mut self.force_rng),
                });
            }
            self.sample_index += 1;
            self.stats.force_samples += 1;
        }
        if samples.len() > MAX_SAMPLES {
            samples.drain(..samples.len() - MAX_SAMPLES);
        }
        self.renderer
            .render_into(&state.pose, &mut self.render_rng, &mut self.pixels);
        let w = usize::from(self.width);
        ForceBlock::encode_into(&samples, &mut self.pixels[..FORCE_ROWS * w * 2]);
        let device_time = DEVICE_CLOCK_ORIGIN_US
            + (t_frame as f64 * (1.0 + DEVICE_DRIFT_PPM * 1e-6)).round() as u64;
        let seq = self.frame_index as u32;
        self.frame_index += 1;
        self.stats.device_frames += 1;
        let (fate, packet) =
            self.receiver
                .receive_frame(seq, device_time, self.width, &mut self.pixels);
        self.last_frame = Some(FrameTruth {
            frame_seq: seq,
            device_time_us: device_time,
            pose: state.pose,
            loads: state.loads,
            annotation: self.platform.annotation(state.segment).clone(),
            forwarded: packet.is_some(),
        });
        if let (Some(p), super::receiver::FrameFate::Forwarded { lost_rows }) = (packet, fate) {
            self.stats.frames_sent += 1;
            self.stats.lost_rows += u64::from(lost_rows);
            self.last_frame_packet.clone_from(&p);
            let on_air_us = if self.width == 480 { 266_667 } else { 100_000 };
            out.push(Emitted::HostTime(HOST_EPOCH_US + t_frame + on_air_us));
            self.emit_packets(vec![p], out);
        }
    }

    fn finish(&mut self, out: &mut Vec<Emitted>) {
        self.finished = true;
        let last = std::mem::take(&mut self.last_frame_packet);
        if let Some(tail) = self.damager.tail(&last) {
            out.push(Emitted::Receiver(tail));
        }
    }

    /// Runs the whole plan (not with `repeat`) and hands every item to `sink`.
    pub fn run(&mut self, mut sink: impl FnMut(Emitted)) {
        let mut out = Vec::new();
        while !self.finished {
            self.step(&mut out);
            for e in out.drain(..) {
                sink(e);
            }
        }
    }
}

/// A host command's packet bytes (for tests and the live link).
#[must_use]
pub fn command_bytes(kind: PacketType) -> Vec<u8> {
    let mut b = Vec::new();
    packet::encode_command(kind, &mut b);
    b
}
