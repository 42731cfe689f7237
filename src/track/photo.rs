//! The photometric refinement: the component's predicted contours fitted to the
//! pixels themselves rather than to edges found one by one.
//!
//! Each contour sample reads the intensity profile across its contour once, at the
//! starting pose: `P(k)` at `k = −W … W` px along its normal (each step the mean
//! of a few reads along the contour). The profile is modelled as a blurred step on
//! a sloping background,
//!
//! `m(k) = a + b k + c Φ((k − o) / s)`,
//!
//! where `o` is where the pose puts the contour along the normal (relative to the
//! starting pose), `s` the blur (one for the frame, fitted), and `a`, `b`, `c` the
//! sample's own level, shading slope and contrast (linear least squares for given
//! `o` and `s`; the contrast is held non-negative, the polarity the contour
//! predicts). The pose, the blur and the limbs' and outer ends' offsets (see
//! [`super::fit`]) are fitted by Gauss-Newton on all profiles at once, each
//! sample's nuisances refitted at every step (variable projection, with Kaufman's
//! simplification of the Jacobian). A sample's weight is its contrast squared over
//! the noise, so weak edges weigh little instead of being cut by a threshold, and a
//! sample whose profile the step does not explain (two edges in the window, a
//! highlight) is down-weighted by Tukey's biweight on its residual.
//!
//! This is the least-squares fit of the predicted appearance to the pixels; it
//! needs a start within a pixel or so, which the edge fit gives.

use nalgebra::{Const, Matrix3, SMatrix, SVector, Vector2, Vector3};

use super::model::{Feature, Sample, Sampling, Sight, Which, normal_jacobian};
use crate::lsq::Normal;
use crate::pose::refine::{ParamPrior, Params, rotation_and_derivatives};

/// The pose (6), the limbs' and outer ends' offsets (2), the blur of the
/// printed and cut edges (markers, notch, ends) and the limbs' (2): a limb's
/// profile is not a step (the metal darkens towards it), and the step that fits
/// it best is wider.
const NP: usize = 10;
type PhotoParams = SVector<f64, NP>;
type PhotoMatrix = SMatrix<f64, NP, NP>;

/// Tukey's biweight constant on a sample's residual RMS in noise units.
const TUKEY_C: f64 = 4.685;

/// The longest profile half-width, steps.
pub(crate) const MAX_HALF: usize = 12;

/// How the refinement runs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PhotoPlan<'a> {
    /// profile half-width `W`, px
    pub(crate) half: usize,
    /// reads per step along the contour, one pixel apart
    pub(crate) reads: usize,
    /// contour sample spacing, px
    pub(crate) spacing_px: f64,
    pub(crate) min_facing: f64,
    /// the blur σ to start from, px
    pub(crate) blur_px: f64,
    /// Gauss-Newton steps
    pub(crate) steps: usize,
    /// the image noise σ
    pub(crate) noise: f64,
    /// `false` holds a pose parameter (θ, ψ, φ, t)
    pub(crate) free: [bool; 6],
    pub(crate) prior: Option<&'a ParamPrior>,
}

/// What the refinement found.
#[derive(Debug, Clone)]
pub(crate) struct PhotoResult {
    pub(crate) q: Params,
    /// the pose's information (`Σ w JᵀJ` over the residuals in units of their
    /// robust scale), with the prior's
    pub(crate) information: nalgebra::Matrix6<f64>,
}

/// One sample's profile.
#[derive(Debug, Clone)]
struct Profile {
    feature: Feature,
    p_f: Vector3<f64>,
    normal: Vector2<f64>,
    /// `νᵀ u` at the starting pose
    base: f64,
    values: [f64; 2 * MAX_HALF + 1],
}

/// Reused buffers.
#[derive(Debug, Default, Clone)]
pub(crate) struct PhotoScratch {
    samples: Vec<Sample>,
    profiles: Vec<Profile>,
}

fn blur_index(feature: Feature) -> usize {
    if matches!(feature, Feature::Limb(..)) {
        9
    } else {
        8
    }
}

fn offset_index(feature: Feature) -> Option<usize> {
    match feature {
        Feature::Limb(..) => Some(6),
        Feature::End(_) => Some(7),
        _ => None,
    }
}

/// `Φ(x)` and the normal density `N(x)`.
fn phi_and_pdf(x: f64) -> (f64, f64) {
    let pdf = (-0.5 * x * x).exp() * 0.398_942_280_401_432_7;
    let t = 1.0 / (1.0 + 0.231_641_9 * x.abs());
    let tail = pdf
        * t
        * (0.319_381_530
            + t * (-0.356_563_782
                + t * (1.781_477_937 + t * (-1.821_255_978 + t * 1.330_274_429))));
    (if x >= 0.0 { 1.0 - tail } else { tail }, pdf)
}

