//! Assembles the per-frame processing chain for a profile: the [`Analyzer`] with the
//! vision + pose stage. The live link, replays and sweeps all call [`analyzer`], so
//! they always process frames identically.
//!
//! Per frame ([`VisionPose`]): the G channel of the image rows → the femoral
//! component tracked in six degrees of freedom ([`crate::track`]: its contours
//! fitted to the frame's edges from the previous frames' prediction, the pairs
//! identified by their markers' shapes, a global search when there is nothing to
//! track) → angles, `t_CF` and the trajectory point P. The denoising and
//! Multi-Scale Retinex of [`crate::vision`] make the picture the screen shows; the
//! tracker reads the raw G channel.
//!
//! While a `setting` annotation is in force the platform holds `φ`, `t_y` and `t_z`
//! at its seat (`reference-device.md` §5): the frame's free pose measures the seat
//! ([`crate::pose::seat`]), and the pose is refitted with the seat as measured by
//! the frames under settings before it as a prior. Pitch, yaw and `t_x`, the
//! quantities under test, stay free. Kinetic motion (no setting in force) gets the
//! free pose, so an ill-fitting spacer is not hidden. With [`Method::PaperP4p`] the
//! pose is the paper's analytic P4P on the markers' centres as measured one by one.

use std::collections::HashMap;

use crate::analysis::{Analyzer, FrameSolver, PoseOutcome, PoseRecord, SolveContext};
use crate::geometry::{Pose, rotation_from_euler};
use crate::pose::seat::{SeatEstimate, as_logged};
use crate::pose::{self, ImagePoint, Method, PoseInput};
use crate::profile::Profile;
use crate::protocol::FrameView;
use crate::track::{FrameInput, TrackConfig, TrackedPose, Tracker};
use crate::vision::GrayImage;

/// The analyzer every command uses.
#[must_use]
pub fn analyzer(profile: Profile) -> Analyzer {
    analyzer_with(profile, Method::Refined)
}

/// The same chain with the pose solved by `method`: [`Method::PaperP4p`] gives the
/// paper's instant pose alone, for the accuracy comparison (`kneebench accuracy`).
#[must_use]
pub fn analyzer_with(profile: Profile, method: Method) -> Analyzer {
    analyzer_of(profile, VisionPose::new(method))
}

/// The chain with a given stage (e.g. [`VisionPose::without_bench_prior`]).
#[must_use]
pub fn analyzer_of(profile: Profile, stage: VisionPose) -> Analyzer {
    Analyzer::new(profile).with_solver(Box::new(stage))
}

/// The tracked pose's measured marker centres as the pose solver takes them.
#[must_use]
pub fn image_points(tracked: &TrackedPose) -> Vec<ImagePoint> {
    tracked
        .points
        .iter()
        .map(|&(id, uv, sigma_px)| ImagePoint {
            id,
            uv,
            sigma_px: sigma_px.max(0.02),
            cov_px: None,
            footprint_width_px: None,
        })
        .collect()
}

/// A frame's pose as `frames.csv` logs it (6 decimals): where the track starts
/// again after an annotation, the same whether the stream starts there (a
/// resumed sweep, which reads it back from the log) or not.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoggedPose {
    /// the frame's device time, s
    pub time_s: f64,
    /// pitch, yaw, roll, degrees
    pub euler_deg: [f64; 3],
    /// `t_CF`, mm
    pub t_mm: [f64; 3],
}

impl LoggedPose {
    /// The pose of `record` at `device_time_us`, rounded as `frames.csv` prints it.
    #[must_use]
    pub fn of(record: &PoseRecord, device_time_us: u64) -> Self {
        Self {
            time_s: device_time_us as f64 * 1e-6,
            euler_deg: [record.pitch_deg, record.yaw_deg, record.roll_deg].map(as_logged),
            t_mm: record.t_mm.map(as_logged),
        }
    }

    /// The rotation and translation.
    #[must_use]
    pub fn pose(&self) -> Pose {
        let [pitch, yaw, roll] = self.euler_deg.map(f64::to_radians);
        Pose {
            rotation: rotation_from_euler(pitch, yaw, roll),
            translation: self.t_mm.into(),
        }
    }
}

/// Tracking and pose, one tracker per resolution, and the rig's seat as measured
/// over the frames under settings so far.
pub struct VisionPose {
    method: Method,
    trackers: HashMap<(u32, u32), Tracker>,
    /// the annotation segment of the last frame, and whether it was a setting
    segment: Option<(u64, bool)>,
    /// the last frame's pose as logged, `None` when it had none
    last: Option<LoggedPose>,
    seat: SeatEstimate,
    /// whether a setting's frames are refitted under the bench prior
    bench_prior: bool,
}

impl VisionPose {
    /// A stage solving with `method`.
    #[must_use]
    pub fn new(method: Method) -> Self {
        Self {
            method,
            trackers: HashMap::new(),
            segment: None,
            last: None,
            seat: SeatEstimate::default(),
            bench_prior: true,
        }
    }

    /// The same stage giving every frame its free pose, settings or not: what
    /// the tracker does with no help from the bench (`kneebench accuracy
    /// --bench-prior off`).
    #[must_use]
    pub fn without_bench_prior(mut self) -> Self {
        self.bench_prior = false;
        self
    }

    /// Starts the seat estimate from frames already logged (a resumed sweep):
    /// each frame's free `φ`, `t_y`, `t_z` under a setting, in stream order.
    pub fn seed_seat(&mut self, frames: impl IntoIterator<Item = [f64; 3]>) {
        for [r, y, z] in frames {
            self.seat.push(r, y, z);
        }
    }

    /// Starts from the last frame already logged (a resumed sweep): its pose, or
    /// `None` when it had none.
    pub fn seed_last_pose(&mut self, last: Option<LoggedPose>) {
        self.last = last;
    }
}

