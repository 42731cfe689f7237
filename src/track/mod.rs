//! Free-motion tracking of the femoral component in six degrees of freedom: the
//! component's predicted contours fitted to the frame's edges, frame after frame.
//!
//! # What pins what
//!
//! The condylar surface is a cylinder about `X_F` (`reference-device.md` §3), so a
//! pitch turn leaves its *outline* where it was: the occluding contours (limbs),
//! the condyles' ends at the notch (`|x| = 6 mm`) and outside (`|x| = 32 mm`)
//! depend on the axis line alone (yaw, roll, `t_y`, `t_z`) and, for the ends, on
//! `t_x`. The printed markers pin pitch. Fitted together they leave no weak
//! direction, which with two pairs of markers alone is a pitch turn mistaken for
//! a shift of the axis (what the bench platform's prior hides on the bench).
//!
//! # Per frame
//!
//! 1. **Predict** the pose from the last two (constant velocity over the frame
//!    interval), or take the last one.
//! 2. **Fit** ([`fit`]): sample every visible contour ([`model`]) at the predicted
//!    pose, search each sample's edge along its normal for the predicted
//!    polarity ([`edges`]), and solve Gauss-Newton on the normal distances with
//!    Tukey's biweight, in rounds of shrinking reach: the outline first with pitch
//!    held, pitch sharpened by the markers' edge contrast, then everything. Under a
//!    setting the bench platform's prior adds its terms. The fit passes its own
//!    test when enough of its outline and marker samples find their edge and the
//!    residuals are small; one that fails it, or keeps far fewer edges than the
//!    last frame's, is fitted again from the start itself (on a dim, noisy frame
//!    the outline alone or the pitch scan can lead the start astray).
//! 3. **Identify** ([`identity`]): the layout repeats every pair spacing, so
//!    every relabelling by a pair shift is a hypothesis scored on the same
//!    pixels, by classifying each place's footprint (which marker kind, or none).
//!    A frame whose labellings do not separate is *ambiguous*: it keeps the
//!    tracked labelling when the track's frames before identified it, and gets
//!    no pose otherwise — a pair is never guessed. The labelling belongs to the
//!    track (a knee cannot turn by a pair spacing in a frame interval): a frame
//!    that prefers another overturns it only with a larger margin than the
//!    track's last clear one, and the global search then decides; a smaller
//!    contrary margin is taken off the track's.
//! 4. **Acquire** ([`acquire`]) when there is nothing to track from or the
//!    tracked fit fails its test: the outline is found first by a coarse search
//!    and outline-only fits, then pitch by a scan of the markers' darkness, and
//!    the scan's best peaks are fitted in full and identified.
//!
//! Every threshold is in [`TrackConfig`].

mod acquire;
mod config;
mod edges;
mod fit;
mod identity;
mod model;
mod photo;

use std::time::Duration;

use cpu_time::ThreadTime;

use nalgebra::Vector2;

pub use config::TrackConfig;

use crate::camera::Camera;
use crate::femoral::Component;
use crate::geometry::Pose;
use crate::pose::PosePrior;
use crate::pose::refine::{ParamPrior, Params, params_of, pose_of, wrap_angle};
use crate::profile::{ControlPointId, Profile};
use crate::vision::GrayImage;
use model::Sight;

/// Why the tracker could not run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum Error {
    /// The image's size does not match the camera's.
    #[error("track: image is {got_w}x{got_h} but the camera is {want_w}x{want_h}")]
    Size {
        /// image width, px
        got_w: usize,
        /// image height, px
        got_h: usize,
        /// camera width, px
        want_w: usize,
        /// camera height, px
        want_h: usize,
    },
    /// A tuning value out of range.
    #[error("track: {what} '{value}' is out of range ({allowed})")]
    Config {
        /// which value
        what: &'static str,
        /// the bad value
        value: f64,
        /// what is allowed
        allowed: &'static str,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// One frame for the tracker.
#[derive(Debug, Clone, Copy)]
pub struct FrameInput<'a> {
    /// the frame's G channel: its image rows, lost rows flagged and filled
    /// ([`GrayImage::from_frame`])
    pub image: &'a GrayImage,
    /// the frame's time, s (the device clock): the prediction's interval
    pub time_s: f64,
    /// a Gaussian prior on some pose parameters (the bench platform's under a
    /// setting); `None` for free motion
    pub prior: Option<&'a PosePrior>,
}

/// How a pose was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Found {
    /// fitted from the previous frames' prediction
    Tracked,
    /// found by the global search
    Acquired,
}

/// A frame's pose.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedPose {
    /// the femoral pose
    pub pose: Pose,
    /// ±1σ of (θ, ψ, φ) in degrees and `t_CF` in mm
    pub sigma: [f64; 6],
    /// how it was found
    pub found: Found,
    /// the pairs whose two markers were both seen, ascending
    pub pairs: Vec<u8>,
    /// the control points of the markers seen, each measured on its own (its
    /// outline's edges fitted by a shift from where the pose projects it), raw
    /// pixels, with the measurement's σ (px)
    pub points: Vec<(ControlPointId, Vector2<f64>, f64)>,
    /// the labelling's margin over the next (χ²); `None` when the frame alone
    /// did not separate them and the track's labelling was kept
    pub identity_margin: Option<f64>,
    /// what the chosen labelling costs over the places seen (χ², 0 when every
    /// place shows the marker kind it puts there, or none where it puts none)
    pub identity_cost: f64,
    /// the robust scale of the edge residuals, px
    pub scale_px: f64,
    /// the outline's and the markers' samples whose edge the pose meets
    pub supported: [usize; 2],
    /// the outline's and the markers' samples the pose puts in view, met or not
    pub sampled: [usize; 2],
}

