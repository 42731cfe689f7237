//! Footprint template fits: each marker's predicted footprint, blurred, fitted to the
//! image by a shift (issue 4: "fit the projected footprint"; `reference-device.md`
//! §3's centroid bias).
//!
//! For a candidate pose every marker's outline projects to a polygon (its
//! *footprint*). The image near it is modelled as a locally linear bright surface
//! `B₀ + B_u·x + B_v·y` with the marker, a uniform darkening `A`, cut out by the
//! footprint shifted by `t` and blurred by a Gaussian of σ = `s`:
//!
//! `I(p) = B₀ + B_u x + B_v y − A · Φ(−d(p − t) / s)`,
//!
//! where `d` is the signed distance to the footprint's outline (negative inside)
//! and `Φ` the normal CDF (a blurred straight edge; the pixel's own box adds
//! 1/12 px² to `s²`). The seven parameters are fitted by damped Gauss-Newton with
//! analytic derivatives; pixels much darker than the model (the notch, the shell
//! beyond the silhouette, which the spec says are darker than a marker) are
//! dropped and the fit repeated.
//!
//! Why this and not the area centroid: the footprint already carries the
//! foreshortening, so the fitted shift moves the *control point's* projection, and
//! the bias of an oblique marker's centroid (up to ~1.5 px at 240²) never enters.
//! Shading, blur and the dark metal near the silhouette go into `B`, `s` and the
//! dropped pixels instead of into the centre. The residual of the same fit with the
//! layout's other marker kinds at the same place says which kind is there.

use nalgebra::{SMatrix, SVector, Vector2};

use super::GrayImage;

/// What one footprint fit found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TemplateFit {
    /// shift of the footprint, px
    pub(crate) shift: Vector2<f64>,
    /// standard error of the shift (RMS of the two axes), px
    pub(crate) sigma_px: f64,
    /// the marker's darkening `A`, intensity units
    pub(crate) darkening: f64,
    /// `A` over its standard error
    pub(crate) snr: f64,
    /// `A / B₀`: how much darker than the surface
    pub(crate) relative: f64,
    /// the blur σ fitted, px
    pub(crate) blur: f64,
    /// sum of squared residuals over the pixels kept
    pub(crate) ssr: f64,
    /// pixels kept
    pub(crate) pixels: usize,
}

/// One pixel of a fit window.
#[derive(Debug, Clone, Copy)]
struct Sample {
    u: f64,
    v: f64,
    value: f64,
    /// signed distance to the footprint as predicted (no shift), px
    d0: f64,
    /// the footprint's segment nearest the pixel, as predicted
    near: usize,
}

/// Reused buffers.
#[derive(Debug, Default, Clone)]
pub(crate) struct FitScratch {
    samples: Vec<Sample>,
    keep: Vec<bool>,
    outline: Outline,
    /// per sample, its distance to each of the outline's segments as predicted
    /// (`outline.len()` per sample): the bound that prunes segments in [`model`]
    seg_dist: Vec<f32>,
}

/// Slack of the segment pruning, px: far above the f32 rounding of the stored
/// distances (≈ 1e-6 px), far below a segment's length.
const PRUNE_SLACK: f64 = 1e-3;

/// The footprint's segments, laid out once per fit for the distance queries
/// (the wrap-around index and the segment vector are not recomputed per pixel).
#[derive(Debug, Default, Clone)]
struct Outline {
    /// segment `i` runs from `a[i]` to `b[i]` (`= a[i + 1]`, wrapping)
    a: Vec<Vector2<f64>>,
    b: Vec<Vector2<f64>>,
    /// `b[i] − a[i]` and its squared length
    ab: Vec<Vector2<f64>>,
    len2: Vec<f64>,
}

