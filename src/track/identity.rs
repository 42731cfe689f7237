//! Which pair is which: the layout of the pairs repeats every 30° of arc (on the
//! reference device), so a pose turned about `X_F` by a pair spacing puts markers
//! on markers, and only their shapes and the layout's ends tell the labellings
//! apart (`reference-device.md` §3). Each labelling is a hypothesis — the fitted
//! pose turned by one of [`Component::pair_shifts`] — and all are scored on the
//! same pixels.
//!
//! The *places* are every spot of the surface where the layout or one of its
//! relabellings has a marker. At the fitted pose each place that faces the lens
//! is classified by least squares: its pixels are modelled as a quadratic surface
//! (the metal's shading) darkened by `A` (≥ 0) over the footprint of one marker
//! kind (the layout's shapes and sizes), its edge blurred, or by no marker at all.
//! Pixels far darker than every kind's fit (the notch or the shell where a window
//! reaches past a condyle) are dropped and the fits repeated, so that all kinds
//! are scored on the same pixels. The sums of squared
//! residuals over one window, divided by the noise variance, are log-likelihoods
//! (× −2) of the kinds there. A hypothesis costs the sum over the places of what
//! it puts there, less the best kind's; the lowest cost wins, and its margin over
//! the next is a χ²-like measure of how clear it is.
//!
//! [`Component::pair_shifts`]: crate::femoral::Component::pair_shifts

use nalgebra::{SMatrix, SVector, Vector2, Vector3};

use super::edges::Pixels;
use super::model::{Lens, Sight};
use crate::femoral::{Component, Marker};
use crate::pose::refine::{Params, rotation_and_derivatives};
use crate::profile::MarkerShape;

/// One place: a spot of the surface, and the marker kind the layout has there.
#[derive(Debug, Clone)]
struct Place {
    x: f64,
    alpha: f64,
    /// index into [`Identity::kinds`], `None` for bare metal
    kind: Option<usize>,
    /// the layout's marker here (index into the component's markers)
    marker: Option<usize>,
    /// each kind's outline centred here, in F
    outlines: Vec<Vec<Vector3<f64>>>,
    /// the largest kind's arc half-extent here, rad
    half_arc: f64,
}

/// The places and kinds of a component, precomputed.
#[derive(Debug, Clone)]
pub(crate) struct Identity {
    kinds: Vec<(MarkerShape, f64)>,
    places: Vec<Place>,
    shifts: Vec<f64>,
    radius: f64,
    inner: f64,
    outer: f64,
}

/// One labelling's score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Hypothesis {
    /// the turn about `X_F` from the fitted pose, rad (0: the fitted labelling)
    pub(crate) shift: f64,
    /// its cost over the places seen (χ²-like, 0 for the best at every place)
    pub(crate) cost: f64,
}

/// What the identity check found at a pose.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Verdict {
    /// every hypothesis, the fitted one first
    pub(crate) hypotheses: Vec<Hypothesis>,
    /// places classified
    pub(crate) places_seen: usize,
    /// the layout's markers (indices into the component's) seen, each with the
    /// darkening's significance `A / σ_A` of its own kind there
    pub(crate) markers_seen: Vec<(usize, f64)>,
}

impl Verdict {
    /// The best hypothesis and its margin over the next best (∞ when alone).
    pub(crate) fn best(&self) -> (Hypothesis, f64) {
        let mut sorted = self.hypotheses.clone();
        sorted.sort_by(|a, b| a.cost.total_cmp(&b.cost));
        let margin = sorted
            .get(1)
            .map_or(f64::INFINITY, |h| h.cost - sorted[0].cost);
        (sorted[0], margin)
    }
}

