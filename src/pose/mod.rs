//! The femoral pose per frame from identified control points (the paper's Sections
//! 4.2–4.4, conventions of `reference-device.md` §1 as in [`crate::geometry`]).
//!
//! # Calling it
//!
//! ```
//! use kneebench::pose::{self, ImagePoint, Method, PoseInput};
//! use kneebench::geometry::Pose;
//! use kneebench::profile::Profile;
//!
//! let profile = Profile::reference();
//! let camera = profile.camera(240, 240).unwrap();
//! let truth = Pose::from_setting(30.0, 5.0, 2.0, 37.0);
//! // what the vision stage would pass: raw (distorted) pixel centres with their 1σ
//! let points: Vec<ImagePoint> = profile
//!     .control_points()
//!     .iter()
//!     .filter_map(|c| {
//!         let uv = camera.project(&truth.femoral_to_spacer(&c.position_f))?;
//!         Some(ImagePoint { id: c.id, uv, sigma_px: 0.3, cov_px: None, footprint_width_px: None })
//!     })
//!     .collect();
//! let input = PoseInput { points: &points, camera: &camera, profile: &profile, method: Method::Refined, prior: None, constraint: None };
//! let solution = pose::solve(&input).unwrap();
//! assert!((solution.euler.pitch - 30.0).abs() < 1e-6);
//! ```
//!
//! `PoseInput::prior` (e.g. the previous frame's pose) is only one more start;
//! `PoseInput::constraint` ([`PosePrior`], e.g. [`PosePrior::bench_platform`]) adds a
//! Gaussian prior on some parameters to the refinement. Per-point `sigma_px` weights the
//! refinement and sets the reported σ. Errors ([`Error`]) say why no pose was given:
//! too few points, NaN, bad σ, unknown or repeated id, outside the lens, collinear or
//! otherwise degenerate, behind the camera, facing away (a wrong pair identity),
//! implausible residual.
//!
//! # Methods
//! - [`Method::PaperP4p`], the paper's instant pose: among the identified points, the two
//!   whole pairs whose four image points enclose the biggest area are the rectangle of an
//!   assistant frame A; the coplanar P4P is solved analytically ([`p4p`], equations
//!   11–26 and Appendix A, with the corrections listed there) on unit rays from
//!   [`Camera::unproject`], and composed with the known `[R_AF, t_AF]` by equation (10);
//!   angles by equation (5) ([`crate::geometry::euler_from_rotation`]). Exact on exact
//!   projections (to 1e-6° and 1e-6 mm, tested), but its chain amplifies pixel noise (each corner's
//!   depth comes from a different subset of equations, and (17), (19) divide by terms
//!   that can be near zero): on the reference sweep with 0.1 px noise at 240² it
//!   refuses about 5 % of the frames and errs by up to ~13° in pitch
//!   (`tests/pose/accuracy.rs` prints the table; on simulated frames, with the marker
//!   centres the tracker measures, `kneebench accuracy --method paper-p4p`).
//! - [`Method::Refined`], beyond the paper: Levenberg-Marquardt over all identified points
//!   on the reprojection error in the camera model ([`refine`], analytic Jacobians),
//!   weighted by each point's σ, started from the homography pose ([`planar`]) of the
//!   whole-pair rectangle that best explains all points, from the paper's P4P pose, from
//!   the planar mirror of each (the two-fold ambiguity of a planar target: all are kept,
//!   the lowest `χ²` wins, and the frame is flagged when a distinct minimum is within
//!   [`Limits::ambiguity_delta_chi2`]) and from the prior if given. Results that put a
//!   point behind the camera or turn its printed side away are dropped.
//!
//! Both report the ±1σ of `(θ, ψ, φ, t_x, t_y, t_z)` from `(JᵀWJ)⁻¹` (scaled by the
//! reduced `χ²` when that exceeds one; calibrated within 10 % on Gaussian pixel noise,
//! `tests/pose/noise.rs`), the RMS pixel error over all identified points, and the
//! trajectory point P in C (equation 27). A pose whose RMS error exceeds
//! [`Limits::max_rms_px_at_240`] (scaled with the image width) is refused with the reason.
//!
//! With two pairs only, the four points lie on a short arc of the condylar cylinder and a
//! pitch turn about `X_F` looks almost like a shift in `t_y, t_z`: a free pose then has a
//! pitch σ of 0.3–0.5° at 0.1 px (240²). On the bench, [`PosePrior::bench_platform`]
//! removes that (the platform fixes `φ`, `t_y`, `t_z`).
//!
//! [`trajectory`] holds the kinetic checks (symmetry, smoothness); [`accuracy`] turns
//! solutions under known settings into the statistics of `reference-device.md` §6.

// Comparisons are written `!(x > 0.0)` on purpose throughout: NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod accuracy;
pub mod p4p;
pub mod planar;
pub mod refine;
pub mod seat;
pub mod trajectory;

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::camera::Camera;
use crate::geometry::{EulerDeg, Pose};
use crate::profile::{ControlPointId, Profile};