/// Time spent per stage of one frame, in the thread's CPU time (what the frame
/// costs one core, whatever else the machine runs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackTimings {
    /// the fits from the prediction
    pub track: Duration,
    /// the identity checks
    pub identify: Duration,
    /// the global search, when it ran
    pub acquire: Duration,
    /// the photometric refinement
    pub refine: Duration,
}

/// The outcome of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracked {
    /// the pose, or why there is none
    pub pose: std::result::Result<TrackedPose, String>,
    /// the image noise σ estimated, intensity units
    pub noise: f64,
    /// per-stage times
    pub timings: TrackTimings,
    /// why the track from the previous frames was given up for the global
    /// search, when there was one to follow
    pub lost: Option<String>,
}

/// The track so far: the last poses and whether their labelling was clear.
#[derive(Debug, Clone, Copy)]
struct TrackState {
    last: (f64, Params),
    before: Option<(f64, Params)>,
    /// by how much (χ²) the frames so far prefer the track's labelling to the
    /// next: 0 when no frame has separated them
    evidence: f64,
    /// the last pose's supporting edges: outline, markers
    supported: [usize; 2],
    /// the last pose's samples in view: outline, markers
    sampled: [usize; 2],
}

/// An identified pose with the edge fit it came from.
type Accepted = (TrackedPose, fit::FitResult);

/// Whether two poses differ by a relabelling alone: the same axis and position,
/// pitch a pair shift apart.
fn same_but_labelling(a: &Params, b: &Params, shifts: &[f64]) -> bool {
    let d = a - b;
    let close = d[1].abs() < 1f64.to_radians()
        && d[2].abs() < 1f64.to_radians()
        && d.fixed_rows::<3>(3).amax() < 0.5;
    let pitch = wrap_angle(d[0]);
    close
        && (pitch.abs() < 1f64.to_radians()
            || shifts
                .iter()
                .any(|s| wrap_angle(pitch - s).abs() < 1f64.to_radians()))
}

/// A candidate pose with its fit's quality.
#[derive(Debug, Clone)]
struct Candidate {
    fit: fit::FitResult,
    found: Found,
    /// the labelling costs of the frames before, when the candidate goes on
    /// from a pose whose labelling they left unclear ([`Pending`])
    carried: Option<Pending>,
}

/// A run of frames none of which told the pairs apart alone: its last pose and
/// the costs of each labelling summed over the run, in the order of the
/// identity check's hypotheses (the frames' noise is independent, so their
/// χ² add, and a labelling is clear once the sums separate).
#[derive(Debug, Clone, PartialEq)]
struct Pending {
    last: (f64, Params),
    costs: Vec<f64>,
    frames: usize,
    /// the pose's supporting edges, outline and markers together
    support: usize,
}

/// The tracker for one camera and one profile; keeps the track between frames.
#[derive(Debug, Clone)]
pub struct Tracker {
    camera: Camera,
    config: TrackConfig,
    /// image width / 240
    scale: f64,
    model: model::ContourModel,
    identity: identity::Identity,
    view: model::View,
    /// the usable field, per pixel (for the noise estimate)
    field: Vec<bool>,
    /// each pixel's unit line of sight in C (`z = −2`: none)
    rays: Vec<[f32; 3]>,
    /// the frame's rows the searches may read ([`edges::usable_rows`])
    usable: Vec<u32>,
    component: Component,
    /// the layout's pair shifts, rad ([`Component::pair_shifts`])
    shifts: Vec<f64>,
    state: Option<TrackState>,
    /// with no track: the last frames whose labelling was not clear
    pending: Option<Pending>,
    /// this frame's run of unclear frames, to go on with (the best candidate's)
    pending_next: Option<Pending>,
    /// this frame's device time, s
    frame_time_s: f64,
    fit_scratch: fit::FitScratch,
    id_scratch: identity::Scratch,
    photo_scratch: photo::PhotoScratch,
    /// the labelling evidence of the pose being accepted, for the track
    evidence: f64,
    noise_scratch: Vec<f32>,
}

/// The [`Sight`] of the tracker's camera, view and contours on `px`, borrowing
/// the fields alone (the fits borrow the scratch buffers mutably beside it).
macro_rules! sight {
    ($tracker:expr, $px:expr) => {
        Sight {
            camera: &$tracker.camera,
            view: &$tracker.view,
            model: &$tracker.model,
            px: $px,
        }
    };
}

