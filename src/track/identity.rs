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
//! kind (the layout's shapes and sizes), each of its sides' edges blurred, or by
//! no marker at all.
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
    /// per kind, the side of the shape each point of its outline starts (a
    /// round is one side)
    kind_sides: Vec<Vec<usize>>,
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
        let probe = |x: f64, alpha: f64, (shape, size): (MarkerShape, f64)| Marker {
            id: component.markers[0].id,
            x,
            s: r * alpha,
            alpha,
            shape,
            size,
            bound: 0.0,
        };
        let kind_sides = kinds
            .iter()
            .map(|&kind| {
                let outline = probe(0.0, 0.0, kind).outline(step_mm);
                let mut side = 0;
                outline
                    .iter()
                    .enumerate()
                    .map(|(i, p)| {
                        if kind.0 != MarkerShape::Round
                            && i > 0
                            && p.tangent != outline[i - 1].tangent
                        {
                            side += 1;
                        }
                        side
                    })
                    .collect()
            })
            .collect();
        let places = spots
            .into_iter()
            .map(|(x, alpha, marker)| {
                let outlines = kinds
                    .iter()
                    .map(|&kind| {
                        probe(x, alpha, kind)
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
            kind_sides,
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
            let Some(fits) = classify(px, &polys, &self.kind_sides, plan, &surface, scratch) else {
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

/// Whether two angles are the same, turns apart or not.
pub(crate) fn same_angle(a: f64, b: f64) -> bool {
    angle_diff(a, b) < 1e-6
}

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
    segments: Vec<Segment>,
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
    kind_sides: &[Vec<usize>],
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
    // each kind's blurred coverage per pixel ([`blurred_cover`])
    s.covers.clear();
    let reach = 4.0 * plan.blur_px;
    let origin = Vector2::new(cu, cv);
    for (poly, sides) in polys.iter().zip(kind_sides) {
        footprint_segments(poly, sides, origin, &mut s.segments);
        // a pixel nearer the centre than the centre is inside every side, less
        // the blur's reach, is covered whole (a side's distance changes by at
        // most the distance moved)
        let centre = polygon_centre(poly, origin);
        let depth = -s
            .segments
            .chunk_by(|a, b| a.side == b.side)
            .map(|side| side_distance(side, centre))
            .fold(f64::NEG_INFINITY, f64::max);
        let inside_r2 = (depth - reach).max(0.0).powi(2);
        // and a pixel the blur's reach outside the outline's bounding box is
        // uncovered (but for less than Φ(−2)² off a 60° corner's bisector)
        let (lo, hi) = poly.iter().fold(
            (
                Vector2::repeat(f64::INFINITY),
                Vector2::repeat(f64::NEG_INFINITY),
            ),
            |(lo, hi), q| (lo.inf(q), hi.sup(q)),
        );
        let (lo, hi) = (
            lo - origin - Vector2::repeat(reach),
            hi - origin + Vector2::repeat(reach),
        );
        for &(x, y, _) in &s.pixels {
            let p = Vector2::new(x, y);
            s.covers.push(if (p - centre).norm_squared() < inside_r2 {
                1.0
            } else if p.x < lo.x || p.y < lo.y || p.x > hi.x || p.y > hi.y {
                0.0
            } else {
                blurred_cover(&s.segments, p, plan.blur_px)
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

/// One segment of a footprint's outline, about the window's centre.
#[derive(Debug, Clone, Copy)]
struct Segment {
    /// its start
    a: Vector2<f64>,
    /// unit direction, counter-clockwise round the footprint
    e: Vector2<f64>,
    len: f64,
    /// unit outward normal
    n: Vector2<f64>,
    /// the shape's side it lies on
    side: usize,
    /// whether it starts its side's curve (and the curve goes on before it
    /// as its line), and whether it ends it
    opens: bool,
    closes: bool,
}

/// The segments of a footprint's projected outline `poly` about `origin`,
/// counter-clockwise whichever way the projection turned it, each with its
/// side (`sides`, per vertex, the side of the segment it starts).
fn footprint_segments(
    poly: &[Vector2<f64>],
    sides: &[usize],
    origin: Vector2<f64>,
    out: &mut Vec<Segment>,
) {
    out.clear();
    let n = poly.len();
    let area2: f64 = (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum();
    let side = |i: usize| sides.get(i % n).copied().unwrap_or(0);
    let mut push = |i: usize, j: usize, s: usize| {
        let (a, b) = (poly[i] - origin, poly[j] - origin);
        let len = (b - a).norm();
        if len < 1e-9 {
            return;
        }
        let e = (b - a) / len;
        // counter-clockwise: outward is the direction turned clockwise
        out.push(Segment {
            a,
            e,
            len,
            n: Vector2::new(e.y, -e.x),
            side: s,
            opens: false,
            closes: false,
        });
    };
    if area2 >= 0.0 {
        for i in 0..n {
            push(i, (i + 1) % n, side(i));
        }
    } else {
        // walked backwards, segment i+1 → i keeps the side of the segment i → i+1
        for i in (0..n).rev() {
            push((i + 1) % n, i, side(i));
        }
    }
    // a side's curve is a run of segments; the runs of a shape with more than
    // one side are open at both ends (the corners), a round's is closed
    let count = out.len();
    if out.iter().any(|g| g.side != out[0].side) {
        // start at a side's first segment so that every side is one run
        let first = (0..count)
            .find(|&i| out[i].side != out[(i + count - 1) % count].side)
            .unwrap_or(0);
        out.rotate_left(first);
        for i in 0..count {
            out[i].opens = out[i].side != out[(i + count - 1) % count].side;
            out[i].closes = out[i].side != out[(i + 1) % count].side;
        }
    }
}

/// The blurred coverage at `p` of the footprint whose outline is `segments`
/// ([`footprint_segments`]): `Π Φ(−d_k / σ)` over its sides, `d_k` the signed
/// distance from side `k`'s curve, each factor 1 or 0 beyond four σ. The
/// blurred intersection of two half-planes is the product of theirs where they
/// meet at a right angle, and near it at the triangle's 60°; the signed distance
/// of the whole polygon, `Φ(−max d_k / σ)`, instead spreads the blur out along a
/// corner's bisector (at 60° by twice the distance from the apex), and made a
/// blurred triangle fit a round's footprint as well as its own. A round is one
/// side, its curve closed.
fn blurred_cover(segments: &[Segment], p: Vector2<f64>, blur: f64) -> f64 {
    let reach = 4.0 * blur;
    let mut cover = 1.0;
    for side in segments.chunk_by(|a, b| a.side == b.side) {
        let d = side_distance(side, p);
        if d >= reach {
            return 0.0;
        }
        if d > -reach {
            cover *= normal_cdf(-d / blur);
        }
    }
    cover
}

/// The signed distance from `p` to one side's curve (negative on the
/// footprint's side): to its nearest segment, or to the nearest vertex where
/// `p` is beyond both segments meeting there; before its first segment and past
/// its last the curve goes on as their lines, so that the side bounds a
/// half-plane and its product with the next side's makes the corner. A side
/// seen obliquely on the cylinder projects curved, even concave: the largest
/// distance from its segments' lines would cut into the footprint there.
fn side_distance(side: &[Segment], p: Vector2<f64>) -> f64 {
    // squared distances compared, one root taken
    let mut best = f64::INFINITY;
    let mut outside = true;
    for g in side {
        let rel = p - g.a;
        let t = rel.dot(&g.e);
        let across = rel.dot(&g.n);
        let dist2 = if t < 0.0 && !g.opens {
            rel.norm_squared()
        } else if t > g.len && !g.closes {
            (rel - g.e * g.len).norm_squared()
        } else {
            across * across
        };
        if dist2 < best {
            best = dist2;
            outside = across >= 0.0;
        }
    }
    if outside { best.sqrt() } else { -best.sqrt() }
}

/// The mean of a polygon's vertices about `origin` (inside a convex one; a
/// caller checks it is inside).
fn polygon_centre(poly: &[Vector2<f64>], origin: Vector2<f64>) -> Vector2<f64> {
    poly.iter()
        .fold(Vector2::zeros(), |acc, p| acc + (p - origin))
        / poly.len().max(1) as f64
}

/// The standard normal CDF ([`super::photo::phi_and_pdf`]).
fn normal_cdf(x: f64) -> f64 {
    super::photo::phi_and_pdf(x).0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The outline's segments of a polygon given side by side, each side's
    /// vertices from its corner on.
    fn outline(sides: &[&[(f64, f64)]]) -> Vec<Segment> {
        let mut poly = Vec::new();
        let mut side_of = Vec::new();
        for (k, side) in sides.iter().enumerate() {
            for &(x, y) in *side {
                poly.push(Vector2::new(x, y));
                side_of.push(k);
            }
        }
        let mut out = Vec::new();
        footprint_segments(&poly, &side_of, Vector2::zeros(), &mut out);
        out
    }

    /// The coverage of a polygon blurred by an isotropic Gaussian of σ `blur`,
    /// integrated numerically at `p` (`inside` tells a point of the polygon).
    fn integrated(inside: impl Fn(f64, f64) -> bool, p: Vector2<f64>, blur: f64) -> f64 {
        let step = blur / 40.0;
        let half = (5.0 * blur / step) as i64;
        let (mut sum, mut weight) = (0.0, 0.0);
        for i in -half..=half {
            for j in -half..=half {
                let (dx, dy) = (i as f64 * step, j as f64 * step);
                let w = (-(dx * dx + dy * dy) / (2.0 * blur * blur)).exp();
                weight += w;
                if inside(p.x + dx, p.y + dy) {
                    sum += w;
                }
            }
        }
        sum / weight
    }

    #[test]
    fn a_side_that_projects_bowed_into_the_footprint_is_measured_to_its_curve() {
        // the first side bows up into the footprint above it, as a marker's side
        // seen obliquely on the cylinder does
        let bowed = [(-4.0, 0.0), (-2.0, 0.75), (0.0, 1.0), (2.0, 0.75)];
        let segments = outline(&[&bowed, &[(4.0, 0.0)], &[(0.0, 6.0)]]);
        let first: Vec<Segment> = segments.iter().copied().filter(|g| g.side == 0).collect();
        assert_eq!(first.len(), 4, "{segments:?}");
        // above the curve between (2, 0.75) and (4, 0), inside the footprint,
        // though outside the line through (−2, 0.75) and (0, 1)
        let p = Vector2::new(3.0, 0.6);
        let (a, b): (Vector2<f64>, Vector2<f64>) =
            (Vector2::new(2.0, 0.75), Vector2::new(4.0, 0.0));
        let e = (b - a).normalize();
        let to_curve = ((p - a).x * e.y - (p - a).y * e.x).abs();
        let d = side_distance(&first, p);
        assert!((d + to_curve).abs() < 1e-12, "{d} against −{to_curve}");
        let line = &first[1];
        assert!(
            (p - line.a).dot(&line.n) > 0.0,
            "the line alone says outside"
        );
        // and the whole footprint covers it, blurred, by more than half
        assert!(blurred_cover(&segments, p, 0.1) > 0.5);
    }

    #[test]
    fn a_blurred_corner_is_the_product_of_its_sides_blurred() {
        // a square's corner: exact where the sides meet at a right angle
        let h = 3.0;
        let square = outline(&[&[(-h, -h)], &[(h, -h)], &[(h, h)], &[(-h, h)]]);
        let blur = 0.8;
        for (x, y) in [(3.5, 3.5), (3.0, 3.0), (2.6, 3.4), (3.9, 2.2)] {
            let p = Vector2::new(x, y);
            let exact = normal_cdf((h - x) / blur) * normal_cdf((h - y) / blur);
            let c = blurred_cover(&square, p, blur);
            assert!((c - exact).abs() < 1e-9, "({x}, {y}): {c} against {exact}");
        }
        // an equilateral triangle's apex (60°): near the blurred triangle, far
        // nearer than the blurred half-plane of its signed distance
        let side = 7.0;
        let ht = side * 3f64.sqrt() / 2.0;
        let corners = [
            (-side / 2.0, -ht / 3.0),
            (side / 2.0, -ht / 3.0),
            (0.0, 2.0 * ht / 3.0),
        ];
        let triangle = outline(&[&[corners[0]], &[corners[1]], &[corners[2]]]);
        let inside = |x: f64, y: f64| {
            triangle
                .iter()
                .all(|g| (Vector2::new(x, y) - g.a).dot(&g.n) <= 0.0)
        };
        for r in [0.0, 0.5, 1.0, 1.5] {
            let p = Vector2::new(0.0, 2.0 * ht / 3.0 + r);
            let truth = integrated(inside, p, blur);
            let product = blurred_cover(&triangle, p, blur);
            let signed = triangle
                .iter()
                .map(|g| (p - g.a).dot(&g.n))
                .fold(f64::NEG_INFINITY, f64::max);
            let whole = normal_cdf(-signed / blur);
            assert!(
                (product - truth).abs() < 0.4 * (whole - truth).abs() + 1e-3,
                "{r} past the apex: product {product}, signed distance {whole}, blurred {truth}"
            );
        }
    }
}