/// Why no pose was produced.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// Fewer points than the method needs.
    #[error("pose: too few control points: {found} identified ({whole_pairs} whole pairs), {need}")]
    TooFewPoints {
        /// points given
        found: usize,
        /// pairs with both points
        whole_pairs: usize,
        /// what is needed
        need: &'static str,
    },
    /// A pixel coordinate is NaN or infinite.
    #[error("pose: point {id} has non-finite pixel coordinates ({u}, {v})")]
    NonFinite {
        /// the point
        id: ControlPointId,
        /// given u
        u: f64,
        /// given v
        v: f64,
    },
    /// A point's σ is not a positive number.
    #[error("pose: point {id} has sigma-px '{sigma}', needs a positive finite value")]
    BadSigma {
        /// the point
        id: ControlPointId,
        /// given σ
        sigma: f64,
    },
    /// A point's covariance is not positive definite.
    #[error("pose: point {id} has covariance-px '{cov:?}', needs a positive definite one")]
    BadCovariance {
        /// the point
        id: ControlPointId,
        /// given `[c_uu, c_uv, c_vv]`
        cov: [f64; 3],
    },
    /// The id is not a control point of the profile.
    #[error("pose: point {id} is not a control point of profile '{profile}'")]
    UnknownPoint {
        /// the point
        id: ControlPointId,
        /// profile name
        profile: String,
    },
    /// The same id was given twice.
    #[error("pose: point {id} is given twice")]
    Duplicate {
        /// the point
        id: ControlPointId,
    },
    /// The pixel cannot be a ray of the lens (outside its image circle).
    #[error("pose: point {id} at ({u:.2}, {v:.2}) px is outside the lens's image circle")]
    OutsideLens {
        /// the point
        id: ControlPointId,
        /// given u
        u: f64,
        /// given v
        v: f64,
    },
    /// The points do not determine a pose (collinear, parallel sides, no valid root).
    #[error("pose: degenerate configuration: {reason}")]
    Degenerate {
        /// what was degenerate
        reason: String,
    },
    /// The solved pose puts a control point behind the camera.
    #[error("pose: point {id} would be behind the camera (z = {z_mm:.3} mm)")]
    BehindCamera {
        /// the point
        id: ControlPointId,
        /// its depth
        z_mm: f64,
    },
    /// The solved pose turns a control point's printed side away from the camera (the
    /// signature of a wrong pair identity).
    #[error(
        "pose: point {id} would face away from the camera ({angle_deg:.1}° from its line of sight)"
    )]
    FacingAway {
        /// the point
        id: ControlPointId,
        /// angle between its outward surface normal and the direction to the camera
        angle_deg: f64,
    },
    /// The best pose still does not explain the points.
    #[error(
        "pose: implausible residual: rms {rms_px:.3} px over {points} points exceeds {limit_px:.3} px"
    )]
    ImplausibleResidual {
        /// RMS reprojection error
        rms_px: f64,
        /// the limit at this resolution
        limit_px: f64,
        /// points used
        points: usize,
    },
    /// The refinement found no finite pose from any start.
    #[error("pose: refinement failed: {reason}")]
    NoConvergence {
        /// why
        reason: String,
    },
    /// A trajectory could not be analysed.
    #[error("pose: trajectory: {reason}")]
    Trajectory {
        /// why
        reason: String,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// Which solver to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// the paper's analytic coplanar P4P on the biggest rectangle (Section 4.3)
    PaperP4p,
    /// Levenberg-Marquardt over all points, started from the P4P
    #[default]
    Refined,
}

/// One identified control point in the image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImagePoint {
    /// which control point
    pub id: ControlPointId,
    /// its centre, raw (distorted) full-frame pixel coordinates
    pub uv: Vector2<f64>,
    /// 1σ of each coordinate, px (the RMS of the two axes' when `cov_px` is given)
    pub sigma_px: f64,
    /// the centre's covariance `[c_uu, c_uv, c_vv]`, px², when known: the
    /// refinement then weighs each axis by it (the paper's P4P and the residual
    /// checks use `sigma_px`)
    pub cov_px: Option<[f64; 3]>,
    /// the narrowest width of the marker's image, px, when the vision stage
    /// measured it: the refinement weighs a sliver less than its covariance
    /// alone would ([`Limits::sliver_weight`])
    pub footprint_width_px: Option<f64>,
}

/// Everything one frame's pose needs.
#[derive(Debug, Clone, Copy)]
pub struct PoseInput<'a> {
    /// the identified points
    pub points: &'a [ImagePoint],
    /// the camera at the frame's resolution
    pub camera: &'a Camera,
    /// the device (control points in F, trajectory point)
    pub profile: &'a Profile,
    /// which solver
    pub method: Method,
    /// e.g. the previous frame's pose: one more start for the refinement
    pub prior: Option<&'a Pose>,
    /// known constraints as a Gaussian prior on some parameters (refinement only), e.g.
    /// [`PosePrior::bench_platform`]; `None` for a free 6-DoF pose
    pub constraint: Option<&'a PosePrior>,
}

impl<'a> PoseInput<'a> {
    /// A frame's input solved on its points alone: no other start, no prior.
    #[must_use]
    pub fn free(
        points: &'a [ImagePoint],
        camera: &'a Camera,
        profile: &'a Profile,
        method: Method,
    ) -> Self {
        Self {
            points,
            camera,
            profile,
            method,
            prior: None,
            constraint: None,
        }
    }
}

/// A Gaussian prior on pose parameters: the refinement then minimises reprojection `χ²`
/// plus `Σ ((q_k − mean_k)/σ_k)²` and reports the posterior σ.
///
/// Why: with two pairs only, the points lie on a short arc of the condylar cylinder
/// and a pitch turn about `X_F` is nearly the same image as a shift in `t_y, t_z`, so a
/// free pose has pitch σ of 0.3–0.5° at 0.1 px noise (240²). On the bench the platform
/// fixes `φ = 0`, `t_y = 0` and `t_z` = the seated height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePrior {
    /// the prior mean
    pub pose: Pose,
    /// σ of `(θ°, ψ°, φ°, t_x, t_y, t_z mm)`; `f64::INFINITY` for a free parameter
    pub sigma: [f64; 6],
}

impl PosePrior {
    /// The bench platform (`reference-device.md` §5): `φ = 0 ± sigma_deg`,
    /// `t_y = 0 ± sigma_mm`, `t_z = seated ± sigma_mm`; pitch, yaw and `t_x` free.
    #[must_use]
    pub fn bench_platform(seated_height_mm: f64, sigma_deg: f64, sigma_mm: f64) -> Self {
        Self {
            pose: Pose::from_setting(0.0, 0.0, 0.0, seated_height_mm),
            sigma: [
                f64::INFINITY,
                f64::INFINITY,
                sigma_deg,
                f64::INFINITY,
                sigma_mm,
                sigma_mm,
            ],
        }
    }

