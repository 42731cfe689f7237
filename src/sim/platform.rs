//! The bench test platform (`reference-device.md` §5) following a plan, frame by frame.
//!
//! A setting `(pitch θ, yaw ψ, tx)` is the pose `φ = 0, θ, ψ, t = [tx, 0, seated]`.
//! Between settings the platform moves (each axis at its own speed, with a smooth
//! start and stop) and settles (a small damped wobble); those frames fall under a
//! `moving` annotation, and the frames held at a setting under a `setting` one with
//! the loads applied. The plan is laid out per frame, so each setting holds exactly
//! the number of frames asked for.
//!
//! Kinetic plans flex the knee from 0° to 130° at about 30°/s (after a short hold at
//! 0°). Well fitted, the component turns about its condylar axis, so the trajectory
//! point P (equation 27) runs on a circle in the `YOZ` plane. Ill fitted (the paper's
//! Figure 18b), the component rocks and lifts off: every 0.25–0.6 s it jumps to a new
//! offset (tx, ty, lift, yaw, roll) with some jitter frame to frame, so P leaves the
//! `YOZ` plane and its path is not smooth.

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
    /// flexion 0° → 130°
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
                p.lay_out_settings(list, config, seated);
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

    fn lay_out_settings(&mut self, list: &[SettingSpec], c: &PlatformConfig, seated: f64) {
        let mut prev: Option<(SettingSpec, Loads)> = None;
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
                        pose: Pose::from_setting(
                            lerp(from.pitch_deg, s.pitch_deg) + wobble,
                            lerp(from.yaw_deg, s.yaw_deg),
                            lerp(from.tx_mm, s.tx_mm),
                            seated,
                        ),
                        loads: from_loads.lerp(loads, f),
                        segment: seg,
                    });
                }
            }
            self.annotations.push(Self::setting_annotation(s, loads));
            let seg = self.annotations.len() - 1;
            let pose = Pose::from_setting(s.pitch_deg, s.yaw_deg, s.tx_mm, seated);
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
        let pose0 = Pose::from_setting(0.0, 0.0, 0.0, seated);
        for _ in 0..c.frames_per_setting {
            self.frames.push(FrameState {
                pose: pose0,
                loads,
                segment: 0,
            });
        }
        let label = match fit {
            Fit::Good => "kinetic flexion 0-130 deg, well fitted",
            Fit::Bad => "kinetic flexion 0-130 deg, ill fitted",
        };
        self.annotations.push(Annotation::Moving {
            label: Some(label.into()),
        });
        let seg = self.annotations.len() - 1;
        let duration = 130.0 / c.flexion_speed_dps;
        let n = (duration * c.fps).ceil() as usize;
        let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
        rng.set_stream(7);
        // ill fit: offsets (tx, ty, lift, yaw°, roll°) that jump at random instants
        let mut offset = [0.0f64; 5];
        let mut next_jump = 0.0;
        for j in 0..=n {
            let t = j as f64 / c.fps;
            let pitch = 130.0 * (t / duration).min(1.0);
            let mut f = Loads {
                medial_n: loads.medial_n,
                lateral_n: loads.lateral_n,
            };
            let pose = match fit {
                Fit::Good => Pose::from_setting(pitch, 0.0, 0.0, seated),
                Fit::Bad => {
                    if t >= next_jump {
                        offset = [
                            rng.random_range(-3.0..3.0),
                            rng.random_range(-2.0..2.0),
                            rng.random_range(0.0..3.0),
                            rng.random_range(-4.0..4.0),
                            rng.random_range(-3.0..3.0),
                        ];
                        next_jump = t + rng.random_range(0.25..0.6);
                    }
                    let mut jit = || rng.random_range(-1.0..1.0);
                    let (tx, ty, lift) = (
                        offset[0] + 0.3 * jit(),
                        offset[1] + 0.3 * jit(),
                        offset[2] + 0.2 * jit(),
                    );
                    let (yaw, roll) = (offset[3] + 0.5 * jit(), offset[4] + 0.5 * jit());
                    // lift-off unloads one compartment, rocking loads the other
                    let shift = 6.0 * offset[4] + 4.0 * lift;
                    f.medial_n = (f.medial_n + shift).max(0.0);
                    f.lateral_n = (f.lateral_n - shift).max(0.0);
                    Pose {
                        rotation: rotation_from_euler(
                            pitch.to_radians(),
                            yaw.to_radians(),
                            roll.to_radians(),
                        ),
                        translation: nalgebra::Vector3::new(tx, ty, seated + lift),
                    }
                }
            };
            self.frames.push(FrameState {
                pose,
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

    fn trajectory(fit: Fit) -> Vec<nalgebra::Vector3<f64>> {
        let profile = Profile::reference();
        let pl = Platform::new(&profile, &Plan::Kinetic(fit), &PlatformConfig::default()).unwrap();
        let p_f = profile.trajectory_point();
        (0..pl.len())
            .filter_map(|k| pl.frame(k))
            .filter(|f| f.segment == 1)
            .map(|f| f.pose.femoral_to_spacer(&p_f))
            .collect()
    }

    #[test]
    fn well_fitted_flexion_stays_in_the_yoz_plane_and_bad_leaves_it() {
        let good = trajectory(Fit::Good);
        let bad = trajectory(Fit::Bad);
        assert!(
            good.len() > 30,
            "0→130° at 30°/s and 8 fps is about 35 frames"
        );
        assert!(good.iter().all(|p| p.x.abs() < 1e-9));
        // on the circle of radius 20 about the axis
        assert!(
            good.iter()
                .all(|p| (p.y.hypot(p.z - 37.0) - 20.0).abs() < 1e-9)
        );
        let max_off = bad.iter().map(|p| p.x.abs()).fold(0.0, f64::max);
        assert!(max_off > 1.0, "ill fit must leave the YOZ plane: {max_off}");
        // non-smooth: some frame-to-frame step much larger than the well-fitted one
        let steps = |t: &[nalgebra::Vector3<f64>]| {
            t.windows(2)
                .map(|w| (w[1] - w[0]).norm())
                .fold(0.0, f64::max)
        };
        assert!(steps(&bad) > 1.5 * steps(&good));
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
