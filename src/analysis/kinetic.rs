//! The kinetic trajectory verdict over the recent frames, for the live screen: the
//! paper's symmetry and smoothness checks (Section 4.4, [`crate::pose::trajectory`])
//! on P over the current kinetic segment.
//!
//! A *kinetic segment* is the run of frames under one ground truth that is neither a
//! platform setting nor the bench platform moving between settings (a `moving`
//! annotation labelled [`PLATFORM_MOVING`], as the sweep, the simulator and the
//! console write it): a `moving` annotation of another label, or none at all (a knee
//! flexed by hand with nobody annotating). Settings and platform moves add nothing;
//! the verdict of the segment before them stays on screen until motion starts again.
//! The window is at most [`KineticWindow::span_s`] long (the last seconds of a long
//! session), and a device clock that runs backwards (a restart) starts it afresh. The
//! checks judge a flexion: until the pitch has spanned [`MIN_FLEXION_DEG`] within the
//! window (a knee held still, or a platform at rest), the verdict is undecided.
//!
//! The smoothing fit needs five samples within its window: at a low frame rate
//! (the example captures run at 4 fps) the profile's `smoothing-window-s` may hold
//! fewer, so the window used is the profile's or 4.5 median frame intervals,
//! whichever is longer, and the verdict says which ([`KineticVerdict::window_s`]).

use std::collections::VecDeque;

use nalgebra::Vector3;

use super::{FrameRecord, GroundTruth};
use crate::pose::trajectory::{TrajectoryReport, TrajectorySample, analyze};
use crate::profile::TrajectorySection;

/// The label of the bench platform's moves between settings.
pub const PLATFORM_MOVING: &str = "platform moving";

/// Flexion the window must span before the checks judge it, degrees.
pub const MIN_FLEXION_DEG: f64 = 10.0;

/// Median frame intervals the smoothing window spans at least (five samples and
/// half an interval of slack).
const MIN_WINDOW_INTERVALS: f64 = 4.5;

/// What the checks made of the window.
#[derive(Debug, Clone, PartialEq)]
pub enum KineticOutcome {
    /// no kinetic frame yet
    Waiting,
    /// the checks could not run (too few poses, a gap too long for the fit), and why
    Undecided(String),
    /// the checks ran
    Report(TrajectoryReport),
}

/// The verdict over one window of the trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct KineticVerdict {
    /// the segment's label (the `moving` annotation's), if any
    pub label: Option<String>,
    /// frames of the segment seen, with or without a pose
    pub frames: u64,
    /// poses in the window
    pub poses: usize,
    /// time the window covers, s (device clock)
    pub span_s: f64,
    /// the smoothing window used, s
    pub window_s: f64,
    /// a setting is in force: this is the verdict of the segment before it
    pub ended: bool,
    /// the checks' result
    pub outcome: KineticOutcome,
    /// P in C of the window's poses, mm, oldest first (what the checks judged)
    pub points: Vec<[f64; 3]>,
}

impl KineticVerdict {
    /// Both checks passed (`None` when they could not run).
    #[must_use]
    pub fn passed(&self) -> Option<bool> {
        match &self.outcome {
            KineticOutcome::Report(r) => Some(r.ok()),
            _ => None,
        }
    }
}

/// The recent trajectory of P and its verdict; fed every frame, judged on demand.
#[derive(Debug, Clone)]
pub struct KineticWindow {
    limits: TrajectorySection,
    span_s: f64,
    samples: VecDeque<TrajectorySample>,
    /// pitch of each sample, degrees
    pitch: VecDeque<f64>,
    /// the ground truth of the current segment
    truth: Option<GroundTruth>,
    frames: u64,
    ended: bool,
}

impl KineticWindow {
    /// A window of at most `span_s` seconds judged against `limits` (the profile's
    /// `[trajectory]`).
    #[must_use]
    pub fn new(limits: TrajectorySection, span_s: f64) -> Self {
        Self {
            limits,
            span_s,
            samples: VecDeque::new(),
            pitch: VecDeque::new(),
            truth: None,
            frames: 0,
            ended: false,
        }
    }