    pub(crate) fn to_params(self) -> refine::ParamPrior {
        let mut weight = refine::Params::zeros();
        for (k, s) in self.sigma.iter().enumerate() {
            let s = if k < 3 { s.to_radians() } else { *s };
            weight[k] = if s.is_finite() && s > 0.0 {
                1.0 / s
            } else {
                0.0
            };
        }
        refine::ParamPrior {
            mean: refine::params_of(&self.pose),
            weight,
        }
    }
}

/// The refinement's weight floor ([`Limits::weight_floor_px_at_240`]).
///
/// The centres' errors are not independent: the vision stage's models leave
/// errors shared by neighbouring markers (the shading, the pose the footprints are
/// drawn at), which a centre's own covariance cannot say. Weighing the sharpest
/// centres as if they were somewhat less sharp keeps the pose from leaning on
/// them more than they earn. Measured on the simulated bench sweep at 480²
/// (`kneebench accuracy`, 1960 frames), weighing by the centres' own covariance:
/// max pitch error 0.34°, RMS 0.064°; with the floor 0.032 px (0.09 px per axis on
/// the sharpest markers there) 0.31° and 0.059°; with the floor at the centres
/// themselves, as before, their σ over-reported by 1.5× (yaw).
///
/// Raised to 0.07 px with the sliver weight ([`SLIVER_WEIGHT`]): the slivers
/// weighed less, the pose leans on the markers that face the camera, whose
/// centres share the shading's errors (at p20 y−15 t10, bench 480², the face-on
/// 3L came 0.04–0.14 px off in v on five noise draws of six, all one way, and
/// pitch 0.07–0.15° off). Diagnosis harness, bench sweep at 480², two noise
/// draws, floor 0.032 / 0.05 / 0.07 / 0.1 px: max pitch error 0.156° / 0.138° /
/// 0.127° / 0.115° (draw 1), 0.194° / 0.170° / 0.140° / 0.116° (draw 2), RMS
/// pitch 0.044° / 0.040° / 0.036° / 0.031°, RMS yaw 0.021° / 0.023° / 0.024° /
/// 0.026°; at 240² 0.1 px took RMS yaw from 0.039° to 0.046° (max 0.19° → 0.24°)
/// for pitch 0.056° → 0.045°. 0.07 px gives most of the pitch for little yaw.
pub const WEIGHT_FLOOR_PX_AT_240: f64 = 0.07;

/// The refinement's sliver weight ([`Limits::sliver_weight`]), px³ at 240².
///
/// A marker seen at 70°–80° incidence images as a sliver 4–7 px (at 240²) wide,
/// whose centre rests on its two long edges: the fit's covariance (the noise's)
/// shrinks with the sliver's length, while what the footprint model leaves
/// across so narrow a shape (the edge's profile, the shading over a few
/// pixels) does not. On the simulated bench sweep at 480² (two noise draws of
/// the diagnosis, 4876 centres, errors under 1 px), the centres 5–6 px wide
/// with a fit σ under 0.08 px were off by 0.086 px RMS, 2.1× their variance,
/// and the same width with σ over 0.2 px by 0.165 px, half of it; over 10 px
/// wide the fit's σ held. So a point `w` px wide is weighed as if its σ had
/// `K / w²` px more: 0.24 px at 5 px wide, 0.06 px at 10, 0.015 px at 20.
/// Measured with `kneebench accuracy` (bench, seed 1, 1960 frames a
/// resolution), K = 0 → 6: max pitch error 0.357° → 0.236° at 240², 0.307° →
/// 0.206° at 480², RMS 0.058° → 0.043° at 480²; the diagnosis's two draws at
/// 480² gave max pitch 0.29° / 0.25° with K = 0, 0.16° / 0.19° with 6 and
/// 0.15° with 10, whose reported σ were then 2× the errors (weighing by `K`
/// changes what the pose leans on; its σ still propagate the centres' own).
pub const SLIVER_WEIGHT: f64 = 6.0;

/// The σ, px, a sliver weight `k` (px³ at 240²) adds to a centre whose footprint
/// is `width_px` wide, at `scale` = the image's width / 240: `k / w²` with `w`
/// in px at 240² (at least 1).
#[must_use]
pub fn sliver_sigma_px(k: f64, width_px: f64, scale: f64) -> f64 {
    let w240 = (width_px / scale).max(1.0);
    k / (w240 * w240) * scale
}

/// Acceptance limits of a solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// largest RMS reprojection error accepted at 240 px width (scaled with the width)
    pub max_rms_px_at_240: f64,
    /// the frame is flagged ambiguous when the mirror candidate's `χ²` is within this of
    /// the best one's
    pub ambiguity_delta_chi2: f64,
    /// iterations of the refinement per start
    pub max_iterations: usize,
    /// px at 240² (scaled with the width), added in quadrature on each axis to
    /// every point's covariance where the refinement weighs the points (not
    /// where its σ are propagated)
    pub weight_floor_px_at_240: f64,
    /// `K`, px³ at 240²: a point whose footprint is `w` px (at 240²) wide is
    /// weighed as if its σ had `K / w²` px (at 240², scaled with the width)
    /// more on each axis, in quadrature with the floor ([`SLIVER_WEIGHT`])
    pub sliver_weight: f64,
}

impl Default for Limits {
    fn default() -> Self {
        // 3 px at 240²: the vision stage's centroid bias is up to 1.5 px (spec §3); a
        // wrong pair identity moves points by tens of pixels. Δχ² 9 (3σ): with 4, an
        // eighth of the wrong picks went unflagged in tests/pose/noise.rs.
        Self {
            max_rms_px_at_240: 3.0,
            ambiguity_delta_chi2: 9.0,
            max_iterations: 30,
            weight_floor_px_at_240: WEIGHT_FLOOR_PX_AT_240,
            sliver_weight: SLIVER_WEIGHT,
        }
    }
}

