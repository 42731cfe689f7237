//! The bench test platform (`reference-device.md` §5) following a plan, frame by frame.
//!
//! A setting `(pitch θ, yaw ψ, tx)` is the pose `φ = 0, θ, ψ, t = [tx, 0, seated]`.
//! Between settings the platform moves (each axis at its own speed, with a smooth
//! start and stop) and settles (a small damped wobble); those frames fall under a
//! `moving` annotation, and the frames held at a setting under a `setting` one with
//! the loads applied. The plan is laid out per frame, so each setting holds exactly
//! the number of frames asked for.
//!
//! Kinetic plans flex the knee from 0° to 110° and back at about 30°/s (after a short
//! hold at 0°), the component moving in all six degrees of freedom
//! ([`KineticMotion`]): well fitted, it turns about its condylar axis with a little
//! rollback and sway, so the trajectory point P (equation 27) stays near the `YOZ`
//! plane on a smooth path; ill fitted (the paper's Figure 18b), it rocks, slides and
//! lifts off and now and then catches, so P leaves the `YOZ` plane and its path is
//! not smooth.
//!
//! A rig's true seat may be off the nominal one its settings stand for
//! ([`PlatformConfig::rig_offset`]): its setting poses are then the settings' on that
//! seat.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::force::Loads;
use super::{Error, Result};
use crate::geometry::{Pose, rotation_from_euler};
use crate::profile::Profile;
use crate::protocol::annotation::{Annotation, Setting};

/// A platform setting read from its scales.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettingSpec {
    /// θ, degrees
    pub pitch_deg: f64,
    /// ψ, degrees
    pub yaw_deg: f64,
    /// mediolateral translation, mm
    pub tx_mm: f64,
    /// loads for this setting (else the load schedule's)
    pub loads: Option<Loads>,
}

/// How the spacer fits in a kinetic motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fit {
    /// turns about its condylar axis: P stays in the `YOZ` plane
    Good,
    /// rocks and lifts off (Figure 18b)
    Bad,
}

/// What the platform does.
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    /// visit these settings in order
    Settings(Vec<SettingSpec>),
    /// flexion 0° → 110° → 0° in free motion ([`KineticMotion`])
    Kinetic(Fit),
}

impl Plan {
    /// The profile's sweep grid, pitch-major.
    #[must_use]
    pub fn grid(profile: &Profile) -> Self {
        Self::settings(&profile.sweep_grid())
    }

    /// A list of `(pitch, yaw, tx)` settings.
    #[must_use]
    pub fn settings(list: &[(f64, f64, f64)]) -> Self {
        Self::Settings(
            list.iter()
                .map(|&(pitch_deg, yaw_deg, tx_mm)| SettingSpec {
                    pitch_deg,
                    yaw_deg,
                    tx_mm,
                    loads: None,
                })
                .collect(),
        )
    }

    /// Parses `"pitch,yaw,tx;pitch,yaw,tx;…"` (degrees, degrees, mm).
    pub fn parse_list(text: &str) -> Result<Self> {
        let mut out = Vec::new();
        for item in text.split(';').map(str::trim).filter(|s| !s.is_empty()) {
            let v = parse_numbers(item, "setting")?;
            let [pitch_deg, yaw_deg, tx_mm] = v[..] else {
                return Err(Error::Parse {
                    what: "setting",
                    text: item.to_owned(),
                    reason: "expected pitch,yaw,tx (degrees, degrees, mm)".into(),
                });
            };
            out.push(SettingSpec {
                pitch_deg,
                yaw_deg,
                tx_mm,
                loads: None,
            });
        }
        if out.is_empty() {
            return Err(Error::EmptyPlan);
        }
        Ok(Self::Settings(out))
    }
}

