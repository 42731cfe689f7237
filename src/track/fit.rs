//! The pose fit of the moving-edge tracker: contour samples projected at the
//! current pose, their edges searched along the normals, and Gauss-Newton on the
//! normal distances with Tukey's biweight (scale from the residuals' median), in
//! rounds of shrinking reach. A Gaussian prior on some pose parameters (the bench
//! platform's) adds its own terms; parameters can also be held fixed (the
//! outline alone says nothing of pitch).

use nalgebra::{Const, Matrix6, SMatrix, SVector, Vector2, Vector3};

use super::edges::{self, Kernel};
use super::model::{Feature, Sample, Sampling, Sight, Which, normal_jacobian};
use crate::camera::Camera;
use crate::lsq::Normal;
use crate::pose::refine::{ParamPrior, Params, rotation_and_derivatives};

/// Tukey's biweight constant, in units of the residuals' scale (95 % efficiency
/// on Gaussian residuals).
const TUKEY_C: f64 = 4.685;

/// Parameters of a fit: the pose `q`, then the limbs' and the outer ends' edge
/// offsets (see [`offset_index`]).
pub(crate) const NP: usize = 8;
type FitParams = SVector<f64, NP>;
type FitMatrix = SMatrix<f64, NP, NP>;

/// One edge found for one sample: the contour point and where its edge is along
/// the normal fixed at the search.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Observation {
    pub(crate) feature: Feature,
    pub(crate) p_f: Vector3<f64>,
    pub(crate) normal: Vector2<f64>,
    /// `νᵀ e` of the edge point `e`, px
    pub(crate) target: f64,
}

/// How one fit runs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FitPlan<'a> {
    /// the search reach of each round, px
    pub(crate) reaches: &'a [usize],
    /// Gauss-Newton steps per round
    pub(crate) steps: usize,
    /// contour sample spacing, px
    pub(crate) spacing_px: f64,
    /// samples on the component need at least this facing cosine
    pub(crate) min_facing: f64,
    pub(crate) which: Which,
    /// `false` holds a parameter at its start: the pose's six, then the limbs'
    /// and the outer ends' edge offsets
    pub(crate) free: [bool; NP],
    pub(crate) prior: Option<&'a ParamPrior>,
    /// how the profiles are read
    pub(crate) kernel: Kernel,
    /// an edge must be at least this strong, intensity per px
    pub(crate) min_strength: f64,
    /// the residual scale never falls below this, px
    pub(crate) scale_floor_px: f64,
    /// a sample supports the fit when its edge is this close at the end, px
    pub(crate) support_px: f64,
}

impl FitPlan<'_> {
    /// How the plan samples the contours `which`.
    pub(crate) fn sampling(&self, which: Which) -> Sampling {
        Sampling {
            spacing_px: self.spacing_px,
            min_facing: self.min_facing,
            which,
        }
    }
}

/// What a fit ended with.
#[derive(Debug, Clone)]
pub(crate) struct FitResult {
    pub(crate) q: Params,
    /// the limbs' and the outer ends' edge offsets, px
    pub(crate) offsets: [f64; 2],
    /// `Σ w JᵀJ` of the pose's parameters at the last step (px⁻² for a unit
    /// scale), with the prior's
    pub(crate) information: Matrix6<f64>,
    /// the robust scale of the residuals, px
    pub(crate) scale_px: f64,
    /// the samples of the last round whose edge lies within the plan's support
    /// distance at `q`: outline, markers
    pub(crate) supported: [usize; 2],
    /// the samples of the last round, found or not: outline, markers
    pub(crate) sampled: [usize; 2],
}

/// Scratch buffers reused between fits.
#[derive(Debug, Default, Clone)]
pub(crate) struct FitScratch {
    pub(crate) samples: Vec<Sample>,
    observations: Vec<Observation>,
    residuals: Vec<f64>,
    rows: Vec<(f64, [f64; 6])>,
    abs: Vec<f64>,
}

/// Samples the features `which` at `q` and searches every sample's edge within
/// `reach`, into `scratch.observations`.
fn observe(
    sight: &Sight<'_>,
    q: &Params,
    which: Which,
    reach: usize,
    plan: &FitPlan<'_>,
    scratch: &mut FitScratch,
) {
    sight.samples(q, plan.sampling(which), &mut scratch.samples);
    let out = &mut scratch.observations;
    out.clear();
    for s in &scratch.samples {
        if let Some(e) = edges::search(
            &sight.px,
            s.uv,
            s.normal,
            reach,
            plan.kernel,
            plan.min_strength,
        ) {
            out.push(Observation {
                feature: s.feature,
                p_f: s.p_f,
                normal: s.normal,
                target: s.normal.dot(&s.uv) + e.offset,
            });
        }
    }
}