/// How the places are scored.
#[derive(Debug, Clone, Copy)]
pub(crate) struct IdentityPlan {
    /// the blur σ of a footprint's edge, px
    pub(crate) blur_px: f64,
    /// pixels around the footprints, px
    pub(crate) margin_px: f64,
    /// a place is classified only where its whole footprint faces the lens by
    /// at least this cosine
    pub(crate) min_facing: f64,
    /// image noise σ (a floor is applied), intensity units
    pub(crate) noise: f64,
    /// a pixel is read only where its line of sight meets a condyle facing the
    /// lens by at least this cosine: beyond the limb, in the notch or off the
    /// component the pixels say nothing of a marker's shape, and the background
    /// model cannot follow them
    pub(crate) surface_facing: f64,
    /// the footprints are read on a lattice of this step, px (the χ² sums
    /// over fewer pixels are smaller in proportion): a 480² footprint has four
    /// times the pixels a classification needs, which would only cost four
    /// times the time
    pub(crate) stride: usize,
}

/// Where a pixel's line of sight meets the component at a pose.
struct Surface<'a> {
    rays: &'a [[f32; 3]],
    width: usize,
    rot: nalgebra::Matrix3<f64>,
    o_f: Vector3<f64>,
    radius: f64,
    inner: f64,
    outer: f64,
    min_facing: f64,
}

impl Surface<'_> {
    /// Whether pixel `(u, v)` shows a condyle facing the lens well enough.
    fn shows_condyle(&self, u: usize, v: usize) -> bool {
        let r = self.rays[v * self.width + u];
        if r[2] < -1.5 {
            return false;
        }
        let d = self.rot * Vector3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
        let o = &self.o_f;
        let a = d.y * d.y + d.z * d.z;
        let b = o.y * d.y + o.z * d.z;
        let c = o.y * o.y + o.z * o.z - self.radius * self.radius;
        let disc = b * b - a * c;
        if a <= 0.0 || disc < 0.0 {
            return false;
        }
        let t = (-b - disc.sqrt()) / a;
        if t <= 0.0 {
            return false;
        }
        let p = o + d * t;
        if !(self.inner..=self.outer).contains(&p.x.abs()) {
            return false;
        }
        // the unit normal (0, y, z)/R against the unit line of sight towards the lens
        -(p.y * d.y + p.z * d.z) / (self.radius * d.norm()) >= self.min_facing
    }
}

impl Identity {
    /// The places of `component`: its markers' and, for every pair shift, the
    /// spots a relabelled marker would take where the layout has none.
    pub(crate) fn new(component: &Component, step_mm: f64) -> Self {
        let mut kinds: Vec<(MarkerShape, f64)> = Vec::new();
        for m in &component.markers {
            if !kinds.contains(&(m.shape, m.size)) {
                kinds.push((m.shape, m.size));
            }
        }
        let shifts = component.pair_shifts();
        let mut spots: Vec<(f64, f64, Option<usize>)> = component
            .markers
            .iter()
            .enumerate()
            .map(|(i, m)| (m.x, m.alpha, Some(i)))
            .collect();
        for m in &component.markers {
            for d in &shifts {
                let alpha = m.alpha - d;
                if alpha.abs() < std::f64::consts::PI
                    && !spots
                        .iter()
                        .any(|s| (s.0 - m.x).abs() < 1e-9 && (s.1 - alpha).abs() < 1e-6)
                {
                    spots.push((m.x, alpha, None));
                }
            }
        }
        let r = component.radius;
        let places = spots
            .into_iter()
            .map(|(x, alpha, marker)| {
                let outlines = kinds
                    .iter()
                    .map(|&(shape, size)| {
                        let probe = Marker {
                            id: component.markers[0].id,
                            x,
                            s: r * alpha,
                            alpha,
                            shape,
                            size,
                            bound: 0.0,
                        };
                        probe
                            .outline(step_mm)
                            .iter()
                            .map(|p| component.point(p.at.0, p.at.1))
                            .collect()
                    })
                    .collect::<Vec<Vec<Vector3<f64>>>>();
                let half_arc = outlines
                    .iter()
                    .flatten()
                    .map(|p| (p.y.atan2(-p.z) - alpha).abs())
                    .fold(0.0, f64::max);
                Place {
                    x,
                    alpha,
                    kind: marker.map(|i| {
                        let m = &component.markers[i];
                        kinds
                            .iter()
                            .position(|&k| k == (m.shape, m.size))
                            .unwrap_or(0)
                    }),
                    marker,
                    outlines,
                    half_arc,
                }
            })
            .collect();
        Self {
            kinds,
            places,
            shifts,
            radius: r,
            inner: component.inner,
            outer: component.outer,
        }
    }