    /// The longest time the window covers, s.
    #[must_use]
    pub fn span_s(&self) -> f64 {
        self.span_s
    }

    /// Takes one frame's record.
    pub fn push(&mut self, record: &FrameRecord) {
        if record.truth.of_the_platform() {
            // a static hold or the platform moving: the segment before it has ended
            self.ended = self.truth.is_some();
            return;
        }
        if self.truth.as_ref() != Some(&record.truth) || self.ended {
            self.samples.clear();
            self.pitch.clear();
            self.frames = 0;
            self.ended = false;
            self.truth = Some(record.truth.clone());
        }
        self.frames += 1;
        let Some(pose) = record.pose() else {
            return;
        };
        let time_s = record.header.device_time_us as f64 * 1e-6;
        if self.samples.back().is_some_and(|s| time_s <= s.time_s) {
            // the device clock went back (a restart): a new trajectory
            self.samples.clear();
            self.pitch.clear();
        }
        let p_c = Vector3::from(pose.p_mm);
        if !p_c.iter().all(|v| v.is_finite()) {
            return;
        }
        self.samples.push_back(TrajectorySample { time_s, p_c });
        self.pitch.push_back(pose.pitch_deg);
        while self
            .samples
            .front()
            .is_some_and(|s| s.time_s < time_s - self.span_s)
        {
            self.samples.pop_front();
            self.pitch.pop_front();
        }
    }

    /// The checks over the window now.
    #[must_use]
    pub fn verdict(&self) -> KineticVerdict {
        let samples: Vec<TrajectorySample> = self.samples.iter().copied().collect();
        let span_s = match (samples.first(), samples.last()) {
            (Some(a), Some(b)) => b.time_s - a.time_s,
            _ => 0.0,
        };
        let mut intervals: Vec<f64> = samples
            .windows(2)
            .map(|w| w[1].time_s - w[0].time_s)
            .collect();
        intervals.sort_by(f64::total_cmp);
        let median = intervals.get(intervals.len() / 2).copied();
        let window_s = median.map_or(self.limits.smoothing_window_s, |m| {
            self.limits.smoothing_window_s.max(MIN_WINDOW_INTERVALS * m)
        });
        let flexion = self.pitch.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - self.pitch.iter().copied().fold(f64::INFINITY, f64::min);
        let outcome = if self.truth.is_none() {
            KineticOutcome::Waiting
        } else if samples.len() < 5 {
            KineticOutcome::Undecided(format!(
                "{} poses in the segment, the checks need 5",
                samples.len()
            ))
        } else if !(flexion >= MIN_FLEXION_DEG) {
            KineticOutcome::Undecided(format!(
                "no flexion: pitch spans {flexion:.1} deg, the checks need {MIN_FLEXION_DEG} deg"
            ))
        } else {
            let limits = TrajectorySection {
                smoothing_window_s: window_s,
                ..self.limits
            };
            match analyze(&samples, &limits) {
                Ok(r) => KineticOutcome::Report(r),
                Err(e) => KineticOutcome::Undecided(e.to_string()),
            }
        };
        KineticVerdict {
            label: self
                .truth
                .as_ref()
                .and_then(|t| t.label().map(str::to_owned)),
            frames: self.frames,
            poses: samples.len(),
            span_s,
            window_s,
            ended: self.ended,
            outcome,
            points: samples.iter().map(|s| s.p_c.into()).collect(),
        }
    }
}

/// One kinetic segment, judged whole when it ended.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentVerdict {
    /// `frame_seq` of its first and last frames
    pub frames_seq: (u32, u32),
    /// the checks over the whole segment
    pub verdict: KineticVerdict,
}

/// The kinetic segments of a stream, each judged over all its frames when it
/// ends (`trajectory.csv`): what the live screen shows for the last 30 s, for
/// every segment of a capture.
#[derive(Debug, Clone)]
pub struct SegmentLog {
    window: KineticWindow,
    open: Option<(u32, u32)>,
    done: Vec<SegmentVerdict>,
}