impl FrameSolver for VisionPose {
    fn solve(
        &mut self,
        frame: &FrameView<'_>,
        profile: &Profile,
        context: &SolveContext,
    ) -> PoseOutcome {
        let outcome = self.solve_frame(frame, profile, context);
        match &outcome {
            PoseOutcome::Pose(record) => {
                self.last = Some(LoggedPose::of(record, frame.header.device_time_us));
            }
            PoseOutcome::NoPose(_) => self.last = None,
            // a frame the stage cannot read is no frame of the track (as a frame
            // the analyzer never hands over)
            PoseOutcome::BadFrame(_) => {}
        }
        outcome
    }
}

impl VisionPose {
    fn solve_frame(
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
        // on the bench platform a new annotation starts a new track — but for a
        // setting right after the platform's move to it, which follows the move:
        // a stretch from one move to the next is tracked the same whether the
        // stream starts there (a resumed sweep starts at a setting's move) or not.
        // The new track starts from the last frame's pose as logged (a resumed
        // sweep reads it back from the log), the global search when it had none.
        // A kinetic stretch carries on the track it follows, labelling and all:
        // the frames before it show the same knee, and its first frame alone may
        // not tell the pairs apart (harsh images); where the knee was handled
        // between stretches, the gap in time ends the track (the tracker starts
        // afresh from a pose older than `max_start_age_s`)
        let restart = self.segment.is_none_or(|(seg, _)| seg != context.segment)
            && !(context.under_setting && self.segment.is_some_and(|(_, set)| !set))
            && context.on_platform;
        self.segment = Some((context.segment, context.under_setting));
        if let std::collections::hash_map::Entry::Vacant(v) = self.trackers.entry((w, h)) {
            match Tracker::new(profile, &camera, TrackConfig::default()) {
                Ok(t) => {
                    v.insert(t);
                }
                Err(e) => return PoseOutcome::BadFrame(e.to_string()),
            }
        }
        if restart {
            let start = self.last;
            for t in self.trackers.values_mut() {
                match &start {
                    Some(l) => t.restart_from(&l.pose(), l.time_s),
                    None => t.reset(),
                }
            }
        }
        let Some(tracker) = self.trackers.get_mut(&(w, h)) else {
            return PoseOutcome::BadFrame(format!("no tracker for {w}x{h}"));
        };
        let image = match GrayImage::from_frame(frame) {
            Ok(i) => i,
            Err(e) => return PoseOutcome::BadFrame(e.to_string()),
        };
        let input = FrameInput {
            image: &image,
            time_s: frame.header.device_time_us as f64 * 1e-6,
            prior: None,
        };
        let tracked = match tracker.track(&input) {
            Ok(t) => t,
            Err(e) => return PoseOutcome::NoPose(e.to_string()),
        };
        if let Some(why) = &tracked.lost {
            tracing::debug!(
                frame = frame.header.frame_seq,
                "track given up for the global search: {why}"
            );
        }
        let free = match tracked.pose {
            Ok(p) => p,
            Err(why) => return PoseOutcome::NoPose(format!("track: {why}")),
        };
        // under a setting the platform holds φ, t_y, t_z at its seat: the free pose
        // measures the seat, and the pose is refitted with the seat as measured by
        // the frames before
        let (tracked, seat) = if context.under_setting && self.bench_prior {
            let e = free.pose.euler();
            let t = free.pose.translation;
            let prior = self.seat.prior(profile.platform.seated_height_mm);
            self.seat.push(e.roll, t.y, t.z);
            let held = tracker
                .refit(&image, &free, &prior)
                .unwrap_or_else(|| free.clone());
            (held, Some([e.roll, t.y, t.z]))
        } else {
            (free, None)
        };
        let record = match self.method {
            Method::Refined => record_of(&tracked, profile),
            Method::PaperP4p => {
                let points = image_points(&tracked);
                let input = PoseInput {
                    points: &points,
                    camera: &camera,
                    profile,
                    method: Method::PaperP4p,
                    prior: None,
                    constraint: None,
                };
                match pose::solve(&input) {
                    Ok(s) => {
                        let t = s.pose.translation;
                        let p = s.trajectory_point_c;
                        PoseRecord {
                            pairs: s.pairs_used.clone(),
                            pitch_deg: s.euler.pitch,
                            yaw_deg: s.euler.yaw,
                            roll_deg: s.euler.roll,
                            t_mm: [t.x, t.y, t.z],
                            p_mm: [p.x, p.y, p.z],
                            sigma: Some(s.sigma),
                            rms_px: Some(s.rms_px),
                            points: points.iter().map(|p| (p.id, p.uv.x, p.uv.y)).collect(),
                            seat: None,
                        }
                    }
                    Err(e) => return PoseOutcome::NoPose(e.to_string()),
                }
            }
        };
        PoseOutcome::Pose(PoseRecord { seat, ..record })
    }
}

/// The record of a tracked pose.
fn record_of(tracked: &TrackedPose, profile: &Profile) -> PoseRecord {
    let e = tracked.pose.euler();
    let t = tracked.pose.translation;
    let p = tracked.pose.femoral_to_spacer(&profile.trajectory_point());
    PoseRecord {
        pairs: tracked.pairs.clone(),
        pitch_deg: e.pitch,
        yaw_deg: e.yaw,
        roll_deg: e.roll,
        t_mm: [t.x, t.y, t.z],
        p_mm: [p.x, p.y, p.z],
        sigma: Some(tracked.sigma),
        rms_px: Some(tracked.scale_px),
        points: tracked
            .points
            .iter()
            .map(|&(id, uv, _)| (id, uv.x, uv.y))
            .collect(),
        seat: None,
    }
}
