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
use super::model::row_crossings;

/// What one footprint fit found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TemplateFit {
    /// shift of the footprint, px
    pub(crate) shift: Vector2<f64>,
    /// standard error of the shift (RMS of the two axes), px
    pub(crate) sigma_px: f64,
    /// the shift's covariance `[c_uu, c_uv, c_vv]`, px² (a sliver's centre is
    /// known far better across it than along it)
    pub(crate) shift_cov: [f64; 3],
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
    /// the surface `[B₀, B_u, B_v]` and the darkening's slope `[A_u, A_v]`, about
    /// the footprint polygon's vertex mean (what [`model_bias`] renders with)
    pub(crate) surface: [f64; 3],
    pub(crate) darkening_slope: [f64; 2],
}

/// One pixel of a fit window.
#[derive(Debug, Clone, Copy)]
struct Sample {
    u: f64,
    v: f64,
    /// relative to the footprint's centre (the model's `x`, `y`)
    x: f64,
    y: f64,
    value: f64,
    /// signed distance to the footprint as predicted (no shift), px
    d0: f64,
    /// the predicted nearest segment
    near: u16,
    /// where its [`Candidate`]s are in [`FitScratch::candidates`] (all
    /// segments) and [`FitScratch::window`] (the near path's)
    cand_at: u32,
    cand_len: u32,
    window_at: u32,
    window_len: u32,
    /// not dropped as darker than the model
    keep: bool,
}

/// Reused buffers.
#[derive(Debug, Default, Clone)]
pub(crate) struct FitScratch {
    samples: Vec<Sample>,
    outline: Outline,
    /// per sample, the segments that can be its nearest (see [`Candidate`])
    candidates: Vec<Candidate>,
    window: Vec<Candidate>,
    /// one sample's distances to every segment, while they are sorted out
    seg_dist: Vec<f64>,
    /// the window's pixels with their predictions, in raster order (the order
    /// every sum runs in, as it always has: a fit sits near enough to the
    /// 3.5 σ cut and the trials' acceptance for the rounding of a reordered
    /// sum to change a frame's outcome now and then)
    pixels: Vec<Sample>,
    /// one trial's edge pixels
    batch: EdgeBatch,
    /// the pixels the first fit found too dark (as [`EdgeBatch`]'s `src`)
    dropped: Vec<u32>,
    /// [`model_bias`]'s rendering: a frame-sized image (only the fit's window
    /// is written) and its coverage rows
    synthetic: Option<GrayImage>,
    coverage: Vec<f64>,
    blurred: Vec<f64>,
}

/// A segment that can be a pixel's nearest under some trial's shift.
///
/// The distance is 1-Lipschitz: shifted by `t`, a pixel's distance to a segment
/// moves by at most `|t|`, so a segment predicted farther than the nearest one
/// plus `2|t|` cannot be the nearest. A pixel's candidates are the segments
/// within twice the largest shift a fit may try, nearest first: each trial
/// stops at the first beyond its own shift's bound (mostly after one or two).
#[derive(Debug, Clone, Copy)]
struct Candidate {
    /// its distance from the pixel as predicted, px
    dist: f32,
    seg: u16,
    /// its place in the unpruned query's order, which breaks exact ties (the
    /// first of equally near segments wins there)
    rank: u16,
}

/// One pixel's [`Candidate`]s: over all segments, and over the near path's window.
#[derive(Clone, Copy)]
struct Cands<'a> {
    all: &'a [Candidate],
    window: &'a [Candidate],
}

impl<'a> Cands<'a> {
    fn of(smp: &Sample, all: &'a [Candidate], window: &'a [Candidate]) -> Self {
        let (a, w) = (smp.cand_at as usize, smp.window_at as usize);
        Self {
            all: &all[a..a + smp.cand_len as usize],
            window: &window[w..w + smp.window_len as usize],
        }
    }
}

/// The distance given a saturated pixel (signed as it lies): far enough that
/// `Φ` is exactly 0 or 1 and `φ` exactly 0, small enough that `0 · d` is 0.
const SATURATED: f64 = 1e300;

/// Shift up to which a pixel's [`Candidate`]s are listed, px at 240².
const CANDIDATE_COVER: f64 = 3.0;

/// Slack of the segment pruning, px: far above the f32 rounding of the stored
/// distances (≈ 1e-6 px), far below a segment's length.
const PRUNE_SLACK: f64 = 1e-3;

/// The footprint's segments, laid out once per fit for the distance queries
/// (the wrap-around index and the segment vector are not recomputed per pixel).
#[derive(Debug, Default, Clone)]
struct Outline {
    /// segment `i` runs from `a[i]` to `a[i + 1]` (wrapping)
    a: Vec<Vector2<f64>>,
    /// `b[i] − a[i]` and its squared length
    ab: Vec<Vector2<f64>>,
    len2: Vec<f64>,
    /// the same, one array per coordinate (loops over every segment vectorise)
    ax: Vec<f64>,
    ay: Vec<f64>,
    by: Vec<f64>,
    abx: Vec<f64>,
    aby: Vec<f64>,
}