/// The nuisances `(a, b, c)` of one profile whose step takes the values `f` (the
/// blurred step `Φ((k − o)/s)` at each of its points), its residuals' sum of
/// squares and `(XᵀX)⁻¹` of its design `X = [1, k, f]` (for the projection of the
/// pose's derivatives, see [`refine`]); `c` is held at 0 where the fit would make
/// it negative, and then there is no design to return.
fn nuisances(
    values: &[f64],
    f: &[f64],
    half: usize,
) -> Option<([f64; 3], f64, Option<Matrix3<f64>>)> {
    // linear in the nuisances: the residual `xᵀβ − y` is `−y` at 0, Jacobian `x`
    let mut n = Normal::zeros(Const::<3>);
    for (i, (&y, &f)) in values.iter().zip(f).enumerate().take(2 * half + 1) {
        let k = i as f64 - half as f64;
        n.add(&Vector3::new(1.0, k, f), -y);
    }
    // the sum of squares at the solution: `yᵀy − βᵀXᵀy`
    let beta = n.step(0.0)?;
    if beta[2] >= 0.0 {
        let ssr = (n.chi2 + beta.dot(&n.g)).max(0.0);
        return Some(([beta[0], beta[1], beta[2]], ssr, n.h.try_inverse()));
    }
    // no step of the predicted polarity: the line alone
    let line = Normal {
        h: n.h.fixed_view::<2, 2>(0, 0).into_owned(),
        g: n.g.fixed_rows::<2>(0).into_owned(),
        chi2: n.chi2,
    };
    let b2 = line.step(0.0)?;
    let ssr = (line.chi2 + b2.dot(&line.g)).max(0.0);
    Some(([b2[0], b2[1], 0.0], ssr, None))
}