/// A second local minimum kept for the planar two-fold ambiguity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alternative {
    /// its pose
    pub pose: Pose,
    /// its angles
    pub euler: EulerDeg,
    /// its whitened `χ²`
    pub chi2: f64,
    /// its RMS pixel error
    pub rms_px: f64,
}

/// One frame's pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSolution {
    /// `[R_CF, t_CF]`
    pub pose: Pose,
    /// `θ, ψ, φ` in degrees
    pub euler: EulerDeg,
    /// ±1σ of `(θ°, ψ°, φ°, t_x, t_y, t_z mm)`; infinite where not determined
    pub sigma: [f64; 6],
    /// the pairs of the points the pose used, ascending
    pub pairs_used: Vec<u8>,
    /// RMS reprojection error over all identified points, px
    pub rms_px: f64,
    /// whitened `χ²` over all identified points
    pub chi2: f64,
    /// the mirror candidate is nearly as good: the pose may be the wrong one of two
    pub ambiguity_flag: bool,
    /// the best distinct other candidate, if any
    pub alternative: Option<Alternative>,
    /// P in C, mm (equation 27)
    pub trajectory_point_c: Vector3<f64>,
    /// the method that produced it
    pub method: Method,
    /// the pairs of the rectangle that started it (P4P)
    pub rectangle: Option<(u8, u8)>,
}

/// Solves one frame with the default [`Limits`].
pub fn solve(input: &PoseInput<'_>) -> Result<PoseSolution> {
    solve_with(input, &Limits::default())
}

struct Checked {
    /// per input point, its position in F, pixel and σ
    observations: Vec<refine::Observation>,
    /// per input point, its unit ray in C
    rays: Vec<Vector3<f64>>,
    /// pairs with both points: (pair, index of L, index of R)
    whole_pairs: Vec<(u8, usize, usize)>,
}

fn check(input: &PoseInput<'_>) -> Result<Checked> {
    let cps = input.profile.control_points();
    let mut observations = Vec::with_capacity(input.points.len());
    for i in 0..input.points.len() {
        observations.push(observation_of(input, &cps, i)?);
    }
    let mut rays = Vec::with_capacity(input.points.len());
    for p in input.points {
        rays.push(ray_of(input, p)?);
    }
    let mut whole_pairs = Vec::with_capacity(input.points.len() / 2);
    for i in 0..input.points.len() {
        if let Some(pair) = whole_pair_at(input.points, i) {
            whole_pairs.push(pair);
        }
    }
    whole_pairs.sort_unstable();
    Ok(Checked {
        observations,
        rays,
        whole_pairs,
    })
}

/// Input point `i` checked (finite, σ, not repeated, a control point of the profile
/// `cps`) with its position in F.
#[inline]
fn observation_of(
    input: &PoseInput<'_>,
    cps: &[crate::profile::ControlPoint],
    i: usize,
) -> Result<refine::Observation> {
    let p = &input.points[i];
    if !(p.uv.x.is_finite() && p.uv.y.is_finite()) {
        return Err(Error::NonFinite {
            id: p.id,
            u: p.uv.x,
            v: p.uv.y,
        });
    }
    if !(p.sigma_px.is_finite() && p.sigma_px > 0.0) {
        return Err(Error::BadSigma {
            id: p.id,
            sigma: p.sigma_px,
        });
    }
    if input.points[..i].iter().any(|o| o.id == p.id) {
        return Err(Error::Duplicate { id: p.id });
    }
    let cp = cps
        .iter()
        .find(|c| c.id == p.id)
        .ok_or_else(|| Error::UnknownPoint {
            id: p.id,
            profile: input.profile.name.clone(),
        })?;
    match p.cov_px {
        None => Ok(refine::Observation::isotropic(
            cp.position_f,
            p.uv,
            p.sigma_px,
        )),
        Some(cov) => refine::Observation::with_covariance(cp.position_f, p.uv, cov)
            .ok_or(Error::BadCovariance { id: p.id, cov }),
    }
}

/// The unit ray of `p`, or why it has none.
fn ray_of(input: &PoseInput<'_>, p: &ImagePoint) -> Result<Vector3<f64>> {
    input
        .camera
        .unproject(p.uv.x, p.uv.y)
        .ok_or(Error::OutsideLens {
            id: p.id,
            u: p.uv.x,
            v: p.uv.y,
        })
}

/// `(pair, index of L, index of R)` when point `i` is the left point of a whole pair.
fn whole_pair_at(points: &[ImagePoint], i: usize) -> Option<(u8, usize, usize)> {
    let p = &points[i];
    if p.id.right {
        return None;
    }
    points
        .iter()
        .position(|o| o.id.pair == p.id.pair && o.id.right)
        .map(|j| (p.id.pair, i, j))
}

