//! The force calibration bench in software: known weights placed on the sensors one
//! by one, on a simulated device (optionally a miscalibrated one,
//! [`super::force::ForceModel::miscalibrated`]).
//!
//! Before each step a capturing host would insert a `setting` ANNOTATION whose
//! `channel_n` gives the weights (spec §5); the device then streams with them on. The
//! platform stands still at pitch 0 (the images do not matter here).

use super::force::ForceModel;
use super::platform::Plan;
use super::{Emitted, Preset, Result, SimConfig, Simulator};
use crate::profile::Profile;
use crate::protocol::annotation::{Annotation, Setting};

/// How the weights are placed.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightSession {
    /// the loads on the six sensors, N, step by step
    pub sequence: Vec<[f64; 6]>,
    /// how long each step lasts, s
    pub seconds_per_step: f64,
    /// seed of the run (noise)
    pub seed: u64,
    /// play a device whose offsets and gains differ from the profile's (seed)
    pub miscalibration: Option<u64>,
    /// force noise σ, N
    pub noise_n: f64,
}

/// The annotation that announces a step.
#[must_use]
pub fn step_annotation(step: usize, loads: &[f64; 6]) -> Annotation {
    let label = match loads.iter().position(|&f| f > 0.0) {
        None => format!("cal {step}: unloaded"),
        Some(c) => format!("cal {step}: {} N on sensor {c}", loads[c]),
    };
    Annotation::Setting(Setting {
        label: Some(label),
        channel_n: Some(*loads),
        ..Setting::default()
    })
}

/// Runs the session at 2 frames/s (15 force samples a frame), handing every item to
/// `sink`; returns the device's true sensors.
pub fn run(
    profile: &Profile,
    session: &WeightSession,
    mut sink: impl FnMut(Emitted),
) -> Result<ForceModel> {
    let fps = 2.0;
    let frames = (session.sequence.len() as f64 * session.seconds_per_step * fps).ceil() as u32 + 4;
    let config = SimConfig {
        preset: Preset::Clean,
        fps,
        seed: session.seed,
        plan: Plan::settings(&[(0.0, 0.0, 0.0)]),
        frames_per_setting: frames.min(10_000),
        force_noise_n: Some(session.noise_n),
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(profile, &config)?;
    if let Some(seed) = session.miscalibration {
        sim.miscalibrate_force(seed);
    }
    let mut out = Vec::new();
    // up to the first frame: the platform's own annotation goes out before the steps
    while sim.last_frame().is_none() && !sim.finished() {
        sim.step(&mut out);
    }
    let mut t_end = sim.now_us();
    for (k, loads) in session.sequence.iter().enumerate() {
        sim.place_weights(Some(*loads));
        out.push(Emitted::Annotation(step_annotation(k, loads)));
        t_end += (session.seconds_per_step * 1e6) as u64;
        while sim.next_event_us() <= t_end && !sim.finished() {
            sim.step(&mut out);
        }
        for e in out.drain(..) {
            sink(e);
        }
    }
    for e in out.drain(..) {
        sink(e);
    }
    Ok(sim.force_model().clone())
}