impl Outline {
    fn set(&mut self, poly: &[Vector2<f64>]) {
        let n = poly.len();
        self.a.clear();
        self.b.clear();
        self.ab.clear();
        self.len2.clear();
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let ab = b - a;
            self.a.push(a);
            self.b.push(b);
            self.ab.push(ab);
            self.len2.push(ab.norm_squared());
        }
    }

    fn len(&self) -> usize {
        self.a.len()
    }

    /// The point of segment `i` nearest `p`, and its squared distance (the
    /// arithmetic of [`nearest_on_segment`], operation for operation).
    fn nearest_on(&self, i: usize, p: Vector2<f64>) -> (Vector2<f64>, f64) {
        let (a, ab, len2) = (self.a[i], self.ab[i], self.len2[i]);
        let t = if len2 > 0.0 {
            ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = a + ab * t;
        (q, (p - q).norm_squared())
    }

    /// Whether `p` is inside, by the crossing rule of [`signed_distance`].
    fn inside(&self, p: Vector2<f64>) -> bool {
        let mut inside = false;
        for (a, b) in self.a.iter().zip(&self.b) {
            if (a.y <= p.y && p.y < b.y) || (b.y <= p.y && p.y < a.y) {
                let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
                if p.x < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// [`signed_distance`] and [`nearest_segment`] at once, and each segment's
    /// distance into `dist`.
    fn predict(&self, p: Vector2<f64>, dist: &mut Vec<f32>) -> (f64, usize) {
        let mut best = f64::INFINITY;
        let mut best_q = self.a[0];
        let mut idx = 0;
        for i in 0..self.len() {
            let (q, d2) = self.nearest_on(i, p);
            dist.push(d2.sqrt() as f32);
            if d2 < best {
                best = d2;
                best_q = q;
                idx = i;
            }
        }
        (signed(p, best_q, best, self.inside(p)).0, idx)
    }

    /// [`signed_distance`] at `p`, skipping the segments whose predicted distance
    /// `dist` exceeds `bound`. Exact when `bound` ≥ the predicted distance plus
    /// twice the shift from the predicted point (the distance is 1-Lipschitz: a
    /// segment skipped is farther than the nearest one).
    fn signed_pruned(&self, p: Vector2<f64>, dist: &[f32], bound: f64) -> (f64, Vector2<f64>) {
        let mut best = f64::INFINITY;
        let mut best_q = self.a[0];
        for (i, &e) in dist.iter().enumerate() {
            if f64::from(e) > bound {
                continue;
            }
            let (q, d2) = self.nearest_on(i, p);
            if d2 < best {
                best = d2;
                best_q = q;
            }
        }
        signed(p, best_q, best, self.inside(p))
    }

    /// [`near_distance`], pruned as [`Outline::signed_pruned`].
    fn near_pruned(
        &self,
        p: Vector2<f64>,
        near: usize,
        inside: bool,
        dist: &[f32],
        bound: f64,
    ) -> (f64, Vector2<f64>) {
        let n = self.len();
        let mut best = f64::INFINITY;
        let mut best_q = self.a[0];
        for k in 0..7 {
            let mut i = near + n + k - 3;
            while i >= n {
                i -= n;
            }
            if f64::from(dist[i]) > bound {
                continue;
            }
            let (q, d2) = self.nearest_on(i, p);
            if d2 < best {
                best = d2;
                best_q = q;
            }
        }
        signed(p, best_q, best, inside)
    }
}

/// The point of segment `ab` nearest `p`, and its squared distance.
#[cfg(test)]
fn nearest_on_segment(a: Vector2<f64>, b: Vector2<f64>, p: Vector2<f64>) -> (Vector2<f64>, f64) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = a + ab * t;
    (q, (p - q).norm_squared())
}

/// The signed distance (negative inside) and outward unit gradient at `p`, from its
/// nearest boundary point `q` at squared distance `d2`.
fn signed(p: Vector2<f64>, q: Vector2<f64>, d2: f64, inside: bool) -> (f64, Vector2<f64>) {
    let dist = d2.sqrt();
    let g = if dist > 1e-12 {
        (p - q) / dist
    } else {
        Vector2::zeros()
    };
    if inside { (-dist, -g) } else { (dist, g) }
}

/// Signed distance from `p` to the closed polygon `poly` (negative inside) and its
/// gradient (unit, pointing outward): the reference the fit's [`Outline`] queries
/// reproduce.
#[cfg(test)]
fn signed_distance(poly: &[Vector2<f64>], p: Vector2<f64>) -> (f64, Vector2<f64>) {
    let n = poly.len();
    let mut best = f64::INFINITY;
    let mut best_q = poly[0];
    let mut inside = false;
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        let (q, d2) = nearest_on_segment(a, b, p);
        if d2 < best {
            best = d2;
            best_q = q;
        }
        if (a.y <= p.y && p.y < b.y) || (b.y <= p.y && p.y < a.y) {
            let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if p.x < x {
                inside = !inside;
            }
        }
    }
    signed(p, best_q, best, inside)
}

/// Distance from `p` to the segments `near ± 3` of `poly` (wrapping), with the
/// sign given: the unsigned part of [`signed_distance`] over a few segments, for a
/// point whose nearest segment is known to be among them.
#[cfg(test)]
fn near_distance(
    poly: &[Vector2<f64>],
    p: Vector2<f64>,
    near: usize,
    inside: bool,
) -> (f64, Vector2<f64>) {
    let n = poly.len();
    let mut best = f64::INFINITY;
    let mut best_q = poly[0];
    for k in 0..7 {
        let i = (near + n + k - 3) % n;
        let (q, d2) = nearest_on_segment(poly[i], poly[(i + 1) % n], p);
        if d2 < best {
            best = d2;
            best_q = q;
        }
    }
    signed(p, best_q, best, inside)
}

/// Normal CDF and density (Abramowitz & Stegun 7.1.26 for erf, |error| < 1.5e-7:
/// ample for a model whose noise is percent-level).
fn phi(x: f64) -> (f64, f64) {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    // e^(−z²) = e^(−x²/2): one exponential serves the CDF and the density
    let gauss = (-z * z).exp();
    let erf = 1.0 - poly * gauss;
    let cdf = if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    };
    let pdf = gauss / (2.0 * std::f64::consts::PI).sqrt();
    (cdf, pdf)
}