/// The four input indices `C1 = iL, C2 = iR, C3 = jR, C4 = jL` of the two whole pairs
/// whose image quadrilateral has the biggest area (Section 4.3).
fn biggest_rectangle(
    points: &[ImagePoint],
    whole: &[(u8, usize, usize)],
) -> Result<((u8, u8), [usize; 4])> {
    // (area, pairs, corner indices)
    type Candidate = (f64, (u8, u8), [usize; 4]);
    let mut best: Option<Candidate> = None;
    for (a, &(pi, il, ir)) in whole.iter().enumerate() {
        for &(pj, jl, jr) in &whole[a + 1..] {
            let idx = [il, ir, jr, jl];
            let c: [Vector2<f64>; 4] = idx.map(|k| points[k].uv);
            // shoelace
            let mut twice = 0.0;
            for k in 0..4 {
                let (p, q) = (c[k], c[(k + 1) % 4]);
                twice += p.x * q.y - q.x * p.y;
            }
            let area = 0.5 * twice.abs();
            if best.as_ref().is_none_or(|b| area > b.0) {
                best = Some((area, (pi, pj), idx));
            }
        }
    }
    let (area, pairs, idx) = best.ok_or(Error::TooFewPoints {
        found: points.len(),
        whole_pairs: whole.len(),
        need: "the paper's P4P needs two whole pairs",
    })?;
    // A square has area / perimeter² = 1/16; a sliver below 1e-3 of that is collinear.
    // (The perimeter of the winner only: four square roots per candidate were a tenth
    // of the P4P's time.)
    let c: [Vector2<f64>; 4] = idx.map(|k| points[k].uv);
    let perimeter: f64 = (0..4).map(|k| (c[(k + 1) % 4] - c[k]).norm()).sum();
    if !(area > 1e-3 / 16.0 * perimeter * perimeter && area > 1e-6) {
        return Err(Error::Degenerate {
            reason: format!(
                "the rectangle of pairs {} and {} is collinear in the image (area {area:.3e} px²)",
                pairs.0, pairs.1
            ),
        });
    }
    Ok((pairs, idx))
}

/// The paper's instant pose from the rectangle `idx` (equations 10–26).
fn paper_p4p(
    rays: &[Vector3<f64>],
    observations: &[refine::Observation],
    idx: [usize; 4],
) -> Result<Pose> {
    // unit rays from Camera::unproject (checked in `check`)
    let rays = idx.map(|i| rays[i]);
    let corners_f = idx.map(|i| observations[i].position_f);
    let side1 = corners_f[1] - corners_f[0];
    let side2 = corners_f[3] - corners_f[0];
    let diagonal = corners_f[2] - corners_f[0];
    let (d1, d2) = (side1.norm(), side2.norm());
    if !(d1 > 0.0 && d2 > 0.0)
        || side1.dot(&side2).abs() > 1e-6 * d1 * d2
        || (diagonal - side1 - side2).norm() > 1e-6 * (d1 + d2)
    {
        return Err(Error::Degenerate {
            reason: "the chosen pairs do not form a rectangle in the profile".into(),
        });
    }
    let corners_c = p4p::solve_rectangle(&rays, d1, d2)?;
    // (25), (26): the frame A seen from C; the same frame from the profile's geometry
    let (axes_c, origin_c) = p4p::rectangle_frame(&corners_c)?;
    let (axes_f, origin_f) = p4p::rectangle_frame(&corners_f)?;
    let r_ca: Matrix3<f64> = axes_c.transpose(); // (8): C_A = R_CA (C_C − t_CA)
    let t_ca = origin_c;
    let r_af = axes_f; // (7): C_F = R_AF (C_A − t_AF)
    let t_af = -axes_f.transpose() * origin_f;
    // (10)
    let pose = Pose {
        rotation: r_af * r_ca,
        translation: r_ca.transpose() * t_af + t_ca,
    };
    if !(pose.rotation.iter().all(|v| v.is_finite())
        && pose.translation.iter().all(|v| v.is_finite()))
    {
        return Err(Error::Degenerate {
            reason: "the P4P pose is not finite".into(),
        });
    }
    Ok(pose)
}

/// Every identified point must be in front of the camera and show it its printed side:
/// the outward normal of the condylar cylinder (about `X_F`) within 100° of the line of
/// sight (10° beyond grazing, for noise on the most oblique markers).
fn physically_possible(
    input: &PoseInput<'_>,
    observations: &[refine::Observation],
    pose: &Pose,
) -> Result<()> {
    for (p, o) in input.points.iter().zip(observations) {
        let f = &o.position_f;
        let c = pose.femoral_to_spacer(f);
        if !(c.z > 0.0) {
            return Err(Error::BehindCamera {
                id: p.id,
                z_mm: c.z,
            });
        }
        let Some(normal_f) = Vector3::new(0.0, f.y, f.z).try_normalize(1e-12) else {
            continue;
        };
        let normal_c = pose.rotation.transpose() * normal_f;
        let cos = normal_c.dot(&(-c)) / c.norm();
        if !(cos > -(10f64.to_radians().sin())) {
            return Err(Error::FacingAway {
                id: p.id,
                angle_deg: cos.clamp(-1.0, 1.0).acos().to_degrees(),
            });
        }
    }
    Ok(())
}

/// The planar mirror of `pose`: the rectangle's plane reflected about the line of sight
/// to its centre, turning about that centre. For a plane seen under perspective the
/// reprojection error has a second local minimum near there.
fn planar_mirror(pose: &Pose, corners_f: &[Vector3<f64>; 4]) -> Option<Pose> {
    let corners_c = corners_f.map(|c| pose.femoral_to_spacer(&c));
    let (axes, centre) = p4p::rectangle_frame(&corners_c).ok()?;
    let n = axes.column(2).into_owned();
    let sight = centre.try_normalize(1e-12)?;
    let mirrored = sight * (2.0 * n.dot(&sight)) - n;
    let axis = n.cross(&mirrored);
    let angle = axis.norm().atan2(n.dot(&mirrored));
    let q = nalgebra::Rotation3::from_scaled_axis(axis.try_normalize(1e-12)? * angle).into_inner();
    // p' = Q (p − centre) + centre with p = R_CFᵀ p_F + t
    Some(Pose {
        rotation: pose.rotation * q.transpose(),
        translation: q * (pose.translation - centre) + centre,
    })
}

/// A point this many of its own σ off the refined pose (and more than
/// [`OUTLIER_MIN_PX`]) is taken for a centre the detector got wrong.
const OUTLIER_Z: f64 = 6.0;

/// Smallest pixel offset (at 240²) taken for an outlier, whatever the σ.
const OUTLIER_MIN_PX: f64 = 0.6;

/// A frame whose weighted `χ²` exceeds this many times its degrees of freedom
/// has each point left out in turn ([`solve_with`]).
const OUTLIER_FRAME_CHI2_PER_DOF: f64 = 3.0;

