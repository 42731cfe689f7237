//! Finding the component with no pose to start from: the outline first (it has
//! no pair ambiguity and says nothing of pitch), then the markers for pitch.
//!
//! 1. A coarse search over the outline's two widest unknowns, `t_x` and yaw, with
//!    the seat's `t_y`, `t_z` and no roll: each grid pose's outline contrast (the
//!    intensity just inside each contour minus just outside, on sparse samples).
//! 2. The best few grid poses refined by the outline alone (pitch held), with long
//!    edge searches first, then short.
//! 3. Pitch by a scan of the markers' darkness at the refined outline pose: the
//!    mean of a few points inside each marker against a ring just outside it.
//!    The scan repeats every pair spacing but for the layout's ends; its best few
//!    peaks are refined in full and the identity check picks among them.

use nalgebra::Vector3;

use super::edges::Pixels;
use super::model::{Sample, Sampling, Sight, Which};
use crate::pose::refine::{Params, rotation_and_derivatives};

/// The coarse grid of the outline search.
#[derive(Debug, Clone, Copy)]
pub(crate) struct OutlineGrid {
    /// `t_x` from, to, step, mm
    pub(crate) tx_mm: (f64, f64, f64),
    /// yaw from, to, step, degrees
    pub(crate) yaw_deg: (f64, f64, f64),
    /// the `t_z` the grid poses take, mm
    pub(crate) tz_mm: f64,
    /// contour samples this far apart, px
    pub(crate) spacing_px: f64,
    /// the contrast is read this far each side of a contour, px
    pub(crate) offset_px: f64,
}

fn range(r: (f64, f64, f64)) -> impl Iterator<Item = f64> {
    let n = ((r.1 - r.0) / r.2).round().max(0.0) as usize;
    (0..=n).map(move |i| r.0 + r.2 * i as f64)
}

/// The mean contrast across the outline's samples at `q`: bright side minus dark
/// side, `offset` px from the contour; 0 for a pose with too few samples.
fn outline_contrast(px: &Pixels<'_>, samples: &[Sample], offset: f64) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for s in samples {
        let (a, b) = (s.uv + s.normal * offset, s.uv - s.normal * offset);
        if let (Some(hi), Some(lo)) = (px.at(a.x, a.y), px.at(b.x, b.y)) {
            sum += f64::from(hi - lo);
            n += 1;
        }
    }
    if n < 12 { 0.0 } else { sum / n as f64 }
}