type P7 = SVector<f64, NP>;

/// Parameters: `[B₀, B_u, B_v, A₀, t_u, t_v, s, A_u, A_v]`.
const NP: usize = 9;

/// Model value and Jacobian at one pixel, parameters
/// `[B₀, B_u, B_v, A₀, t_u, t_v, s, A_u, A_v]`; `(x, y)` relative to the window
/// centre. The darkening is linear across the window too: a marker reflects part
/// of the light the metal would, so where the shading is brighter the marker's
/// contrast is larger, and a uniform `A` would pull the fit towards the bright side.
fn model(o: &Outline, p: &P7, smp: &Sample, dist: &[f32], centre: Vector2<f64>) -> (f64, P7) {
    let (u, v) = (smp.u, smp.v);
    let (x, y) = (u - centre.x, v - centre.y);
    let t = Vector2::new(p[4], p[5]);
    let s = (p[6] * p[6] + 1.0 / 12.0).sqrt();
    let a = p[3] + p[7] * x + p[8] * y;
    let t_norm = t.norm();
    // The distance is 1-Lipschitz: |d(p − t) − d(p)| ≤ |t|. A pixel farther from
    // the predicted outline than the shift plus four blur σ sees a saturated edge
    // (Φ within 3e-5 of 0 or 1, no slope), so its distance need not be computed:
    // most of a window is such pixels. (Measured: the distance to the outline's
    // segments was most of the fit's time.)
    if smp.d0.abs() - t_norm > 4.0 * s {
        let cdf = if smp.d0 < 0.0 { 1.0 } else { 0.0 };
        let value = p[0] + p[1] * x + p[2] * y - a * cdf;
        let j = P7::from_column_slice(&[1.0, x, y, -cdf, 0.0, 0.0, 0.0, -x * cdf, -y * cdf]);
        return (value, j);
    }
    // the sign cannot change while |d0| > |t| (Lipschitz again); the nearest
    // segment moves little for a shift of a pixel or two. Lipschitz once more:
    // a segment predicted farther than |d0| + 2|t| cannot be the nearest now.
    let q = Vector2::new(u, v) - t;
    let bound = smp.d0.abs() + 2.0 * t_norm + PRUNE_SLACK;
    let (d, g) = if smp.d0.abs() > t_norm + 0.25 {
        o.near_pruned(q, smp.near, smp.d0 < 0.0, dist, bound)
    } else {
        o.signed_pruned(q, dist, bound)
    };
    let (cdf, pdf) = phi(-d / s);
    let value = p[0] + p[1] * x + p[2] * y - a * cdf;
    // ∂Φ(−d/s)/∂t = φ · g / s ; ∂Φ(−d/s)/∂s_eff = φ · d / s² ; ∂s_eff/∂s = s / s_eff
    let dt = -a * pdf / s;
    let ds = -a * pdf * d / (s * s) * (p[6] / s);
    let j = P7::from_column_slice(&[1.0, x, y, -cdf, dt * g.x, dt * g.y, ds, -x * cdf, -y * cdf]);
    (value, j)
}

