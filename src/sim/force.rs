//! The six force sensors: compartment loads to ADC codes (`receiver-protocol.md` §3–4,
//! `reference-device.md` §4).
//!
//! The forces follow the contact (`contact.md` §4): each compartment's load acts at
//! its contact centroid at the frame's pose, and the three sensors under it are a
//! statically determinate support, so the load splits over them by the centroid's
//! barycentric coordinates in their triangle (negative shares set to zero and the
//! rest scaled to the load when the centroid lies outside it); a compartment without
//! contact carries nothing. A profile whose insert the contact model refuses falls
//! back to a contact straight under the condyle's axis, at its middle
//! `x_F = ±(inner + outer) / 2`. Forces become codes by `code = offset + F / gain`
//! (the inverse of `F = gain · (code − offset)`), with Gaussian noise, and saturate
//! at the range. Two sensors' wires may be swapped ([`ForceModel::swap_wires`]): a
//! fault the cross-check must catch.

use nalgebra::Vector3;
use rand::Rng;
use rand_distr::StandardNormal;

use crate::contact::ContactModel;
use crate::geometry::Pose;
use crate::profile::Profile;
use crate::protocol::force::{CHANNELS, CODE_MAX, CODE_MIN, ForceSample};

/// Loads on the two compartments, N.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Loads {
    /// on the medial compartment
    pub medial_n: f64,
    /// on the lateral compartment
    pub lateral_n: f64,
}

impl Loads {
    /// Linear blend, `t` in 0..1.
    #[must_use]
    pub fn lerp(self, to: Self, t: f64) -> Self {
        Self {
            medial_n: self.medial_n + (to.medial_n - self.medial_n) * t,
            lateral_n: self.lateral_n + (to.lateral_n - self.lateral_n) * t,
        }
    }
}

/// The force sensors of one profile.
#[derive(Debug, Clone)]
pub struct ForceModel {
    positions: [(f64, f64); CHANNELS],
    offsets: [f64; CHANNELS],
    gains: [f64; CHANNELS],
    medial: [bool; CHANNELS],
    range_n: f64,
    condyle_mid_x: f64,
    /// where the loads act: at the contact centroids (`contact.md` §4)
    contact: Option<ContactModel>,
    /// two channels whose sensors' wires are swapped
    swapped: Option<(usize, usize)>,
    /// σ of each channel's noise, N
    pub noise_n: f64,
}

impl ForceModel {
    /// The profile's sensors, with a noise σ in newtons.
    #[must_use]
    pub fn new(profile: &Profile, noise_n: f64) -> Self {
        let ch = &profile.force.channel;
        let f = &profile.femoral;
        Self {
            positions: std::array::from_fn(|i| (ch[i].x_mm, ch[i].y_mm)),
            offsets: std::array::from_fn(|i| ch[i].offset),
            gains: std::array::from_fn(|i| ch[i].gain_n_per_code),
            medial: std::array::from_fn(|i| profile.is_medial(i)),
            range_n: profile.force.range_n,
            condyle_mid_x: f64::midpoint(f.condyle_inner_x_mm, f.condyle_outer_x_mm),
            contact: ContactModel::new(profile).ok(),
            swapped: None,
            noise_n: noise_n.max(0.0),
        }
    }

    /// The same sensors with channels `a` and `b`'s wires swapped: what sensor `a`
    /// measures arrives on channel `b` and the other way round.
    #[must_use]
    pub fn swap_wires(mut self, a: usize, b: usize) -> Self {
        self.swapped = (a < CHANNELS && b < CHANNELS && a != b).then_some((a, b));
        self
    }

    /// Where each condyle touches the spacer, `(x, y)` in C: `[x < 0 side, x > 0 side]`.
    #[must_use]
    pub fn contacts(&self, pose: &Pose) -> [(f64, f64); 2] {
        let c = |x: f64| {
            let p = pose.femoral_to_spacer(&Vector3::new(x, 0.0, 0.0));
            (p.x, p.y)
        };
        let (a, b) = (c(-self.condyle_mid_x), c(self.condyle_mid_x));
        if a.0 <= b.0 { [a, b] } else { [b, a] }
    }

    /// Whether channel `i` is under the medial compartment.
    #[must_use]
    pub fn is_medial(&self, i: usize) -> bool {
        self.medial.get(i).copied().unwrap_or(false)
    }

    /// The noise-free force on each sensor, N (before saturation and before any
    /// swapped wires).
    #[must_use]
    pub fn channel_forces(&self, loads: Loads, pose: &Pose) -> [f64; CHANNELS] {
        if let Some(m) = &self.contact {
            return m.forces_following(&m.contact(pose), [loads.medial_n, loads.lateral_n]);
        }
        let contacts = self.contacts(pose);
        let mut out = [0.0; CHANNELS];
        for (side, &contact) in contacts.iter().enumerate() {
            let negative_x = side == 0;
            let chans: Vec<usize> = (0..CHANNELS)
                .filter(|&i| (self.positions[i].0 < 0.0) == negative_x)
                .collect();
            if chans.is_empty() {
                continue;
            }
            // the compartment's load: medial or lateral, whichever this side is
            let load = if self.medial[chans[0]] {
                loads.medial_n
            } else {
                loads.lateral_n
            };
            let weights = crate::contact::statics(
                &chans.iter().map(|&i| self.positions[i]).collect::<Vec<_>>(),
                contact,
            );
            for (&i, w) in chans.iter().zip(weights) {
                out[i] = load * w;
            }
        }
        out
    }