/// How much of its frame's `χ²` a point left out must explain (a five-σ point).
const OUTLIER_CHI2_DROP: f64 = 25.0;

/// Solves one frame.
///
/// With [`Method::Refined`] a centre the detector got wrong is left out and the
/// frame solved again, while enough points remain (at most twice): one bad
/// centre among four to six would otherwise bend the whole pose (a
/// least-squares fit spreads it). A centre is taken for wrong when it lies
/// more than [`OUTLIER_Z`] of its σ off the pose, or, in a frame whose `χ²` is
/// implausible ([`OUTLIER_FRAME_CHI2_PER_DOF`]), when leaving it out drops the
/// `χ²` by more than [`OUTLIER_CHI2_DROP`] and the pose of the others puts it
/// over [`OUTLIER_MIN_PX`] off. The second test is the one a bad centre cannot
/// hide from by pulling the pose its way: measured on the simulated bench sweep
/// at 480², slivers at 73–78° incidence fitted 1.6–2.8 px (at 240²) off across
/// their width, σ 0.2 px, kept only 4–5σ of residual at the pose they bent,
/// and put the pitch 0.5–1.0° off.
pub fn solve_with(input: &PoseInput<'_>, limits: &Limits) -> Result<PoseSolution> {
    let mut solution = solve_all(input, limits)?;
    if input.method != Method::Refined {
        return Ok(solution);
    }
    let need = if input.constraint.is_some() { 3 } else { 4 };
    let free = 6 - input.constraint.map_or(0, |c| c.to_params().terms());
    let cps = input.profile.control_points();
    let min_px = OUTLIER_MIN_PX * f64::from(input.camera.width) / 240.0;
    let residual_px = |pose: &Pose, p: &ImagePoint| -> Option<f64> {
        let pf = cps.iter().find(|c| c.id == p.id)?.position_f;
        let pr = input.camera.project(&pose.femoral_to_spacer(&pf))?;
        Some((pr - p.uv).norm())
    };
    // the others solved again, started from the pose of all as well (without a
    // prior, a point of a pair left out leaves the paper's rectangle undefined)
    let without = |points: &[ImagePoint], i: usize, from: &Pose| {
        let mut fewer = points.to_vec();
        fewer.remove(i);
        let again = PoseInput {
            points: &fewer,
            prior: input.prior.or(Some(from)),
            ..*input
        };
        solve_all(&again, limits).ok().map(|s| (s, fewer))
    };
    let mut points = input.points.to_vec();
    for _ in 0..2 {
        if points.len() <= need {
            break;
        }
        let worst = points
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                let r = residual_px(&solution.pose, p)?;
                Some((i, r, r / p.sigma_px))
            })
            .max_by(|a, b| a.2.total_cmp(&b.2));
        let Some((i, r, z)) = worst else { break };
        let dof = (2 * points.len()).saturating_sub(free).max(1);
        let next = if z > OUTLIER_Z && r > min_px {
            without(&points, i, &solution.pose).filter(|(s, _)| s.chi2 < solution.chi2)
        } else if solution.chi2 > OUTLIER_FRAME_CHI2_PER_DOF * dof as f64 {
            (0..points.len())
                .filter_map(|i| {
                    let (s, fewer) = without(&points, i, &solution.pose)?;
                    let r = residual_px(&s.pose, &points[i])?;
                    (r > min_px).then_some((s, fewer))
                })
                .max_by(|a, b| b.0.chi2.total_cmp(&a.0.chi2))
                .filter(|(s, _)| solution.chi2 - s.chi2 > OUTLIER_CHI2_DROP)
        } else {
            None
        };
        let Some((s, fewer)) = next else { break };
        solution = s;
        points = fewer;
    }
    Ok(solution)
}

/// Solves one frame on all its points.
fn solve_all(input: &PoseInput<'_>, limits: &Limits) -> Result<PoseSolution> {
    if input.method == Method::PaperP4p {
        return solve_paper(input, limits);
    }
    let checked = check(input)?;
    let observations = &checked.observations;
    let rectangle = if checked.whole_pairs.len() >= 2 || input.prior.is_none() {
        Some(biggest_rectangle(input.points, &checked.whole_pairs)?)
    } else {
        None
    };
    // the refinement has other starts when the paper's chain fails on noisy rays
    let p4p_pose = rectangle.and_then(|(_, idx)| paper_p4p(&checked.rays, observations, idx).ok());
    let rect = Rect {
        rectangle,
        p4p_pose,
    };
    let solution = refined_solution(input, limits, &checked, observations, &rect)?;
    accept(input, limits, observations, solution)
}

/// The checks every solution passes (in front of the camera, printed side towards it,
/// a plausible residual); infinite σ where not finite.
fn accept(
    input: &PoseInput<'_>,
    limits: &Limits,
    observations: &[refine::Observation],
    mut solution: PoseSolution,
) -> Result<PoseSolution> {
    physically_possible(input, observations, &solution.pose)?;
    let limit_px = limits.max_rms_px_at_240 * f64::from(input.camera.width) / 240.0;
    if !(solution.rms_px <= limit_px) {
        return Err(Error::ImplausibleResidual {
            rms_px: solution.rms_px,
            limit_px,
            points: input.points.len(),
        });
    }
    solution.sigma = solution
        .sigma
        .map(|s| if s.is_finite() { s } else { f64::INFINITY });
    Ok(solution)
}

/// Frames with up to this many points take [`solve_paper`]'s path without heap
/// allocations (the reference profile has ten control points; more points than the
/// profile has are refused as repeated or unknown, on the general path).
const PAPER_MAX_POINTS: usize = 10;