impl Outline {
    fn set(&mut self, poly: &[Vector2<f64>]) {
        let n = poly.len();
        self.a.clear();
        self.ab.clear();
        self.len2.clear();
        for v in [
            &mut self.ax,
            &mut self.ay,
            &mut self.by,
            &mut self.abx,
            &mut self.aby,
        ] {
            v.clear();
        }
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let ab = b - a;
            self.a.push(a);
            self.ab.push(ab);
            self.len2.push(ab.norm_squared());
            self.ax.push(a.x);
            self.ay.push(a.y);
            self.by.push(b.y);
            self.abx.push(ab.x);
            self.aby.push(ab.y);
        }
    }

    fn len(&self) -> usize {
        self.a.len()
    }

    /// The point of segment `i` nearest `p`, and its squared distance (the
    /// arithmetic of [`nearest_on_segment`], operation for operation).
    #[inline]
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

    /// Whether `p` is inside, by the crossing rule of [`signed_distance`]
    /// (without branches: segment `i` spans `p.y` when exactly one end is at or
    /// below it; the crossing abscissa is the same expression).
    #[inline]
    fn inside(&self, p: Vector2<f64>) -> bool {
        let n = self.len();
        let (ax, ay, by, abx, aby) = (
            &self.ax[..n],
            &self.ay[..n],
            &self.by[..n],
            &self.abx[..n],
            &self.aby[..n],
        );
        let mut crossings = 0u32;
        for i in 0..n {
            let spans = (ay[i] <= p.y) != (by[i] <= p.y);
            let x = ax[i] + (p.y - ay[i]) * abx[i] / aby[i];
            crossings += u32::from(spans) & u32::from(p.x < x);
        }
        crossings % 2 == 1
    }

    /// [`signed_distance`] at `p` and its nearest segment, and into `all` its
    /// [`Candidate`]s for shifts up to `max_shift`, into `window` those among the
    /// nearest segment ± 3 (the near path's; `dist`: a buffer).
    fn predict(
        &self,
        p: Vector2<f64>,
        max_shift: f64,
        dist: &mut Vec<f64>,
        all: &mut Vec<Candidate>,
        window: &mut Vec<Candidate>,
    ) -> (f64, usize) {
        let n = self.len();
        dist.clear();
        dist.resize(n, 0.0);
        let (ax, ay, abx, aby, len2) = (
            &self.ax[..n],
            &self.ay[..n],
            &self.abx[..n],
            &self.aby[..n],
            &self.len2[..n],
        );
        // the squared distances to every segment, as [`Outline::nearest_on`]
        for (i, d2) in dist.iter_mut().enumerate() {
            let (dx, dy) = (p.x - ax[i], p.y - ay[i]);
            let t = if len2[i] > 0.0 {
                ((dx * abx[i] + dy * aby[i]) / len2[i]).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (ex, ey) = (p.x - (ax[i] + abx[i] * t), p.y - (ay[i] + aby[i] * t));
            *d2 = ex * ex + ey * ey;
        }
        let mut best = f64::INFINITY;
        let mut near = 0;
        for (i, &d2) in dist.iter().enumerate() {
            if d2 < best {
                best = d2;
                near = i;
            }
        }
        let (best_q, best) = self.nearest_on(near, p);
        let d0 = signed(p, best_q, best, self.inside(p)).0;
        let limit = d0.abs() + 2.0 * max_shift + PRUNE_SLACK;
        let limit2 = limit * limit * (1.0 + 1e-12);
        let (first_all, first_window) = (all.len(), window.len());
        for (i, &d2) in dist.iter().enumerate() {
            if d2 <= limit2 {
                let e = d2.sqrt();
                let c = Candidate {
                    dist: e as f32,
                    seg: i as u16,
                    rank: i as u16,
                };
                all.push(c);
                // the segments `(near + n + k − 3) mod n`, k = 0‥6
                let k = (i + n + 3 - near) % n;
                if k <= 6 {
                    window.push(Candidate {
                        rank: k as u16,
                        ..c
                    });
                }
            }
        }
        all[first_all..].sort_unstable_by(|a, b| a.dist.total_cmp(&b.dist));
        window[first_window..].sort_unstable_by(|a, b| a.dist.total_cmp(&b.dist));
        (d0, near)
    }

    /// [`signed_distance`] at `p`, over the `candidates` not beyond `bound`: exact
    /// when `bound` ≥ the predicted distance plus twice the shift from the
    /// predicted point (see [`Candidate`]).
    #[inline]
    fn signed_pruned(
        &self,
        p: Vector2<f64>,
        candidates: &[Candidate],
        bound: f64,
    ) -> (f64, Vector2<f64>) {
        self.near_pruned(p, self.inside(p), candidates, bound)
    }

    /// [`signed_distance`] at `p`.
    fn signed_all(&self, p: Vector2<f64>) -> (f64, Vector2<f64>) {
        let mut best = f64::INFINITY;
        let mut best_q = self.a[0];
        for i in 0..self.len() {
            let (q, d2) = self.nearest_on(i, p);
            if d2 < best {
                best = d2;
                best_q = q;
            }
        }
        signed(p, best_q, best, self.inside(p))
    }

    /// [`near_distance`] at `p`.
    fn near_all(&self, p: Vector2<f64>, near: usize, inside: bool) -> (f64, Vector2<f64>) {
        let n = self.len();
        let mut best = f64::INFINITY;
        let mut best_q = self.a[0];
        for k in 0..7 {
            let (q, d2) = self.nearest_on((near + n + k - 3) % n, p);
            if d2 < best {
                best = d2;
                best_q = q;
            }
        }
        signed(p, best_q, best, inside)
    }

    /// [`near_distance`] at `p`, pruned as [`Outline::signed_pruned`].
    #[inline]
    fn near_pruned(
        &self,
        p: Vector2<f64>,
        inside: bool,
        candidates: &[Candidate],
        bound: f64,
    ) -> (f64, Vector2<f64>) {
        let mut best = (f64::INFINITY, u16::MAX);
        let mut best_q = self.a[0];
        for c in candidates {
            if f64::from(c.dist) > bound {
                break;
            }
            let (q, d2) = self.nearest_on(usize::from(c.seg), p);
            if (d2, c.rank) < best {
                best = (d2, c.rank);
                best_q = q;
            }
        }
        let best = best.0;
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
#[inline]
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
#[inline]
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

/// What one trial's parameters give every pixel alike.
struct Trial {
    t: Vector2<f64>,
    t_norm: f64,
    /// the effective blur σ (the pixel's box added)
    s: f64,
    /// the shift within the candidates' cover
    covered: bool,
}

impl Trial {
    fn new(p: &P7, cover: f64) -> Self {
        let t = Vector2::new(p[4], p[5]);
        Self {
            t,
            t_norm: t.norm(),
            s: (p[6] * p[6] + 1.0 / 12.0).sqrt(),
            covered: t.norm() <= cover,
        }
    }

    /// The distance is 1-Lipschitz: |d(p − t) − d(p)| ≤ |t|. A pixel farther from
    /// the predicted outline than the shift plus four blur σ sees a saturated
    /// edge (Φ within 3e-5 of 0 or 1, no slope), so its distance need not be
    /// computed: most of a window is such pixels. (Measured: the distance to the
    /// outline's segments was most of the fit's time.)
    fn saturated(&self, smp: &Sample) -> bool {
        smp.d0.abs() - self.t_norm > 4.0 * self.s
    }
}

/// The signed distance of a pixel the edge does not saturate to the shifted
/// outline, and its gradient.
#[inline]
fn edge_distance(o: &Outline, tr: &Trial, smp: &Sample, cands: Cands) -> (f64, Vector2<f64>) {
    // the sign cannot change while |d0| > |t| (Lipschitz again); the nearest
    // segment moves little for a shift of a pixel or two. Lipschitz once more:
    // a segment predicted farther than |d0| + 2|t| cannot be the nearest now.
    let q = Vector2::new(smp.u, smp.v) - tr.t;
    let near = smp.d0.abs() > tr.t_norm + 0.25;
    if !tr.covered {
        // a shift beyond the candidates' cover: every segment of the window
        return if near {
            o.near_all(q, usize::from(smp.near), smp.d0 < 0.0)
        } else {
            o.signed_all(q)
        };
    }
    let bound = smp.d0.abs() + 2.0 * tr.t_norm + PRUNE_SLACK;
    if near {
        o.near_pruned(q, smp.d0 < 0.0, cands.window, bound)
    } else {
        o.signed_pruned(q, cands.all, bound)
    }
}

/// The kept pixels of one trial, one array per quantity; a pixel the edge
/// saturates has distance ±[`SATURATED`] and no gradient.
#[derive(Debug, Default, Clone)]
struct EdgeBatch {
    x: Vec<f64>,
    y: Vec<f64>,
    value: Vec<f64>,
    d: Vec<f64>,
    gx: Vec<f64>,
    gy: Vec<f64>,
    /// which pixel: its index in the window
    src: Vec<u32>,
    /// the edge's `Φ` and `φ` at each pixel, from [`EdgeBatch::residual`]
    cdf: Vec<f64>,
    pdf: Vec<f64>,
    /// pixels in the batch (the arrays are longer: they only grow)
    len: usize,
    /// the shift and blur collected under
    shift_blur: [f64; 3],
}

impl EdgeBatch {
    /// Whether the batch was collected under `p`'s shift and blur, exactly.
    fn collected_under(&self, p: &P7) -> bool {
        self.shift_blur.map(f64::to_bits) == [p[4], p[5], p[6]].map(f64::to_bits)
    }

    /// Empties the batch, with room for `n` pixels.
    fn clear(&mut self, n: usize) {
        self.len = 0;
        if self.src.len() < n {
            self.src.resize(n, 0);
        }
        if self.x.len() < n {
            for v in [
                &mut self.x,
                &mut self.y,
                &mut self.value,
                &mut self.d,
                &mut self.gx,
                &mut self.gy,
                &mut self.cdf,
                &mut self.pdf,
            ] {
                v.resize(n, 0.0);
            }
        }
    }

    fn push(&mut self, smp: &Sample, src: u32, d: f64, g: Vector2<f64>) {
        let i = self.len;
        self.src[i] = src;
        self.x[i] = smp.x;
        self.y[i] = smp.y;
        self.value[i] = smp.value;
        self.d[i] = d;
        self.gx[i] = g.x;
        self.gy[i] = g.y;
        self.len = i + 1;
    }

    /// Keeps the pixels `keep` says (order kept).
    fn retain(&mut self, keep: impl Fn(u32) -> bool) {
        let mut n = 0;
        for i in 0..self.len {
            if keep(self.src[i]) {
                self.src[n] = self.src[i];
                self.x[n] = self.x[i];
                self.y[n] = self.y[i];
                self.value[n] = self.value[i];
                self.d[n] = self.d[i];
                self.gx[n] = self.gx[i];
                self.gy[n] = self.gy[i];
                n += 1;
            }
        }
        self.len = n;
    }

    /// The model at a pixel, parameters `[B₀, B_u, B_v, A₀, t_u, t_v, s, A_u, A_v]`,
    /// `(x, y)` relative to the window centre, is
    /// `B₀ + B_u x + B_v y − (A₀ + A_u x + A_v y) Φ(−d/s)`. The darkening is linear across the window too: a marker
    /// reflects part of the light the metal would, so where the shading is
    /// brighter the marker's contrast is larger, and a uniform `A` would pull the
    /// fit towards the bright side.
    ///
    /// `Σr²` over the batch, keeping each pixel's `Φ` and `φ` for
    /// [`EdgeBatch::sums`]: a trial that does not lower the residual needs no
    /// more (its Jacobian is never used).
    fn residual(&mut self, p: &P7, s: f64) -> f64 {
        let n = self.len;
        let (xs, ys, vs, ds) = (&self.x[..n], &self.y[..n], &self.value[..n], &self.d[..n]);
        let (cdfs, pdfs) = (&mut self.cdf[..n], &mut self.pdf[..n]);
        let mut ssr = 0.0;
        for i in 0..n {
            let (x, y) = (xs[i], ys[i]);
            let a = p[3] + p[7] * x + p[8] * y;
            let (cdf, pdf) = if ds[i].abs() == SATURATED {
                (if ds[i] < 0.0 { 1.0 } else { 0.0 }, 0.0)
            } else {
                phi(-ds[i] / s)
            };
            let value = p[0] + p[1] * x + p[2] * y - a * cdf;
            let r = vs[i] - value;
            ssr += r * r;
            (cdfs[i], pdfs[i]) = (cdf, pdf);
        }
        ssr
    }

    /// `[JᵀJ upper triangle row by row (45), Jᵀr (9)]` over the batch, after
    /// [`EdgeBatch::residual`] at the same `p` (the derivatives of the model of [`EdgeBatch::residual`]).
    fn sums(&self, p: &P7, s: f64) -> [f64; ACC] {
        let mut acc = [0.0; ACC];
        let n = self.len;
        let (xs, ys, vs, ds, gxs, gys) = (
            &self.x[..n],
            &self.y[..n],
            &self.value[..n],
            &self.d[..n],
            &self.gx[..n],
            &self.gy[..n],
        );
        let (cdfs, pdfs) = (&self.cdf[..n], &self.pdf[..n]);
        for i in 0..n {
            let (x, y, d) = (xs[i], ys[i], ds[i]);
            let (cdf, pdf) = (cdfs[i], pdfs[i]);
            let a = p[3] + p[7] * x + p[8] * y;
            let value = p[0] + p[1] * x + p[2] * y - a * cdf;
            if d.abs() == SATURATED {
                // no slope: only the entries of `[1, x, y, −Φ, 0, 0, 0, −xΦ, −yΦ]`
                // that are not zero (Φ is 0 or 1), added in the same order
                let r = vs[i] - value;
                let j = [1.0, x, y, -cdf, 0.0, 0.0, 0.0, -x * cdf, -y * cdf];
                let rows: &[usize] = if cdf == 0.0 {
                    &[0, 1, 2]
                } else {
                    &[0, 1, 2, 3, 7, 8]
                };
                for &a in rows {
                    for &b in rows.iter().filter(|&&b| b >= a) {
                        acc[TRIANGLE_AT[a] + b - a] += j[a] * j[b];
                    }
                }
                for &a in rows {
                    acc[NP * (NP + 1) / 2 + a] += j[a] * r;
                }
                continue;
            }
            let dt = -a * pdf / s;
            let dsig = -a * pdf * d / (s * s) * (p[6] / s);
            let j = [
                1.0,
                x,
                y,
                -cdf,
                dt * gxs[i],
                dt * gys[i],
                dsig,
                -x * cdf,
                -y * cdf,
            ];
            let r = vs[i] - value;
            let mut k = 0;
            for a in 0..NP {
                for b in a..NP {
                    acc[k] += j[a] * j[b];
                    k += 1;
                }
            }
            for a in 0..NP {
                acc[k + a] += j[a] * r;
            }
        }
        acc
    }
}

/// Where row `a` of the upper triangle starts in [`EdgeBatch::sums`].
const TRIANGLE_AT: [usize; NP] = {
    let mut at = [0; NP];
    let mut a = 1;
    while a < NP {
        at[a] = at[a - 1] + NP - (a - 1);
        a += 1;
    }
    at
};

/// Entries of [`EdgeBatch::sums`].
const ACC: usize = NP * (NP + 1) / 2 + NP;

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

/// The pixels within `pad` of the box `b`, inside a `w × h` image:
/// `[lo_u, lo_v, hi_u, hi_v]`, inclusive (empty when `hi < lo`).
fn window_box(b: [f64; 4], pad: f64, w: usize, h: usize) -> [i64; 4] {
    [
        ((b[0] - pad).floor() as i64).max(0),
        ((b[1] - pad).floor() as i64).max(0),
        ((b[2] + pad).ceil() as i64).min(w as i64 - 1),
        ((b[3] + pad).ceil() as i64).min(h as i64 - 1),
    ]
}

/// The fit window: valid pixels within `pad` of the box.
fn gather(image: &GrayImage, circle: &[bool], b: [f64; 4], pad: f64, out: &mut Vec<Sample>) {
    out.clear();
    let [lo_u, lo_v, hi_u, hi_v] = window_box(b, pad, image.width, image.height);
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
                    x: 0.0,
                    y: 0.0,
                    value: f64::from(image.data[i]),
                    d0: 0.0,
                    near: 0,
                    cand_at: 0,
                    cand_len: 0,
                    window_at: 0,
                    window_len: 0,
                    keep: true,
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

/// One fit's window (see [`FitScratch`]).
struct Window<'a> {
    outline: &'a Outline,
    candidates: &'a [Candidate],
    near_candidates: &'a [Candidate],
    /// the shift the candidates cover
    cover: f64,
    pixels: &'a [Sample],
}

impl Window<'_> {
    fn candidates(&self, smp: &Sample) -> Cands<'_> {
        Cands::of(smp, self.candidates, self.near_candidates)
    }

    /// The kept pixels under `p`'s shift and blur, their distances and gradients
    /// into `batch` (they depend on nothing else: the linear parameters may
    /// change and the batch serve again).
    fn collect(&self, p: &P7, batch: &mut EdgeBatch) {
        let tr = Trial::new(p, self.cover);
        batch.clear(self.pixels.len());
        for (i, smp) in self.pixels.iter().enumerate() {
            if !smp.keep {
                continue;
            }
            let (d, g) = if tr.saturated(smp) {
                (SATURATED.copysign(smp.d0), Vector2::zeros())
            } else {
                edge_distance(self.outline, &tr, smp, self.candidates(smp))
            };
            batch.push(smp, i as u32, d, g);
        }
        batch.shift_blur = [p[4], p[5], p[6]];
    }

    /// The normal equations and the residual over the kept pixels, from a batch
    /// collected under `p`'s shift and blur.
    fn normal_of(&self, p: &P7, batch: &mut EdgeBatch) -> (SMatrix<f64, NP, NP>, P7, f64) {
        let ssr = self.residual_of(p, batch);
        let (jtj, jtr) = self.jacobian_of(p, batch);
        (jtj, jtr, ssr)
    }

    /// The residual `Σr²` from a batch collected under `p`'s shift and blur.
    fn residual_of(&self, p: &P7, batch: &mut EdgeBatch) -> f64 {
        debug_assert!(batch.collected_under(p));
        batch.residual(p, Trial::new(p, self.cover).s)
    }

    /// The normal equations `JᵀJ`, `Jᵀr` after [`Window::residual_of`] at `p`.
    fn jacobian_of(&self, p: &P7, batch: &EdgeBatch) -> (SMatrix<f64, NP, NP>, P7) {
        let mut jtj = SMatrix::<f64, NP, NP>::zeros();
        let mut jtr = P7::zeros();
        let acc = batch.sums(p, Trial::new(p, self.cover).s);
        let mut k = 0;
        for a in 0..NP {
            for b in a..NP {
                jtj[(a, b)] += acc[k];
                k += 1;
            }
        }
        for a in 0..NP {
            jtr[a] += acc[k + a];
        }
        symmetrise(&mut jtj);
        (jtj, jtr)
    }

    /// Solves for the linear parameters `[B₀, B_u, B_v, A₀, A_u, A_v]` with the
    /// shift and blur held: the starting point of the Gauss-Newton iterations.
    /// With them all zero in `p` the residual is the image, so the normal
    /// equations' linear block is theirs. Leaves `batch` collected under `p`.
    fn linear_start(&self, p: &mut P7, batch: &mut EdgeBatch) -> bool {
        const LIN: [usize; 6] = [0, 1, 2, 3, 7, 8];
        debug_assert!(LIN.iter().all(|&k| p[k] == 0.0));
        self.collect(p, batch);
        let (jtj, jtr, _) = self.normal_of(p, batch);
        let ata = SMatrix::<f64, 6, 6>::from_fn(|i, k| jtj[(LIN[i], LIN[k])]);
        let atb = SVector::<f64, 6>::from_fn(|i, _| jtr[LIN[i]]);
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
    // A lost row is left out of the window (its pixels are zeros, not image),
    // and the rows that did arrive still hold the footprint's shape: a marker
    // cut by one lost row is still measured. Measured on the simulated bench
    // sweep: 37 of the 42 frames left without a pose had a lost row, through a
    // marker; refusing every cut marker left too few. A footprint most of whose
    // rows are lost has no shape left: at most a fifth of the rows it spans
    // (and one either side, for the blur) may be lost. The rows counted are the
    // window's, which the footprints of every kind at one place share: a rule
    // per footprint refused the one kind whose outline reached one row further
    // into the lost rows and took the others, and the verification read "not
    // this kind" where it could only not measure it (harsh stream at 240², frame
    // 1794, p50 y10 t5: the round 3R refused, the square fitted, pairs 4-5 for 3-4).
    let b = bbox(poly);
    let (r0, r1) = (
        (window[1].min(b[1]).floor() as i64 - 1).max(0),
        (window[3].max(b[3]).ceil() as i64 + 1).min(image.height as i64 - 1),
    );
    let lost = (r0..=r1).filter(|&r| !image.row_valid[r as usize]).count() as i64;
    if 5 * lost > r1 - r0 + 1 {
        return None;
    }
    let n_all = scratch.samples.len();
    if n_all < 12 {
        return None;
    }
    let centre = poly.iter().sum::<Vector2<f64>>() / poly.len() as f64;
    scratch.outline.set(poly);
    // the largest shift any trial tries: the start's, or the reach (the steps are
    // held within it), with a margin for the rounding of that hold
    let max_shift = reach * scale;
    let (t0, s0) = start.map_or((Vector2::zeros(), 0.6 * scale), |f| (f.shift, f.blur));
    let shift_cap = max_shift.max(t0.norm()) * (1.0 + 1e-9) + 1e-9;
    // the candidates cover the shifts most trials try; a trial beyond falls back
    // to every segment (the longer the lists, the more each pixel sorts)
    let cover = shift_cap.min(CANDIDATE_COVER * scale);
    scratch.candidates.clear();
    scratch.window.clear();
    scratch.pixels.clear();
    for smp in &mut scratch.samples {
        let (all_at, window_at) = (scratch.candidates.len(), scratch.window.len());
        let near;
        (smp.d0, near) = scratch.outline.predict(
            Vector2::new(smp.u, smp.v),
            cover,
            &mut scratch.seg_dist,
            &mut scratch.candidates,
            &mut scratch.window,
        );
        smp.near = near as u16;
        smp.cand_at = all_at as u32;
        smp.cand_len = (scratch.candidates.len() - all_at) as u32;
        smp.window_at = window_at as u32;
        smp.window_len = (scratch.window.len() - window_at) as u32;
        (smp.x, smp.y) = (smp.u - centre.x, smp.v - centre.y);
        scratch.pixels.push(*smp);
    }
    // the window must hold the whole footprint: a marker cut by the image
    // circle or edge has no measurable shape. The footprint's pixels on its lost
    // rows (allowed above) are counted as held: they are not in the window, but
    // the shape is measured without them, and a footprint of another kind at the
    // same place (fitted over the same window and rows) must not be refused where
    // this one is taken. Measured on the simulated harsh stream at 240² (p70 y−5
    // t10, frame 2606): five lost rows through a square at 4L left 505 of its 637
    // px, under the 80 %, while the smaller round fitted, so the verification
    // read "a round where 4L's square must be" and shifted the pair (a false
    // identity, 30° of pitch).
    let held_lost = if lost == 0 {
        0
    } else {
        let (lo, hi) = (
            b[1].ceil().max(0.0) as usize,
            b[3].floor().max(0.0) as usize,
        );
        let (u0, u1) = (
            b[0].ceil().max(0.0) as usize,
            b[2].floor().max(0.0) as usize,
        );
        let mut n = 0usize;
        for v in lo..=hi.min(image.height - 1) {
            if image.row_valid[v] {
                continue;
            }
            for u in u0..=u1.min(image.width - 1) {
                let p = Vector2::new(u as f64, v as f64);
                if circle[v * image.width + u] && scratch.outline.inside(p) {
                    n += 1;
                }
            }
        }
        n
    };
    let area_px = {
        let mut a = 0.0;
        for i in 0..poly.len() {
            let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
            a += p.x * q.y - q.x * p.y;
        }
        a.abs() / 2.0
    };
    let inside = scratch.pixels.iter().filter(|s| s.d0 < 0.0).count() + held_lost;
    if (inside as f64) < 0.8 * area_px.max(1.0) - 2.0 {
        return None;
    }
    // from another kind's fit at the same place when given: its shift and blur
    let mut p = P7::from_column_slice(&[0.0, 0.0, 0.0, 0.0, t0.x, t0.y, s0, 0.0, 0.0]);
    let limits = Limits {
        scale,
        max_shift,
        blur: (0.2 * scale, 3.0 * scale),
    };
    let mut jtj;
    let mut ssr;
    {
        let win = Window {
            outline: &scratch.outline,
            candidates: &scratch.candidates,
            near_candidates: &scratch.window,
            cover,
            pixels: &scratch.pixels,
        };
        if !win.linear_start(&mut p, &mut scratch.batch) {
            return None;
        }
        let mut jtr;
        (jtj, jtr, ssr) = win.normal_of(&p, &mut scratch.batch);
        (p, jtj, jtr, ssr) = descend(
            &win,
            &mut scratch.batch,
            p,
            &(jtj, jtr, ssr),
            2 * iterations,
            &limits,
        );
        let _ = jtr;
    }
    // drop pixels far darker than the model (notch, shell, silhouette) and refit
    let kept = scratch.pixels.iter().filter(|s| s.keep).count();
    let sigma = (ssr / (kept as f64 - NP as f64).max(1.0)).sqrt().max(noise);
    // (every pixel is kept until now, so the batch holds them all; collected
    // again only when the last trial was not taken)
    debug_assert!(scratch.pixels.iter().all(|s| s.keep));
    scratch.dropped.clear();
    {
        let win = Window {
            outline: &scratch.outline,
            candidates: &scratch.candidates,
            near_candidates: &scratch.window,
            cover,
            pixels: &scratch.pixels,
        };
        let batch = &mut scratch.batch;
        if !batch.collected_under(&p) {
            win.collect(&p, batch);
        }
        batch.residual(&p, Trial::new(&p, cover).s);
        let model_at = |x: f64, y: f64, cdf: f64| {
            let a = p[3] + p[7] * x + p[8] * y;
            p[0] + p[1] * x + p[2] * y - a * cdf
        };
        for i in 0..batch.len {
            let m = model_at(batch.x[i], batch.y[i], batch.cdf[i]);
            if batch.value[i] - m < -3.5 * sigma {
                scratch.dropped.push(batch.src[i]);
            }
        }
    }
    let changed = !scratch.dropped.is_empty();
    for &src in &scratch.dropped {
        scratch.pixels[src as usize].keep = false;
    }
    if changed {
        let pixels = &scratch.pixels;
        scratch.batch.retain(|src| pixels[src as usize].keep);
        let win = Window {
            outline: &scratch.outline,
            candidates: &scratch.candidates,
            near_candidates: &scratch.window,
            cover,
            pixels: &scratch.pixels,
        };
        let normal = win.normal_of(&p, &mut scratch.batch);
        // the refit after dropping pixels starts close: fewer steps
        (p, jtj, _, ssr) = descend(
            &win,
            &mut scratch.batch,
            p,
            &normal,
            2 * iterations.div_ceil(2),
            &limits,
        );
    }
    let kept = scratch.pixels.iter().filter(|s| s.keep).count();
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
        shift_cov: [cov[(4, 4)], cov[(4, 5)], cov[(5, 5)]],
        darkening: p[3],
        snr: if sigma_a > 0.0 { p[3] / sigma_a } else { 0.0 },
        relative: if p[0] > 0.0 { p[3] / p[0] } else { 0.0 },
        blur: p[6],
        ssr,
        pixels: kept,
        surface: [p[0], p[1], p[2]],
        darkening_slope: [p[7], p[8]],
    })
}