impl SegmentLog {
    /// Judged against `limits` (the profile's `[trajectory]`).
    #[must_use]
    pub fn new(limits: TrajectorySection) -> Self {
        Self {
            window: KineticWindow::new(limits, f64::INFINITY),
            open: None,
            done: Vec::new(),
        }
    }

    /// Takes one frame's record; a segment it ends is judged.
    pub fn push(&mut self, record: &FrameRecord) {
        let kinetic = !record.truth.of_the_platform();
        let same = self.window.truth.as_ref() == Some(&record.truth) && !self.window.ended;
        if self.open.is_some() && !(kinetic && same) {
            self.close();
        }
        self.window.push(record);
        if kinetic {
            let seq = record.header.frame_seq;
            self.open = Some(self.open.map_or((seq, seq), |(first, _)| (first, seq)));
        }
    }

    /// Judges the open segment, if any (at the end of the stream).
    pub fn close(&mut self) {
        if let Some(frames_seq) = self.open.take() {
            self.done.push(SegmentVerdict {
                frames_seq,
                verdict: self.window.verdict(),
            });
        }
    }

    /// The segments judged since the last call.
    pub fn drain(&mut self) -> Vec<SegmentVerdict> {
        std::mem::take(&mut self.done)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::{PoseOutcome, PoseRecord};
    use crate::protocol::{FrameHeader, Setting};

    /// A frame with P (and the pitch, degrees) or without a pose.
    fn record(seq: u32, t_us: u64, p: Option<([f64; 3], f64)>, truth: GroundTruth) -> FrameRecord {
        FrameRecord {
            header: FrameHeader {
                frame_seq: seq,
                device_time_us: t_us,
                width: 240,
                height: 240,
                pixel_format: 1,
                rssi_dbm: -60,
                radio_expected: 240,
                radio_received: 240,
            },
            host_time_us: None,
            offset: 0,
            outcome: match p {
                Some((p_mm, pitch_deg)) => PoseOutcome::Pose(PoseRecord {
                    pairs: vec![2, 3],
                    pitch_deg,
                    yaw_deg: 0.0,
                    roll_deg: 0.0,
                    t_mm: [0.0, 0.0, 37.0],
                    p_mm,
                    sigma: None,
                    rms_px: None,
                    points: Vec::new(),
                    seat: None,
                }),
                None => PoseOutcome::NoPose("none".into()),
            },
            forces: None,
            force_block_error: None,
            missing_samples: 0,
            lost_rows: 0,
            truth,
            contact: crate::contact::FrameContact::default(),
        }
    }

    fn moving(label: &str) -> GroundTruth {
        GroundTruth::Moving(Some(label.into()))
    }

    /// P on a circle in YOZ, `x_of(t)` off the plane, 4 frames a second.
    fn flexion(w: &mut KineticWindow, label: &str, x_of: impl Fn(f64) -> f64) {
        for i in 0..20u32 {
            let t = f64::from(i) * 0.25;
            let a = (30.0 * t).to_radians();
            let p = [x_of(t), 20.0 * a.sin(), 40.0 - 20.0 * a.cos()];
            w.push(&record(
                i,
                3_600_000_000 + u64::from(i) * 250_005,
                Some((p, 30.0 * t)),
                moving(label),
            ));
        }
    }

    #[test]
    fn a_smooth_arc_passes_and_a_sideways_jump_fails_at_four_frames_a_second() {
        let limits = TrajectorySection::default();
        let mut w = KineticWindow::new(limits, 30.0);
        assert_eq!(w.verdict().outcome, KineticOutcome::Waiting);
        flexion(&mut w, "good", |_| 0.0);
        let v = w.verdict();
        assert_eq!(v.passed(), Some(true), "{v:?}");
        assert_eq!((v.poses, v.frames), (20, 20));
        assert_eq!(v.points.len(), 20);
        assert!(
            (v.points[19][2] - (40.0 - 20.0 * (30.0f64 * 4.75).to_radians().cos())).abs() < 1e-9
        );
        // the profile's 1 s holds only four samples at 4 fps: widened to 4.5 intervals
        assert!(
            (v.window_s - 4.5 * 0.250_005).abs() < 1e-9,
            "{}",
            v.window_s
        );
        assert!((v.span_s - 19.0 * 0.250_005).abs() < 1e-9);

        // a new segment starts afresh; P leaves the plane by 3 mm after 2 s
        flexion(&mut w, "bad", |t| if t > 2.0 { 3.0 } else { 0.0 });
        let v = w.verdict();
        assert_eq!(v.label.as_deref(), Some("bad"));
        assert_eq!(v.poses, 20);
        let KineticOutcome::Report(r) = &v.outcome else {
            panic!("{v:?}")
        };
        assert!(!r.symmetric && !r.ok(), "{r:?}");
    }

    #[test]
    fn settings_end_a_segment_and_few_poses_are_undecided() {
        let mut w = KineticWindow::new(TrajectorySection::default(), 30.0);
        flexion(&mut w, "good", |_| 0.0);
        w.push(&record(
            50,
            3_700_000_000,
            Some(([9.0, 9.0, 9.0], 0.0)),
            GroundTruth::Setting(Setting::default()),
        ));
        let v = w.verdict();
        assert!(v.ended && v.passed() == Some(true), "{v:?}");
        // motion again: a new segment, three poses and a frame without one
        for i in 0..4u32 {
            let p = (i < 3).then_some(([0.0, f64::from(i), 40.0], f64::from(i) * 5.0));
            w.push(&record(
                60 + i,
                3_800_000_000 + u64::from(i) * 125_000,
                p,
                moving("again"),
            ));
        }
        let v = w.verdict();
        assert!(!v.ended);
        assert_eq!((v.frames, v.poses), (4, 3));
        assert!(
            matches!(&v.outcome, KineticOutcome::Undecided(why) if why.contains("3 poses")),
            "{v:?}"
        );
    }

    #[test]
    fn the_window_keeps_the_last_seconds_and_restarts_with_the_device_clock() {
        let mut w = KineticWindow::new(TrajectorySection::default(), 2.0);
        for i in 0..40u32 {
            let p = [0.0, f64::from(i) * 0.1, 40.0];
            w.push(&record(
                i,
                u64::from(i) * 100_000,
                Some((p, f64::from(i))),
                GroundTruth::None,
            ));
        }
        let v = w.verdict();
        // 2 s at 10 fps, both ends in
        assert_eq!(v.poses, 21);
        assert!((v.span_s - 2.0).abs() < 1e-9);
        w.push(&record(
            41,
            5_000,
            Some(([0.0, 0.0, 40.0], 0.0)),
            GroundTruth::None,
        ));
        assert_eq!(w.verdict().poses, 1);
    }

    #[test]
    fn platform_moves_and_a_knee_held_still_are_not_judged() {
        let mut w = KineticWindow::new(TrajectorySection::default(), 30.0);
        flexion(&mut w, "good", |_| 0.0);
        // the bench platform moving between settings (tx changes: P leaves YOZ)
        for i in 0..10u32 {
            let p = ([f64::from(i), 0.0, 37.0], 30.0);
            let t = 4_000_000_000 + u64::from(i) * 125_000;
            w.push(&record(100 + i, t, Some(p), moving(PLATFORM_MOVING)));
        }
        let v = w.verdict();
        assert!(v.ended && v.passed() == Some(true), "{v:?}");
        assert_eq!(v.label.as_deref(), Some("good"));
        // unannotated, the knee held still 5 mm off the plane: no flexion, no verdict
        for i in 0..10u32 {
            let p = ([5.0, 0.0, 37.0], 30.0 + f64::from(i) * 0.1);
            let t = 5_000_000_000 + u64::from(i) * 125_000;
            w.push(&record(200 + i, t, Some(p), GroundTruth::None));
        }
        let v = w.verdict();
        assert_eq!(v.poses, 10);
        assert!(
            matches!(&v.outcome, KineticOutcome::Undecided(why)
                if why.starts_with("no flexion: pitch spans 0.9 deg")),
            "{v:?}"
        );
    }
}