    /// Scores the fitted labelling at `q` and every pair shift.
    pub(crate) fn check(
        &self,
        sight: &Sight<'_>,
        rays: &[[f32; 3]],
        q: &Params,
        plan: &IdentityPlan,
        scratch: &mut Scratch,
    ) -> Verdict {
        let (camera, view, px) = (sight.camera, sight.view, &sight.px);
        let [rt, ..] = rotation_and_derivatives(q);
        let t = Vector3::new(q[3], q[4], q[5]);
        let lens = Lens::new(&rt.transpose(), &t, self.radius);
        let surface = Surface {
            rays,
            width: view.width,
            rot: rt.transpose(),
            o_f: lens.o_f,
            radius: self.radius,
            inner: self.inner,
            outer: self.outer,
            min_facing: plan.surface_facing,
        };
        let sigma2 = plan.noise.max(NOISE_FLOOR).powi(2);
        // per place seen: its kinds' χ² (the last entry bare metal)
        let mut seen: Vec<(usize, Vec<f64>)> = Vec::new();
        let mut markers_seen = Vec::new();
        for (pi, place) in self.places.iter().enumerate() {
            if !faces(
                &lens,
                self.radius,
                place.x,
                place.alpha,
                place.half_arc,
                plan.min_facing,
            ) {
                continue;
            }
            let mut polys = Vec::with_capacity(place.outlines.len());
            let mut ok = true;
            for o in &place.outlines {
                let mut poly = Vec::with_capacity(o.len());
                for p in o {
                    let p_c = rt * p + t;
                    match camera.project(&p_c) {
                        Some(uv) if view.contains(&uv, &p_c) => poly.push(uv),
                        _ => {
                            ok = false;
                            break;
                        }
                    }
                }
                if !ok {
                    break;
                }
                polys.push(poly);
            }
            if !ok {
                continue;
            }
            let Some(fits) = classify(px, &polys, plan, &surface, scratch) else {
                continue;
            };
            // the kinds' misfit in units of the best one's residual variance (or the
            // noise's, if larger): the footprint model's own error (shading beyond
            // affine, the blur's shape) is common to the kinds and must not pass for
            // evidence
            let best = fits.iter().map(|f| f.ssr).fold(f64::INFINITY, f64::min);
            let var = (best / (scratch.pixels.len() as f64 - (BACKGROUND + 1) as f64).max(1.0))
                .max(sigma2);
            let chi: Vec<f64> = fits.iter().map(|f| f.ssr / var).collect();
            if let (Some(m), Some(k)) = (place.marker, place.kind) {
                markers_seen.push((m, fits[k].significance));
            }
            seen.push((pi, chi));
        }
        let hypotheses = std::iter::once(0.0)
            .chain(self.shifts.iter().copied())
            .map(|shift| {
                let mut cost = 0.0;
                for (pi, chi) in &seen {
                    let place = &self.places[*pi];
                    let best = chi.iter().copied().fold(f64::INFINITY, f64::min);
                    // under a turn `shift` the model's marker at α + shift sits here
                    let kind = self.kind_at(place.x, place.alpha + shift);
                    let k = kind.unwrap_or(self.kinds.len());
                    cost += chi[k] - best;
                }
                Hypothesis { shift, cost }
            })
            .collect();
        Verdict {
            hypotheses,
            places_seen: seen.len(),
            markers_seen,
        }
    }