/// One pixel of [`refit_flattened`]'s window: `(x, y)` about the footprint, its
/// value, `1 − Φ` of the first fit, that fit's residual, and whether only metal
/// is seen there (beyond the edge's blur).
struct WindowPixel {
    x: f64,
    y: f64,
    value: f64,
    out: f64,
    r: f64,
    metal: bool,
    i: usize,
}

/// The fit again, with the metal's curvature round the marker taken out first.
///
/// The fitted surface is a plane, but the metal's shading is not: the specular
/// lobe (`cos^n` of the incidence, steep where markers face the camera) and the
/// light's unevenness bend it across a window, and a bent surface pulls the edge
/// fit towards its bright side. Measured on the simulator's `bench` preset:
/// 0.07–0.10 px (at 240²) outward below 30° incidence, 0.02 px with the
/// highlight and unevenness off. The curvature is measured where only metal is
/// seen (pixels beyond the fitted edge's blur, not much darker than the fit): a
/// quadratic fitted to the first fit's residual there. Its second-order part,
/// on the metal only (`(1 − Φ)`: the print is matte and lit alike), is taken off
/// the window, and the same fit starts again from `f`. `None` when too few metal
/// pixels are seen round the marker to measure a curvature, or the fit fails.
#[allow(clippy::too_many_arguments)] // the fit's inputs, and the fit
pub(crate) fn refit_flattened(
    image: &GrayImage,
    circle: &[bool],
    poly: &[Vector2<f64>],
    window: [f64; 4],
    reach: f64,
    scale: f64,
    noise: f64,
    f: &TemplateFit,
    terms: usize,
    scratch: &mut FitScratch,
) -> Option<TemplateFit> {
    if poly.len() < 3 {
        return None;
    }
    let terms = terms.clamp(3, BEND_TERMS);
    let (w, h) = (image.width, image.height);
    let mut syn = synthetic_like(image, scratch);
    let [lo_u, lo_v, hi_u, hi_v] = window_box(window, (reach + 0.5) * scale, w, h);
    let centre = poly.iter().sum::<Vector2<f64>>() / poly.len() as f64;
    let shifted: Vec<Vector2<f64>> = poly.iter().map(|q| q + f.shift).collect();
    let s = (f.blur * f.blur + 1.0 / 12.0).sqrt();
    let [b0, bu, bv] = f.surface;
    let [au, av] = f.darkening_slope;
    let metal_at = 2.5 * s + 0.5;
    let mut px: Vec<WindowPixel> = Vec::new();
    scratch.outline.set(&shifted);
    for v in lo_v..=hi_v {
        if !image.row_valid[v as usize] {
            continue;
        }
        for u in lo_u..=hi_u {
            let i = v as usize * w + u as usize;
            if !circle[i] {
                continue;
            }
            let (d, _) = scratch.outline.signed_all(Vector2::new(u as f64, v as f64));
            let cdf = phi(-d / s).0;
            let (x, y) = (u as f64 - centre.x, v as f64 - centre.y);
            let value = f64::from(image.data[i]);
            let model = b0 + bu * x + bv * y - (f.darkening + au * x + av * y) * cdf;
            px.push(WindowPixel {
                x,
                y,
                value,
                out: 1.0 - cdf,
                r: value - model,
                metal: d >= metal_at,
                i,
            });
        }
    }
    let polynomial = |q: &[f64; BEND_TERMS], x: f64, y: f64| {
        bend_terms(x, y)
            .iter()
            .zip(q)
            .map(|(t, c)| t * c)
            .sum::<f64>()
    };
    // a polynomial to the metal's residual; twice, leaving out what the first
    // finds far off (the notch, the shell: darker than the metal)
    let mut q = [0.0; BEND_TERMS];
    let mut limit = f64::INFINITY;
    for _ in 0..2 {
        let mut m = SMatrix::<f64, BEND_TERMS, BEND_TERMS>::zeros();
        let mut rhs = SVector::<f64, BEND_TERMS>::zeros();
        let (mut n, mut ss) = (0usize, 0.0);
        for p in px.iter().filter(|p| p.metal) {
            let off = p.r - polynomial(&q, p.x, p.y);
            if off.abs() > limit {
                continue;
            }
            let j = SVector::<f64, BEND_TERMS>::from(bend_terms(p.x, p.y));
            m += j * j.transpose();
            rhs += j * p.r;
            n += 1;
            ss += off * off;
        }
        if n < 4 * terms {
            scratch.synthetic = Some(syn);
            return None;
        }
        // the terms not used held at zero
        for k in terms..BEND_TERMS {
            m[(k, k)] += 1e12;
        }
        let Some(sol) = m.cholesky().map(|c| c.solve(&rhs)) else {
            scratch.synthetic = Some(syn);
            return None;
        };
        q.copy_from_slice(sol.as_slice());
        limit = 3.5 * (ss / n as f64).sqrt().max(noise);
    }
    for p in &px {
        // the bend only: the plane is the fit's own
        let curve: f64 = bend_terms(p.x, p.y)
            .iter()
            .zip(&q)
            .skip(3)
            .map(|(t, c)| t * c)
            .sum();
        syn.data[p.i] = (p.value - curve * p.out) as f32;
    }
    let g = fit(
        &syn,
        circle,
        poly,
        window,
        reach,
        scale,
        noise,
        REFIT_ITERATIONS,
        Some(f),
        scratch,
    );
    scratch.synthetic = Some(syn);
    g
}