/// Refines the pose `q0` on the profiles read at it.
pub(crate) fn refine(
    sight: &Sight<'_>,
    q0: &Params,
    offsets0: [f64; 2],
    plan: &PhotoPlan<'_>,
    scratch: &mut PhotoScratch,
) -> Option<PhotoResult> {
    let (camera, px) = (sight.camera, &sight.px);
    let half = plan.half.clamp(2, MAX_HALF);
    let sigma = plan.noise.max(0.002);
    let sampling = Sampling {
        spacing_px: plan.spacing_px,
        min_facing: plan.min_facing,
        which: Which::ALL,
    };
    sight.samples(q0, sampling, &mut scratch.samples);
    scratch.profiles.clear();
    let first = -0.5 * (plan.reads as f64 - 1.0);
    'samples: for smp in &scratch.samples {
        let tangent = Vector2::new(-smp.normal.y, smp.normal.x);
        let mut values = [0.0; 2 * MAX_HALF + 1];
        for (i, v) in values.iter_mut().enumerate().take(2 * half + 1) {
            let c = smp.uv + smp.normal * (i as f64 - half as f64);
            let mut sum = 0.0;
            for j in 0..plan.reads {
                let p = c + tangent * (first + j as f64);
                let Some(x) = px.at(p.x, p.y) else {
                    continue 'samples;
                };
                sum += f64::from(x);
            }
            *v = sum / plan.reads as f64;
        }
        scratch.profiles.push(Profile {
            feature: smp.feature,
            p_f: smp.p_f,
            normal: smp.normal,
            base: smp.normal.dot(&smp.uv),
            values,
        });
    }
    if scratch.profiles.len() < 12 {
        return None;
    }
    // a step's mean of `reads` reads has the noise over √reads
    let noise = sigma / (plan.reads as f64).sqrt();
    let mut p = PhotoParams::zeros();
    p.fixed_rows_mut::<6>(0).copy_from(q0);
    p[6] = offsets0[0];
    p[7] = offsets0[1];
    p[8] = plan.blur_px.max(0.3);
    p[9] = plan.blur_px.max(0.3);
    // the samples' residual RMS in noise units, for the robust scale: the step
    // model's own misfit (shading beyond a slope, a limb's shape) can exceed the
    // noise, and must then set the scale
    let mut scale = 1.0;
    let mut rms_of = Vec::with_capacity(scratch.profiles.len());
    // the last pose evaluated that did not make the fit worse: a step that raises
    // the residual (the blur running off on profiles of two edges, say) is undone
    let mut kept: Option<(PhotoParams, PhotoMatrix, f64)> = None;
    let mut steps_taken = 0;
    for _ in 0..=plan.steps {
        let q: Params = p.fixed_rows::<6>(0).into();
        let d = rotation_and_derivatives(&q);
        let t = Vector3::new(q[3], q[4], q[5]);
        rms_of.clear();
        // residuals `m − v` (the model less the value read), whitened by the noise
        let mut n = Normal::zeros(Const::<NP>);
        let (mut ssr_all, mut n_all) = (0.0, 0usize);
        for pr in &scratch.profiles {
            let (uv, j6) = normal_jacobian(camera, &d, &t, &pr.p_f, &pr.normal)?;
            let k_off = offset_index(pr.feature);
            let o = pr.normal.dot(&uv) - pr.base + k_off.map_or(0.0, |k| p[k]);
            if o.abs() > half as f64 - 1.0 {
                continue;
            }
            let s = p[blur_index(pr.feature)];
            // the step and its density at each point, once per profile and step
            let points = 2 * half + 1;
            let (mut step_f, mut step_pdf) = ([0.0; 2 * MAX_HALF + 1], [0.0; 2 * MAX_HALF + 1]);
            for i in 0..points {
                (step_f[i], step_pdf[i]) = phi_and_pdf((i as f64 - half as f64 - o) / s);
            }
            let Some(([a, b, c], ssr, design)) = nuisances(&pr.values, &step_f, half) else {
                continue;
            };
            let rms_i = (ssr / (points as f64 - 3.0)).sqrt() / noise;
            rms_of.push(rms_i);
            let u = rms_i / (TUKEY_C * scale);
            let Some(xtx_inv) = design.filter(|_| u < 1.0 && c > 0.0) else {
                continue;
            };
            let w = (1.0 - u * u).powi(2);
            ssr_all += ssr;
            n_all += points;
            let mut jo = PhotoParams::zeros();
            jo.fixed_rows_mut::<6>(0).copy_from_slice(&j6);
            if let Some(k) = k_off {
                jo[k] = 1.0;
            }
            // every point's Jacobian is `jo ∂m/∂o + e_s ∂m/∂s` (`e_s` the blur's
            // unit vector), with ∂m/∂o = −c N(x)/s and ∂m/∂s = −c N(x) x/s: the
            // sums over the points are scalars, and the profile adds one
            // outer product of `jo` and its cross terms with `e_s`.
            //
            // Variable projection (Golub and Pereyra) eliminates the nuisances:
            // its Jacobian is the derivative projected off the design's columns,
            // `P⊥ ∂m/∂o` with `P⊥ = I − X (XᵀX)⁻¹ Xᵀ` (Kaufman's simplification
            // drops only the second-order term through β). Unprojected, the step
            // of a blurred edge also "explains" what the level and the shading
            // slope would take up, the information is overstated about twofold
            // and each step falls short of the minimum by half: the fit then
            // creeps towards it and the pose's σ come out too small. The
            // residual is already orthogonal to the design, so `rᵀ P⊥ d = rᵀ d`.
            let (mut oo, mut os, mut ss, mut ro, mut rs) = (0.0, 0.0, 0.0, 0.0, 0.0);
            let (mut xo, mut xs) = (Vector3::zeros(), Vector3::zeros());
            for i in 0..points {
                let k = i as f64 - half as f64;
                let x = (k - o) / s;
                let r = pr.values[i] - (a + b * k + c * step_f[i]);
                let dm_do = -c * step_pdf[i] / s;
                let dm_ds = dm_do * x;
                oo += dm_do * dm_do;
                os += dm_do * dm_ds;
                ss += dm_ds * dm_ds;
                ro += r * dm_do;
                rs += r * dm_ds;
                let row = Vector3::new(1.0, k, step_f[i]);
                xo += row * dm_do;
                xs += row * dm_ds;
            }
            let (pxo, pxs) = (xtx_inv * xo, xtx_inv * xs);
            oo -= xo.dot(&pxo);
            os -= xo.dot(&pxs);
            ss -= xs.dot(&pxs);
            let wn = w / (noise * noise * scale * scale);
            let bi = blur_index(pr.feature);
            // jo[bi] is 0: the blur is no pose parameter or offset
            n.h += jo * jo.transpose() * (oo * wn);
            for i in 0..NP {
                n.h[(i, bi)] += jo[i] * os * wn;
                n.h[(bi, i)] += jo[i] * os * wn;
            }
            n.h[(bi, bi)] += ss * wn;
            n.g -= jo * (ro * wn);
            n.g[bi] -= rs * wn;
        }
        if n_all == 0 {
            return None;
        }
        let rms = (ssr_all / n_all as f64).sqrt() / noise;
        if kept.as_ref().is_some_and(|k| rms > 1.02 * k.2) {
            break;
        }
        steps_taken += 1;
        if !rms_of.is_empty() {
            let mid = rms_of.len() / 2;
            let (_, m, _) = rms_of.select_nth_unstable_by(mid, f64::total_cmp);
            scale = m.max(1.0);
        }
        if let Some(pr) = plan.prior {
            pr.add_to(&q, &mut n, 1.0);
        }
        kept = Some((p, n.h, rms));
        n.hold_all_but(|k| k >= 6 || plan.free[k]);
        let delta = n.step(1e-6)?;
        // a step is at most a pixel along any normal (the profiles were read
        // at the start) and the blur stays in reason
        p += delta;
        for k in [8, 9] {
            p[k] = p[k].clamp(0.3, 0.6 * half as f64);
        }
        if delta.fixed_rows::<3>(0).amax() < 1e-7 && delta.fixed_rows::<3>(3).amax() < 1e-5 {
            break;
        }
    }
    // not even the first step held: the start (the blur guessed) is no refinement
    if steps_taken < 2 {
        return None;
    }
    let (p, info, _) = kept?;
    Some(PhotoResult {
        q: p.fixed_rows::<6>(0).into(),
        information: info.fixed_view::<6, 6>(0, 0).into_owned(),
    })
}