/// Parses a load schedule `"medial,lateral;medial,lateral;…"`, newtons.
pub fn parse_loads(text: &str) -> Result<Vec<Loads>> {
    let mut out = Vec::new();
    for item in text.split(';').map(str::trim).filter(|s| !s.is_empty()) {
        let v = parse_numbers(item, "loads")?;
        let [medial_n, lateral_n] = v[..] else {
            return Err(Error::Parse {
                what: "loads",
                text: item.to_owned(),
                reason: "expected medial,lateral in N".into(),
            });
        };
        if !(0.0..=1000.0).contains(&medial_n) || !(0.0..=1000.0).contains(&lateral_n) {
            return Err(Error::Parse {
                what: "loads",
                text: item.to_owned(),
                reason: "loads must be 0 to 1000 N".into(),
            });
        }
        out.push(Loads {
            medial_n,
            lateral_n,
        });
    }
    if out.is_empty() {
        return Err(Error::Parse {
            what: "loads",
            text: text.to_owned(),
            reason: "expected medial,lateral in N".into(),
        });
    }
    Ok(out)
}

fn parse_numbers(item: &str, what: &'static str) -> Result<Vec<f64>> {
    item.split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| Error::Parse {
                    what,
                    text: item.to_owned(),
                    reason: format!("{:?} is not a number", t.trim()),
                })
        })
        .collect()
}

/// How the platform moves.
#[derive(Debug, Clone, PartialEq)]
pub struct PlatformConfig {
    /// frames held at each setting
    pub frames_per_setting: u32,
    /// device frame rate, frames per second
    pub fps: f64,
    /// loads, cycled over the settings (one entry: constant)
    pub loads: Vec<Loads>,
    /// pitch track speed, °/s
    pub pitch_speed_dps: f64,
    /// yaw turntable speed, °/s
    pub yaw_speed_dps: f64,
    /// slide speed, mm/s
    pub tx_speed_mm_s: f64,
    /// settling after a move, s
    pub settle_s: f64,
    /// flexion speed of the kinetic plans, °/s
    pub flexion_speed_dps: f64,
    /// seed of the ill-fitted motion
    pub seed: u64,
    /// how the rig's true seat differs from the nominal one a setting stands for:
    /// roll φ (degrees), `t_y` and `t_z` (mm); zero on a perfect rig
    pub rig_offset: [f64; 3],
    /// the zero offsets of the platform's scales: the true pitch, yaw (degrees)
    /// and `t_x` (mm) minus what the scales read; zero on a perfect rig
    pub scale_offset: [f64; 3],
    /// the platform's load cells in the load path, with this σ in newtons: a
    /// setting's `medial_n`, `lateral_n` are then what each compartment carries at
    /// the setting's true pose (nothing where its condyle lifts clear) read with
    /// this noise; `None`: the loads applied, exactly
    pub load_cell_noise_n: Option<f64>,
}

impl Default for PlatformConfig {
    fn default() -> Self {
        Self {
            frames_per_setting: 3,
            fps: 8.0,
            loads: vec![Loads {
                medial_n: 40.0,
                lateral_n: 35.0,
            }],
            pitch_speed_dps: 60.0,
            yaw_speed_dps: 30.0,
            tx_speed_mm_s: 30.0,
            settle_s: 0.15,
            flexion_speed_dps: 30.0,
            seed: 1,
            rig_offset: [0.0; 3],
            scale_offset: [0.0; 3],
            load_cell_noise_n: None,
        }
    }
}

/// The platform's state during one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameState {
    /// the true pose
    pub pose: Pose,
    /// loads on the compartments
    pub loads: Loads,
    /// index of the annotation this frame falls under
    pub segment: usize,
}

/// A plan laid out frame by frame.
#[derive(Debug, Clone)]
pub struct Platform {
    frames: Vec<FrameState>,
    annotations: Vec<Annotation>,
}

/// The label the platform writes for a setting, e.g. `p30 y-5 t10`.
#[must_use]
pub fn setting_label(s: &SettingSpec) -> String {
    format!("p{} y{} t{}", s.pitch_deg, s.yaw_deg, s.tx_mm)
}

/// The flexion of the kinetic plans, degrees: 0° → this → 0°.
pub const KINETIC_FLEXION_DEG: f64 = 110.0;
/// The ill-fitted spacer's rocking (varus/valgus, roll φ) amplitude, degrees.
pub const KINETIC_ROCK_DEG: f64 = 4.0;
/// Its anteroposterior sliding (`t_y`) amplitude, mm.
pub const KINETIC_SLIDE_MM: f64 = 2.5;
/// Its largest lift-off (`t_z` above the seat), mm.
pub const KINETIC_LIFT_MM: f64 = 2.0;