/// `JᵀJ += j jᵀ` on the upper triangle, skipping the zeros a saturated pixel's
/// row has (most rows); [`symmetrise`] completes it.
fn accumulate(jtj: &mut SMatrix<f64, NP, NP>, j: &P7) {
    for a in 0..NP {
        let ja = j[a];
        if ja == 0.0 {
            continue;
        }
        for b in a..NP {
            jtj[(a, b)] += ja * j[b];
        }
    }
}

/// Copies the upper triangle of `m` to the lower.
fn symmetrise(m: &mut SMatrix<f64, NP, NP>) {
    for a in 0..NP {
        for b in 0..a {
            m[(a, b)] = m[(b, a)];
        }
    }
}

/// Bounding box `[u0, v0, u1, v1]` of points, px.
pub(crate) fn bbox(points: &[Vector2<f64>]) -> [f64; 4] {
    let mut b = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    for q in points {
        b[0] = b[0].min(q.x);
        b[1] = b[1].min(q.y);
        b[2] = b[2].max(q.x);
        b[3] = b[3].max(q.y);
    }
    b
}

/// The fit window: valid pixels within `pad` of the box.
fn gather(image: &GrayImage, circle: &[bool], b: [f64; 4], pad: f64, out: &mut Vec<Sample>) {
    out.clear();
    let (w, h) = (image.width as i64, image.height as i64);
    let lo_u = ((b[0] - pad).floor() as i64).max(0);
    let lo_v = ((b[1] - pad).floor() as i64).max(0);
    let hi_u = ((b[2] + pad).ceil() as i64).min(w - 1);
    let hi_v = ((b[3] + pad).ceil() as i64).min(h - 1);
    for v in lo_v..=hi_v {
        if !image.row_valid[v as usize] {
            continue;
        }
        for u in lo_u..=hi_u {
            let i = v as usize * image.width + u as usize;
            if circle[i] {
                out.push(Sample {
                    u: u as f64,
                    v: v as f64,
                    value: f64::from(image.data[i]),
                    d0: 0.0,
                    near: 0,
                });
            }
        }
    }
}

/// At most `n` vertices of an outline, evenly picked: the distance to a
/// projected outline needs no more, and each vertex costs every pixel a segment.
pub(crate) fn decimate(poly: &[Vector2<f64>], n: usize) -> Vec<Vector2<f64>> {
    if poly.len() <= n {
        return poly.to_vec();
    }
    let step = poly.len().div_ceil(n);
    poly.iter().step_by(step).copied().collect()
}

/// Solves for the linear parameters `[B₀, B_u, B_v, A₀, A_u, A_v]` with the
/// shift and blur held: the starting point of the Gauss-Newton iterations.
fn linear_start(
    o: &Outline,
    samples: &[Sample],
    seg_dist: &[f32],
    keep: &[bool],
    p: &mut P7,
    centre: Vector2<f64>,
) -> bool {
    const LIN: [usize; 6] = [0, 1, 2, 3, 7, 8];
    let mut ata = SMatrix::<f64, 6, 6>::zeros();
    let mut atb = SVector::<f64, 6>::zeros();
    let n = o.len();
    for ((smp, &k), dist) in samples.iter().zip(keep).zip(seg_dist.chunks_exact(n)) {
        if !k {
            continue;
        }
        let (_, j) = model(o, p, smp, dist, centre);
        let a = SVector::<f64, 6>::from_fn(|i, _| j[LIN[i]]);
        ata += a * a.transpose();
        atb += a * smp.value;
    }
    match ata.try_inverse() {
        Some(inv) => {
            let x = inv * atb;
            for (i, &k) in LIN.iter().enumerate() {
                p[k] = x[i];
            }
            true
        }
        None => false,
    }
}