/// [`Method::PaperP4p`] on one frame: the checks of `check` in the same order, into
/// fixed arrays (the five `Vec`s of the general path were 5 % of the P4P's 2 µs, perf
/// on `cargo bench --bench pose`, `paper_p4p_solve_noisy_240`).
fn solve_paper(input: &PoseInput<'_>, limits: &Limits) -> Result<PoseSolution> {
    let n = input.points.len();
    if n > PAPER_MAX_POINTS {
        let checked = check(input)?;
        return paper_on(
            input,
            limits,
            &checked.observations,
            &checked.rays,
            &checked.whole_pairs,
        );
    }
    let cps = input.profile.control_points();
    let mut observations =
        [refine::Observation::isotropic(Vector3::zeros(), Vector2::zeros(), 1.0); PAPER_MAX_POINTS];
    for (i, o) in observations[..n].iter_mut().enumerate() {
        *o = observation_of(input, &cps, i)?;
    }
    let mut rays = [Vector3::zeros(); PAPER_MAX_POINTS];
    for (r, p) in rays.iter_mut().zip(input.points) {
        *r = ray_of(input, p)?;
    }
    // distinct ids: a whole pair takes two of the points
    let mut whole = [(0, 0, 0); PAPER_MAX_POINTS / 2];
    let mut n_whole = 0;
    for i in 0..n {
        if let Some(pair) = whole_pair_at(input.points, i) {
            whole[n_whole] = pair;
            n_whole += 1;
        }
    }
    // by pair, as `check` (insertion: `sort_unstable` on these two or three was 2 % of
    // the P4P in perf)
    for k in 1..n_whole {
        let mut j = k;
        while j > 0 && whole[j - 1] > whole[j] {
            whole.swap(j - 1, j);
            j -= 1;
        }
    }
    paper_on(
        input,
        limits,
        &observations[..n],
        &rays[..n],
        &whole[..n_whole],
    )
}

/// [`Method::PaperP4p`] on checked points: the biggest rectangle, its pose, σ, checks.
fn paper_on(
    input: &PoseInput<'_>,
    limits: &Limits,
    observations: &[refine::Observation],
    rays: &[Vector3<f64>],
    whole_pairs: &[(u8, usize, usize)],
) -> Result<PoseSolution> {
    let (pairs, idx) = biggest_rectangle(input.points, whole_pairs)?;
    let pose = paper_p4p(rays, observations, idx)?;
    let solution = paper_solution(input, observations, (pairs, idx), pose)?;
    accept(input, limits, observations, solution)
}

/// The rectangle chosen and the paper's pose on it.
struct Rect {
    rectangle: Option<((u8, u8), [usize; 4])>,
    p4p_pose: Option<Pose>,
}

/// [`Method::PaperP4p`]: the analytic pose, with σ from its four points.
fn paper_solution(
    input: &PoseInput<'_>,
    observations: &[refine::Observation],
    (pairs, idx): ((u8, u8), [usize; 4]),
    pose: Pose,
) -> Result<PoseSolution> {
    let n = input.points.len();
    let euler = pose.euler();
    let t = pose.translation;
    // refine::params_of without computing the angles twice
    let q = refine::params_of_parts(&euler, &t);
    // σ from the four points the pose used and their given σ, scaled by the reduced
    // χ² of all the points at the P4P pose when that exceeds 1. The analytic P4P is
    // not the least-squares pose of its four points, and its error is far more than
    // their information says where they are nearly degenerate; the other points
    // see it. Measured on the simulated bench sweep (`kneebench accuracy`): unscaled,
    // RMS of error/σ 3.9–8.2 for pitch, yaw and t_x at 240² and 480².
    let (variance, chi2, sq) = refine::p4p_variance(input.camera, observations, &q, idx)
        .ok_or_else(|| Error::Degenerate {
            reason: "the P4P pose puts a point outside the camera's domain".into(),
        })?;
    let variance = variance.map(|v| v * refine::reduced_chi2_scale(chi2, 2 * n));
    Ok(build(
        input,
        (pose, euler),
        variance.as_ref(),
        vec![pairs.0, pairs.1],
        (sq / n as f64).sqrt(),
        chi2,
        Method::PaperP4p,
        Some(pairs),
    ))
}

/// The starts of the refinement: the homography pose of the whole-pair rectangle that
/// best explains all points and its planar mirror, the paper's P4P pose and its
/// mirror, and the prior.
fn refinement_starts(
    input: &PoseInput<'_>,
    checked: &Checked,
    observations: &[refine::Observation],
    rect: &Rect,
) -> Vec<Pose> {
    let chi2_at = |pose: &Pose| {
        refine::normal_equations(input.camera, observations, &refine::params_of(pose))
            .map_or(f64::INFINITY, |(_, _, chi2, _)| chi2)
    };
    let mut starts = Vec::with_capacity(5);
    let rays = &checked.rays;
    let whole = &checked.whole_pairs;
    let mut best: Option<(f64, Pose, [usize; 4])> = None;
    for (a, &(_, il, ir)) in whole.iter().enumerate() {
        for &(_, jl, jr) in &whole[a + 1..] {
            let idx = [il, ir, jr, jl];
            let corners_f = idx.map(|i| checked.observations[i].position_f);
            let Some(pose) = planar::homography_pose(&idx.map(|i| rays[i]), &corners_f) else {
                continue;
            };
            let chi2 = chi2_at(&pose);
            if best.as_ref().is_none_or(|b| chi2 < b.0) {
                best = Some((chi2, pose, idx));
            }
        }
    }
    let mut with_mirror = |pose: Pose, idx: [usize; 4]| {
        starts.push(pose);
        if let Some(m) = planar_mirror(&pose, &idx.map(|i| checked.observations[i].position_f)) {
            starts.push(m);
        }
    };
    // The paper's P4P pose is kept as a start next to the homography: on noisy rays it
    // often lands in the other basin of a two-pair frame, which the mirror of the
    // homography pose does not always reach (tests/pose/noise.rs).
    if let Some((_, pose, idx)) = best {
        with_mirror(pose, idx);
    }
    if let (Some(pose), Some((_, idx))) = (rect.p4p_pose, rect.rectangle) {
        with_mirror(pose, idx);
    }
    if let Some(prior) = input.prior {
        starts.push(*prior);
    }
    starts
}

