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
    sums: ValueSums,
}

/// Reused buffers.
#[derive(Debug, Default, Clone)]
pub(crate) struct PhotoScratch {
    samples: Vec<Sample>,
    profiles: Vec<Profile>,
    terms: Vec<ProfileTerms>,
    rms: Vec<f64>,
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

/// `1/√(2π)`
const INV_SQRT_TAU: f64 = 0.398_942_280_401_432_7;

/// `Φ(x)` and the normal density `N(x)`.
pub(super) fn phi_and_pdf(x: f64) -> (f64, f64) {
    phi_of(x, (-0.5 * x * x).exp() * INV_SQRT_TAU)
}

/// `Φ(x)` and `N(x)` from `N(x)` (Abramowitz & Stegun 26.2.17, |error| < 7.5e-8).
fn phi_of(x: f64, pdf: f64) -> (f64, f64) {
    let t = 1.0 / (1.0 + 0.231_641_9 * x.abs());
    let tail = pdf
        * t
        * (0.319_381_530
            + t * (-0.356_563_782
                + t * (1.781_477_937 + t * (-1.821_255_978 + t * 1.330_274_429))));
    (if x >= 0.0 { 1.0 - tail } else { tail }, pdf)
}

/// The blurred step `Φ((k − o)/s)` and its density at the profile's points
/// `k = −half … half`. The densities of points `1/s` apart follow by
/// multiplication, `N(x + h) = N(x) e^{−xh − h²/2}`, the factor itself by
/// `e^{−h²}` each point, so a profile costs three exponentials instead of
/// one per point; the recurrences run outwards from the point nearest the
/// step, where the density is largest (a running product never underflows
/// before the density it stands for).
fn blurred_step(o: f64, s: f64, half: usize, f: &mut [f64], pdf: &mut [f64]) {
    let points = 2 * half + 1;
    let h = 1.0 / s;
    let x_of = |i: usize| (i as f64 - half as f64 - o) * h;
    let centre = ((half as f64 + o).round().max(0.0) as usize).min(points - 1);
    let x0 = x_of(centre);
    let n0 = (-0.5 * x0 * x0).exp() * INV_SQRT_TAU;
    let step = (-h * h).exp();
    (f[centre], pdf[centre]) = phi_of(x0, n0);
    // forwards: N(x + h) = N(x) e^{−xh − h²/2}
    let (mut n, mut r) = (n0, (-x0 * h - 0.5 * h * h).exp());
    for i in centre + 1..points {
        n *= r;
        r *= step;
        (f[i], pdf[i]) = phi_of(x_of(i), n);
    }
    // backwards: N(x − h) = N(x) e^{xh − h²/2}
    let (mut n, mut r) = (n0, (x0 * h - 0.5 * h * h).exp());
    for i in (0..centre).rev() {
        n *= r;
        r *= step;
        (f[i], pdf[i]) = phi_of(x_of(i), n);
    }
}

/// A profile's sums that no step changes: `Σ y`, `Σ k y`, `Σ y²` over its
/// points, and `Σ k²` (`Σ 1` is the point count, `Σ k` is 0).
#[derive(Debug, Clone, Copy)]
struct ValueSums {
    y: f64,
    ky: f64,
    yy: f64,
    kk: f64,
}

impl ValueSums {
    fn of(values: &[f64], half: usize) -> Self {
        let (mut y, mut ky, mut yy) = (0.0, 0.0, 0.0);
        for (i, &v) in values.iter().enumerate().take(2 * half + 1) {
            let k = i as f64 - half as f64;
            y += v;
            ky += k * v;
            yy += v * v;
        }
        let h = half as f64;
        Self {
            y,
            ky,
            yy,
            kk: h * (h + 1.0) * (2.0 * h + 1.0) / 3.0,
        }
    }
}

/// The nuisances `(a, b, c)` of one profile whose step takes the values `f` (the
/// blurred step `Φ((k − o)/s)` at each of its points), its residuals' sum of
/// squares and `(XᵀX)⁻¹` of its design `X = [1, k, f]` (for the projection of the
/// pose's derivatives, see [`refine`]); `c` is held at 0 where the fit would make
/// it negative, and then there is no design to return. The normal equations
/// are assembled from the profile's fixed sums and the four that involve the
/// step: `XᵀX` has `Σ 1`, `Σ k = 0` and `Σ k²` known beforehand.
fn nuisances(
    values: &[f64],
    sums: &ValueSums,
    f: &[f64],
    half: usize,
) -> Option<([f64; 3], f64, Option<Matrix3<f64>>)> {
    let (mut sf, mut skf, mut sff, mut sfy) = (0.0, 0.0, 0.0, 0.0);
    for (i, (&y, &f)) in values.iter().zip(f).enumerate().take(2 * half + 1) {
        let k = i as f64 - half as f64;
        sf += f;
        skf += k * f;
        sff += f * f;
        sfy += f * y;
    }
    let points = (2 * half + 1) as f64;
    let xtx = Matrix3::new(
        points, 0.0, sf, //
        0.0, sums.kk, skf, //
        sf, skf, sff,
    );
    let xty = Vector3::new(sums.y, sums.ky, sfy);
    let chol = xtx.cholesky()?;
    let beta = chol.solve(&xty);
    if !beta.iter().all(|v| v.is_finite()) {
        return None;
    }
    if beta[2] >= 0.0 {
        // the sum of squares at the solution: `yᵀy − βᵀXᵀy`
        let ssr = (sums.yy - beta.dot(&xty)).max(0.0);
        return Some(([beta[0], beta[1], beta[2]], ssr, Some(chol.inverse())));
    }
    // no step of the predicted polarity: the line alone (its design's columns
    // are orthogonal)
    let (a, b) = (sums.y / points, sums.ky / sums.kk);
    let ssr = (sums.yy - a * sums.y - b * sums.ky).max(0.0);
    Some(([a, b, 0.0], ssr, None))
}

/// One profile's terms of the normal equations at the parameters `p`, before
/// its robust weight.
#[derive(Debug, Clone)]
struct ProfileTerms {
    /// `∂o/∂q`: the pose's row of the normal coordinate (`∂o` by the offset,
    /// where the profile has one, is 1)
    j6: [f64; 6],
    /// the index of the blur the profile's step has
    blur: usize,
    /// the index of the offset the profile's place has, if any
    offset: Option<usize>,
    /// the sums over the profile's points of the projected derivatives' products
    /// (`o` the step's place, `s` its blur, `r` the residual)
    oo: f64,
    os: f64,
    ss: f64,
    ro: f64,
    rs: f64,
    /// the residuals' sum of squares and its share per degree of freedom
    ssr: f64,
    ssr_per_point: f64,
    points: usize,
    /// whether the step has the predicted polarity (else only the line fits)
    stepped: bool,
}

/// The terms of profile `pr` at `p`, whose pose puts its sample at `uv` with
/// the normal coordinate's pose derivative `j6`; `None` when the step lies
/// beyond the profile or its nuisances cannot be fitted.
fn profile_terms(
    pr: &Profile,
    p: &PhotoParams,
    uv: Vector2<f64>,
    j6: [f64; 6],
    half: usize,
) -> Option<ProfileTerms> {
    let k_off = offset_index(pr.feature);
    let o = pr.normal.dot(&uv) - pr.base + k_off.map_or(0.0, |k| p[k]);
    if o.abs() > half as f64 - 1.0 {
        return None;
    }
    let bi = blur_index(pr.feature);
    let s = p[bi];
    // the step and its density at each point, once per profile and step
    let points = 2 * half + 1;
    let (mut step_f, mut step_pdf) = ([0.0; 2 * MAX_HALF + 1], [0.0; 2 * MAX_HALF + 1]);
    blurred_step(o, s, half, &mut step_f, &mut step_pdf);
    let ([a, b, c], ssr, design) = nuisances(&pr.values, &pr.sums, &step_f, half)?;
    let mut terms = ProfileTerms {
        j6,
        blur: bi,
        offset: k_off,
        oo: 0.0,
        os: 0.0,
        ss: 0.0,
        ro: 0.0,
        rs: 0.0,
        ssr,
        ssr_per_point: ssr / (points as f64 - 3.0),
        points,
        stepped: false,
    };
    let Some(xtx_inv) = design.filter(|_| c > 0.0) else {
        return Some(terms);
    };
    // every point's Jacobian is `(∂o/∂p) ∂m/∂o + e_s ∂m/∂s` (`e_s` the blur's
    // unit vector), with ∂m/∂o = −c N(x)/s and ∂m/∂s = −c N(x) x/s: the sums
    // over the points are scalars, and the profile adds one outer product of
    // `∂o/∂p` and its cross terms with `e_s`.
    //
    // Variable projection (Golub and Pereyra) eliminates the nuisances: its
    // Jacobian is the derivative projected off the design's columns,
    // `P⊥ ∂m/∂o` with `P⊥ = I − X (XᵀX)⁻¹ Xᵀ` (Kaufman's simplification drops
    // only the second-order term through β). Unprojected, the step of a
    // blurred edge also "explains" what the level and the shading slope would
    // take up, the information is overstated about twofold and each step falls
    // short of the minimum by half: the fit then creeps towards it and the
    // pose's σ come out too small. The residual is already orthogonal to the
    // design, so `rᵀ P⊥ d = rᵀ d`.
    let (mut xo, mut xs) = (Vector3::zeros(), Vector3::zeros());
    let inv_s = 1.0 / s;
    for i in 0..points {
        let k = i as f64 - half as f64;
        let x = (k - o) * inv_s;
        let r = pr.values[i] - (a + b * k + c * step_f[i]);
        let dm_do = -c * step_pdf[i] * inv_s;
        let dm_ds = dm_do * x;
        terms.oo += dm_do * dm_do;
        terms.os += dm_do * dm_ds;
        terms.ss += dm_ds * dm_ds;
        terms.ro += r * dm_do;
        terms.rs += r * dm_ds;
        let row = Vector3::new(1.0, k, step_f[i]);
        xo += row * dm_do;
        xs += row * dm_ds;
    }
    let (pxo, pxs) = (xtx_inv * xo, xtx_inv * xs);
    terms.oo -= xo.dot(&pxo);
    terms.os -= xo.dot(&pxs);
    terms.ss -= xs.dot(&pxs);
    terms.stepped = true;
    Some(terms)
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
    let points = 2 * half + 1;
    for smp in &scratch.samples {
        let tangent = Vector2::new(-smp.normal.y, smp.normal.x);
        let mut means = [None; 2 * MAX_HALF + 1];
        let start = smp.uv - smp.normal * half as f64;
        px.means(start, smp.normal, tangent, points, plan.reads, &mut means);
        // a profile is read whole or not at all
        let mut values = [0.0; 2 * MAX_HALF + 1];
        if means[..points].iter().any(Option::is_none) {
            continue;
        }
        for (v, m) in values.iter_mut().zip(&means).take(points) {
            *v = f64::from(m.unwrap_or_default());
        }
        scratch.profiles.push(Profile {
            feature: smp.feature,
            p_f: smp.p_f,
            normal: smp.normal,
            base: smp.normal.dot(&smp.uv),
            sums: ValueSums::of(&values, half),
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
    // the last pose evaluated that did not make the fit worse: a step that raises
    // the residual (the blur running off on profiles of two edges, say) is undone
    let mut kept: Option<(PhotoParams, PhotoMatrix, f64)> = None;
    let mut steps_taken = 0;
    // the size of the last step (rotation, rad; translation, mm), and whether it
    // was no longer than the one before it
    let mut last_step: Option<[f64; 2]> = None;
    let mut contracting = false;
    for round in 0..=plan.steps {
        // the last step is taken without an evaluation of its own when the fit
        // contracts: one more evaluation of every profile would only confirm it
        if round == plan.steps && contracting {
            if let Some(k) = kept.as_mut() {
                k.0 = p;
            }
            break;
        }
        let q: Params = p.fixed_rows::<6>(0).into();
        let d = rotation_and_derivatives(&q);
        let t = Vector3::new(q[3], q[4], q[5]);
        // every profile's terms at `p`, then their weights: the robust scale is
        // the profiles' median residual RMS in noise units at `p` itself (the
        // step model's own misfit, shading beyond a slope or a limb's shape,
        // can exceed the noise, and must then set the scale: on a frame with
        // little noise a scale of the noise alone would cut nearly every
        // profile)
        scratch.terms.clear();
        for pr in &scratch.profiles {
            let (uv, j6) = normal_jacobian(camera, &d, &t, &pr.p_f, &pr.normal)?;
            if let Some(terms) = profile_terms(pr, &p, uv, j6, half) {
                scratch.terms.push(terms);
            }
        }
        scratch.rms.clear();
        scratch.rms.extend(
            scratch
                .terms
                .iter()
                .map(|pt| pt.ssr_per_point.sqrt() / noise),
        );
        let scale = if scratch.rms.is_empty() {
            1.0
        } else {
            let mid = scratch.rms.len() / 2;
            let (_, m, _) = scratch.rms.select_nth_unstable_by(mid, f64::total_cmp);
            m.max(1.0)
        };
        // residuals `m − v` (the model less the value read), whitened by the noise
        let mut n = Normal::zeros(Const::<NP>);
        let (mut ssr_all, mut n_all) = (0.0, 0usize);
        for pt in &scratch.terms {
            let u = pt.ssr_per_point.sqrt() / noise / (TUKEY_C * scale);
            if u >= 1.0 || !pt.stepped {
                continue;
            }
            let w = (1.0 - u * u).powi(2);
            ssr_all += pt.ssr;
            n_all += pt.points;
            let wn = w / (noise * noise * scale * scale);
            // `∂o/∂p` is zero but for the pose's six and the profile's offset,
            // and the blur is neither: only those rows and columns take terms
            let bi = pt.blur;
            let j6 = pt.j6;
            let (idx, jo, used) = match pt.offset {
                Some(k) => (
                    [0, 1, 2, 3, 4, 5, k],
                    [j6[0], j6[1], j6[2], j6[3], j6[4], j6[5], 1.0],
                    7,
                ),
                None => (
                    [0, 1, 2, 3, 4, 5, 0],
                    [j6[0], j6[1], j6[2], j6[3], j6[4], j6[5], 0.0],
                    6,
                ),
            };
            let (oo, os) = (pt.oo * wn, pt.os * wn);
            for (&i, &ji) in idx.iter().zip(&jo).take(used) {
                for (&j, &jj) in idx.iter().zip(&jo).take(used) {
                    n.h[(i, j)] += ji * jj * oo;
                }
                n.h[(i, bi)] += ji * os;
                n.h[(bi, i)] += ji * os;
                n.g[i] -= ji * pt.ro * wn;
            }
            n.h[(bi, bi)] += pt.ss * wn;
            n.g[bi] -= pt.rs * wn;
        }
        if n_all == 0 {
            return None;
        }
        let rms = (ssr_all / n_all as f64).sqrt() / noise;
        if kept.as_ref().is_some_and(|k| rms > 1.02 * k.2) {
            break;
        }
        steps_taken += 1;
        if let Some(pr) = plan.prior {
            pr.add_to(&q, &mut n, 1.0);
        }
        kept = Some((p, n.h, rms));
        n.hold_all_but(|k| k >= 6 || plan.free[k]);
        let delta = n.step(1e-6)?;
        // the blurs stay in reason
        p += delta;
        for k in [8, 9] {
            p[k] = p[k].clamp(0.3, 0.6 * half as f64);
        }
        let size = [
            delta.fixed_rows::<3>(0).amax(),
            delta.fixed_rows::<3>(3).amax(),
        ];
        if size[0] < 1e-7 && size[1] < 1e-5 {
            break;
        }
        contracting = last_step.is_some_and(|l| size[0] <= l[0] && size[1] <= l[1]);
        last_step = Some(size);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nuisances_from_the_profile_sums_equal_a_direct_least_squares_fit() {
        let half = 5;
        let points = 2 * half + 1;
        let (mut f, mut pdf) = ([0.0; 2 * MAX_HALF + 1], [0.0; 2 * MAX_HALF + 1]);
        blurred_step(0.7, 1.3, half, &mut f, &mut pdf);
        for (level, slope, contrast) in [(0.2, 0.01, 0.4), (0.5, -0.02, -0.3)] {
            let mut values = [0.0; 2 * MAX_HALF + 1];
            for (i, v) in values.iter_mut().enumerate().take(points) {
                let k = i as f64 - half as f64;
                // a little misfit, so that the sum of squares is not zero
                *v = level + slope * k + contrast * f[i] + 0.01 * (k * 1.7).sin();
            }
            let sums = ValueSums::of(&values, half);
            let (beta, ssr, design) = nuisances(&values, &sums, &f, half).unwrap();
            // the same fit from the normal equations of every point
            let mut n = Normal::zeros(Const::<3>);
            for i in 0..points {
                n.add(&Vector3::new(1.0, i as f64 - half as f64, f[i]), -values[i]);
            }
            let direct = n.step(0.0).unwrap();
            if direct[2] >= 0.0 {
                for k in 0..3 {
                    assert!((beta[k] - direct[k]).abs() < 1e-10, "{beta:?} {direct}");
                }
                let direct_ssr = n.chi2 + direct.dot(&n.g);
                assert!((ssr - direct_ssr).abs() < 1e-12, "{ssr} {direct_ssr}");
                let inv = n.h.try_inverse().unwrap();
                assert!((design.unwrap() - inv).amax() < 1e-9);
            } else {
                // a step of the wrong polarity: the line alone, and no design
                assert!(beta[2].abs() < f64::MIN_POSITIVE);
                assert!(design.is_none());
                let k2: f64 = (0..points).map(|i| (i as f64 - half as f64).powi(2)).sum();
                let ky: f64 = (0..points)
                    .map(|i| (i as f64 - half as f64) * values[i])
                    .sum();
                assert!((beta[1] - ky / k2).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_blurred_step_by_recurrence_equals_its_direct_evaluation() {
        for (o, s, half) in [
            (0.0, 1.0, 4),
            (-2.7, 0.3, 8),
            (3.4, 2.5, 6),
            (0.49, 0.8, 12),
        ] {
            let (mut f, mut pdf) = ([0.0; 2 * MAX_HALF + 1], [0.0; 2 * MAX_HALF + 1]);
            blurred_step(o, s, half, &mut f, &mut pdf);
            for i in 0..=2 * half {
                let (f0, p0) = phi_and_pdf((i as f64 - half as f64 - o) / s);
                assert!((f[i] - f0).abs() < 1e-12, "{o} {s} {i}: {} {f0}", f[i]);
                assert!(
                    (pdf[i] - p0).abs() <= 1e-12 * p0.max(1e-300) + 1e-300,
                    "{o} {s} {i}: {} {p0}",
                    pdf[i]
                );
            }
        }
    }
}
