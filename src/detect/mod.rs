//! Marker detection and identification: from one grayscale frame to the control
//! points 1L…5R with sub-pixel, bias-corrected centres (issue 4; the paper's
//! Section 4.3, made robust for the wide-angle view of `reference-device.md` §2–3).
//!
//! # API
//!
//! ```no_run
//! use kneebench::detect::{Detector, DetectConfig, GrayImage};
//! use kneebench::profile::Profile;
//! # fn frame() -> kneebench::protocol::frame::FrameView<'static> { unimplemented!() }
//! let profile = Profile::reference();
//! let camera = profile.camera(240, 240).unwrap();
//! let mut detector = Detector::new(&profile, &camera, DetectConfig::default()).unwrap();
//! let image = GrayImage::from_frame(&frame()).unwrap();
//! let detection = detector.detect(&image).unwrap();
//! for p in &detection.points {
//!     println!("{} at {:?} ± {:.2} px (confidence {:.2})", p.id, p.uv, p.sigma_px, p.confidence);
//! }
//! ```
//!
//! Input is a [`GrayImage`]: one intensity per pixel (0–1, the G channel of the
//! RGB565 frame, or a pre-processed image such as the Multi-Scale Retinex output) in
//! full-frame coordinates, with a per-row validity flag (lost rows, and rows 0–3,
//! which hold the force block, are invalid). Output is a [`Detection`]: the
//! identified points in **raw (distorted) pixel coordinates**, the dark regions
//! considered ([`Blob`], with why each rejected one was rejected) and per-stage
//! timings.
//!
//! # Stages
//!
//! 1. **Blobs** (`blobs.rs`). A light box smoothing (for the threshold only), then
//!    the local background as a grey-level *closing* (max then min over a square
//!    wider than any marker; van Herk / Gil-Werman, O(1) per pixel, on a grid
//!    max-pooled by 2 at 240² and read back bilinearly): it fills the dark markers
//!    and keeps what is larger (shell, notch) and any monotone shading (vignetting,
//!    the metal darkening towards the silhouette), so a pixel is dark only against
//!    its own surround. Dark = below `threshold ×` background by 3 noise σ (the
//!    closing is a maximum filter, biased up by the noise in dim regions; σ is
//!    estimated per frame). 8-connected components (union-find) stand in for
//!    Suzuki-Abe contours: only the regions are needed. A region touching a lost
//!    row, the force rows, the image edge or the image circle is *cut*; too small is
//!    noise; too large or wide is the notch or the shell; too faint is a highlight's
//!    edge; a non-positive spread is a strip along the notch. Each kept region is
//!    measured over itself dilated by a margin: a quadratic background `B` fitted
//!    robustly to the margin's outer ring, the marker's own level `M` (first
//!    quartile of its pixels: matt black, lit mostly by scattered light), the
//!    coverage `f = (B − I)/(B − M)` per pixel, whose centroid is the marker's area
//!    centroid whatever the blur; the half-level region `f ≥ ½`; and the pixels
//!    where the metal is as dark as the marker (`B − M` small), which say nothing.
//! 2. **Identification** (`identify.rs`). Ten marker models on the cylinder.
//!    Coarse poses of the seated component (pitch −40°…130°, yaw ±20°, tx ±20 mm,
//!    projections precomputed) are ranked by a chamfer distance to the blobs; the
//!    best four seed a trimmed ICP (nearest-blob assignment ⇄ six-parameter
//!    Gauss-Newton, the worst match dropped while it is more than 3 px off). The
//!    layout repeats every 30° of arc, so every assignment is also *relabelled* by
//!    ±1 and ±2 pairs (an exact symmetry: the pose turned by 30° per pair about
//!    `X_F`), and tried without its worst blob. Each is refitted to bias-corrected
//!    centres and scored: centre against predicted footprint centroid, half-level
//!    region against the predicted footprint (pixels not in both, per pixel of
//!    outline, over the measurable pixels) — this is what tells a square from a
//!    round or a triangle —, markers predicted broad and whole in valid image but
//!    not found, blobs left over; one blob costs at most "stray blob + missed
//!    marker". A point is reported only if every assignment that gives its blob
//!    another identity (or its identity another blob) scores worse by
//!    [`DetectConfig::min_margin`]; otherwise it is left out.
//! 3. **Centroid bias** — the area centroid of a foreshortened blob lies up to
//!    ~1.5 px (240²) from the projected control point. With the fitted pose each
//!    marker's predicted footprint centroid minus its predicted control-point
//!    projection is subtracted from the measured centroid, the pose refitted
//!    (weighted by the centres' σ) and the correction taken again. Points whose
//!    marker lies partly where the metal is as dark as the marker, or whose
//!    corrected centre is off the final pose by more than
//!    [`DetectConfig::max_residual`], are left out.
//!
//! Between frames the detector keeps the last identified pose: a frame whose own
//! blobs leave its identities open is verified from it (see [`Detector::detect`]).