    /// The layout's marker kind at `(x, α)`, if it has one there.
    fn kind_at(&self, x: f64, alpha: f64) -> Option<usize> {
        self.places
            .iter()
            .find(|p| {
                p.marker.is_some() && (p.x - x).abs() < 1e-9 && angle_diff(p.alpha, alpha) < 1e-6
            })
            .and_then(|p| p.kind)
    }
}

/// The smallest noise σ the χ² divide by (the G channel's quantisation,
/// 1/63/√12).
const NOISE_FLOOR: f64 = 0.0046;

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

/// Whether the surface at `x` over the arc `alpha ± half` faces the lens with
/// at least `min_facing` (the cosine between the surface normal and the line of
/// sight, checked at both ends of the arc and in the middle).
fn faces(lens: &Lens, radius: f64, x: f64, alpha: f64, half: f64, min_facing: f64) -> bool {
    [alpha - half, alpha, alpha + half].iter().all(|&a| {
        let (sa, ca) = a.sin_cos();
        let p = Vector3::new(x, radius * sa, -radius * ca);
        let n = Vector3::new(0.0, sa, -ca);
        let sight = lens.o_f - p;
        n.dot(&sight) >= min_facing * sight.norm()
    })
}

/// Reused buffers of [`classify`].
#[derive(Debug, Default, Clone)]
pub(crate) struct Scratch {
    pixels: Vec<(f64, f64, f64)>,
    sides: Vec<(Vector2<f64>, f64)>,
    covers: Vec<f64>,
    terms: Vec<[f64; BACKGROUND]>,
}

/// One kind's least-squares fit at a place.
#[derive(Debug, Clone, Copy)]
struct KindFit {
    ssr: f64,
    /// `A / σ_A`, 0 for bare metal
    significance: f64,
}