    /// A device whose true zero-load codes and gains are not the profile's (a new,
    /// uncalibrated spacer, for the force calibration): each offset moved by 0.15–0.6 N
    /// worth of codes and each gain by 1–4 %, either way, drawn from `seed`.
    #[must_use]
    pub fn miscalibrated(mut self, seed: u64) -> Self {
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
        for i in 0..CHANNELS {
            let sign =
                |r: &mut rand_chacha::ChaCha8Rng| if r.random::<bool>() { 1.0 } else { -1.0 };
            let shift_n = rng.random_range(0.15..0.6) * sign(&mut rng);
            self.offsets[i] += (shift_n / self.gains[i]).round();
            self.gains[i] *= 1.0 + rng.random_range(0.01..0.04) * sign(&mut rng);
        }
        self
    }

    /// The device's true zero-load codes.
    #[must_use]
    pub fn offsets(&self) -> [f64; CHANNELS] {
        self.offsets
    }

    /// The device's true gains, N per code.
    #[must_use]
    pub fn gains(&self) -> [f64; CHANNELS] {
        self.gains
    }

    /// One ADC sample: forces with noise, saturated at the range, as codes.
    pub fn sample<R: Rng + ?Sized>(
        &self,
        sample_seq: u16,
        loads: Loads,
        pose: &Pose,
        rng: &mut R,
    ) -> ForceSample {
        self.sample_forces(sample_seq, self.channel_forces(loads, pose), rng)
    }

    /// One ADC sample of given per-channel forces (weights placed on the sensors).
    pub fn sample_forces<R: Rng + ?Sized>(
        &self,
        sample_seq: u16,
        forces: [f64; CHANNELS],
        rng: &mut R,
    ) -> ForceSample {
        let mut forces = forces;
        if let Some((a, b)) = self.swapped {
            forces.swap(a, b);
        }
        let codes = std::array::from_fn(|i| {
            let noise: f64 = if self.noise_n > 0.0 {
                rng.sample::<f64, _>(StandardNormal) * self.noise_n
            } else {
                0.0
            };
            let f = (forces[i] + noise).min(self.range_n);
            let code = (self.offsets[i] + f / self.gains[i]).round();
            code.clamp(f64::from(CODE_MIN), f64::from(CODE_MAX)) as i32
        });
        ForceSample { sample_seq, codes }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_go_to_their_compartments_and_back_through_the_profile() {
        let p = Profile::reference();
        let m = ForceModel::new(&p, 0.0);
        let pose = Pose::from_setting(30.0, 10.0, 5.0, 37.0);
        let loads = Loads {
            medial_n: 40.0,
            lateral_n: 25.0,
        };
        let f = m.channel_forces(loads, &pose);
        let medial: f64 = (0..6).filter(|&i| p.is_medial(i)).map(|i| f[i]).sum();
        let lateral: f64 = (0..6).filter(|&i| !p.is_medial(i)).map(|i| f[i]).sum();
        assert!(
            (medial - 40.0).abs() < 1e-9 && (lateral - 25.0).abs() < 1e-9,
            "{f:?}"
        );
        assert!(f.iter().all(|&x| x >= 0.0));
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let s = m.sample(7, loads, &pose, &mut rng);
        for (i, (&code, &force)) in s.codes.iter().zip(&f).enumerate() {
            assert!(
                (p.force_n(i, f64::from(code)) - force).abs() < 1e-5,
                "channel {i}"
            );
        }
        // a contact moved towards sensor 0 (y = +10) puts more of the load there
        let fwd = Pose {
            translation: Vector3::new(0.0, 6.0, 37.0),
            ..pose
        };
        assert!(m.channel_forces(loads, &fwd)[0] > f[0]);
    }

    #[test]
    fn forces_follow_the_contact_and_a_lifted_condyle_carries_nothing() {
        let p = Profile::reference();
        let m = ForceModel::new(&p, 0.0);
        let contact = ContactModel::reference();
        let loads = Loads {
            medial_n: 40.0,
            lateral_n: 25.0,
        };
        // rolled 2°: the medial condyle presses in, the lateral one lifts 0.61 mm
        let rolled = Pose {
            rotation: crate::geometry::rotation_from_euler(0.0, 0.0, 2f64.to_radians()),
            translation: Vector3::new(0.0, 0.0, 37.0),
        };
        let f = m.channel_forces(loads, &rolled);
        assert_eq!(&f[3..], &[0.0; 3], "{f:?}");
        let (load, cop) = contact.centre_of_pressure(&f);
        let centroid = contact.contact(&rolled)[0].centroid_mm.unwrap();
        let q = cop[0].unwrap();
        assert!((load[0] - 40.0).abs() < 1e-9);
        assert!((q.0 - centroid.0).abs() < 1e-9 && (q.1 - centroid.1).abs() < 1e-9);
        // swapped wires: sensor 0's force arrives on channel 1
        let swapped = ForceModel::new(&p, 0.0).swap_wires(0, 1);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let s = swapped.sample(0, loads, &rolled, &mut rng);
        assert!((p.force_n(1, f64::from(s.codes[1])) - f[0]).abs() < 1e-4);
        assert!((p.force_n(0, f64::from(s.codes[0])) - f[1]).abs() < 1e-4);
    }

    #[test]
    fn saturates_at_the_range() {
        let p = Profile::reference();
        let m = ForceModel::new(&p, 0.0);
        let pose = Pose::from_setting(0.0, 0.0, 0.0, 37.0);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let s = m.sample(
            0,
            Loads {
                medial_n: 400.0,
                lateral_n: 0.0,
            },
            &pose,
            &mut rng,
        );
        for i in 0..3 {
            assert!((p.force_n(i, f64::from(s.codes[i])) - 45.0).abs() < 1e-4);
        }
    }
}