/// Terms of [`refit_flattened`]'s bend: a plane (the fit's own) and the
/// second- and third-order monomials (the specular lobe is steeper than a
/// parabola across a marker facing the camera). Coordinates are scaled by
/// 1/8 px to keep the normal equations well conditioned.
const BEND_TERMS: usize = 10;

fn bend_terms(x: f64, y: f64) -> [f64; BEND_TERMS] {
    let (x, y) = (x / 8.0, y / 8.0);
    [
        1.0,
        x,
        y,
        x * x,
        x * y,
        y * y,
        x * x * x,
        x * x * y,
        x * y * y,
        y * y * y,
    ]
}

/// Iterations of a fit that starts from a converged one (the refits of
/// [`refit_flattened`], [`model_bias`] and the masked refit of a centre).
/// Measured (`cargo bench --bench detect`, bench 240²): 3 instead of 6 saves
/// nothing (17.9 against 18.1 ms, the fits stop early) and moves the centres'
/// RMS from 0.132 to 0.134 px.
pub(crate) const REFIT_ITERATIONS: usize = 6;

/// The scratch's frame-sized buffer for a drawing (taken out of it: put it back),
/// with `image`'s row validity.
fn synthetic_like(image: &GrayImage, scratch: &mut FitScratch) -> GrayImage {
    let (w, h) = (image.width, image.height);
    let mut syn = scratch
        .synthetic
        .take()
        .filter(|g| g.width == w && g.height == h)
        .unwrap_or_else(|| GrayImage {
            width: w,
            height: h,
            data: vec![0.0; w * h],
            row_valid: image.row_valid.clone(),
        });
    syn.row_valid.copy_from_slice(&image.row_valid);
    syn
}