/// The grid poses of the outline search, best first, each at least two grid
/// steps from a better one.
pub(crate) fn outline_candidates(
    sight: &Sight<'_>,
    grid: &OutlineGrid,
    keep: usize,
    samples: &mut Vec<Sample>,
) -> Vec<Params> {
    // a grid pose: mid-flexion (pitch does not move the outline), no roll, no
    // slide, at the grid's height
    let at = |tx: f64, yaw: f64| {
        Params::new(
            45f64.to_radians(),
            yaw.to_radians(),
            0.0,
            tx,
            0.0,
            grid.tz_mm,
        )
    };
    let mut scored: Vec<(f64, f64, f64)> = Vec::new();
    for yaw in range(grid.yaw_deg) {
        for tx in range(grid.tx_mm) {
            let q = at(tx, yaw);
            let sampling = Sampling {
                spacing_px: grid.spacing_px,
                min_facing: 0.25,
                which: Which::OUTLINE,
            };
            sight.samples(&q, sampling, samples);
            // the contrast summed, not averaged: a pose that sees more of a bright
            // outline is the better
            let c = outline_contrast(&sight.px, samples, grid.offset_px)
                * (samples.len() as f64).sqrt();
            scored.push((c, tx, yaw));
        }
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut out: Vec<(f64, f64)> = Vec::new();
    for &(_, tx, yaw) in &scored {
        if out.len() >= keep {
            break;
        }
        let near = out.iter().any(|&(t, y)| {
            (t - tx).abs() < 2.0 * grid.tx_mm.2 && (y - yaw).abs() < 2.0 * grid.yaw_deg.2
        });
        if !near {
            out.push((tx, yaw));
        }
    }
    out.iter().map(|&(tx, yaw)| at(tx, yaw)).collect()
}

/// The markers' darkness at pose `q`: per marker facing the lens, the ring's mean
/// minus the interior's, over the ring's, summed.
pub(crate) fn marker_darkness(sight: &Sight<'_>, q: &Params) -> f64 {
    let (camera, view, px) = (sight.camera, sight.view, &sight.px);
    let c = sight.model.component();
    let [rt, ..] = rotation_and_derivatives(q);
    let t = Vector3::new(q[3], q[4], q[5]);
    let lens = super::model::Lens::new(&rt.transpose(), &t, c.radius);
    let read = |x: f64, s: f64| -> Option<f32> {
        let p_f = c.point(x, s);
        let p_c = rt * p_f + t;
        let uv = camera.project(&p_c)?;
        if !view.contains(&uv, &p_c) {
            return None;
        }
        px.at(uv.x, uv.y)
    };
    let mut total = 0.0;
    for m in &c.markers {
        let sight = lens.o_f - c.point(m.x, m.s);
        if sight.dot(&c.normal(m.s)) < 0.35 * sight.norm() {
            continue;
        }
        let inner = 0.3 * m.size;
        let outer = m.bound + 0.25 * m.size;
        let (mut si, mut ni, mut so, mut no) = (0.0, 0, 0.0, 0);
        if let Some(v) = read(m.x, m.s) {
            si += f64::from(v);
            ni += 1;
        }
        for k in 0..8 {
            let a = std::f64::consts::TAU * f64::from(k) / 8.0;
            let (ca, sa) = (a.cos(), a.sin());
            if k % 2 == 0 {
                if let Some(v) = read(m.x + inner * ca, m.s + inner * sa) {
                    si += f64::from(v);
                    ni += 1;
                }
            }
            if let Some(v) = read(m.x + outer * ca, m.s + outer * sa) {
                so += f64::from(v);
                no += 1;
            }
        }
        if ni >= 3 && no >= 6 {
            let (mi, mo) = (si / f64::from(ni), so / f64::from(no));
            if mo > 1e-3 {
                total += ((mo - mi) / mo).clamp(-1.0, 1.0);
            }
        }
    }
    total
}

/// The contrast across the markers' outlines at `q`: per sample, the intensity
/// one offset outside its marker minus one inside, summed (a sharp measure of
/// how well the outlines sit on the markers' edges, where the darkness is a
/// broad one).
pub(crate) fn marker_edge_contrast(
    sight: &Sight<'_>,
    q: &Params,
    spacing_px: f64,
    offset_px: f64,
    samples: &mut Vec<Sample>,
) -> f64 {
    let sampling = Sampling {
        spacing_px,
        min_facing: 0.2,
        which: Which {
            markers: true,
            outline: false,
        },
    };
    sight.samples(q, sampling, samples);
    samples
        .iter()
        .filter_map(|s| {
            let (a, b) = (s.uv + s.normal * offset_px, s.uv - s.normal * offset_px);
            Some(f64::from(sight.px.at(a.x, a.y)? - sight.px.at(b.x, b.y)?))
        })
        .sum()
}

/// The pitch near `q`'s (within `half_deg`, to `step_deg`) where the markers'
/// outlines sit best on their edges ([`marker_edge_contrast`], samples
/// `spacing_px` apart read `offset_px` each side): scanned in steps of twice
/// `step_deg`, then the best step's neighbours `step_deg` either side (the
/// contrast's peak is a few degrees wide, a marker's edge blurred over pixels).
pub(crate) fn sharpen_pitch(
    sight: &Sight<'_>,
    q: &Params,
    (half_deg, step_deg): (f64, f64),
    (spacing_px, offset_px): (f64, f64),
    samples: &mut Vec<Sample>,
) -> f64 {
    let pitch_deg = q[0].to_degrees();
    let mut contrast = |p: f64| {
        let mut qp = *q;
        qp[0] = p.to_radians();
        marker_edge_contrast(sight, &qp, spacing_px, offset_px, samples)
    };
    let mut best = (f64::NEG_INFINITY, pitch_deg);
    for p in range((pitch_deg - half_deg, pitch_deg + half_deg, 2.0 * step_deg)) {
        let c = contrast(p);
        if c > best.0 {
            best = (c, p);
        }
    }
    let centre = best.1;
    for p in [centre - step_deg, centre + step_deg] {
        let c = contrast(p);
        if c > best.0 {
            best = (c, p);
        }
    }
    best.1
}

/// The pitches of the best peaks of the darkness scan at the outline pose `q`,
/// best first.
pub(crate) fn pitch_candidates(
    sight: &Sight<'_>,
    q: &Params,
    range_deg: (f64, f64, f64),
    keep: usize,
) -> Vec<(f64, f64)> {
    let pitches: Vec<f64> = range(range_deg).collect();
    let scores: Vec<f64> = pitches
        .iter()
        .map(|&p| {
            let mut qp = *q;
            qp[0] = p.to_radians();
            marker_darkness(sight, &qp)
        })
        .collect();
    let mut peaks: Vec<(f64, f64)> = (0..scores.len())
        .filter(|&i| {
            let l = if i > 0 {
                scores[i - 1]
            } else {
                f64::NEG_INFINITY
            };
            let r = scores.get(i + 1).copied().unwrap_or(f64::NEG_INFINITY);
            scores[i] >= l && scores[i] >= r && scores[i] > 0.0
        })
        .map(|i| (scores[i], pitches[i]))
        .collect();
    peaks.sort_by(|a, b| b.0.total_cmp(&a.0));
    peaks.truncate(keep);
    peaks.iter().map(|&(s, p)| (p, s)).collect()
}