/// Fits every kind (each polygon, then bare metal) to the pixels around the
/// polygons.
fn classify(
    px: &Pixels<'_>,
    polys: &[Vec<Vector2<f64>>],
    plan: &IdentityPlan,
    surface: &Surface<'_>,
    s: &mut Scratch,
) -> Option<Vec<KindFit>> {
    let (fw, fh) = px.frame_size();
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in polys.iter().flatten() {
        u0 = u0.min(p.x);
        v0 = v0.min(p.y);
        u1 = u1.max(p.x);
        v1 = v1.max(p.y);
    }
    let m = plan.margin_px + 2.0 * plan.blur_px;
    let (iu0, iv0) = (
        (u0 - m).floor().max(0.0) as usize,
        (v0 - m).floor().max(0.0) as usize,
    );
    let iu1 = ((u1 + m).ceil() as usize).min(fw - 1);
    let iv1 = ((v1 + m).ceil() as usize).min(fh - 1);
    s.pixels.clear();
    let (cu, cv) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
    let stride = plan.stride.max(1);
    for v in (iv0..=iv1).step_by(stride) {
        for u in (iu0..=iu1).step_by(stride) {
            let Some(value) = px.pixel(u, v).map(f64::from) else {
                continue;
            };
            if value <= 0.0 || !surface.shows_condyle(u, v) {
                // outside the image circle, or a pixel that is not of the condyle
                // round the marker
                continue;
            }
            s.pixels.push((u as f64 - cu, v as f64 - cv, value));
        }
    }
    let n = s.pixels.len();
    if n < 16 {
        return None;
    }
    // the background's coordinates in units of half the window
    let unit = (0.5 * (u1 - u0).max(v1 - v0) + m).max(1.0);
    // each kind's blurred coverage per pixel
    s.covers.clear();
    for poly in polys {
        convex_sides(poly, Vector2::new(cu, cv), &mut s.sides);
        let reach = 4.0 * plan.blur_px;
        // a pixel within the polygon's inscribed circle less the blur's reach
        // is inside every side by more than the reach: covered whole, without
        // the sides (the centre's distance from every side line is at least the
        // inradius, and moving `ρ` changes a side's distance by at most `ρ`)
        let centre = polygon_centre(poly, Vector2::new(cu, cv));
        let inradius = s
            .sides
            .iter()
            .map(|&(n, c)| c - n.dot(&centre))
            .fold(f64::INFINITY, f64::min);
        let inside_r2 = (inradius - reach).max(0.0).powi(2);
        for &(x, y, _) in &s.pixels {
            if inradius > reach && (Vector2::new(x, y) - centre).norm_squared() < inside_r2 {
                s.covers.push(1.0);
                continue;
            }
            // the signed distance is the largest over the sides; once past the
            // reach it is uncovered whatever the other sides say
            let mut d = f64::NEG_INFINITY;
            for &(n, c) in &s.sides {
                d = d.max(n.x * x + n.y * y - c);
                if d >= reach {
                    break;
                }
            }
            s.covers.push(if d >= reach {
                0.0
            } else if d <= -reach {
                1.0
            } else {
                normal_cdf(-d / plan.blur_px)
            });
        }
    }
    let kinds = polys.len();
    // each pixel's background terms and their sums, shared by the kinds
    s.terms.clear();
    s.terms.extend(
        s.pixels
            .iter()
            .map(|&(x, y, _)| background(x / unit, y / unit)),
    );
    let base = Sums::of_background(&s.terms, &s.pixels);
    let cover = |k: usize, i: usize| if k < kinds { s.covers[k * n + i] } else { 0.0 };
    let mut fits = Vec::with_capacity(kinds + 1);
    for k in 0..=kinds {
        let mut sums = base;
        if k < kinds {
            sums.add_cover(&s.terms, &s.pixels, |i| cover(k, i));
        }
        let f = sums.fit(k < kinds)?;
        fits.push((sums, f));
    }
    // drop the pixels far darker than every kind's fit (notch, shell), once, and
    // fit again on the rest: their terms leave the sums. The kinds are compared
    // on the same pixels, so a pixel dark against some kinds only (a corner one
    // kind's footprint lacks) stays as the evidence it is: dropped by the kinds
    // it speaks against, it would let a wrong kind explain away the marker on a
    // noiseless frame
    let cuts: Vec<f64> = fits
        .iter()
        .map(|(_, f)| -4.0 * f.rms.max(plan.noise))
        .collect();
    let mut dropped = false;
    for i in 0..n {
        let (b, v) = (&s.terms[i], s.pixels[i].2);
        let dark = fits
            .iter()
            .zip(&cuts)
            .enumerate()
            .all(|(k, ((_, f), &cut))| v - f.at(b, cover(k, i)) < cut);
        if dark {
            for (k, (sums, _)) in fits.iter_mut().enumerate() {
                sums.remove(b, cover(k, i), v);
            }
            dropped = true;
        }
    }
    let mut out = Vec::with_capacity(kinds + 1);
    for (k, (sums, f)) in fits.into_iter().enumerate() {
        let f = if dropped { sums.fit(k < kinds)? } else { f };
        out.push(KindFit {
            ssr: f.ssr,
            significance: f.significance,
        });
    }
    Some(out)
}

struct Linear {
    /// the background's coefficients, then the darkening `A`
    coef: Design,
    /// `Some(ρ)` when the darkening is held at `ρ B₀`
    held: Option<f64>,
    ssr: f64,
    rms: f64,
    significance: f64,
}

impl Linear {
    /// The fit's value at a pixel of background terms `b` and coverage `c`.
    fn at(&self, b: &[f64; BACKGROUND], c: f64) -> f64 {
        let bg: f64 = b.iter().zip(self.coef.iter()).map(|(b, k)| b * k).sum();
        match self.held {
            Some(rho) => bg - rho * c * self.coef[0],
            None => bg - c * self.coef[BACKGROUND],
        }
    }
}