mod blobs;
mod identify;
mod model;
mod template;
mod verify;

use std::time::{Duration, Instant};

use nalgebra::Vector2;

pub use blobs::{Blob, BlobConfig, Rejection};

use crate::camera::Camera;
use crate::geometry::Pose;
use crate::profile::{ControlPointId, Profile};
use crate::protocol::frame::{FORCE_ROWS, FrameView};
use crate::protocol::rgb565::green8;

/// Why detection could not run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum Error {
    /// The image's size does not match what the detector was built for.
    #[error("detect: image is {got_w}x{got_h} but the detector was built for {want_w}x{want_h}")]
    Size {
        /// image width, px
        got_w: usize,
        /// image height, px
        got_h: usize,
        /// detector width, px
        want_w: usize,
        /// detector height, px
        want_h: usize,
    },
    /// The buffers of an image do not agree with its dimensions.
    #[error("detect: {what} has {len} entries, expected {need}")]
    Buffer {
        /// which buffer
        what: &'static str,
        /// its length
        len: usize,
        /// what it should be
        need: usize,
    },
    /// A tuning value out of range.
    #[error("detect: {what} '{value}' is out of range ({allowed})")]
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

/// A grayscale frame in full-frame coordinates with its row validity.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GrayImage {
    /// px
    pub width: usize,
    /// px
    pub height: usize,
    /// intensity per pixel, 0–1, row-major
    pub data: Vec<f32>,
    /// per row: it arrived and holds image (rows 0–3 are forced invalid)
    pub row_valid: Vec<bool>,
}

impl GrayImage {
    /// From intensities and the row validity; rows 0–3 are marked invalid.
    pub fn new(
        width: usize,
        height: usize,
        data: Vec<f32>,
        mut row_valid: Vec<bool>,
    ) -> Result<Self> {
        if data.len() != width * height {
            return Err(Error::Buffer {
                what: "image data",
                len: data.len(),
                need: width * height,
            });
        }
        if row_valid.len() != height {
            return Err(Error::Buffer {
                what: "row validity",
                len: row_valid.len(),
                need: height,
            });
        }
        for r in row_valid.iter_mut().take(FORCE_ROWS) {
            *r = false;
        }
        Ok(Self {
            width,
            height,
            data,
            row_valid,
        })
    }

    /// The G channel of RGB565 pixels (OV7670 byte order) with the rows lost listed.
    pub fn from_rgb565(
        width: usize,
        height: usize,
        pixels: &[u8],
        lost_rows: &[usize],
    ) -> Result<Self> {
        if pixels.len() != width * height * 2 {
            return Err(Error::Buffer {
                what: "rgb565 pixels",
                len: pixels.len(),
                need: width * height * 2,
            });
        }
        let data = pixels
            .chunks_exact(2)
            .map(|p| f32::from(green8(p[0], p[1])) / 255.0)
            .collect();
        let mut valid = vec![true; height];
        for &r in lost_rows {
            if let Some(v) = valid.get_mut(r) {
                *v = false;
            }
        }
        Self::new(width, height, data, valid)
    }

    /// The G channel of a FRAME, its line-valid bitmap as the row validity.
    pub fn from_frame(frame: &FrameView<'_>) -> Result<Self> {
        let (w, h) = (frame.width(), frame.height());
        let lost: Vec<usize> = (0..h).filter(|&r| !frame.row_valid(r)).collect();
        Self::from_rgb565(w, h, frame.pixels, &lost)
    }
}