/// The pose of a kinetic plan at one instant, relative to the seat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KineticPose {
    /// θ, degrees
    pub pitch_deg: f64,
    /// ψ, degrees
    pub yaw_deg: f64,
    /// φ, degrees
    pub roll_deg: f64,
    /// `t_x`, mm
    pub tx_mm: f64,
    /// `t_y`, mm
    pub ty_mm: f64,
    /// `t_z` above the seat, mm
    pub lift_mm: f64,
}

/// The motion of a kinetic plan: a flexion 0° → 110° → 0° (a raised cosine, at the
/// flexion speed on average) with the other five degrees of freedom moving too.
///
/// Well fitted, the component turns about its condylar axis while it rolls back
/// a little (`t_y` up to −1.5 mm at full flexion), rotates internally (yaw up to
/// 1.5°, the screw-home motion undone) and sways gently (roll ±0.8°, `t_x` ±0.3 mm,
/// `t_z` +0.3 mm): P stays near the `YOZ` plane and its path is smooth.
///
/// Ill fitted (the paper's Figure 18b), the component rocks up to ±4° varus/valgus
/// (leaning to one side),
/// slides up to ±2.5 mm anteroposteriorly and lifts off by up to 2 mm, with yaw
/// up to ±4° and `t_x` up to ±2 mm: half of each range in slow waves, each at its
/// own rate, half in catches — jumps to new offsets every quarter to half a
/// second, as a loose spacer lets the femur jump from one seat to another — and
/// some jitter from frame to frame. P leaves the `YOZ` plane and its path is not
/// smooth.
#[derive(Debug, Clone)]
pub struct KineticMotion {
    fit: Fit,
    /// the whole flexion, s
    pub duration_s: f64,
    /// per degree of freedom (yaw, roll, tx, ty, lift): phase, rad
    phases: [f64; 5],
    /// the catches: (start s, end s, offsets yaw°, roll°, tx, ty, lift mm)
    catches: Vec<(f64, f64, [f64; 5])>,
    /// per-frame jitter seed
    seed: u64,
}