/// The least darkening a marker has against the metal around it, as a fraction
/// of the metal's level: the markers are matt black on polished metal
/// (`reference-device.md` §3), far darker than a quarter below it.
const MIN_RELATIVE_DARKENING: f64 = 0.25;

/// Background terms of a place's fit: a quadratic surface (the metal's shading
/// over a marker's window: vignetting, the fall-off towards a limb, a
/// highlight's flank).
const BACKGROUND: usize = 6;
type Design = SVector<f64, { BACKGROUND + 1 }>;
type Normal = SMatrix<f64, { BACKGROUND + 1 }, { BACKGROUND + 1 }>;
type Terms = SVector<f64, BACKGROUND>;

/// The background terms at `(x, y)` (coordinates scaled to about ±1); the
/// first is the constant.
fn background(x: f64, y: f64) -> [f64; BACKGROUND] {
    [1.0, x, y, x * x, x * y, y * y]
}

/// The sums of a place's least squares over its kept pixels, for a model of a
/// background `b·β` less a darkening `A c` (`c` the kind's coverage): `Σ b bᵀ`,
/// `Σ b v`, `Σ v²`, and the coverage's `Σ c b`, `Σ c²`, `Σ c v`. The kinds share
/// the background's sums, and a dropped pixel leaves by subtraction, so every
/// kind's fits cost a pass over the pixels for its coverage alone.
#[derive(Debug, Clone, Copy)]
struct Sums {
    bb: SMatrix<f64, BACKGROUND, BACKGROUND>,
    bv: Terms,
    yy: f64,
    n: usize,
    cb: Terms,
    cc: f64,
    cv: f64,
}

impl Sums {
    /// The background's sums over all `pixels` (coverage none).
    fn of_background(terms: &[[f64; BACKGROUND]], pixels: &[(f64, f64, f64)]) -> Self {
        let mut s = Self {
            bb: SMatrix::zeros(),
            bv: Terms::zeros(),
            yy: 0.0,
            n: 0,
            cb: Terms::zeros(),
            cc: 0.0,
            cv: 0.0,
        };
        for (b, &(_, _, v)) in terms.iter().zip(pixels) {
            let b = Terms::from(*b);
            s.bb += b * b.transpose();
            s.bv += b * v;
            s.yy += v * v;
            s.n += 1;
        }
        s
    }

    /// Adds the coverage's sums over all pixels.
    fn add_cover(
        &mut self,
        terms: &[[f64; BACKGROUND]],
        pixels: &[(f64, f64, f64)],
        cover: impl Fn(usize) -> f64,
    ) {
        for (i, (b, &(_, _, v))) in terms.iter().zip(pixels).enumerate() {
            let c = cover(i);
            if c != 0.0 {
                self.cb += Terms::from(*b) * c;
                self.cc += c * c;
                self.cv += c * v;
            }
        }
    }

    /// Takes one pixel out.
    fn remove(&mut self, b: &[f64; BACKGROUND], c: f64, v: f64) {
        let b = Terms::from(*b);
        self.bb -= b * b.transpose();
        self.bv -= b * v;
        self.yy -= v * v;
        self.n -= 1;
        self.cb -= b * c;
        self.cc -= c * c;
        self.cv -= c * v;
    }

    /// Least squares of the background less `A c`; with `darkening` false,
    /// `A = 0`. A marker is darker than the metal by at least
    /// [`MIN_RELATIVE_DARKENING`] of it: a fit with less is refitted with `A`
    /// held at that bound (so "a marker here" cannot pass for "nothing here").
    fn fit(&self, darkening: bool) -> Option<Linear> {
        if !darkening {
            return self.solve(None, BACKGROUND);
        }
        let free = self.solve(None, BACKGROUND + 1)?;
        if free.coef[BACKGROUND] >= MIN_RELATIVE_DARKENING * free.coef[0] {
            return Some(free);
        }
        self.solve(Some(MIN_RELATIVE_DARKENING), BACKGROUND)
    }