/// Tuning of the detector. Lengths are at 240² and scale with the image width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectConfig {
    /// the blob stage
    pub blobs: BlobConfig,
    /// the lens's image circle, degrees off axis; pixels beyond are not image
    pub image_circle_deg: f64,
    /// score margin the chosen identities need over any conflicting assignment
    /// (a score is a sum of squared normalised residuals, so this is like χ²)
    pub min_margin: f64,
    /// σ of a centre against its predicted footprint centroid when scoring, px at 240²
    pub position_sigma: f64,
    /// σ of the shape mismatch of a footprint: pixels of the blob's half-level
    /// region and of the predicted footprint that are not in both, per pixel of the
    /// predicted outline
    pub shape_sigma: f64,
    /// σ of the third-moment mismatch of a footprint, relative to its size^1.5
    pub skew_sigma: f64,
    /// footprints narrower than this (px at 240²) are not compared by shape
    pub min_width_for_area: f64,
    /// score of a marker predicted whole in the valid image but not found
    pub missing_cost: f64,
    /// score of a kept blob no marker accounts for
    pub extra_cost: f64,
    /// an identified point whose bias-corrected residual exceeds this (px at 240²)
    /// after the final fit is left out
    pub max_residual: f64,
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            blobs: BlobConfig::default(),
            image_circle_deg: 87.5,
            min_margin: 16.0,
            position_sigma: 0.7,
            shape_sigma: 0.35,
            skew_sigma: 0.03,
            min_width_for_area: 5.0,
            missing_cost: 9.0,
            extra_cost: 4.0,
            max_residual: 2.0,
        }
    }
}

/// One identified control point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentifiedPoint {
    /// which point
    pub id: ControlPointId,
    /// its image, raw (distorted) pixel coordinates, full frame, bias-corrected
    pub uv: Vector2<f64>,
    /// standard error of `uv` (noise and model), px: the RMS of the two axes'
    pub sigma_px: f64,
    /// the covariance of `uv`, `[c_uu, c_uv, c_vv]`, px²: a marker seen obliquely
    /// is measured far better across its foreshortened sliver than along it
    pub cov_px: [f64; 3],
    /// 0–1: how clearly the identity beats the best conflicting one
    pub confidence: f64,
    /// the narrowest width of the marker's footprint at the pose it was fitted
    /// at, px: a marker seen at 70° incidence images as a sliver a few pixels
    /// wide, whose centre the footprint model holds less well than its
    /// covariance (the noise's) says (see [`crate::pose::Limits::sliver_weight`])
    pub footprint_width_px: f64,
}

/// One identity assignment the identification stage scored.
#[derive(Debug, Clone, PartialEq)]
pub struct Alternative {
    /// χ²-like score, lower is better
    pub score: f64,
    /// `(index into Detection::blobs, identity)`
    pub assignment: Vec<(usize, ControlPointId)>,
}

/// Wall-clock time of each stage of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StageTimings {
    /// background, threshold, labelling, sub-pixel centres
    pub blobs: Duration,
    /// hypotheses, pose fits, scoring
    pub identify: Duration,
    /// centroid bias correction and final fit
    pub refine: Duration,
}

/// The outcome for one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Detection {
    /// identified control points, in profile order
    pub points: Vec<IdentifiedPoint>,
    /// every dark region considered (rejected ones say why)
    pub blobs: Vec<Blob>,
    /// the pose of the chosen assignment (a by-product, for seeding a pose stage)
    pub pose: Option<Pose>,
    /// score margin of the chosen assignment over the best conflicting one
    pub margin: f64,
    /// the image noise σ estimated round the blobs, intensity units (0–1)
    pub noise: f64,
    /// the assignments scored, best first (for diagnosis)
    pub alternatives: Vec<Alternative>,
    /// per-stage timings
    pub timings: StageTimings,
}

/// Largest cost (shape evidence against it, markers expected and not found) of a
/// clear verification that settles the frame without the other coarse poses'.
///
/// A coarse pose skewed by a large yaw can make the wrong shapes look right: at
/// p80 y5 t5 (480², a lost row through 5L) the seated fallback's first pose
/// (yaw 22°) verified to the pairs one off (4L, 4R, 5R read as 3L, 3R, 4R:
/// the squares' footprints skewed by the wrong yaw fitted worse than the round
/// ones), margin 30, cost 27, while the three other coarse poses verified to
/// the right pairs at cost 0. Measured on the simulated bench sweep: 3 of 490
/// winners at 240² and 4 at 480² cost over 20, none over 30, most under 10.
const SETTLED_COST: f64 = 20.0;