/// Sub-rows per pixel of [`model_bias`]'s coverage (along a row the coverage is
/// integrated exactly).
const BIAS_SUBROWS: usize = 16;

/// The fit's own bias at `f`: how far [`fit`] puts a footprint it is given drawn
/// exactly as the image shows it.
///
/// The model's edge, `Φ(−d/s)` of the distance to the *nearest* outline point, is
/// exact for a straight edge only. Across a sliver narrower than a few blur
/// widths both edges blur into each other, and at corners two edges do; the
/// model reads such a marker too dark where it is narrow, and moves it (and
/// bends its darkening and blur to make up). Measured on the simulator: 0.1–0.2
/// px (at 240²) of bias past 60° incidence, doubling with 0.6 px of defocus,
/// against 0.03 px below 40°.
///
/// So the footprint (its full outline, not the fit's decimated one) is drawn
/// over the same pixels: its area coverage per pixel (rows sampled, columns
/// exact), blurred by a Gaussian, on a linear surface and darkening. The drawing's
/// parameters are found by indirect inference: starting from the fit's own, each
/// round draws, fits the drawing as the image was fitted, and moves every drawn
/// parameter by what the image's fit and the drawing's fit differ in. Where they
/// agree, the drawing is what the image shows as the fit sees it, and its shift
/// is the footprint's (the fit's shift minus the returned bias). Nothing is
/// assumed of the image but a Gaussian blur, which the fit assumes already.
#[allow(clippy::too_many_arguments)] // the fit's inputs, and the fit
pub(crate) fn model_bias(
    image: &GrayImage,
    circle: &[bool],
    outline: &[Vector2<f64>],
    poly: &[Vector2<f64>],
    window: [f64; 4],
    reach: f64,
    scale: f64,
    noise: f64,
    f: &TemplateFit,
    scratch: &mut FitScratch,
) -> Option<Vector2<f64>> {
    if outline.len() < 3 || poly.len() < 3 {
        return None;
    }
    let mut syn = synthetic_like(image, scratch);
    // the drawing has no noise: the fit of it must drop what the fit of the
    // image dropped, no more, so it is given the image fit's residual σ as
    // its noise floor (a mismatch the image's noise hid must not be dropped
    // from the drawing)
    let image_sigma = (f.ssr / (f.pixels as f64 - NP as f64).max(1.0))
        .sqrt()
        .max(noise);
    let mut drawn = *f;
    let mut result = None;
    for _ in 0..BIAS_ROUNDS {
        if !draw_footprint(
            &mut syn, outline, poly, window, reach, scale, &drawn, scratch,
        ) {
            break;
        }
        let Some(g) = fit(
            &syn,
            circle,
            poly,
            window,
            reach,
            scale,
            image_sigma,
            REFIT_ITERATIONS,
            Some(f),
            scratch,
        ) else {
            break;
        };
        // every drawn parameter moved by the two fits' difference
        drawn.shift += f.shift - g.shift;
        drawn.blur = (drawn.blur + f.blur - g.blur).max(0.05 * scale);
        drawn.darkening += f.darkening - g.darkening;
        for k in 0..3 {
            drawn.surface[k] += f.surface[k] - g.surface[k];
        }
        for k in 0..2 {
            drawn.darkening_slope[k] += f.darkening_slope[k] - g.darkening_slope[k];
        }
        result = Some(f.shift - drawn.shift);
        if (f.shift - g.shift).norm() < 0.005 * scale {
            break;
        }
    }
    scratch.synthetic = Some(syn);
    result
}