    /// The normal equations of the terms `[b, −c]` (or, with the darkening held
    /// at `ρ B₀`, of `b` with the constant `1 − ρ c`), solved on their first
    /// `dims`.
    fn solve(&self, held: Option<f64>, dims: usize) -> Option<Linear> {
        if self.n < dims + 4 {
            return None;
        }
        let mut h = Normal::zeros();
        let mut g = Design::zeros();
        h.fixed_view_mut::<BACKGROUND, BACKGROUND>(0, 0)
            .copy_from(&self.bb);
        g.fixed_rows_mut::<BACKGROUND>(0).copy_from(&self.bv);
        if let Some(rho) = held {
            // the constant term `1 − ρ c` = b₀ − ρ c
            for k in 0..BACKGROUND {
                h[(0, k)] -= rho * self.cb[k];
                h[(k, 0)] -= rho * self.cb[k];
            }
            h[(0, 0)] += rho * rho * self.cc;
            g[0] -= rho * self.cv;
        } else {
            for k in 0..BACKGROUND {
                h[(BACKGROUND, k)] = -self.cb[k];
                h[(k, BACKGROUND)] = -self.cb[k];
            }
            h[(BACKGROUND, BACKGROUND)] = self.cc;
            g[BACKGROUND] = -self.cv;
        }
        let hs = h.view((0, 0), (dims, dims)).into_owned();
        let gs = g.rows(0, dims).into_owned();
        let chol = hs.cholesky()?;
        let b = chol.solve(&gs);
        let mut coef = Design::zeros();
        coef.rows_mut(0, dims).copy_from(&b);
        // SSR = yᵀy − bᵀ g at the least-squares solution
        let ssr = (self.yy - b.dot(&gs)).max(0.0);
        let rms = (ssr / (self.n as f64 - dims as f64).max(1.0)).sqrt();
        let significance = if dims > BACKGROUND {
            coef[BACKGROUND] / (chol.inverse()[(dims - 1, dims - 1)].sqrt() * rms).max(1e-12)
        } else {
            0.0
        };
        Some(Linear {
            coef,
            held,
            ssr,
            rms,
            significance,
        })
    }
}

/// The sides of a convex polygon as lines `n·p = c` with unit outward normals,
/// about `origin`: the largest of `n·p − c` is the signed distance from `p`
/// (negative inside; outside it is the distance to the nearest side's line,
/// which near a corner is a little short of the corner's — what a footprint's
/// blurred edge needs). A marker's footprint is convex: a convex shape on the
/// surface seen through the lens stays convex as far as a pixel can tell.
fn convex_sides(poly: &[Vector2<f64>], origin: Vector2<f64>, out: &mut Vec<(Vector2<f64>, f64)>) {
    out.clear();
    let n = poly.len();
    let area2: f64 = (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum();
    let orient = if area2 >= 0.0 { 1.0 } else { -1.0 };
    for i in 0..n {
        let (a, b) = (poly[i] - origin, poly[(i + 1) % n] - origin);
        let e = b - a;
        let len = e.norm();
        if len < 1e-9 {
            continue;
        }
        // counter-clockwise: outward is the edge turned clockwise
        let normal = Vector2::new(e.y, -e.x) * (orient / len);
        out.push((normal, normal.dot(&a)));
    }
}

/// The mean of a polygon's vertices about `origin` (inside a convex one).
fn polygon_centre(poly: &[Vector2<f64>], origin: Vector2<f64>) -> Vector2<f64> {
    poly.iter()
        .fold(Vector2::zeros(), |acc, p| acc + (p - origin))
        / poly.len().max(1) as f64
}

/// The standard normal CDF ([`super::photo::phi_and_pdf`]).
fn normal_cdf(x: f64) -> f64 {
    super::photo::phi_and_pdf(x).0
}
