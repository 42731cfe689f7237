//! The simulator: the sensing spacer, its receiver and the bench test platform in
//! software, so the console can be seen working with no hardware plugged in.
//!
//! Everything here is pure and deterministic by seed: poses, images, force samples,
//! radio losses and receiver packets come out byte-identical for the same settings.
//! Serial ports and pseudo-terminals live in `src/cli/sim.rs`, not here.
//!
//! The parts, each usable alone:
//!
//! - [`render::Renderer`] — what the spacer camera sees for a femoral [`Pose`]: the
//!   condylar cylinder (`reference-device.md` §3), its notch, the ten printed markers
//!   wrapped on the surface, ray-cast through the profile's [`Camera`] (both lens
//!   models) with supersampling near every edge, then lighting, vignetting,
//!   highlights, defocus, noise and RGB565 quantisation per an [`Appearance`].
//!   [`render::Renderer::marker_coverage`] gives the noise-free coverage of each
//!   marker, whose centroid is the unbiased image of the marker.
//! - [`truth::ground_truth`] — for a pose, every control point projected with the
//!   camera model, whether it faces the camera and whether each pair is *shown whole*
//!   (both markers facing the camera, `|α − θ| < acos(R / d)`, their whole outline
//!   inside the lens's image circle and the image proper, rows 4 and up). This is the
//!   ground truth the vision and pose accuracy tests compare against.
//! - [`force::ForceModel`] — compartment loads spread over the six sensors by the
//!   contact location, turned into ADC codes with the profile's offsets and gains,
//!   noise and saturation at the sensors' range.
//! - [`platform::Platform`] — the test platform following a [`platform::Plan`]
//!   (sweep grid, a list of settings, or a kinetic flexion, well- or ill-fitted),
//!   frame by frame, with the ANNOTATION each frame falls under.
//! - [`receiver::Receiver`] — the receiver firmware: radio loss tied to RSSI, STATUS
//!   once a second, INFO, the host commands, the spec's byte stream.
//! - [`chessboard`] — chessboard views through a known camera (either lens model), for
//!   the camera calibration's tests; [`weights`] — known weights placed on the sensors
//!   one by one, on an optionally miscalibrated device, for the force calibration's.
//! - [`Simulator`] — all of the above on one clock, producing the receiver's bytes and
//!   the annotations a capturing host would insert ([`Emitted`]); after each step,
//!   [`Simulator::last_frame`] tells the true pose and loads of the latest frame.
//!
//! ```
//! use kneebench::profile::Profile;
//! use kneebench::sim::{Emitted, SimConfig, Simulator, platform::Plan};
//! let profile = Profile::reference();
//! let config = SimConfig { plan: Plan::settings(&[(30.0, 0.0, 0.0)]), frames_per_setting: 1, ..SimConfig::default() };
//! let mut sim = Simulator::new(&profile, &config).unwrap();
//! let mut out = Vec::new();
//! while !sim.finished() {
//!     sim.step(&mut out);
//! }
//! assert!(out.iter().any(|e| matches!(e, Emitted::Annotation(_))));
//! ```

pub mod appearance;
pub mod chessboard;
pub mod damage;
pub mod force;
pub mod platform;
pub mod receiver;
pub mod render;
pub mod simulator;
pub mod truth;
pub mod weights;

pub use appearance::{Appearance, Preset};
pub use simulator::{Emitted, FrameTruth, SimConfig, Simulator};

#[allow(unused_imports)] // doc links
use crate::{camera::Camera, geometry::Pose};

/// Why a simulation could not be set up.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum Error {
    /// The profile has no camera calibration for the resolution asked for.
    #[error("sim: profile {profile:?} has no camera calibration for {width}x{height}")]
    NoCalibration {
        /// profile name
        profile: String,
        /// px
        width: u32,
        /// px
        height: u32,
    },
    /// A resolution the receiver does not stream.
    #[error("sim: resolution {0} is not one the device streams (240 or 480)")]
    Resolution(u32),
    /// A frame rate outside what the receiver can forward at that resolution.
    #[error("sim: {fps} fps at {width}x{width} is out of range (needs {min} to {max} fps)")]
    FrameRate {
        /// asked for
        fps: f64,
        /// px
        width: u32,
        /// lowest rate (so a frame carries at most 16 force samples)
        min: f64,
        /// highest rate the radio carries at that resolution
        max: f64,
    },
    /// A value that must be finite and in a range is not.
    #[error("sim: {what} '{value}' is out of range ({allowed})")]
    OutOfRange {
        /// which setting
        what: &'static str,
        /// the bad value
        value: f64,
        /// what is allowed
        allowed: &'static str,
    },
    /// A plan with nothing to do.
    #[error("sim: the plan has no settings")]
    EmptyPlan,
    /// A text form (setting list, loads, preset name) did not parse.
    #[error("sim: {what} {text:?} is not understood: {reason}")]
    Parse {
        /// what was being read
        what: &'static str,
        /// the bad text
        text: String,
        /// why, and what is expected
        reason: String,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;