/// Fits the footprint `poly` (projected outline, px) to the image over the
/// window `window` (a box, px, grown by a margin; fits compared with each other
/// must share it). `scale` is the image width over 240; `noise` the frame's noise
/// σ (a floor for the residual's). `None` when too few pixels are valid or the
/// fit diverges.
#[allow(clippy::too_many_arguments)] // the arguments are the fit's inputs
pub(crate) fn fit(
    image: &GrayImage,
    circle: &[bool],
    poly: &[Vector2<f64>],
    window: [f64; 4],
    reach: f64,
    scale: f64,
    noise: f64,
    iterations: usize,
    start: Option<&TemplateFit>,
    scratch: &mut FitScratch,
) -> Option<TemplateFit> {
    if poly.len() < 3 {
        return None;
    }
    // `reach`: how far off the footprint may be, px at 240²
    let pad = (reach + 0.5) * scale;
    gather(image, circle, window, pad, &mut scratch.samples);
    // a marker cut by a lost row has no measurable shape: every row the
    // footprint spans (and one either side, for the blur) must have arrived
    let b = bbox(poly);
    let (r0, r1) = (
        (b[1].floor() as i64 - 1).max(0),
        (b[3].ceil() as i64 + 1).min(image.height as i64 - 1),
    );
    if (r0..=r1).any(|r| !image.row_valid[r as usize]) {
        return None;
    }
    scratch.outline.set(poly);
    scratch.seg_dist.clear();
    for smp in &mut scratch.samples {
        (smp.d0, smp.near) = scratch
            .outline
            .predict(Vector2::new(smp.u, smp.v), &mut scratch.seg_dist);
    }
    let samples = &scratch.samples;
    let outline = &scratch.outline;
    let seg_dist = &scratch.seg_dist;
    let n_seg = outline.len();
    let n_all = samples.len();
    if n_all < 12 {
        return None;
    }
    // the window must hold the whole footprint: a marker cut by a lost row or the
    // image circle has no measurable shape
    let area_px = {
        let mut a = 0.0;
        for i in 0..poly.len() {
            let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
            a += p.x * q.y - q.x * p.y;
        }
        a.abs() / 2.0
    };
    let centre = poly.iter().sum::<Vector2<f64>>() / poly.len() as f64;
    scratch.keep.clear();
    scratch.keep.resize(n_all, true);
    let inside = samples.iter().filter(|s| s.d0 < 0.0).count();
    if (inside as f64) < 0.8 * area_px.max(1.0) - 2.0 {
        return None;
    }
    // from another kind's fit at the same place when given: its shift and blur
    let (t0, s0) = start.map_or((Vector2::zeros(), 0.6 * scale), |f| (f.shift, f.blur));
    let mut p = P7::from_column_slice(&[0.0, 0.0, 0.0, 0.0, t0.x, t0.y, s0, 0.0, 0.0]);
    if !linear_start(outline, samples, seg_dist, &scratch.keep, &mut p, centre) {
        return None;
    }
    let max_shift = reach * scale;
    let (s_lo, s_hi) = (0.2 * scale, 3.0 * scale);
    // one pass over the kept pixels gives the normal equations and the residual
    // at once: every Levenberg-Marquardt trial costs one pass, accepted or not
    let normal = |p: &P7, keep: &[bool]| -> (SMatrix<f64, NP, NP>, P7, f64) {
        let mut jtj = SMatrix::<f64, NP, NP>::zeros();
        let mut jtr = P7::zeros();
        let mut ssr = 0.0;
        for ((s, &k), dist) in samples.iter().zip(keep).zip(seg_dist.chunks_exact(n_seg)) {
            if !k {
                continue;
            }
            let (m, j) = model(outline, p, s, dist, centre);
            let r = s.value - m;
            accumulate(&mut jtj, &j);
            jtr += j * r;
            ssr += r * r;
        }
        symmetrise(&mut jtj);
        (jtj, jtr, ssr)
    };
    let (mut jtj, mut jtr, mut ssr) = normal(&p, &scratch.keep);
    for pass in 0..2 {
        let mut lambda = 1e-3;
        // the refit after dropping pixels starts close: fewer steps
        let trials = 2 * if pass == 0 {
            iterations
        } else {
            iterations.div_ceil(2)
        };
        for _ in 0..trials {
            let mut a = jtj;
            for d in 0..NP {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = a.lu().solve(&jtr) else {
                lambda *= 10.0;
                continue;
            };
            let mut q = p + step;
            q[6] = q[6].clamp(s_lo, s_hi);
            let sh = Vector2::new(q[4], q[5]);
            if sh.norm() > max_shift {
                let c = sh * (max_shift / sh.norm());
                q[4] = c.x;
                q[5] = c.y;
            }
            let (jtj_q, jtr_q, ssr_q) = normal(&q, &scratch.keep);
            if ssr_q < ssr {
                // converged: the shift and blur have stopped moving
                let done = (q[4] - p[4]).hypot(q[5] - p[5]) < 0.005 * scale
                    && (q[6] - p[6]).abs() < 0.01 * scale;
                p = q;
                (jtj, jtr, ssr) = (jtj_q, jtr_q, ssr_q);
                lambda = (lambda * 0.3).max(1e-7);
                if done {
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e6 {
                    break;
                }
            }
        }
        if pass == 1 {
            break;
        }
        // drop pixels far darker than the model (notch, shell, silhouette) and refit
        let kept = scratch.keep.iter().filter(|k| **k).count();
        let sigma = (ssr / (kept as f64 - NP as f64).max(1.0)).sqrt().max(noise);
        let mut changed = false;
        for ((s, k), dist) in samples
            .iter()
            .zip(scratch.keep.iter_mut())
            .zip(seg_dist.chunks_exact(n_seg))
        {
            let (m, _) = model(outline, &p, s, dist, centre);
            let dark = s.value - m < -3.5 * sigma;
            if dark == *k {
                *k = !dark;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        (jtj, jtr, ssr) = normal(&p, &scratch.keep);
    }
    let _ = jtr;
    let kept = scratch.keep.iter().filter(|k| **k).count();
    if kept < 12 || !ssr.is_finite() {
        return None;
    }
    // covariance from the Jacobian at the solution with the residual's variance
    let var = (ssr / (kept as f64 - NP as f64).max(1.0)).max(noise * noise);
    let cov = jtj.try_inverse()? * var;
    let sigma_a = cov[(3, 3)].max(0.0).sqrt();
    Some(TemplateFit {
        shift: Vector2::new(p[4], p[5]),
        sigma_px: (0.5 * (cov[(4, 4)] + cov[(5, 5)])).max(0.0).sqrt(),
        darkening: p[3],
        snr: if sigma_a > 0.0 { p[3] / sigma_a } else { 0.0 },
        relative: if p[0] > 0.0 { p[3] / p[0] } else { 0.0 },
        blur: p[6],
        ssr,
        pixels: kept,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(c: Vector2<f64>, h: f64) -> Vec<Vector2<f64>> {
        let mut v = Vec::new();
        for k in 0..40 {
            let t = f64::from(k) / 10.0;
            let (x, y) = match k / 10 {
                0 => (-h + 2.0 * h * (t - 0.0), -h),
                1 => (h, -h + 2.0 * h * (t - 1.0)),
                2 => (h - 2.0 * h * (t - 2.0), h),
                _ => (-h, h - 2.0 * h * (t - 3.0)),
            };
            v.push(c + Vector2::new(x, y));
        }
        v
    }

    /// A blurred square rendered by supersampling, on a sloped background.
    fn render(c: Vector2<f64>, h: f64) -> GrayImage {
        let (w, hh) = (48usize, 48usize);
        let mut data = vec![0f32; w * hh];
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        for v in 0..hh {
            for u in 0..w {
                let mut cover = 0.0;
                for a in 0..8 {
                    for b in 0..8 {
                        let x = u as f64 - 0.5 + (f64::from(a) + 0.5) / 8.0;
                        let y = v as f64 - 0.5 + (f64::from(b) + 0.5) / 8.0;
                        if (x - c.x).abs() < h && (y - c.y).abs() < h {
                            cover += 1.0 / 64.0;
                        }
                    }
                }
                let bg = 0.5 + 0.004 * u as f64;
                // sensor noise, σ ≈ 0.01 (a fixed LCG: the test is deterministic)
                seed = seed
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                let noise = ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.0346;
                data[v * w + u] = (bg - 0.3 * cover + noise) as f32;
            }
        }
        GrayImage::new(w, hh, data, vec![true; hh]).unwrap()
    }

    #[test]
    fn signed_distance_of_a_square() {
        let sq = square(Vector2::new(0.0, 0.0), 1.0);
        let (d, g) = signed_distance(&sq, Vector2::new(0.0, 0.0));
        assert!((d + 1.0).abs() < 1e-9, "{d}");
        assert!((g.norm() - 1.0).abs() < 1e-9);
        let (d, g) = signed_distance(&sq, Vector2::new(3.0, 0.0));
        assert!(
            (d - 2.0).abs() < 1e-9 && (g.x - 1.0).abs() < 1e-9,
            "{d} {g:?}"
        );
    }

    #[test]
    fn normal_cdf_matches_known_values() {
        assert!((phi(0.0).0 - 0.5).abs() < 1e-7);
        assert!((phi(1.0).0 - 0.841_344_746).abs() < 2e-7);
        assert!((phi(-2.0).0 - 0.022_750_132).abs() < 2e-7);
    }

    #[test]
    fn fit_finds_the_shift_of_a_displaced_square() {
        let truth = Vector2::new(23.7, 24.35);
        let image = render(truth, 6.0);
        let circle = vec![true; 48 * 48];
        // the footprint predicted 1.2 px off
        let predicted = square(Vector2::new(22.9, 25.1), 6.0);
        let mut scratch = FitScratch::default();
        let f = fit(
            &image,
            &circle,
            &predicted,
            bbox(&predicted),
            2.5,
            1.0,
            0.002,
            20,
            None,
            &mut scratch,
        )
        .unwrap();
        let found = Vector2::new(22.9, 25.1) + f.shift;
        // measured: 0.10 px off along the background's slope on this hard-edged
        // (unblurred) square: the Gaussian edge model is not a box edge. Open
        // question for the next round (see the closing note); the bound keeps it
        // from growing.
        assert!((found - truth).norm() < 0.15, "{found:?} vs {truth:?}");
        assert!((f.darkening - 0.3).abs() < 0.01, "{f:?}");
        assert!(f.snr > 50.0);
    }

    #[test]
    fn the_wrong_shape_fits_worse() {
        let image = render(Vector2::new(24.0, 24.0), 6.0);
        let circle = vec![true; 48 * 48];
        let sq = square(Vector2::new(24.0, 24.0), 6.0);
        let disc: Vec<_> = (0..48)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 48.0;
                Vector2::new(24.0 + 6.77 * a.cos(), 24.0 + 6.77 * a.sin())
            })
            .collect();
        let mut scratch = FitScratch::default();
        let win = bbox(&disc);
        let mut fit_in_window = |poly: &[Vector2<f64>]| {
            fit(
                &image,
                &circle,
                poly,
                win,
                2.5,
                1.0,
                0.002,
                20,
                None,
                &mut scratch,
            )
            .unwrap()
        };
        let own = fit_in_window(&sq);
        let other = fit_in_window(&disc);
        assert!(other.ssr > 5.0 * own.ssr, "{own:?} {other:?}");
    }
}