/// Rounds of [`model_bias`]'s inference (each a drawing and a fit). Measured: on
/// the simulator's sweeps a second and third round change the centres' RMS by
/// under 0.001 px (bench 240², 0.132 px either way); the first takes off the
/// decimated outline's bias and most of the edge model's on markers a few
/// pixels wide. A sliver much longer than wide (20 × 2.4 px, 0.8 px of blur)
/// converges slowly across its width, where the fit trades the shift for a
/// slope of the darkening: 10 rounds take its 0.77 px error to 0.15. Such
/// slivers are rare on the reference geometry and each round costs a drawing
/// and a fit.
const BIAS_ROUNDS: usize = 1;

/// Draws the footprint `outline` shifted by `d.shift` into `syn` over the pixels
/// [`fit`] gathers for `window`: area coverage, blurred by `d.blur`, on `d`'s
/// surface and darkening (about `poly`'s vertex mean, as the fit takes them).
/// `false` when the window holds no pixel.
#[allow(clippy::too_many_arguments)] // the drawing's inputs
fn draw_footprint(
    syn: &mut GrayImage,
    outline: &[Vector2<f64>],
    poly: &[Vector2<f64>],
    window: [f64; 4],
    reach: f64,
    scale: f64,
    d: &TemplateFit,
    scratch: &mut FitScratch,
) -> bool {
    let (w, h) = (syn.width, syn.height);
    // the pixels [`gather`] reads, and round them the blur's reach
    let [lo_u, lo_v, hi_u, hi_v] = window_box(window, (reach + 0.5) * scale, w, h);
    if hi_u < lo_u || hi_v < lo_v {
        return false;
    }
    let sigma = d.blur.max(1e-3);
    let r = (3.5 * sigma).ceil() as i64;
    let (ru0, rv0) = (lo_u - r, lo_v - r);
    let (cw, ch) = (
        (hi_u - lo_u + 1 + 2 * r) as usize,
        (hi_v - lo_v + 1 + 2 * r) as usize,
    );
    let cov = &mut scratch.coverage;
    cov.clear();
    cov.resize(cw * ch, 0.0);
    let mut crossings: Vec<f64> = Vec::with_capacity(8);
    let sub = BIAS_SUBROWS as f64;
    for row in 0..ch {
        let v = (rv0 + row as i64) as f64;
        for k in 0..BIAS_SUBROWS {
            // pixel (u, v) covers [u − ½, u + ½] × [v − ½, v + ½]
            let y = v - 0.5 + (k as f64 + 0.5) / sub;
            // the outline where the drawing puts it: shifted by `d.shift`
            row_crossings(outline, y - d.shift.y, &mut crossings);
            for span in crossings.chunks_exact(2) {
                let (x0, x1) = (span[0] + d.shift.x, span[1] + d.shift.x);
                let c0 = ((x0 + 0.5).floor() as i64).max(ru0);
                let c1 = ((x1 + 0.5).floor() as i64).min(ru0 + cw as i64 - 1);
                for u in c0..=c1 {
                    let overlap = x1.min(u as f64 + 0.5) - x0.max(u as f64 - 0.5);
                    if overlap > 0.0 {
                        cov[row * cw + (u - ru0) as usize] += overlap / sub;
                    }
                }
            }
        }
    }
    // the blur, separable, on the pixel grid
    let taps: Vec<f64> = {
        let t: Vec<f64> = (-r..=r)
            .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp())
            .collect();
        let sum: f64 = t.iter().sum();
        t.iter().map(|x| x / sum).collect()
    };
    let tmp = &mut scratch.blurred;
    tmp.clear();
    tmp.resize(cw * ch, 0.0);
    let r = r as usize;
    for row in 0..ch {
        for col in r..cw - r {
            tmp[row * cw + col] = (0..taps.len())
                .map(|k| taps[k] * cov[row * cw + col + k - r])
                .sum();
        }
    }
    let centre = poly.iter().sum::<Vector2<f64>>() / poly.len() as f64;
    let [b0, bu, bv] = d.surface;
    let [au, av] = d.darkening_slope;
    for v in lo_v..=hi_v {
        let row = (v - rv0) as usize;
        for u in lo_u..=hi_u {
            let col = (u - ru0) as usize;
            let c: f64 = (0..taps.len())
                .map(|k| taps[k] * tmp[(row + k - r) * cw + col])
                .sum();
            let (x, y) = (u as f64 - centre.x, v as f64 - centre.y);
            let value = b0 + bu * x + bv * y - (d.darkening + au * x + av * y) * c;
            syn.data[v as usize * w + u as usize] = value as f32;
        }
    }
    true
}