impl KineticMotion {
    /// The motion of `fit` at `speed` °/s on average, drawn from `seed`.
    #[must_use]
    pub fn new(fit: Fit, speed_dps: f64, seed: u64) -> Self {
        let duration_s = 2.0 * KINETIC_FLEXION_DEG / speed_dps.max(1e-3);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(7);
        let phases = std::array::from_fn(|_| rng.random_range(0.0..std::f64::consts::TAU));
        let mut catches = Vec::new();
        if fit == Fit::Bad {
            let mut t = 0.0;
            while t < duration_s {
                let hold = rng.random_range(0.15..0.4);
                catches.push((
                    t,
                    t + hold,
                    [
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-0.5..0.5),
                        rng.random_range(-2.5..2.5),
                        rng.random_range(0.0..2.0),
                    ],
                ));
                t += hold;
            }
        }
        Self {
            fit,
            duration_s,
            phases,
            catches,
            seed,
        }
    }

    /// The pose at `t` s from the start of the flexion (held at 0° after the end).
    #[must_use]
    pub fn at(&self, t: f64) -> KineticPose {
        let u = (t / self.duration_s).clamp(0.0, 1.0);
        // 0 → 1 → 0: a raised cosine over the whole flexion
        let flex = 0.5 * (1.0 - (std::f64::consts::TAU * u).cos());
        let pitch_deg = KINETIC_FLEXION_DEG * flex;
        let wave =
            |k: usize, cycles: f64| (std::f64::consts::TAU * cycles * u + self.phases[k]).sin();
        // every wave vanishes at the start and the end (the hold at 0° is seated)
        let envelope = (std::f64::consts::PI * u).sin();
        match self.fit {
            Fit::Good => KineticPose {
                pitch_deg,
                yaw_deg: 1.5 * flex,
                roll_deg: 0.8 * envelope * wave(1, 1.0),
                tx_mm: 0.3 * envelope * wave(2, 1.0),
                ty_mm: -1.5 * flex,
                lift_mm: 0.3 * envelope * (0.5 + 0.5 * wave(4, 1.5)),
            },
            Fit::Bad => {
                // part of each range in slow waves, the rest in the catches; the
                // component leans to one side (the compartment the spacer is loose
                // on): sideways and turned, so P leaves the YOZ plane one way
                let lean = if self.phases[0] < std::f64::consts::PI {
                    1.0
                } else {
                    -1.0
                };
                let mut p = KineticPose {
                    pitch_deg,
                    yaw_deg: -lean * envelope * (3.0 + 1.0 * wave(0, 1.5)),
                    roll_deg: lean * envelope * (2.0 + 1.5 * wave(1, 2.5)),
                    tx_mm: lean * envelope * (1.5 + 0.5 * wave(2, 2.0)),
                    ty_mm: 0.5 * KINETIC_SLIDE_MM * envelope * wave(3, 1.75),
                    lift_mm: 0.5 * KINETIC_LIFT_MM * envelope * (0.5 + 0.5 * wave(4, 3.0)),
                };
                if let Some(&(_, _, o)) = self.catches.iter().find(|c| (c.0..c.1).contains(&t)) {
                    // the catches come in early and stay to the end
                    let envelope = envelope.sqrt();
                    p.yaw_deg =
                        (p.yaw_deg + envelope * o[0]).clamp(-KINETIC_ROCK_DEG, KINETIC_ROCK_DEG);
                    p.roll_deg =
                        (p.roll_deg + envelope * o[1]).clamp(-KINETIC_ROCK_DEG, KINETIC_ROCK_DEG);
                    p.tx_mm = (p.tx_mm + envelope * o[2]).clamp(-2.0, 2.0);
                    p.ty_mm =
                        (p.ty_mm + envelope * o[3]).clamp(-KINETIC_SLIDE_MM, KINETIC_SLIDE_MM);
                    p.lift_mm = (p.lift_mm + envelope * o[4]).clamp(0.0, KINETIC_LIFT_MM);
                }
                // jitter, the same for the same instant
                let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ (t * 1e6) as u64);
                let calm = envelope.sqrt();
                let mut jit = |a: f64| a * calm * rng.random_range(-1.0..1.0);
                p.roll_deg = (p.roll_deg + jit(0.5)).clamp(-KINETIC_ROCK_DEG, KINETIC_ROCK_DEG);
                p.ty_mm = (p.ty_mm + jit(0.4)).clamp(-KINETIC_SLIDE_MM, KINETIC_SLIDE_MM);
                p.lift_mm = (p.lift_mm + jit(0.25)).clamp(0.0, KINETIC_LIFT_MM);
                p
            }
        }
    }
}