/// The median of `|r|`, reusing `buf`.
fn median_abs(r: &[f64], buf: &mut Vec<f64>) -> f64 {
    buf.clear();
    buf.extend(r.iter().map(|x| x.abs()));
    if buf.is_empty() {
        return 0.0;
    }
    let mid = buf.len() / 2;
    let (_, m, _) = buf.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// Which edge offset, if any, an observation of `feature` carries: the limbs'
/// (index 6) and the outer ends' (index 7). A limb's edge is found inside the
/// silhouette by a distance that grows with the blur (the metal darkens towards
/// the limb like the square root of the distance from it, so the steepest slope
/// of the blurred profile lies inwards); an outer end's, on shading that falls
/// towards the lens's edge, a little inwards too. One offset per class, fitted
/// with the pose, takes what the class's edges share off the pose: their common
/// displacement still places the axis, while how wide the silhouette is, is left
/// to the markers and the notch.
fn offset_index(feature: Feature) -> Option<usize> {
    match feature {
        Feature::Limb(..) => Some(6),
        Feature::End(_) => Some(7),
        _ => None,
    }
}

/// The residuals of the observations at `p`, px; `None` if one leaves the camera.
fn residuals(
    camera: &Camera,
    obs: &[Observation],
    p: &FitParams,
    out: &mut Vec<f64>,
) -> Option<()> {
    let q: Params = p.fixed_rows::<6>(0).into();
    let d = rotation_and_derivatives(&q);
    let t = Vector3::new(q[3], q[4], q[5]);
    out.clear();
    for o in obs {
        let uv = camera.project(&(d[0] * o.p_f + t))?;
        let b = offset_index(o.feature).map_or(0.0, |k| p[k]);
        out.push(o.normal.dot(&uv) + b - o.target);
    }
    Some(())
}

/// Each observation's residual and its 1×6 pose derivative at `p`, px; `None`
/// if one leaves the camera. One projection per observation serves both the
/// robust scale and the step.
fn linearize(
    camera: &Camera,
    obs: &[Observation],
    p: &FitParams,
    rows: &mut Vec<(f64, [f64; 6])>,
    residuals: &mut Vec<f64>,
) -> Option<()> {
    let q: Params = p.fixed_rows::<6>(0).into();
    let d = rotation_and_derivatives(&q);
    let t = Vector3::new(q[3], q[4], q[5]);
    rows.clear();
    residuals.clear();
    for o in obs {
        let (uv, j6) = normal_jacobian(camera, &d, &t, &o.p_f, &o.normal)?;
        let r = o.normal.dot(&uv) + offset_index(o.feature).map_or(0.0, |k| p[k]) - o.target;
        rows.push((r, j6));
        residuals.push(r);
    }
    Some(())
}

/// One Gauss-Newton step on the linearized observations at `p`; returns the new
/// parameters and the information `Σ w JᵀJ` (plus the prior's) at `p`.
fn step(
    obs: &[Observation],
    rows: &[(f64, [f64; 6])],
    p: &FitParams,
    scale: f64,
    plan: &FitPlan<'_>,
) -> Option<(FitParams, FitMatrix)> {
    let q: Params = p.fixed_rows::<6>(0).into();
    let c = TUKEY_C * scale;
    let mut n = Normal::zeros(Const::<NP>);
    for (o, &(r, j6)) in obs.iter().zip(rows) {
        if r.abs() >= c {
            continue;
        }
        let u = r / c;
        let w = (1.0 - u * u).powi(2);
        let mut j = FitParams::zeros();
        j.fixed_rows_mut::<6>(0).copy_from_slice(&j6);
        if let Some(k) = offset_index(o.feature) {
            j[k] = 1.0;
        }
        n.add_weighted(&j, r, w);
    }
    // the prior's terms are in units of its σ, the residuals in px of the
    // scale's σ: scaled by the scale, they weigh as their σ says
    if let Some(pr) = plan.prior {
        pr.add_to(&q, &mut n, scale);
    }
    let info = n.h;
    n.hold_all_but(|k| plan.free[k]);
    // a little Levenberg damping keeps a poorly seen parameter from running off
    let delta = n.step(1e-6)?;
    Some((p + delta, info))
}

/// Fits the pose from `start`, round by round; `None` when too few edges are
/// found or a sample leaves the camera.
pub(crate) fn fit(
    sight: &Sight<'_>,
    start: &Params,
    plan: &FitPlan<'_>,
    scratch: &mut FitScratch,
) -> Option<FitResult> {
    let camera = sight.camera;
    let mut p = FitParams::zeros();
    p.fixed_rows_mut::<6>(0).copy_from(start);
    let mut info = FitMatrix::zeros();
    for &reach in plan.reaches {
        let q: Params = p.fixed_rows::<6>(0).into();
        observe(sight, &q, plan.which, reach, plan, scratch);
        if scratch.observations.len() < 8 {
            return None;
        }
        for _ in 0..plan.steps {
            linearize(
                camera,
                &scratch.observations,
                &p,
                &mut scratch.rows,
                &mut scratch.residuals,
            )?;
            // the scale of a round is at most half its reach: the first, long
            // searches find many far edges, whose median must not let them all in
            let scale = (1.4826 * median_abs(&scratch.residuals, &mut scratch.abs)).clamp(
                plan.scale_floor_px,
                (reach as f64 / 2.0).max(plan.scale_floor_px),
            );
            let (next, h) = step(&scratch.observations, &scratch.rows, &p, scale, plan)?;
            info = h;
            let moved = (next - p).abs();
            p = next;
            if moved.fixed_rows::<3>(0).amax() < 1e-6 && moved.fixed_rows::<3>(3).amax() < 1e-4 {
                break;
            }
        }
    }
    residuals(camera, &scratch.observations, &p, &mut scratch.residuals)?;
    let scale =
        (1.4826 * median_abs(&scratch.residuals, &mut scratch.abs)).max(plan.scale_floor_px);
    let mut sampled = [0usize, 0];
    for smp in &scratch.samples {
        sampled[usize::from(!smp.feature.is_outline())] += 1;
    }
    let mut found = [0usize, 0];
    for (o, r) in scratch.observations.iter().zip(&scratch.residuals) {
        if r.abs() <= plan.support_px {
            found[usize::from(!o.feature.is_outline())] += 1;
        }
    }
    Some(FitResult {
        q: p.fixed_rows::<6>(0).into(),
        offsets: [p[6], p[7]],
        information: info.fixed_view::<6, 6>(0, 0).into_owned(),
        scale_px: scale,
        supported: found,
        sampled,
    })
}

/// Each marker's image centre measured on its own: its outline's samples at the
/// fitted pose, their edges searched, and the 2-D shift of the marker's image
/// that best puts its outline on them (Tukey-weighted least squares, three
/// rounds). The control point's projection moved by that shift is the marker's
/// measured centre; its σ is the shift's, from the residuals' scale. Markers with
/// fewer than six edges found are left out.
pub(crate) fn marker_centres(
    sight: &Sight<'_>,
    q: &Params,
    plan: &FitPlan<'_>,
    scratch: &mut FitScratch,
) -> Vec<(u8, Vector2<f64>, f64)> {
    let (camera, model) = (sight.camera, sight.model);
    let which = Which {
        markers: true,
        outline: false,
    };
    let reach = plan.reaches.last().copied().unwrap_or(2);
    observe(sight, q, which, reach, plan, scratch);
    let component = model.component();
    let d = rotation_and_derivatives(q);
    let t = Vector3::new(q[3], q[4], q[5]);
    let mut out = Vec::new();
    let obs = &scratch.observations;
    let mut i = 0;
    while i < obs.len() {
        let f = obs[i].feature;
        let mut j = i + 1;
        while j < obs.len() && obs[j].feature == f {
            j += 1;
        }
        let group = &obs[i..j];
        i = j;
        let Feature::Marker(k) = f else { continue };
        if group.len() < 6 {
            continue;
        }
        // each edge's offset from the outline as projected: νᵀ(u + s) = target
        let offsets: Vec<(Vector2<f64>, f64)> = group
            .iter()
            .filter_map(|o| {
                let uv = camera.project(&(d[0] * o.p_f + t))?;
                Some((o.normal, o.target - o.normal.dot(&uv)))
            })
            .collect();
        let mut shift = Vector2::zeros();
        let mut scale = plan.scale_floor_px;
        let mut info = nalgebra::Matrix2::zeros();
        for _ in 0..3 {
            let res: Vec<f64> = offsets.iter().map(|(n, b)| n.dot(&shift) - b).collect();
            scale = (1.4826 * median_abs(&res, &mut scratch.abs)).max(plan.scale_floor_px);
            let c = TUKEY_C * scale;
            // linear in the shift: the residual `νᵀs − b` is `−b` at 0, Jacobian `ν`
            let mut normal = Normal::zeros(Const::<2>);
            for ((n, b), r) in offsets.iter().zip(&res) {
                if r.abs() < c {
                    normal.add_weighted(n, -b, (1.0 - (r / c).powi(2)).powi(2));
                }
            }
            let Some(s) = normal.step(0.0) else { break };
            shift = s;
            info = normal.h;
        }
        let Some(cov) = info.try_inverse() else {
            continue;
        };
        let m = &component.markers[k as usize];
        let Some(centre) = camera.project(&(d[0] * component.point(m.x, m.s) + t)) else {
            continue;
        };
        let sigma = (0.5 * (cov[(0, 0)] + cov[(1, 1)])).max(0.0).sqrt() * scale;
        out.push((k, centre + shift, sigma));
    }
    out
}