impl Tracker {
    /// A tracker for `camera` and the component of `profile`.
    pub fn new(profile: &Profile, camera: &Camera, config: TrackConfig) -> Result<Self> {
        let checks = [
            (
                "field",
                config.field_deg,
                config.field_deg > 10.0 && config.field_deg < 90.0,
                "10° to 90°",
            ),
            (
                "sample spacing",
                config.sample_spacing_px,
                config.sample_spacing_px >= 0.5,
                "≥ 0.5 px",
            ),
            (
                "edge sigmas",
                config.edge_sigmas,
                config.edge_sigmas > 0.0,
                "> 0",
            ),
            (
                "scale floor",
                config.scale_floor_px,
                config.scale_floor_px > 0.0,
                "> 0 px",
            ),
            (
                "kernel reads",
                config.kernel_reads as f64,
                (1..=9).contains(&config.kernel_reads),
                "1 to 9",
            ),
            (
                "kernel span",
                config.kernel_span as f64,
                (1..=edges::MAX_SPAN).contains(&config.kernel_span),
                "1 to 4",
            ),
            (
                "identity margin",
                config.identity_margin,
                config.identity_margin >= 0.0,
                "≥ 0",
            ),
        ];
        for (what, value, ok, allowed) in checks {
            if !ok || !value.is_finite() {
                return Err(Error::Config {
                    what,
                    value,
                    allowed,
                });
            }
        }
        let scale = f64::from(camera.width) / 240.0;
        let component = Component::from_profile(profile);
        let cos_field = config.field_deg.to_radians().cos();
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut field = Vec::with_capacity(w * h);
        let mut rays = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let d = camera.unproject(u as f64, v as f64);
                field.push(d.is_some_and(|d| d.z > cos_field));
                rays.push(d.map_or([0.0, 0.0, -2.0], |d| [d.x as f32, d.y as f32, d.z as f32]));
            }
        }
        Ok(Self {
            camera: *camera,
            scale,
            // points 0.15 mm apart on the component: finer than the 2 px spacing
            // even where the surface is closest (17 mm, 5.6 px/mm at 240²)
            model: model::ContourModel::new(&component, 0.15 / scale),
            identity: identity::Identity::new(&component, 0.8),
            view: model::View {
                width: w,
                height: h,
                cos_field,
                margin: 2.0 * scale,
            },
            field,
            rays,
            usable: Vec::new(),
            shifts: component.pair_shifts(),
            component,
            config,
            state: None,
            pending: None,
            pending_next: None,
            frame_time_s: 0.0,
            fit_scratch: fit::FitScratch::default(),
            id_scratch: identity::Scratch::default(),
            photo_scratch: photo::PhotoScratch::default(),
            evidence: 0.0,
            noise_scratch: Vec::new(),
        })
    }

    /// Forgets the track: the next frame is found by the global search.
    pub fn reset(&mut self) {
        self.state = None;
        self.pending = None;
    }

    /// Starts a new track at `pose`, seen at `time_s`: the next frame is fitted
    /// from it (no velocity, no labelling carried over, no edge counts to keep
    /// up with) and found by the global search only when that fit fails its
    /// test or its labelling is not clear on the frame alone.
    pub fn restart_from(&mut self, pose: &Pose, time_s: f64) {
        self.pending = None;
        self.state = Some(TrackState {
            last: (time_s, params_of(pose)),
            before: None,
            evidence: 0.0,
            supported: [0, 0],
            sampled: [0, 0],
        });
    }

    /// The camera it was built for.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// A length of the configuration (px at 240²) at this camera's resolution.
    fn px(&self, at_240: f64) -> f64 {
        at_240 * self.scale
    }

    fn reaches(&self, at_240: &[usize]) -> Vec<usize> {
        at_240
            .iter()
            .map(|&r| ((r as f64 * self.scale).round() as usize).clamp(1, edges::MAX_REACH_PX))
            .collect()
    }

    /// The fit plan for this frame's noise.
    fn plan<'a>(
        &self,
        reaches: &'a [usize],
        which: model::Which,
        free: [bool; fit::NP],
        prior: Option<&'a ParamPrior>,
        noise: f64,
    ) -> fit::FitPlan<'a> {
        let mut kernel = self.config.kernel();
        if noise > self.config.noisy_sigma {
            kernel.span = self.config.noisy_kernel_span;
        }
        fit::FitPlan {
            reaches,
            steps: self.config.steps_per_round,
            spacing_px: self.px(self.config.sample_spacing_px),
            min_facing: self.config.min_facing,
            which,
            free,
            prior,
            kernel,
            min_strength: (self.config.edge_sigmas * kernel.derivative_noise(noise))
                .max(self.config.min_edge_strength),
            scale_floor_px: self.px(self.config.scale_floor_px),
            support_px: self.px(self.config.support_px),
        }
    }

    /// The fit of a frame from a predicted pose: the outline first (pitch held:
    /// it pins the rest, and a knee that catches jumps off the prediction by
    /// more than a short search reaches), then pitch by the markers' edges near
    /// the prediction, then everything. When that fit fails its test, or keeps
    /// far fewer edges than `last_supported` (the last frame's: outline,
    /// markers), everything is fitted from the start itself as well, and the fit
    /// meeting more edges is returned.
    fn track_from(
        &mut self,
        px: &edges::Pixels<'_>,
        start: &Params,
        prior: Option<&ParamPrior>,
        noise: f64,
        last_supported: Option<[usize; 2]>,
    ) -> Option<fit::FitResult> {
        let outline_reaches = self.reaches(&self.config.track_outline_reaches);
        let held = [false, true, true, true, true, true, true, true];
        let plan = self.plan(&outline_reaches, model::Which::OUTLINE, held, None, noise);
        let mut q = fit::fit(&sight!(self, *px), start, &plan, &mut self.fit_scratch)
            .filter(|f| f.supported[0] >= self.config.min_outline_edges)
            .map_or(*start, |f| f.q);
        let mut samples = std::mem::take(&mut self.fit_scratch.samples);
        let pitch = acquire::sharpen_pitch(
            &sight!(self, *px),
            &q,
            self.config.track_sharpen_deg,
            (self.px(self.config.sample_spacing_px), self.px(1.0)),
            &mut samples,
        );
        self.fit_scratch.samples = samples;
        q[0] = pitch.to_radians();
        let reaches = self.reaches(&self.config.track_reaches);
        let plan = self.plan(&reaches, model::Which::ALL, [true; fit::NP], prior, noise);
        let sharpened = fit::fit(&sight!(self, *px), &q, &plan, &mut self.fit_scratch);
        if sharpened
            .as_ref()
            .is_some_and(|f| self.passes(f) && self.kept(f, last_supported))
        {
            return sharpened;
        }
        // on a dim, noisy frame with a condyle at the image circle's edge the
        // outline alone, and the pitch scan of a few markers, can lead the start
        // astray: the start itself is fitted too, and the fit meeting more edges
        // stands
        let direct = fit::fit(&sight!(self, *px), start, &plan, &mut self.fit_scratch);
        match (sharpened, direct) {
            (Some(a), Some(b)) => Some(
                if b.supported[0] + b.supported[1] > a.supported[0] + a.supported[1] {
                    b
                } else {
                    a
                },
            ),
            (a, b) => a.or(b),
        }
    }

    /// Whether a fit keeps enough of the last frame's supporting edges (`last`:
    /// outline, markers) not to have slipped off the component, whatever its
    /// absolute counts.
    fn kept(&self, f: &fit::FitResult, last: Option<[usize; 2]>) -> bool {
        last.is_none_or(|l| {
            (0..2).all(|k| f.supported[k] as f64 >= self.config.min_kept_edges * l[k] as f64)
        })
    }

    /// Whether a fit passes its own test.
    fn passes(&self, f: &fit::FitResult) -> bool {
        let c = &self.config;
        f.supported[0] >= c.min_outline_edges
            && f.supported[1] >= c.min_marker_edges
            && f.scale_px <= self.px(c.max_scale_px)
    }

    /// Tracks one frame.
    pub fn track(&mut self, input: &FrameInput<'_>) -> Result<Tracked> {
        let img = input.image;
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        if img.width != w
            || img.height + img.origin_row != h
            || img.data.len() != img.width * img.height
            || img.row_valid.len() != img.height
        {
            return Err(Error::Size {
                got_w: img.width,
                got_h: img.height + img.origin_row,
                want_w: w,
                want_h: h,
            });
        }
        let noise = edges::noise_sigma(img, &self.field, &mut self.noise_scratch);
        let mut usable = std::mem::take(&mut self.usable);
        edges::usable_rows(img, self.config.max_filled_rows, &mut usable);
        let px = edges::Pixels::new(img, &usable);
        let prior = input.prior.map(|p| p.to_params());
        let mut timings = TrackTimings::default();
        let t0 = ThreadTime::now();
        self.frame_time_s = input.time_s;
        self.pending_next = None;
        let mut chosen: Option<Candidate> = None;
        // a tracked fit that left features behind, for when the global search
        // finds nothing
        let mut fallback: Option<Candidate> = None;
        let mut lost = None;
        if let Some(s) = self.state {
            let age = input.time_s - s.last.0;
            if age > self.config.max_start_age_s {
                self.state = None;
                lost = Some(format!("the last pose is {age:.2} s old"));
            }
        }
        if let Some(state) = self.state {
            let (t1, q1) = state.last;
            let predicted = match state.before {
                Some((t0s, q0))
                    if t1 > t0s && input.time_s - t1 <= self.config.max_velocity_gap_s =>
                {
                    let f = (input.time_s - t1) / (t1 - t0s);
                    let mut d = q1 - q0;
                    for k in 0..3 {
                        d[k] = wrap_angle(d[k]);
                    }
                    q1 + d * f.clamp(0.0, 2.0)
                }
                _ => q1,
            };
            let starts = if (predicted - q1).amax() < 1e-12 {
                vec![q1]
            } else {
                vec![predicted, q1]
            };
            for start in starts {
                let Some(f) =
                    self.track_from(&px, &start, prior.as_ref(), noise, Some(state.supported))
                else {
                    continue;
                };
                // a fit that keeps far fewer edges than the last frame's has slipped
                if self.passes(&f) && self.kept(&f, Some(state.supported)) {
                    chosen = Some(Candidate {
                        fit: f,
                        found: Found::Tracked,
                        carried: None,
                    });
                    break;
                }
                // unless as many of the samples it puts in view meet their edge as
                // the last frame's did: then the features may have left the view (a
                // pair turning away past the end of the flexion range), and the fit
                // is where they went. Such a fit stands only when the global search
                // finds nothing: a slipped fit can put few features in view and meet
                // them all too
                let share = |met: usize, of: usize| met as f64 / of.max(1) as f64;
                let kept_share = (0..2).all(|k| {
                    f.sampled[k] > 0
                        && share(f.supported[k], f.sampled[k])
                            >= self.config.min_kept_edges
                                * share(state.supported[k], state.sampled[k])
                });
                if self.passes(&f) && kept_share && fallback.is_none() {
                    fallback = Some(Candidate {
                        fit: f.clone(),
                        found: Found::Tracked,
                        carried: None,
                    });
                }
                lost = Some(format!(
                    "the fit kept {} outline and {} marker edges (the last frame {} and {})",
                    f.supported[0], f.supported[1], state.supported[0], state.supported[1]
                ));
            }
            if chosen.is_some() {
                lost = None;
            } else if lost.is_none() {
                lost = Some("the fit from the prediction failed".to_owned());
            }
        }
        // with no track, a run of frames whose labelling was not clear goes on
        // from its last pose, its costs carried
        if self.state.is_none() {
            if let Some(run) = self.pending.take() {
                let age = input.time_s - run.last.0;
                if age > 0.0 && age <= self.config.max_start_age_s {
                    if let Some(f) = self.track_from(&px, &run.last.1, prior.as_ref(), noise, None)
                    {
                        if self.passes(&f) {
                            chosen = Some(Candidate {
                                fit: f,
                                found: Found::Tracked,
                                carried: Some(run),
                            });
                        }
                    }
                }
            }
        }
        timings.track = t0.elapsed();
        // the tracked pose, identified; else the global search's
        let chosen_found = chosen.as_ref().map(|c| c.found);
        let mut outcome = match chosen {
            Some(c) => self.identified(&px, c, noise, prior.as_ref(), &mut timings),
            None => Err("nothing tracked".to_owned()),
        };
        if let (Err(why), Some(_)) = (&outcome, chosen_found) {
            lost = Some(why.clone());
        }
        if outcome.is_err() {
            let t = ThreadTime::now();
            outcome = self.acquire(&px, noise, prior.as_ref(), &mut timings);
            timings.acquire = t.elapsed();
        }
        if let (Err(_), Some(c)) = (&outcome, fallback) {
            if let Ok(a) = self.identified(&px, c, noise, prior.as_ref(), &mut timings) {
                outcome = Ok(a);
            }
        }
        // the chosen pose refined on the pixels
        let outcome = outcome.map(|(mut p, f)| {
            let t = ThreadTime::now();
            if let Some((pose, sigma)) = self.photometric(&px, &f, noise, prior.as_ref()) {
                p.pose = pose;
                p.sigma = sigma;
            }
            timings.refine = t.elapsed();
            p
        });
        match &outcome {
            Ok(p) => {
                let q = params_of(&p.pose);
                self.state = Some(TrackState {
                    last: (input.time_s, q),
                    before: self.state.map(|s| s.last),
                    evidence: p.identity_margin.unwrap_or(self.evidence),
                    supported: p.supported,
                    sampled: p.sampled,
                });
            }
            Err(_) => {
                // a lost frame keeps the last pose as a start for the next, without
                // velocity, while it is recent enough
                if let Some(s) = self.state.as_mut() {
                    s.before = None;
                }
            }
        }
        self.pending = match &outcome {
            Ok(_) => None,
            Err(_) => self.pending_next.take(),
        };
        self.usable = usable;
        Ok(Tracked {
            pose: outcome,
            noise,
            timings,
            lost,
        })
    }

    /// The identity plan for this frame.
    fn identity_plan(&self, noise: f64, found: Found) -> identity::IdentityPlan {
        identity::IdentityPlan {
            blur_px: self.px(self.config.identity_blur_px),
            margin_px: self.px(self.config.identity_margin_px),
            min_facing: self.config.identity_min_facing,
            noise,
            surface_facing: self.config.identity_surface_facing,
            stride: self.identity_stride(found),
        }
    }

    /// The identity check's pixel lattice step: a tracked pose's labelling is
    /// read on a lattice of twice the frame's scale over 240² (a quarter of a
    /// 240² footprint's pixels: the track holds a labelling already, and on
    /// a quarter of the pixels the right labelling still leads by over a
    /// hundred in χ² on the simulator's `bench` frames), an acquired one's,
    /// with no track to fall back on, on every pixel.
    fn identity_stride(&self, found: Found) -> usize {
        match found {
            Found::Tracked => (2.0 * self.scale).round() as usize,
            Found::Acquired => 1,
        }
    }

    /// Identifies a candidate: keeps its labelling when it is clear, refits at
    /// another that is clearly better, keeps a tracked labelling when the frame
    /// alone cannot tell; else no pose.
    fn identified(
        &mut self,
        px: &edges::Pixels<'_>,
        mut cand: Candidate,
        noise: f64,
        prior: Option<&ParamPrior>,
        timings: &mut TrackTimings,
    ) -> std::result::Result<Accepted, String> {
        // a run of unclear frames holds no labelling yet: its frames are read on
        // every pixel, as a frame of the global search is
        let plan = self.identity_plan(
            noise,
            if cand.carried.is_some() {
                Found::Acquired
            } else {
                cand.found
            },
        );
        for _attempt in 0..2 {
            // the χ² sum over a place's pixels, as many as the lattice reads
            let per_240 = self.scale / plan.stride as f64;
            let max_cost = self.config.max_identity_cost * per_240 * per_240;
            let t = ThreadTime::now();
            let verdict = self.identity.check(
                &sight!(self, *px),
                &self.rays,
                &cand.fit.q,
                &plan,
                &mut self.id_scratch,
            );
            timings.identify += t.elapsed();
            // the frames before, when the candidate goes on from a run of them
            let carried = cand
                .carried
                .take()
                .filter(|c| c.costs.len() == verdict.hypotheses.len());
            let mut summed = verdict.clone();
            if let Some(c) = &carried {
                for (h, c) in summed.hypotheses.iter_mut().zip(&c.costs) {
                    h.cost += c;
                }
            }
            let frames = carried.as_ref().map_or(0, |c| c.frames) + 1;
            let (best, margin) = summed.best();
            // what this frame alone says of that labelling, against one frame's limit
            let frame_cost = verdict
                .hypotheses
                .iter()
                .find(|h| identity::same_angle(h.shift, best.shift))
                .map_or(f64::INFINITY, |h| h.cost);
            let clear = margin >= self.config.identity_margin;
            if best.shift == 0.0 || !clear {
                let track_evidence = self.state.map_or(0.0, |s| s.evidence);
                let keep_track = !clear && cand.found == Found::Tracked && track_evidence > 0.0;
                if (clear || keep_track) && frame_cost <= max_cost {
                    self.evidence = if clear { margin } else { track_evidence };
                    return self.accepted(
                        px,
                        noise,
                        &cand,
                        &verdict,
                        clear.then_some(margin),
                        frame_cost,
                    );
                }
                if frame_cost > max_cost {
                    return Err(format!(
                        "the places do not show the markers the pose puts there (χ² {frame_cost:.1} over {} places, at most {max_cost:.1})",
                        verdict.places_seen
                    ));
                }
                // the run goes on: the next frame is fitted from this pose and its
                // costs add to these
                self.offer_pending(&cand, &summed, frames);
                return Err(format!(
                    "ambiguous labelling: the next best differs by χ² {margin:.1} (needs {:.1}) over {} places{}",
                    self.config.identity_margin,
                    verdict.places_seen,
                    if frames > 1 {
                        format!(" and {frames} frames")
                    } else {
                        String::new()
                    }
                ));
            }
            // another labelling is clearly better. A track cannot turn by a pair
            // spacing in a frame interval, so either it slipped or the frame
            // misleads the check: the global search decides among all
            // candidates. A candidate of the global search, or of a run of
            // unclear frames, is refitted there.
            if cand.found == Found::Tracked && carried.is_none() {
                // the labelling belongs to the track: a frame overturns it only
                // with more evidence than the frames before gave it, and weakens
                // it by what it says against
                let track_evidence = self.state.map_or(0.0, |s| s.evidence);
                let own = verdict.hypotheses.first().map_or(f64::INFINITY, |h| h.cost);
                if track_evidence > margin && own <= max_cost {
                    self.evidence = track_evidence - margin;
                    return self.accepted(px, noise, &cand, &verdict, None, own);
                }
                return Err(format!(
                    "the track's labelling is not the frame's best (a pair shift of {:.0}° is better by χ² {margin:.1})",
                    best.shift.to_degrees()
                ));
            }
            let mut start = cand.fit.q;
            start[0] += best.shift;
            let reaches = self.reaches(&self.config.refine_reaches);
            let fplan = self.plan(&reaches, model::Which::ALL, [true; fit::NP], prior, noise);
            let Some(f) = fit::fit(&sight!(self, *px), &start, &fplan, &mut self.fit_scratch)
            else {
                return Err("the better labelling's fit failed".to_owned());
            };
            if !self.passes(&f) {
                return Err("the better labelling's fit fails its test".to_owned());
            }
            // the run's earlier costs, seen from the new labelling: its
            // hypothesis `h` is the old one's `h + shift` (none where the old
            // had none: no evidence against it)
            let carried = carried.map(|c| Pending {
                costs: verdict
                    .hypotheses
                    .iter()
                    .map(|h| {
                        verdict
                            .hypotheses
                            .iter()
                            .position(|o| identity::same_angle(o.shift, h.shift + best.shift))
                            .map_or(0.0, |i| c.costs[i])
                    })
                    .collect(),
                ..c
            });
            cand = Candidate {
                fit: f,
                found: cand.found,
                carried,
            };
        }
        Err("the labelling did not settle".to_owned())
    }

    /// Keeps `cand` as this frame's run of unclear frames to go on with, if it
    /// is the longest run, or of runs as long the best supported; a run as long
    /// as [`TrackConfig::max_unclear_run`] ends, and the next frame starts anew.
    fn offer_pending(&mut self, cand: &Candidate, summed: &identity::Verdict, frames: usize) {
        if frames >= self.config.max_unclear_run {
            return;
        }
        let support = cand.fit.supported[0] + cand.fit.supported[1];
        let better = self
            .pending_next
            .as_ref()
            .is_none_or(|p| frames > p.frames || (frames == p.frames && support > p.support));
        if better {
            self.pending_next = Some(Pending {
                last: (self.frame_time_s, cand.fit.q),
                costs: summed.hypotheses.iter().map(|h| h.cost).collect(),
                frames,
                support,
            });
        }
    }

    /// The pose of an identified candidate, or why it is refused.
    fn accepted(
        &mut self,
        px: &edges::Pixels<'_>,
        noise: f64,
        cand: &Candidate,
        verdict: &identity::Verdict,
        margin: Option<f64>,
        cost: f64,
    ) -> std::result::Result<Accepted, String> {
        let pose = pose_of(&cand.fit.q);
        let pitch = pose.euler().pitch;
        let (lo, hi) = self.config.pitch_range_deg;
        if !(lo..=hi).contains(&pitch) {
            return Err(format!(
                "pitch {pitch:.1}° is beyond a knee's {lo}° to {hi}°"
            ));
        }
        let seen: Vec<usize> = verdict
            .markers_seen
            .iter()
            .filter(|(_, s)| *s >= self.config.marker_significance)
            .map(|(m, _)| *m)
            .collect();
        if seen.len() < self.config.min_markers {
            return Err(format!(
                "{} markers seen, a pose needs {}",
                seen.len(),
                self.config.min_markers
            ));
        }
        let mut pairs: Vec<u8> = Vec::new();
        for &m in &seen {
            let id = self.component.markers[m].id;
            let other = seen.iter().any(|&o| {
                let oid = self.component.markers[o].id;
                oid.pair == id.pair && oid.right != id.right
            });
            if other && !pairs.contains(&id.pair) {
                pairs.push(id.pair);
            }
        }
        pairs.sort_unstable();
        let reaches = [self
            .reaches(&self.config.refine_reaches)
            .last()
            .copied()
            .unwrap_or(2)];
        let plan = self.plan(&reaches, model::Which::ALL, [true; fit::NP], None, noise);
        let points = fit::marker_centres(
            &sight!(self, *px),
            &cand.fit.q,
            &plan,
            &mut self.fit_scratch,
        )
        .into_iter()
        .filter(|(k, _, _)| seen.contains(&usize::from(*k)))
        .map(|(k, uv, sigma)| (self.component.markers[usize::from(k)].id, uv, sigma))
        .collect();
        Ok((
            TrackedPose {
                pose,
                sigma: self.sigma(&cand.fit),
                found: cand.found,
                pairs,
                points,
                identity_margin: margin,
                identity_cost: cost,
                scale_px: cand.fit.scale_px,
                supported: cand.fit.supported,
                sampled: cand.fit.sampled,
            },
            cand.fit.clone(),
        ))
    }

    /// The photometric refinement of an edge fit ([`photo`]), with its ±1σ
    /// (degrees, mm); `None` when it is off or fails.
    fn photometric(
        &mut self,
        px: &edges::Pixels<'_>,
        f: &fit::FitResult,
        noise: f64,
        prior: Option<&ParamPrior>,
    ) -> Option<(Pose, [f64; 6])> {
        if !self.config.photometric {
            return None;
        }
        let plan = photo::PhotoPlan {
            half: (self.px(self.config.photo_half_px).round() as usize).clamp(2, photo::MAX_HALF),
            reads: self.config.photo_reads,
            spacing_px: self.px(self.config.sample_spacing_px),
            min_facing: self.config.min_facing,
            blur_px: self.px(self.config.photo_blur_px),
            steps: self.config.photo_steps,
            noise,
            free: [true; 6],
            prior,
        };
        let r = photo::refine(
            &sight!(self, *px),
            &f.q,
            f.offsets,
            &plan,
            &mut self.photo_scratch,
        )?;
        // the refinement moves a pose by far less than the edge fit's own errors;
        // more, and it has run off
        let moved = r.q - f.q;
        if moved.fixed_rows::<3>(0).amax().to_degrees() > 2.0
            || moved.fixed_rows::<3>(3).amax() > 1.0
        {
            return None;
        }
        let inv = r.information.try_inverse()?;
        let mut sigma = [0.0; 6];
        for (k, o) in sigma.iter_mut().enumerate() {
            let v = inv[(k, k)].max(0.0).sqrt() * self.config.sigma_inflation;
            let v = if k < 3 { v.to_degrees() } else { v };
            *o = v.hypot(self.config.sigma_floor[k]);
        }
        Some((pose_of(&r.q), sigma))
    }

    /// ±1σ of the pose's parameters (degrees, mm) from an edge fit.
    fn sigma(&self, f: &fit::FitResult) -> [f64; 6] {
        let mut out = [f64::NAN; 6];
        if let Some(inv) = f.information.try_inverse() {
            for (k, o) in out.iter_mut().enumerate() {
                let s = inv[(k, k)].max(0.0).sqrt() * f.scale_px * self.config.sigma_inflation;
                let s = if k < 3 { s.to_degrees() } else { s };
                *o = s.hypot(self.config.sigma_floor[k]);
            }
        }
        out
    }

    /// The global search.
    fn acquire(
        &mut self,
        px: &edges::Pixels<'_>,
        noise: f64,
        prior: Option<&ParamPrior>,
        timings: &mut TrackTimings,
    ) -> std::result::Result<Accepted, String> {
        let c = self.config.clone();
        let grid = acquire::OutlineGrid {
            tx_mm: c.grid_tx_mm,
            yaw_deg: c.grid_yaw_deg,
            tz_mm: c.grid_tz_mm,
            spacing_px: self.px(c.grid_spacing_px),
            offset_px: self.px(c.grid_offset_px),
        };
        let mut samples = std::mem::take(&mut self.fit_scratch.samples);
        let coarse =
            acquire::outline_candidates(&sight!(self, *px), &grid, c.grid_keep, &mut samples);
        self.fit_scratch.samples = samples;
        // the outline alone: pitch held, the rest free
        let reaches = self.reaches(&c.acquire_reaches);
        let outline_free = [false, true, true, true, true, true, true, true];
        let plan = self.plan(&reaches, model::Which::OUTLINE, outline_free, None, noise);
        let mut outlines: Vec<fit::FitResult> = Vec::new();
        for q in &coarse {
            if let Some(f) = fit::fit(&sight!(self, *px), q, &plan, &mut self.fit_scratch) {
                if f.supported[0] >= c.min_outline_edges && f.scale_px <= self.px(c.max_scale_px) {
                    outlines.push(f);
                }
            }
        }
        outlines.sort_by(|a, b| b.supported[0].cmp(&a.supported[0]));
        outlines.truncate(2);
        if outlines.is_empty() {
            return Err("no outline of the component found".to_owned());
        }
        let refine = self.reaches(&c.refine_reaches);
        let mut best: Option<(Accepted, usize)> = None;
        let mut why = String::from("no pitch found for the outline");
        for o in &outlines {
            let peaks =
                acquire::pitch_candidates(&sight!(self, *px), &o.q, c.pitch_scan_deg, c.pitch_keep);
            for (pitch, _) in peaks {
                let mut peak = o.q;
                peak[0] = pitch.to_radians();
                let mut samples = std::mem::take(&mut self.fit_scratch.samples);
                let pitch = acquire::sharpen_pitch(
                    &sight!(self, *px),
                    &peak,
                    c.pitch_sharpen_deg,
                    (self.px(c.sample_spacing_px), self.px(1.0)),
                    &mut samples,
                );
                self.fit_scratch.samples = samples;
                let mut start = o.q;
                start[0] = pitch.to_radians();
                let plan = self.plan(&refine, model::Which::ALL, [true; fit::NP], prior, noise);
                let Some(f) = fit::fit(&sight!(self, *px), &start, &plan, &mut self.fit_scratch)
                else {
                    continue;
                };
                if !self.passes(&f) {
                    why = format!(
                        "the fits fail their test ({} outline and {} marker edges, scale {:.2} px)",
                        f.supported[0], f.supported[1], f.scale_px
                    );
                    continue;
                }
                // a peak a pair spacing from one already identified fits the same
                // pose (relabelled): its identity check would only repeat
                if best.as_ref().is_some_and(|((p, _), _)| {
                    same_but_labelling(&params_of(&p.pose), &f.q, &self.shifts)
                }) {
                    continue;
                }
                let cand = Candidate {
                    fit: f,
                    found: Found::Acquired,
                    carried: None,
                };
                let r = self.identified(px, cand, noise, prior, timings);
                match r {
                    Ok(a) => {
                        let score = a.0.supported[0] + a.0.supported[1];
                        if best.as_ref().is_none_or(|(_, s)| score > *s) {
                            best = Some((a, score));
                        }
                    }
                    Err(e) => why = e,
                }
            }
        }
        best.map(|(p, _)| p).ok_or(why)
    }
}