/// The pose the rig holds for `(pitch, yaw, tx)` read on its scales: the setting's
/// off by the scales' zero offsets, on the rig's true seat (`c.rig_offset`: roll φ
/// in degrees, `t_y`, `t_z` in mm off the nominal seat).
fn seat_pose(pitch_deg: f64, yaw_deg: f64, tx_mm: f64, seated: f64, c: &PlatformConfig) -> Pose {
    let [p0, y0, t0] = c.scale_offset;
    let offset = c.rig_offset;
    Pose {
        rotation: rotation_from_euler(
            (pitch_deg + p0).to_radians(),
            (yaw_deg + y0).to_radians(),
            offset[0].to_radians(),
        ),
        translation: nalgebra::Vector3::new(tx_mm + t0, offset[1], seated + offset[2]),
    }
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl Platform {
    /// Lays out a plan.
    pub fn new(profile: &Profile, plan: &Plan, config: &PlatformConfig) -> Result<Self> {
        if !(config.fps.is_finite() && config.fps > 0.0) {
            return Err(Error::OutOfRange {
                what: "fps",
                value: config.fps,
                allowed: "> 0",
            });
        }
        if config.frames_per_setting == 0 || config.frames_per_setting > 10_000 {
            return Err(Error::OutOfRange {
                what: "frames per setting",
                value: f64::from(config.frames_per_setting),
                allowed: "1 to 10000",
            });
        }
        if config.loads.is_empty() {
            return Err(Error::Parse {
                what: "loads",
                text: String::new(),
                reason: "the load schedule is empty".into(),
            });
        }
        let seated = profile.platform.seated_height_mm;
        let mut p = Self {
            frames: Vec::new(),
            annotations: Vec::new(),
        };
        match plan {
            Plan::Settings(list) => {
                if list.is_empty() {
                    return Err(Error::EmptyPlan);
                }
                for s in list {
                    for (what, v, lim) in [
                        ("pitch", s.pitch_deg, 180.0),
                        ("yaw", s.yaw_deg, 90.0),
                        ("tx", s.tx_mm, 50.0),
                    ] {
                        if !(v.is_finite() && v.abs() <= lim) {
                            return Err(Error::OutOfRange {
                                what,
                                value: v,
                                allowed: "|pitch| ≤ 180°, |yaw| ≤ 90°, |tx| ≤ 50 mm",
                            });
                        }
                    }
                }
                let cells = config
                    .load_cell_noise_n
                    .map(|sigma| (super::force::ForceModel::new(profile, 0.0), sigma));
                p.lay_out_settings(list, config, seated, cells.as_ref());
            }
            Plan::Kinetic(fit) => p.lay_out_kinetic(*fit, config, seated),
        }
        Ok(p)
    }

    fn setting_annotation(s: &SettingSpec, loads: Loads) -> Annotation {
        Annotation::Setting(Setting {
            pitch_deg: Some(s.pitch_deg),
            yaw_deg: Some(s.yaw_deg),
            tx_mm: Some(s.tx_mm),
            label: Some(setting_label(s)),
            medial_n: Some(loads.medial_n),
            lateral_n: Some(loads.lateral_n),
            channel_n: None,
        })
    }

    /// Lays out a list of settings; with `cells` (the sensors' statics and the
    /// load cells' σ) a setting's loads are read by the platform's load cells.
    fn lay_out_settings(
        &mut self,
        list: &[SettingSpec],
        c: &PlatformConfig,
        seated: f64,
        cells: Option<&(super::force::ForceModel, f64)>,
    ) {
        let mut prev: Option<(SettingSpec, Loads)> = None;
        let mut rng = ChaCha8Rng::seed_from_u64(c.seed ^ 0x10AD_CE11);
        // what the load cells read at a pose, rounded to the 0.01 N they display
        let mut read = |loads: Loads, pose: &Pose| -> Loads {
            let Some((model, sigma)) = cells else {
                return loads;
            };
            let carried = model.channel_forces(loads, pose);
            let mut out = [0.0; 2];
            for (i, f) in carried.iter().enumerate() {
                out[usize::from(!model.is_medial(i))] += f;
            }
            let [medial_n, lateral_n] = out.map(|f| {
                let z: f64 = rng.sample(rand_distr::StandardNormal);
                ((f + sigma * z) * 100.0).round() / 100.0
            });
            Loads {
                medial_n,
                lateral_n,
            }
        };
        for (k, s) in list.iter().enumerate() {
            let loads = s.loads.unwrap_or(c.loads[k % c.loads.len()]);
            if let Some((from, from_loads)) = prev {
                let t_move = ((s.pitch_deg - from.pitch_deg).abs() / c.pitch_speed_dps)
                    .max((s.yaw_deg - from.yaw_deg).abs() / c.yaw_speed_dps)
                    .max((s.tx_mm - from.tx_mm).abs() / c.tx_speed_mm_s);
                let total = t_move + c.settle_s;
                let n = ((total * c.fps).ceil() as usize).max(1);
                self.annotations.push(Annotation::Moving {
                    label: Some("platform moving".into()),
                });
                let seg = self.annotations.len() - 1;
                for j in 1..=n {
                    let tau = j as f64 / c.fps;
                    let f = if t_move > 0.0 {
                        smoothstep(tau / t_move)
                    } else {
                        1.0
                    };
                    let lerp = |a: f64, b: f64| a + (b - a) * f;
                    // settling: a damped wobble of the pitch track after the stop
                    let wobble = if tau > t_move {
                        let ts = tau - t_move;
                        0.4 * (-ts / 0.08).exp() * (std::f64::consts::TAU * 6.0 * ts).cos()
                    } else {
                        0.0
                    };
                    self.frames.push(FrameState {
                        pose: seat_pose(
                            lerp(from.pitch_deg, s.pitch_deg) + wobble,
                            lerp(from.yaw_deg, s.yaw_deg),
                            lerp(from.tx_mm, s.tx_mm),
                            seated,
                            c,
                        ),
                        loads: from_loads.lerp(loads, f),
                        segment: seg,
                    });
                }
            }
            let pose = seat_pose(s.pitch_deg, s.yaw_deg, s.tx_mm, seated, c);
            self.annotations
                .push(Self::setting_annotation(s, read(loads, &pose)));
            let seg = self.annotations.len() - 1;
            for _ in 0..c.frames_per_setting {
                self.frames.push(FrameState {
                    pose,
                    loads,
                    segment: seg,
                });
            }
            prev = Some((*s, loads));
        }
    }

    fn lay_out_kinetic(&mut self, fit: Fit, c: &PlatformConfig, seated: f64) {
        let loads = c.loads[0];
        let start = SettingSpec {
            pitch_deg: 0.0,
            yaw_deg: 0.0,
            tx_mm: 0.0,
            loads: Some(loads),
        };
        self.annotations
            .push(Self::setting_annotation(&start, loads));
        let pose0 = seat_pose(0.0, 0.0, 0.0, seated, c);
        for _ in 0..c.frames_per_setting {
            self.frames.push(FrameState {
                pose: pose0,
                loads,
                segment: 0,
            });
        }
        let label = match fit {
            Fit::Good => "kinetic flexion 0-110-0 deg, well fitted",
            Fit::Bad => "kinetic flexion 0-110-0 deg, ill fitted",
        };
        self.annotations.push(Annotation::Moving {
            label: Some(label.into()),
        });
        let seg = self.annotations.len() - 1;
        let motion = KineticMotion::new(fit, c.flexion_speed_dps, c.seed);
        let n = (motion.duration_s * c.fps).ceil() as usize;
        for j in 0..=n {
            let m = motion.at(j as f64 / c.fps);
            // the load eases as the component rocks and lifts: less on the
            // compartment the condyle rocks off (roll φ > 0 lifts the x < 0 side) and
            // on both as it lifts; a condyle lifted clear carries nothing at all, as
            // the sensors' forces follow the contact (`contact.md` §4, sim::force)
            let mut f = loads;
            let tilt = m.roll_deg / KINETIC_ROCK_DEG;
            let lift = m.lift_mm / KINETIC_LIFT_MM;
            f.medial_n = (loads.medial_n * (1.0 - 0.5 * tilt.max(0.0) - 0.3 * lift)).max(0.0);
            f.lateral_n = (loads.lateral_n * (1.0 + 0.5 * tilt.min(0.0) - 0.3 * lift)).max(0.0);
            self.frames.push(FrameState {
                pose: Pose {
                    rotation: rotation_from_euler(
                        m.pitch_deg.to_radians(),
                        m.yaw_deg.to_radians(),
                        (m.roll_deg + c.rig_offset[0]).to_radians(),
                    ),
                    translation: nalgebra::Vector3::new(
                        m.tx_mm,
                        m.ty_mm + c.rig_offset[1],
                        seated + c.rig_offset[2] + m.lift_mm,
                    ),
                },
                loads: f,
                segment: seg,
            });
        }
    }

    /// Frames in the whole plan.
    #[must_use]
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether the plan has no frames (never, for a valid plan).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The state of frame `k` of the plan.
    #[must_use]
    pub fn frame(&self, k: usize) -> Option<&FrameState> {
        self.frames.get(k)
    }

    /// The annotation of a segment.
    #[must_use]
    pub fn annotation(&self, segment: usize) -> &Annotation {
        &self.annotations[segment]
    }

    /// Every annotation, in order.
    #[must_use]
    pub fn annotations(&self) -> &[Annotation] {
        &self.annotations
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(fit: Fit, seed: u64) -> Vec<nalgebra::Vector3<f64>> {
        let profile = Profile::reference();
        let config = PlatformConfig {
            seed,
            ..PlatformConfig::default()
        };
        let pl = Platform::new(&profile, &Plan::Kinetic(fit), &config).unwrap();
        let p_f = profile.trajectory_point();
        (0..pl.len())
            .filter_map(|k| pl.frame(k))
            .filter(|f| f.segment == 1)
            .map(|f| f.pose.femoral_to_spacer(&p_f))
            .collect()
    }

    fn kinetic_poses(fit: Fit) -> Vec<Pose> {
        let profile = Profile::reference();
        let pl = Platform::new(&profile, &Plan::Kinetic(fit), &PlatformConfig::default()).unwrap();
        (0..pl.len())
            .filter_map(|k| pl.frame(k))
            .filter(|f| f.segment == 1)
            .map(|f| f.pose)
            .collect()
    }

    #[test]
    fn well_fitted_flexion_stays_near_the_yoz_plane_and_bad_leaves_it() {
        let profile = Profile::reference();
        for seed in 1..=6 {
            let good = trajectory(Fit::Good, seed);
            let bad = trajectory(Fit::Bad, seed);
            assert!(
                good.len() > 55,
                "0→110→0° at 30°/s and 8 fps is about 60 frames"
            );
            assert!(
                good.iter().all(|p| p.x.abs() < 1.2),
                "well fitted stays near YOZ"
            );
            let max_off = bad.iter().map(|p| p.x.abs()).fold(0.0, f64::max);
            assert!(max_off > 2.0, "ill fit must leave the YOZ plane: {max_off}");
            let samples =
                |t: &[nalgebra::Vector3<f64>]| -> Vec<crate::pose::trajectory::TrajectorySample> {
                    t.iter()
                        .enumerate()
                        .map(|(i, p)| crate::pose::trajectory::TrajectorySample {
                            time_s: i as f64 / 8.0,
                            p_c: *p,
                        })
                        .collect()
                };
            let limits = &profile.trajectory;
            let g = crate::pose::trajectory::analyze(&samples(&good), limits).unwrap();
            let b = crate::pose::trajectory::analyze(&samples(&bad), limits).unwrap();
            assert!(g.ok(), "seed {seed}: {g:?}");
            assert!(!b.symmetric && !b.smooth, "seed {seed}: {b:?}");
            // by a margin: measured poses add their own errors
            assert!(
                b.symmetry_max_abs_x_mm > 1.15 * limits.symmetry_max_mm
                    && b.smoothness_rms_mm > 1.15 * limits.smoothness_max_rms_mm,
                "seed {seed}: {b:?}"
            );
            assert!(
                g.symmetry_max_abs_x_mm < 0.7 * limits.symmetry_max_mm
                    && g.smoothness_rms_mm < 0.5 * limits.smoothness_max_rms_mm,
                "seed {seed}: {g:?}"
            );
        }
    }

    /// The ill-fitted plan lifts a condyle off now and then: its compartment unloads
    /// (the forces follow the contact, `contact.md` §4) while the other carries on.
    #[test]
    fn on_the_ill_fitted_plan_a_lifted_condyle_unloads_its_compartment() {
        let profile = Profile::reference();
        let contact = crate::contact::ContactModel::reference();
        let force = super::super::force::ForceModel::new(&profile, 0.0);
        let pl = Platform::new(
            &profile,
            &Plan::Kinetic(Fit::Bad),
            &PlatformConfig::default(),
        )
        .unwrap();
        let (mut one_side, mut lifted) = (0, 0);
        for k in 0..pl.len() {
            let f = pl.frame(k).unwrap();
            let c = contact.contact(&f.pose);
            let forces = force.channel_forces(f.loads, &f.pose);
            let load = [
                forces[..3].iter().sum::<f64>(),
                forces[3..].iter().sum::<f64>(),
            ];
            for side in 0..2 {
                if c[side].gap_mm.is_some_and(|g| g > 0.6) {
                    lifted += 1;
                    assert!(
                        load[side].abs() < 1e-12,
                        "frame {k}: a lifted condyle carries nothing"
                    );
                    if c[1 - side].cells > 0 && load[1 - side] > 5.0 {
                        one_side += 1;
                    }
                }
            }
        }
        assert!(lifted >= 10, "{lifted} lifted compartments");
        assert!(one_side >= 5, "{one_side} frames loaded on one side only");
    }

    #[test]
    fn kinetic_plans_move_in_six_degrees_of_freedom_within_their_ranges() {
        for (fit, rock, slide, lift) in [
            (Fit::Good, 0.8, 1.5, 0.3),
            (
                Fit::Bad,
                KINETIC_ROCK_DEG,
                KINETIC_SLIDE_MM,
                KINETIC_LIFT_MM,
            ),
        ] {
            let poses = kinetic_poses(fit);
            let span = |f: &dyn Fn(&Pose) -> f64| {
                let v: Vec<f64> = poses.iter().map(f).collect();
                (
                    v.iter().copied().fold(f64::INFINITY, f64::min),
                    v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                )
            };
            let pitch = span(&|p| p.euler().pitch);
            assert!(
                pitch.0.abs() < 1e-9 && (pitch.1 - KINETIC_FLEXION_DEG).abs() < 0.5,
                "{fit:?} {pitch:?}"
            );
            let roll = span(&|p| p.euler().roll);
            let ty = span(&|p| p.translation.y);
            let tz = span(&|p| p.translation.z - 37.0);
            // within the ranges, and using most of them
            assert!(
                roll.0 >= -rock - 1e-9 && roll.1 <= rock + 1e-9 && roll.1 - roll.0 > rock,
                "{fit:?} roll {roll:?}"
            );
            assert!(
                ty.0 >= -slide - 1e-9 && ty.1 <= slide + 1e-9 && ty.1 - ty.0 > 0.7 * slide,
                "{fit:?} ty {ty:?}"
            );
            assert!(
                tz.0 >= -1e-9 && tz.1 <= lift + 1e-9 && tz.1 > 0.7 * lift,
                "{fit:?} lift {tz:?}"
            );
            // seated at both ends
            for p in [poses[0], poses[poses.len() - 1]] {
                assert!(
                    (p.translation - nalgebra::Vector3::new(0.0, 0.0, 37.0)).norm() < 0.2,
                    "{fit:?}"
                );
            }
        }
    }

    #[test]
    fn settings_hold_exactly_their_frames_and_lists_parse() {
        let profile = Profile::reference();
        let plan = Plan::parse_list("0,0,0; 30,-5,10").unwrap();
        let c = PlatformConfig {
            frames_per_setting: 4,
            ..PlatformConfig::default()
        };
        let pl = Platform::new(&profile, &plan, &c).unwrap();
        let count = |seg| {
            (0..pl.len())
                .filter(|&k| pl.frame(k).unwrap().segment == seg)
                .count()
        };
        assert_eq!(pl.annotations().len(), 3);
        assert_eq!((count(0), count(2)), (4, 4));
        assert!(count(1) >= 1);
        assert!(matches!(pl.annotation(1), Annotation::Moving { .. }));
        let Annotation::Setting(s) = pl.annotation(2) else {
            panic!()
        };
        assert_eq!(s.label.as_deref(), Some("p30 y-5 t10"));
        let last = pl.frame(pl.len() - 1).unwrap();
        assert_eq!(last.pose, Pose::from_setting(30.0, -5.0, 10.0, 37.0));
        assert!(
            Plan::parse_list("1,2")
                .unwrap_err()
                .to_string()
                .contains("\"1,2\"")
        );
        assert!(Plan::parse_list("a,2,3").is_err());
        assert_eq!(parse_loads("40,35;10,20").unwrap().len(), 2);
        assert!(parse_loads("40").is_err());
    }
}
