//! The simulator's test platform behind [`PlatformDriver`]: `set` runs the simulation
//! through the move to the planned setting and returns what the simulated scales read;
//! [`SimPlatform::hold`] runs it through the frames taken at the setting. Everything
//! the simulated receiver and platform produced meanwhile is queued, in stream order,
//! for the caller to process ([`SimPlatform::drain`]).

use std::collections::VecDeque;

use super::stage::{PlatformDriver, Reading};
use super::{Error, PlannedSetting, Result};
use crate::profile::Profile;
use crate::protocol::Annotation;
use crate::sim::{Emitted, SimConfig, Simulator};

/// See the module documentation.
pub struct SimPlatform {
    sim: Simulator,
    queue: VecDeque<Emitted>,
    /// events that belong to the next setting (its move), held back
    carry: VecDeque<Emitted>,
}

impl SimPlatform {
    /// The simulator for `config` (whose plan must list the settings in the order
    /// they will be set).
    pub fn new(profile: &Profile, config: &SimConfig) -> Result<Self> {
        let sim = Simulator::new(profile, config).map_err(|e| Error::Platform(e.to_string()))?;
        Ok(Self {
            sim,
            queue: VecDeque::new(),
            carry: VecDeque::new(),
        })
    }

    /// Runs the simulation while the platform holds the setting: up to the next move
    /// (which is kept for the next [`PlatformDriver::set`]) or the end.
    pub fn hold(&mut self) {
        let mut out = Vec::new();
        while self.carry.is_empty() && !self.sim.finished() {
            self.sim.step(&mut out);
            let mut moved = false;
            for e in out.drain(..) {
                moved |= matches!(e, Emitted::Annotation(_));
                if moved {
                    self.carry.push_back(e);
                } else {
                    self.queue.push_back(e);
                }
            }
        }
    }

    /// Runs the simulation to its end (the last STATUS after the last setting).
    pub fn finish(&mut self) {
        self.queue.extend(self.carry.drain(..));
        let mut out = Vec::new();
        while !self.sim.finished() {
            self.sim.step(&mut out);
            self.queue.extend(out.drain(..));
        }
    }

    /// The events produced so far, in stream order.
    pub fn drain(&mut self) -> impl Iterator<Item = Emitted> + '_ {
        self.queue.drain(..)
    }
}

impl PlatformDriver for SimPlatform {
    fn describe(&self) -> String {
        "simulated platform".into()
    }

    fn set(&mut self, planned: &PlannedSetting) -> Result<Reading> {
        let mut pending: VecDeque<Emitted> = std::mem::take(&mut self.carry);
        let mut out = Vec::new();
        loop {
            while let Some(e) = pending.pop_front() {
                let reached = match &e {
                    Emitted::Annotation(Annotation::Setting(s)) => Some(s.clone()),
                    _ => None,
                };
                self.queue.push_back(e);
                if let Some(s) = reached {
                    // the rest of this step is already at the setting
                    self.queue.extend(pending.drain(..));
                    let want =
                        crate::sim::platform::setting_label(&crate::sim::platform::SettingSpec {
                            pitch_deg: planned.pitch_deg,
                            yaw_deg: planned.yaw_deg,
                            tx_mm: planned.tx_mm,
                            loads: None,
                        });
                    if s.label.as_deref() != Some(want.as_str()) {
                        return Err(Error::Platform(format!(
                            "simulated platform reached {:?}, the plan says {want:?}",
                            s.label
                        )));
                    }
                    return Ok(Reading::Values(PlannedSetting {
                        pitch_deg: s.pitch_deg.unwrap_or(planned.pitch_deg),
                        yaw_deg: s.yaw_deg.unwrap_or(planned.yaw_deg),
                        tx_mm: s.tx_mm.unwrap_or(planned.tx_mm),
                        medial_n: s.medial_n,
                        lateral_n: s.lateral_n,
                        label: s.label,
                    }));
                }
            }
            if self.sim.finished() {
                return Ok(Reading::Abort);
            }
            self.sim.step(&mut out);
            pending.extend(out.drain(..));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_each_planned_setting_and_holds_its_frames() {
        let profile = Profile::reference();
        let plan = [(30.0, -5.0, 10.0), (40.0, 0.0, 5.0)];
        let config = SimConfig {
            plan: crate::sim::platform::Plan::settings(&plan),
            frames_per_setting: 3,
            ..SimConfig::default()
        };
        let mut p = SimPlatform::new(&profile, &config).unwrap();
        for &(pitch, yaw, tx) in &plan {
            let planned = PlannedSetting {
                pitch_deg: pitch,
                yaw_deg: yaw,
                tx_mm: tx,
                medial_n: None,
                lateral_n: None,
                label: None,
            };
            let Reading::Values(v) = p.set(&planned).unwrap() else {
                panic!("abort")
            };
            assert_eq!((v.pitch_deg, v.yaw_deg, v.tx_mm), (pitch, yaw, tx));
            p.hold();
            let events: Vec<Emitted> = p.drain().collect();
            let frames = events
                .iter()
                .filter(|e| matches!(e, Emitted::Receiver(b) if b.len() > 100_000))
                .count();
            let settings = events
                .iter()
                .filter(|e| matches!(e, Emitted::Annotation(Annotation::Setting(_))))
                .count();
            assert_eq!(settings, 1, "one setting per stretch");
            assert!(frames >= 3, "the held frames (and the move's): {frames}");
        }
        let other = PlannedSetting {
            pitch_deg: 1.0,
            yaw_deg: 0.0,
            tx_mm: 0.0,
            medial_n: None,
            lateral_n: None,
            label: None,
        };
        assert_eq!(p.set(&other).unwrap(), Reading::Abort, "the plan has ended");
        let mut q = SimPlatform::new(&profile, &config).unwrap();
        assert!(
            q.set(&other).is_err(),
            "a setting off the simulator's plan is refused"
        );
    }
}