impl Tracker {
    /// The pose of `tracked` fitted again under `prior` (the bench platform's seat),
    /// from that pose, with the refining reaches; its labelling and markers are
    /// `tracked`'s. The track keeps the free pose. `None` when the fit fails its
    /// test.
    pub fn refit(
        &mut self,
        image: &GrayImage,
        tracked: &TrackedPose,
        prior: &PosePrior,
    ) -> Option<TrackedPose> {
        let noise = edges::noise_sigma(image, &self.field, &mut self.noise_scratch);
        let mut usable = Vec::new();
        edges::usable_rows(image, self.config.max_filled_rows, &mut usable);
        let px = edges::Pixels::new(image, &usable);
        let prior = prior.to_params();
        let reaches = self.reaches(&self.config.held_reaches);
        let plan = self.plan(
            &reaches,
            model::Which::ALL,
            [true; fit::NP],
            Some(&prior),
            noise,
        );
        let f = fit::fit(
            &sight!(self, px),
            &params_of(&tracked.pose),
            &plan,
            &mut self.fit_scratch,
        )?;
        if !self.passes(&f) {
            return None;
        }
        let (pose, sigma) = self
            .photometric(&px, &f, noise, Some(&prior))
            .unwrap_or((pose_of(&f.q), self.sigma(&f)));
        Some(TrackedPose {
            pose,
            sigma,
            scale_px: f.scale_px,
            supported: f.supported,
            sampled: f.sampled,
            ..tracked.clone()
        })
    }
}