/// [`Method::Refined`]: LM from the P4P pose, its planar mirror and the prior.
fn refined_solution(
    input: &PoseInput<'_>,
    limits: &Limits,
    checked: &Checked,
    observations: &[refine::Observation],
    rect: &Rect,
) -> Result<PoseSolution> {
    let n = input.points.len();
    let rectangle = rect.rectangle;

    // Six parameters: four points (eight equations), or two under a constraint
    // that pins three parameters (the bench platform's φ, t_y, t_z), which leaves
    // four equations for three free parameters (a whole pair, or a marker of
    // each of two pairs on one condyle: either fixes pitch, yaw and t_x).
    let need = if input.constraint.is_some() { 2 } else { 4 };
    // Two markers of different pairs leave more than one seated pose that
    // projects them exactly (measured on the reference sweep: poses 12° and
    // 34° off); a whole pair has only the one.
    let loose_two = n == 2 && checked.whole_pairs.is_empty();
    if n < need || loose_two {
        return Err(Error::TooFewPoints {
            found: n,
            whole_pairs: checked.whole_pairs.len(),
            need: if input.constraint.is_some() {
                "the refinement needs at least 3 points under a constraint, or a whole pair"
            } else {
                "the refinement needs at least 4 points"
            },
        });
    }
    let starts = refinement_starts(input, checked, observations, rect);
    let constraint = input.constraint.map(|c| c.to_params());
    // every point weighed as if its σ had the weight floor more (in quadrature);
    // the pose's σ still propagates the points' own (the sandwich below)
    let scale = f64::from(input.camera.width) / 240.0;
    let floor = limits.weight_floor_px_at_240 * scale;
    let weighted: Vec<refine::Observation> = observations
        .iter()
        .zip(input.points)
        .map(|(o, p)| {
            let sliver = p
                .footprint_width_px
                .map_or(0.0, |w| sliver_sigma_px(limits.sliver_weight, w, scale));
            o.with_weight_floor(floor.hypot(sliver))
        })
        .collect();
    let observations = &weighted[..];
    // Results that are not physically possible are dropped, keeping the first reason to
    // report when nothing is left.
    let mut first_reason: Option<Error> = None;
    let mut candidates: Vec<refine::Refined> = Vec::with_capacity(starts.len());
    for start in &starts {
        let Some(r) = refine::levenberg_marquardt(
            input.camera,
            observations,
            &refine::params_of(start),
            limits.max_iterations,
            constraint.as_ref(),
        ) else {
            continue;
        };
        if !(r.params.iter().all(|v| v.is_finite()) && r.chi2.is_finite()) {
            continue;
        }
        match physically_possible(input, &checked.observations, &refine::pose_of(&r.params)) {
            Ok(()) => candidates.push(r),
            Err(e) => {
                first_reason.get_or_insert(e);
            }
        }
    }
    if candidates.is_empty() {
        return Err(first_reason.unwrap_or_else(|| Error::NoConvergence {
            reason: format!("no finite pose from {} starts", starts.len()),
        }));
    }
    candidates.sort_by(|a, b| a.chi2.total_cmp(&b.chi2));
    let best = candidates[0];
    let best_pose = refine::pose_of(&best.params);
    let alternative = candidates[1..]
        .iter()
        .find(|c| {
            // a distinct minimum: more than 2σ away in the joint metric of the best
            // one's information (closer is the same minimum, met from another start)
            let mut d = c.params - best.params;
            for k in 0..3 {
                d[k] = refine::wrap_angle(d[k]);
            }
            (d.transpose() * best.information * d)[(0, 0)] > 4.0
        })
        .map(|c| {
            let pose = refine::pose_of(&c.params);
            Alternative {
                pose,
                euler: pose.euler(),
                chi2: c.chi2,
                rms_px: c.rms_px,
            }
        });
    let free = 6 - constraint.as_ref().map_or(0, refine::ParamPrior::terms);
    let variance = refine::weighted_covariance_diagonal(
        input.camera,
        observations,
        &best.params,
        &best.information,
        free,
    );
    let mut pairs: Vec<u8> = input.points.iter().map(|p| p.id.pair).collect();
    pairs.sort_unstable();
    pairs.dedup();
    let mut s = build(
        input,
        (best_pose, best_pose.euler()),
        variance.as_ref(),
        pairs,
        best.rms_px,
        best.chi2,
        Method::Refined,
        rectangle.map(|r| r.0),
    );
    s.ambiguity_flag =
        alternative.is_some_and(|a| a.chi2 - best.chi2 < limits.ambiguity_delta_chi2);
    s.alternative = alternative;
    Ok(s)
}

#[allow(clippy::too_many_arguments)]
fn build(
    input: &PoseInput<'_>,
    (pose, euler): (Pose, EulerDeg),
    variance: Option<&nalgebra::Vector6<f64>>,
    pairs_used: Vec<u8>,
    rms_px: f64,
    chi2: f64,
    method: Method,
    rectangle: Option<(u8, u8)>,
) -> PoseSolution {
    let sigma = variance.map_or([f64::INFINITY; 6], |c| {
        let mut s = [0.0; 6];
        for (i, v) in s.iter_mut().enumerate() {
            let sd = c[i].max(0.0).sqrt();
            *v = if i < 3 { sd.to_degrees() } else { sd };
        }
        s
    });
    PoseSolution {
        pose,
        euler,
        sigma,
        pairs_used,
        rms_px,
        chi2,
        ambiguity_flag: false,
        alternative: None,
        trajectory_point_c: pose.femoral_to_spacer(&input.profile.trajectory_point()),
        method,
        rectangle,
    }
}