/// The detector for one camera and one profile; reuses its buffers between frames.
#[derive(Debug, Clone)]
pub struct Detector {
    camera: Camera,
    config: DetectConfig,
    circle: Vec<bool>,
    identifier: identify::Identifier,
    scratch: blobs::Scratch,
    fit_scratch: template::FitScratch,
    /// the pose of the last frame with identified points (see [`Detector::detect`])
    previous: Option<Pose>,
}

impl Detector {
    /// Prepares the detector: image-circle mask, marker models, the coarse pose grid.
    pub fn new(profile: &Profile, camera: &Camera, config: DetectConfig) -> Result<Self> {
        let checks = [
            (
                "threshold",
                config.blobs.threshold,
                config.blobs.threshold > 0.0 && config.blobs.threshold < 1.0,
                "0 < t < 1",
            ),
            (
                "background radius",
                config.blobs.background_radius,
                config.blobs.background_radius >= 2.0,
                "≥ 2 px",
            ),
            (
                "image circle",
                config.image_circle_deg,
                config.image_circle_deg > 10.0 && config.image_circle_deg <= 90.0,
                "10° to 90°",
            ),
            (
                "min margin",
                config.min_margin,
                config.min_margin >= 0.0,
                "≥ 0",
            ),
            (
                "shape sigma",
                config.shape_sigma,
                config.shape_sigma > 0.0,
                "> 0",
            ),
            (
                "skew sigma",
                config.skew_sigma,
                config.skew_sigma > 0.0,
                "> 0",
            ),
            (
                "position sigma",
                config.position_sigma,
                config.position_sigma > 0.0,
                "> 0",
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
        let (w, h) = (camera.width as usize, camera.height as usize);
        let cos_circle = config.image_circle_deg.to_radians().cos();
        let mut circle = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                circle.push(
                    camera
                        .unproject(u as f64, v as f64)
                        .is_some_and(|d| d.z > cos_circle),
                );
            }
        }
        Ok(Self {
            camera: *camera,
            config,
            identifier: identify::Identifier::new(profile, camera, &config),
            circle,
            scratch: blobs::Scratch::default(),
            fit_scratch: template::FitScratch::default(),
            previous: None,
        })
    }

    /// Forgets the previous frames: the next frame is identified from its own
    /// blobs alone (after a jump in a replay, or a new setting in a harness that
    /// measures frames one by one).
    pub fn forget_previous(&mut self) {
        self.previous = None;
    }

    /// The camera it was built for.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The detection stage alone: local background, adaptive threshold,
    /// connected regions, rejection (noise, the notch and shell, highlights,
    /// blobs cut by lost rows or the edge) and each blob's sub-pixel centroid,
    /// without the identification and its footprint fits. What the speed budget
    /// of "pre-processing + detection" is timed on (`cargo bench --bench
    /// detect`), and what a view of the raw detections needs.
    pub fn blobs(&mut self, image: &GrayImage) -> Result<Vec<Blob>> {
        self.check(image)?;
        Ok(blobs::detect_blobs(image, &self.circle, &self.config.blobs, &mut self.scratch).blobs)
    }

    /// Refuses an image of another size than the camera's, or whose buffers do
    /// not match its size.
    fn check(&self, image: &GrayImage) -> Result<()> {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        if image.width != w || image.height != h {
            return Err(Error::Size {
                got_w: image.width,
                got_h: image.height,
                want_w: w,
                want_h: h,
            });
        }
        if image.data.len() != w * h || image.row_valid.len() != h {
            return Err(Error::Buffer {
                what: "image data",
                len: image.data.len(),
                need: w * h,
            });
        }
        Ok(())
    }