/// What holds a fit's steps: the image scale, the largest shift, the blur's range.
#[derive(Clone, Copy)]
struct Limits {
    scale: f64,
    max_shift: f64,
    blur: (f64, f64),
}

/// Damped Gauss-Newton (Levenberg-Marquardt) from `p`, whose normal equations
/// and residual are `normal`, for at most `trials` trials, within `limits`.
fn descend(
    win: &Window,
    batch: &mut EdgeBatch,
    mut p: P7,
    normal: &(SMatrix<f64, NP, NP>, P7, f64),
    trials: usize,
    limits: &Limits,
) -> (P7, SMatrix<f64, NP, NP>, P7, f64) {
    let Limits {
        scale,
        max_shift,
        blur,
    } = *limits;
    let (mut jtj, mut jtr, mut ssr) = *normal;
    let mut lambda = 1e-3;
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
        q[6] = q[6].clamp(blur.0, blur.1);
        let sh = Vector2::new(q[4], q[5]);
        if sh.norm() > max_shift {
            let c = sh * (max_shift / sh.norm());
            q[4] = c.x;
            q[5] = c.y;
        }
        win.collect(&q, batch);
        let ssr_q = win.residual_of(&q, batch);
        if ssr_q < ssr {
            let (jtj_q, jtr_q) = win.jacobian_of(&q, batch);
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
    (p, jtj, jtr, ssr)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`fit`] over a 48 × 48 image all in view, 2.5 px of reach at scale 1, 20
    /// iterations, no start.
    fn fit_whole(
        image: &GrayImage,
        poly: &[Vector2<f64>],
        window: [f64; 4],
        noise: f64,
        scratch: &mut FitScratch,
    ) -> TemplateFit {
        fit(
            image,
            &vec![true; 48 * 48],
            poly,
            window,
            2.5,
            1.0,
            noise,
            20,
            None,
            scratch,
        )
        .unwrap()
    }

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

    /// A round footprint of radius `r` about `c`, 48 vertices.
    fn disc(c: Vector2<f64>, r: f64) -> Vec<Vector2<f64>> {
        (0..48)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 48.0;
                c + r * Vector2::new(a.cos(), a.sin())
            })
            .collect()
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

    /// The pruned distance queries of a fit give what the full ones give, for
    /// every shift the candidates cover.
    #[test]
    fn pruned_distances_match_the_full_ones() {
        let disc: Vec<_> = (0..16)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 16.0;
                Vector2::new(20.0 + 7.0 * a.cos(), 20.0 + 4.0 * a.sin())
            })
            .collect();
        let mut o = Outline::default();
        o.set(&disc);
        let (mut buf, mut all, mut window) = (Vec::new(), Vec::new(), Vec::new());
        let cover = 2.0;
        let mut checked = 0;
        for v in 10..31 {
            for u in 8..33 {
                let p = Vector2::new(f64::from(u), f64::from(v));
                all.clear();
                window.clear();
                let (d0, near) = o.predict(p, cover, &mut buf, &mut all, &mut window);
                assert!((d0 - signed_distance(&disc, p).0).abs() < 1e-12);
                for k in 0..12 {
                    let a = std::f64::consts::TAU * f64::from(k) / 12.0;
                    let t = Vector2::new(a.cos(), a.sin()) * (cover * f64::from(k % 4) / 3.0);
                    let q = p - t;
                    let bound = d0.abs() + 2.0 * t.norm() + PRUNE_SLACK;
                    let (d, g) = o.signed_pruned(q, &all, bound);
                    let (d_ref, g_ref) = signed_distance(&disc, q);
                    assert!(
                        (d - d_ref).abs() < 1e-12 && (g - g_ref).norm() < 1e-9,
                        "{p:?} {t:?}"
                    );
                    let (d, g) = o.near_pruned(q, d0 < 0.0, &window, bound);
                    let (d_ref, g_ref) = near_distance(&disc, q, near, d0 < 0.0);
                    assert!(
                        (d - d_ref).abs() < 1e-12 && (g - g_ref).norm() < 1e-9,
                        "{p:?} {t:?}"
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 21 * 25 * 12);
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
        // the footprint predicted 1.2 px off
        let predicted = square(Vector2::new(22.9, 25.1), 6.0);
        let mut scratch = FitScratch::default();
        let f = fit_whole(&image, &predicted, bbox(&predicted), 0.002, &mut scratch);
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
        let sq = square(Vector2::new(24.0, 24.0), 6.0);
        let disc = disc(Vector2::new(24.0, 24.0), 6.77);
        let mut scratch = FitScratch::default();
        let win = bbox(&disc);
        let mut fit_in_window =
            |poly: &[Vector2<f64>]| fit_whole(&image, poly, win, 0.002, &mut scratch);
        let own = fit_in_window(&sq);
        let other = fit_in_window(&disc);
        assert!(other.ssr > 5.0 * own.ssr, "{own:?} {other:?}");
    }

    /// A square cut by lost rows is measured as the smaller round at its place
    /// is, over the same window: three rows lost of the twelve a 12 px square
    /// spans leave 75 % of its area in the window, and the round of the same
    /// place (fitted there) must not be the only kind measured (see the
    /// coverage check in [`fit`]).
    #[test]
    fn a_square_cut_by_lost_rows_is_measured_like_the_round_beside_it() {
        let mut image = render(Vector2::new(24.0, 24.0), 6.0);
        let lost = [19usize, 23, 27];
        for &r in &lost {
            image.data[r * 48..(r + 1) * 48].fill(0.0);
            image.row_valid[r] = false;
        }
        let sq = square(Vector2::new(24.0, 24.0), 6.0);
        let disc = disc(Vector2::new(24.0, 24.0), 5.0);
        let mut scratch = FitScratch::default();
        let win = bbox(&sq);
        let circle = vec![true; 48 * 48];
        let fit_over = |image: &GrayImage, poly: &[Vector2<f64>], scratch: &mut FitScratch| {
            fit(
                image, &circle, poly, win, 2.5, 1.0, 0.002, 20, None, scratch,
            )
        };
        let own = fit_over(&image, &sq, &mut scratch).expect("the cut square is measured");
        let round = fit_over(&image, &disc, &mut scratch).expect("the round is measured");
        assert!(own.shift.norm() < 0.2, "{own:?}");
        assert!(round.ssr > 3.0 * own.ssr, "{own:?} {round:?}");
        // a footprint most of whose rows are lost is still refused
        let mut worse = image.clone();
        for r in [18usize, 20, 21, 25, 29] {
            worse.data[r * 48..(r + 1) * 48].fill(0.0);
            worse.row_valid[r] = false;
        }
        assert!(fit_over(&worse, &sq, &mut scratch).is_none());
    }

    /// A polygon drawn as the optics would: its area coverage per pixel
    /// (8 × 8 samples), blurred by a Gaussian of `blur` px, the print `ink` on
    /// the metal `metal(u, v)`; no noise.
    fn draw(
        poly: &[Vector2<f64>],
        blur: f64,
        metal: impl Fn(f64, f64) -> f64,
        ink: f64,
    ) -> GrayImage {
        let n = 48usize;
        let inside = |p: Vector2<f64>| signed_distance(poly, p).0 < 0.0;
        let mut cover = vec![0.0; n * n];
        for v in 0..n {
            for u in 0..n {
                for a in 0..8 {
                    for b in 0..8 {
                        let p = Vector2::new(
                            u as f64 - 0.5 + (f64::from(a) + 0.5) / 8.0,
                            v as f64 - 0.5 + (f64::from(b) + 0.5) / 8.0,
                        );
                        if inside(p) {
                            cover[v * n + u] += 1.0 / 64.0;
                        }
                    }
                }
            }
        }
        let r = (4.0 * blur).ceil() as i64;
        let taps: Vec<f64> = (-r..=r)
            .map(|k| (-((k * k) as f64) / (2.0 * blur * blur)).exp())
            .collect();
        let sum: f64 = taps.iter().sum();
        let blur_1d = |src: &[f64], along_rows: bool| -> Vec<f64> {
            let mut out = vec![0.0; n * n];
            for v in 0..n as i64 {
                for u in 0..n as i64 {
                    let mut acc = 0.0;
                    for k in -r..=r {
                        let (uu, vv) = if along_rows { (u + k, v) } else { (u, v + k) };
                        let (uu, vv) = (uu.clamp(0, n as i64 - 1), vv.clamp(0, n as i64 - 1));
                        acc += taps[(k + r) as usize] * src[(vv * n as i64 + uu) as usize];
                    }
                    out[(v * n as i64 + u) as usize] = acc / sum;
                }
            }
            out
        };
        let cover = blur_1d(&blur_1d(&cover, true), false);
        let data = (0..n * n)
            .map(|i| {
                let (u, v) = ((i % n) as f64, (i / n) as f64);
                let c = cover[i];
                (metal(u, v) * (1.0 - c) + ink * c) as f32
            })
            .collect();
        GrayImage::new(n, n, data, vec![true; n]).unwrap()
    }

    /// The centre of `poly`'s fit from a footprint predicted `off` away, and
    /// the fit.
    fn fit_from(image: &GrayImage, poly: &[Vector2<f64>], off: Vector2<f64>) -> TemplateFit {
        let predicted: Vec<_> = poly.iter().map(|q| q + off).collect();
        let mut scratch = FitScratch::default();
        let f = fit_whole(image, &predicted, bbox(&predicted), 0.01, &mut scratch);
        TemplateFit {
            shift: f.shift + off,
            ..f
        }
    }

    #[test]
    fn the_bias_of_a_decimated_outline_is_taken_off() {
        // a round marker seen obliquely (an ellipse 14 × 6 px), blurred by
        // 0.6 px; the fit takes 16 of its 48 outline points, which cut inside
        // the ellipse more where it curves more
        let c = Vector2::new(24.2, 23.7);
        let full: Vec<_> = (0..48)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 48.0;
                c + Vector2::new(7.0 * a.cos(), 3.0 * a.sin() + 0.8 * a.cos().powi(2))
            })
            .collect();
        let image = draw(&full, 0.6, |u, v| 0.5 + 0.002 * u - 0.001 * v, 0.1);
        let off = Vector2::new(0.6, -0.4);
        let outline: Vec<_> = full.iter().map(|q| q - off).collect();
        let predicted = decimate(&outline, 16);
        let circle = vec![true; 48 * 48];
        let mut scratch = FitScratch::default();
        let f = fit_whole(&image, &predicted, bbox(&predicted), 0.002, &mut scratch);
        let error = f.shift - off;
        let bias = model_bias(
            &image,
            &circle,
            &outline,
            &predicted,
            bbox(&predicted),
            2.5,
            1.0,
            0.002,
            &f,
            &mut scratch,
        )
        .unwrap();
        let corrected = error - bias;
        assert!(
            error.norm() > 0.03,
            "the test needs a biased fit: {error:?}"
        );
        assert!(
            corrected.norm() < 0.5 * error.norm(),
            "{error:?} → {corrected:?} (bias {bias:?})"
        );
    }

    #[test]
    fn a_bent_surface_is_flattened_before_the_centre_is_taken() {
        // a square on metal with a broad bright lobe to one side (a highlight):
        // the plane the fit assumes leans, and the edge moves with it. What
        // the lobe does is measured against the same square on even metal (the
        // edge model's own error, the same in both, cancels).
        let c = Vector2::new(24.3, 23.8);
        let sq = square(c, 5.0);
        let lobe = |u: f64, v: f64| {
            0.4 + 0.35 * (-((u - 38.0).powi(2) + (v - 20.0).powi(2)) / (2.0 * 14.0 * 14.0)).exp()
        };
        let even = fit_from(&draw(&sq, 0.6, |_, _| 0.5, 0.08), &sq, Vector2::zeros());
        let image = draw(&sq, 0.6, lobe, 0.08);
        let f = fit_from(&image, &sq, Vector2::zeros());
        let mut scratch = FitScratch::default();
        let g = refit_flattened(
            &image,
            &vec![true; 48 * 48],
            &sq,
            bbox(&sq),
            2.5,
            1.0,
            0.01,
            &f,
            6,
            &mut scratch,
        )
        .unwrap();
        let (lean, flattened) = ((f.shift - even.shift).norm(), (g.shift - even.shift).norm());
        assert!(lean > 0.02, "the test needs a leaning fit: {lean}");
        // measured: 0.030 px → 0.024 (what is left is not the bend: a wider
        // ring to measure it over changes nothing); on the simulator's bench
        // preset it takes the outward bias below 30° incidence from 0.09 px to
        // 0.03
        assert!(flattened < 0.85 * lean, "{lean} → {flattened}");
    }
}
