//! Assembles the per-frame processing chain for a profile: the [`Analyzer`] with the
//! vision + pose stage. The live link, replays and sweeps all call [`analyzer`], so
//! they always process frames identically.
//!
//! Per frame ([`VisionPose`]): the G channel of the image rows → marker detection and
//! identification ([`crate::detect`], which normalises the dim, uneven lighting
//! itself) → the femoral pose ([`crate::pose`], refined over every identified control
//! point from the paper's analytic P4P and the planar starts) → angles, `t_CF` and the
//! trajectory point P. The denoising and Multi-Scale Retinex of [`crate::vision`] make
//! the picture the screen shows; detection does not need them (measured: it is as
//! accurate on the raw G channel and 0.5 ms faster per 240² frame).
//!
//! While a `setting` annotation is in force the platform holds `φ = 0`, `t_y = 0` and
//! `t_z` = the seated height (`reference-device.md` §5), and the pose uses them as a
//! prior ([`crate::pose::PosePrior::bench_platform`]): with only two whole pairs in view
//! a pitch turn is otherwise almost indistinguishable from a shift in `t_y, t_z`. Pitch,
//! yaw and `t_x`, the quantities under test, stay free. Kinetic motion (no setting in
//! force) gets a free pose, so an ill-fitting spacer is not hidden.

use std::collections::HashMap;

use crate::analysis::{Analyzer, FrameSolver, PoseOutcome, PoseRecord, SolveContext};
use crate::detect::{DetectConfig, Detection, Detector, GrayImage};
use crate::geometry::Pose;
use crate::pose::{self, ImagePoint, Method, PoseInput, PosePrior};
use crate::profile::Profile;
use crate::protocol::FrameView;

/// The analyzer every command uses.
#[must_use]
pub fn analyzer(profile: Profile) -> Analyzer {
    analyzer_with(profile, Method::Refined)
}

/// The same chain with the pose solved by `method`: [`Method::PaperP4p`] gives the
/// paper's instant pose alone, for the accuracy comparison (`kneebench accuracy`).
#[must_use]
pub fn analyzer_with(profile: Profile, method: Method) -> Analyzer {
    Analyzer::new(profile).with_solver(Box::new(VisionPose::new(method)))
}

/// The identified control points as the pose solver takes them.
#[must_use]
pub fn image_points(detection: &Detection) -> Vec<ImagePoint> {
    detection
        .points
        .iter()
        .map(|p| ImagePoint {
            id: p.id,
            uv: p.uv,
            sigma_px: p.sigma_px,
            cov_px: Some(p.cov_px),
            footprint_width_px: Some(p.footprint_width_px),
        })
        .collect()
}

/// The bench platform's prior under a setting: `φ = 0`, `t_y = 0`, `t_z` seated, each
/// to ±0.05 (° or mm), the rig's machining tolerance.
#[must_use]
pub fn bench_prior(profile: &Profile) -> PosePrior {
    PosePrior::bench_platform(profile.platform.seated_height_mm, 0.05, 0.05)
}

/// Detection and pose, with one detector per resolution and the previous pose as an
/// extra start for the next frame.
pub struct VisionPose {
    method: Method,
    detectors: HashMap<(u32, u32), Detector>,
    /// the last pose, and the annotation segment it was solved in
    previous: Option<(Pose, u64)>,
}

impl VisionPose {
    /// A stage solving with `method`.
    #[must_use]
    pub fn new(method: Method) -> Self {
        Self {
            method,
            detectors: HashMap::new(),
            previous: None,
        }
    }
}

impl FrameSolver for VisionPose {
    fn solve(
        &mut self,
        frame: &FrameView<'_>,
        profile: &Profile,
        context: &SolveContext,
    ) -> PoseOutcome {
        let (w, h) = (
            u32::from(frame.header.width),
            u32::from(frame.header.height),
        );
        let Some(camera) = profile.camera(w, h) else {
            return PoseOutcome::BadFrame(format!(
                "profile {:?} has no camera for {w}x{h}",
                profile.name
            ));
        };
        let detector = match self.detectors.entry((w, h)) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(v) => {
                match Detector::new(profile, &camera, DetectConfig::default()) {
                    Ok(d) => v.insert(d),
                    Err(e) => return PoseOutcome::BadFrame(e.to_string()),
                }
            }
        };
        let image = match GrayImage::from_frame(frame) {
            Ok(i) => i,
            Err(e) => return PoseOutcome::BadFrame(e.to_string()),
        };
        let detection = match detector.detect(&image) {
            Ok(d) => d,
            Err(e) => return PoseOutcome::NoPose(e.to_string()),
        };
        let points = image_points(&detection);
        if self.previous.is_some_and(|(_, seg)| seg != context.segment) {
            self.previous = None;
        }
        let constraint = context.under_setting.then(|| bench_prior(profile));
        let input = PoseInput {
            points: &points,
            camera: &camera,
            profile,
            method: self.method,
            // the previous frame's pose in this segment, else the detector's own
            // (fitted to the same centres): a start where one pair alone leaves
            // the paper's rectangle undefined
            prior: self
                .previous
                .as_ref()
                .map(|(p, _)| p)
                .or(detection.pose.as_ref()),
            constraint: constraint.as_ref(),
        };
        match pose::solve(&input) {
            Ok(s) => {
                self.previous = Some((s.pose, context.segment));
                let t = s.pose.translation;
                let p = s.trajectory_point_c;
                PoseOutcome::Pose(PoseRecord {
                    pairs: s.pairs_used.clone(),
                    pitch_deg: s.euler.pitch,
                    yaw_deg: s.euler.yaw,
                    roll_deg: s.euler.roll,
                    t_mm: [t.x, t.y, t.z],
                    p_mm: [p.x, p.y, p.z],
                    sigma: Some(s.sigma),
                    rms_px: Some(s.rms_px),
                    points: points.iter().map(|p| (p.id, p.uv.x, p.uv.y)).collect(),
                })
            }
            Err(e) => {
                self.previous = None;
                PoseOutcome::NoPose(e.to_string())
            }
        }
    }
}