    /// Detects and identifies the control points of one frame.
    pub fn detect(&mut self, image: &GrayImage) -> Result<Detection> {
        self.check(image)?;
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let t0 = Instant::now();
        let stage = blobs::detect_blobs(image, &self.circle, &self.config.blobs, &mut self.scratch);
        let t1 = Instant::now();
        let valid = |u: f64, v: f64| -> bool {
            let (ui, vi) = (u.round(), v.round());
            if ui < 0.0 || vi < 0.0 || ui >= w as f64 || vi >= h as f64 {
                return false;
            }
            let (ui, vi) = (ui as usize, vi as usize);
            image.row_valid[vi] && vi >= FORCE_ROWS && self.circle[vi * w + ui]
        };
        // the verification's template fits leave lost rows out themselves; a
        // footprint need only be in view
        let in_view = |u: f64, v: f64| -> bool {
            let (ui, vi) = (u.round(), v.round());
            if ui < 0.0 || vi < 0.0 || ui >= w as f64 || vi >= h as f64 {
                return false;
            }
            let (ui, vi) = (ui as usize, vi as usize);
            vi >= FORCE_ROWS && self.circle[vi * w + ui]
        };
        let outcome = self.identifier.identify(&stage, &valid);
        let t2 = Instant::now();
        // the poses verified from in this frame (see `Identifier::verify`)
        let mut tried: Vec<Pose> = Vec::new();
        let (points, pose, margin, alternatives) = match outcome {
            Some(o) => {
                // the first coarse pose whose verification is clear and settled
                // wins; a clear one with evidence against it is weighed against
                // the other coarse poses' verifications, the lowest cost taking
                // it; none clear: the best-verified one, with no points
                let min_margin = self.config.min_margin;
                let better = |v: &verify::Verified, c: &verify::Verified| match (
                    v.margin >= min_margin,
                    c.margin >= min_margin,
                ) {
                    (true, false) => true,
                    (false, true) => false,
                    // two points (one condyle's neighbours) only where no
                    // verification gives more: measured on the simulated bench
                    // sweep at 240², a clear two-point verification settling
                    // the frame took 6 markers from frames the next coarse
                    // pose identified with three or more
                    (true, true) => match (v.two_points(), c.two_points()) {
                        (false, true) => true,
                        (true, false) => false,
                        _ => v.cost < c.cost,
                    },
                    (false, false) => v.margin > c.margin,
                };
                let mut chosen: Option<verify::Verified> = None;
                for coarse in &o.coarse {
                    let Some(v) = self.identifier.verify(
                        image,
                        &self.circle,
                        &in_view,
                        stage.noise,
                        coarse,
                        &mut self.fit_scratch,
                        &mut tried,
                    ) else {
                        continue;
                    };
                    if chosen.as_ref().is_none_or(|c| better(&v, c)) {
                        chosen = Some(v);
                    }
                    if chosen.as_ref().is_some_and(|c| {
                        c.margin >= min_margin && c.cost <= SETTLED_COST && !c.two_points()
                    }) {
                        break;
                    }
                }
                match chosen {
                    Some(v) => {
                        let points = if v.margin >= self.config.min_margin {
                            v.points
                        } else {
                            Vec::new()
                        };
                        (points, Some(v.pose), v.margin, o.alternatives)
                    }
                    None => (Vec::new(), None, 0.0, o.alternatives),
                }
            }
            None => (Vec::new(), None, 0.0, Vec::new()),
        };
        // Continuity with the previous frames (issue 4): a frame whose blobs
        // leave its identities open (a lost row through a marker, a highlight
        // over one) is verified from the last identified frame's pose, which a
        // live stream at 8 fps hardly moves from. The verification is the same,
        // margin and all, so a stale pose only costs its fits. Measured on the
        // simulated bench sweep: most frames left without a pose were one of
        // the four of a setting.
        let (points, pose, margin) = match (points.is_empty(), self.previous) {
            (true, Some(previous)) => match self.identifier.verify(
                image,
                &self.circle,
                &in_view,
                stage.noise,
                &previous,
                &mut self.fit_scratch,
                &mut tried,
            ) {
                Some(v) if v.margin >= self.config.min_margin => (v.points, Some(v.pose), v.margin),
                _ => (points, pose, margin),
            },
            _ => (points, pose, margin),
        };
        if !points.is_empty() {
            self.previous = pose;
        }
        let t3 = Instant::now();
        Ok(Detection {
            noise: stage.noise,
            points,
            blobs: stage.blobs,
            pose,
            margin,
            alternatives,
            timings: StageTimings {
                blobs: t1 - t0,
                identify: t2 - t1,
                refine: t3 - t2,
            },
        })
    }
}
