//! Dark-blob detection: local background, adaptive threshold, connected components,
//! rejection, and sub-pixel centres.
//!
//! Connected components (two-pass labelling with union-find, 8-connected) stand in
//! for Suzuki-Abe contour tracing: the detector never needs the contour itself, only
//! each region's pixels and whether it touches invalid pixels, and the model-based
//! footprint fit (`identify.rs`) replaces polygon approximation, which cannot tell a
//! square from a triangle on a sliver anyway.

use nalgebra::{Matrix2, Matrix6, Vector2, Vector6};

use super::GrayImage;
use crate::protocol::frame::FORCE_ROWS;

/// Why a dark region is not taken as a marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// too few pixels (noise)
    TooSmall,
    /// too many pixels or too wide (the notch, the shell interior)
    TooLarge,
    /// touches the force rows, the image edge or the image circle, or too many
    /// of its rows are lost
    Cut,
    /// too little contrast with its surround (edge of a highlight, shading)
    Faint,
    /// its darkness has no sensible spread (a strip along the notch or shell, not a
    /// printed marker)
    Irregular,
}

/// One dark region of the thresholded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Blob {
    /// pixels below the threshold
    pub pixels: usize,
    /// bounding box `[u0, v0, u1, v1]`, inclusive
    pub bbox: [usize; 4],
    /// darkness-weighted centroid `(u, v)`, px, full-frame, not bias-corrected
    pub centroid: Vector2<f64>,
    /// area estimated from the darkness (`Σ (B − I) / (B − M)`), px²
    pub area: f64,
    /// darkness-weighted central second moments / area, px²
    pub cov: Matrix2<f64>,
    /// darkness-weighted central third moments / area `[μ30, μ21, μ12, μ03]`, px³
    pub m3: [f64; 4],
    /// relative contrast `(B − M) / B` at its darkest
    pub contrast: f64,
    /// standard error of the centroid from the image noise, px
    pub sigma_px: f64,
    /// why it was rejected, if it was
    pub rejected: Option<Rejection>,
    /// pixels darker than half way from the background to the marker's core
    /// level `(u, v)`, by row: the marker's extent, free of blur and of contrast
    pub half_level: Vec<(u16, u16)>,
    /// pixels round it where the metal is too dark to tell the marker from it
    pub unmeasurable: Vec<(u16, u16)>,
}

/// Tuning of the blob stage; lengths are given at 240² and scale with the width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlobConfig {
    /// half-width of the square of the background closing, px at 240² (more than the
    /// largest marker's half-width)
    pub background_radius: f64,
    /// a pixel is dark below this fraction of its background
    pub threshold: f64,
    /// smallest region kept, px at 240²
    pub min_pixels: f64,
    /// largest region kept, px at 240²
    pub max_pixels: f64,
    /// largest bounding-box side kept, px at 240²
    pub max_extent: f64,
    /// smallest relative contrast `(B − M)/B` kept
    pub min_contrast: f64,
    /// margin round a region for its sub-pixel centre, px at 240²
    pub margin: f64,
}

impl Default for BlobConfig {
    fn default() -> Self {
        Self {
            background_radius: 18.0,
            threshold: 0.8,
            min_pixels: 3.0,
            max_pixels: 1600.0,
            max_extent: 70.0,
            min_contrast: 0.3,
            margin: 4.0,
        }
    }
}

/// Scratch buffers reused from frame to frame.
#[derive(Debug, Default, Clone)]
pub(crate) struct Scratch {
    valid: Vec<bool>,
    smooth: Vec<f32>,
    background: Vec<f32>,
    line: Vec<f32>,
    line2: Vec<f32>,
    pooled: Vec<f32>,
    /// pixels darker than their background by the threshold
    dark: Vec<bool>,
    /// per column of the frame, the background's two grid cells and weight
    columns: Vec<(u32, u32, f32)>,
    labels: Vec<u32>,
    parent: Vec<u32>,
}

/// Per-frame intermediate results the identification stage may look at.
pub(crate) struct BlobStage {
    pub(crate) blobs: Vec<Blob>,
    /// the noise estimate, intensity units
    pub(crate) noise: f64,
}

/// Mean over a `(2r + 1)²` box (shrunk at the image edges), rows then columns.
fn box_smooth(
    src: &[f32],
    dst: &mut [f32],
    tmp: &mut Vec<f32>,
    (w, h): (usize, usize),
    rows: &[bool],
    r: usize,
) {
    tmp.clear();
    tmp.resize(w * h, 0.0);
    // rows: horizontal means, each a direct sum over its window (r is a pixel
    // or two: a running sum carries one addition's latency per pixel from the
    // last, and was the blob stage's largest single cost, measured)
    for v in 0..h {
        let row = &src[v * w..(v + 1) * w];
        let out = &mut tmp[v * w..(v + 1) * w];
        let inner = if w > 2 * r { r..w - r } else { 0..0 };
        let full = (2 * r + 1) as f32;
        for (u, o) in out.iter_mut().enumerate().take(inner.end).skip(inner.start) {
            *o = row[u - r..=u + r].iter().sum::<f32>() / full;
        }
        for u in (0..inner.start.min(w)).chain(inner.end.max(inner.start)..w) {
            let (a, b) = (u.saturating_sub(r), (u + r).min(w - 1));
            out[u] = row[a..=b].iter().sum::<f32>() / (b - a + 1) as f32;
        }
    }
    // columns: vertical sums of the row means, a whole row at a time, over the
    // rows that arrived (a lost row is zeros: averaged in, it would darken its
    // neighbours into a dark line that swallows every marker it passes near)
    for v in 0..h {
        let (v0, v1) = (v.saturating_sub(r), (v + r).min(h - 1));
        let out = &mut dst[v * w..(v + 1) * w];
        out.fill(0.0);
        let mut n = 0usize;
        for vv in (v0..=v1).filter(|&vv| rows[vv]) {
            for (o, &x) in out.iter_mut().zip(&tmp[vv * w..(vv + 1) * w]) {
                *o += x;
            }
            n += 1;
        }
        if n == 0 {
            out.copy_from_slice(&tmp[v * w..(v + 1) * w]);
        } else {
            let inv = 1.0 / n as f32;
            for o in out.iter_mut() {
                *o *= inv;
            }
        }
    }
}

/// Running maximum (or minimum) over a window of `2r + 1` along one line of
/// `len` values `stride` apart, in place: van Herk / Gil-Werman, three comparisons
/// per value whatever `r`. Beyond the ends the line is padded with `pad`.
#[allow(clippy::too_many_arguments)] // one line of an image and its scratch: all needed
fn running_extreme(
    data: &mut [f32],
    start: usize,
    stride: usize,
    len: usize,
    r: usize,
    max: bool,
    pad: f32,
    buf: &mut Vec<f32>,
) {
    let k = 2 * r + 1;
    let n = len + 2 * r;
    let blocks = n.div_ceil(k);
    let total = blocks * k;
    buf.clear();
    buf.resize(3 * total, pad);
    let (x, rest) = buf.split_at_mut(total);
    let (g, hh) = rest.split_at_mut(total);
    for i in 0..len {
        x[r + i] = data[start + i * stride];
    }
    // plain comparisons: the values are never NaN, and f32::max's NaN handling
    // costs here
    let op = |a: f32, b: f32| if (a > b) == max { a } else { b };
    for b in 0..blocks {
        let o = b * k;
        g[o] = x[o];
        for i in 1..k {
            g[o + i] = op(g[o + i - 1], x[o + i]);
        }
        hh[o + k - 1] = x[o + k - 1];
        for i in (0..k - 1).rev() {
            hh[o + i] = op(hh[o + i + 1], x[o + i]);
        }
    }
    // window of padded positions [i, i + 2r] is centred on output i
    for i in 0..len {
        data[start + i * stride] = op(hh[i], g[i + 2 * r]);
    }
}

/// Running maximum (or minimum) over `2r + 1` rows, for all columns at once: van
/// Herk / Gil-Werman with whole rows as the unit, so the inner loops run along
/// memory (a column-at-a-time pass was the blob stage's bottleneck, measured).
#[allow(clippy::too_many_arguments)] // the image, the window and two scratch rows
fn running_extreme_rows(
    img: &mut [f32],
    w: usize,
    h: usize,
    r: usize,
    max: bool,
    pad: f32,
    g: &mut Vec<f32>,
    hh: &mut Vec<f32>,
) {
    let k = 2 * r + 1;
    let n = h + 2 * r;
    let total = n.div_ceil(k) * k;
    g.clear();
    g.resize(total * w, pad);
    hh.clear();
    hh.resize(total * w, pad);
    let x = |row: usize| -> Option<&[f32]> {
        (row >= r && row < r + h).then(|| &img[(row - r) * w..(row - r + 1) * w])
    };
    let op = |a: f32, b: f32| if (a > b) == max { a } else { b };
    for o in (0..total).step_by(k) {
        // prefix extreme within the block
        for i in 0..k {
            let row = o + i;
            let (before, cur) = g.split_at_mut(row * w);
            let cur = &mut cur[..w];
            match x(row) {
                Some(src) => cur.copy_from_slice(src),
                None => cur.fill(pad),
            }
            if i > 0 {
                let prev = &before[(row - 1) * w..row * w];
                for (c, &p) in cur.iter_mut().zip(prev) {
                    *c = op(*c, p);
                }
            }
        }
        // suffix extreme within the block
        for i in (0..k).rev() {
            let row = o + i;
            let (cur, after) = hh.split_at_mut((row + 1) * w);
            let cur = &mut cur[row * w..];
            match x(row) {
                Some(src) => cur.copy_from_slice(src),
                None => cur.fill(pad),
            }
            if i + 1 < k {
                let next = &after[..w];
                for (c, &p) in cur.iter_mut().zip(next) {
                    *c = op(*c, p);
                }
            }
        }
    }
    for v in 0..h {
        let out = &mut img[v * w..(v + 1) * w];
        let a = &hh[v * w..(v + 1) * w];
        let b = &g[(v + 2 * r) * w..(v + 2 * r + 1) * w];
        for ((o, &p), &q) in out.iter_mut().zip(a).zip(b) {
            *o = op(p, q);
        }
    }
}

/// Grey-level closing with a `(2r + 1)²` square: rows then columns, max then min.
/// Padding keeps the image edge from darkening the background.
fn closing(img: &mut [f32], buf: &mut Vec<f32>, buf2: &mut Vec<f32>, w: usize, h: usize, r: usize) {
    for (max, pad) in [(true, 0.0f32), (false, f32::MAX)] {
        for v in 0..h {
            running_extreme(img, v * w, 1, w, r, max, pad, buf);
        }
        running_extreme_rows(img, w, h, r, max, pad, buf, buf2);
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[parent[x as usize] as usize];
        parent[x as usize] = p;
        x = p;
    }
    x
}

/// Lost rows a region is joined across (a marker a lost row runs through is
/// labelled one region, not two).
const BRIDGED_LOST_ROWS: usize = 2;

/// A region keeps its place when it has this many arrived rows per lost row
/// through it or next to it; fewer, and too much of its shape is missing (the
/// template fits ask the same of a footprint, at most a fifth of its rows lost).
const LOST_ROW_SHARE: f64 = 4.0;

/// Accumulates a region during labelling.
#[derive(Debug, Clone, Copy)]
struct Region {
    pixels: usize,
    bbox: [usize; 4],
    touches_invalid: bool,
    darkest: f32,
}

/// Runs the blob stage on one frame. `circle` marks the pixels inside the lens's
/// image circle.
pub(crate) fn detect_blobs(
    image: &GrayImage,
    circle: &[bool],
    cfg: &BlobConfig,
    s: &mut Scratch,
) -> BlobStage {
    let (w, h) = (image.width, image.height);
    let n = w * h;
    let scale = w as f64 / 240.0;
    let data = &image.data;

    // validity: rows that arrived, not the force rows, inside the image circle
    s.valid.clear();
    s.valid.resize(n, false);
    for v in FORCE_ROWS..h {
        if image.row_valid[v] {
            s.valid[v * w..(v + 1) * w].copy_from_slice(&circle[v * w..(v + 1) * w]);
        }
    }
    let valid = &s.valid;

    // a light smoothing (3×3 box at 240², 5×5 at 480²) for the threshold only, so
    // sensor noise of σ ≈ 8/255 does not speckle the mask. Separable running sums
    // over the raw values of the rows that arrived.
    let rs = (scale.round() as usize).max(1);
    s.smooth.resize(n, 0.0);
    s.background.resize(n, 0.0);
    box_smooth(
        data,
        &mut s.smooth,
        &mut s.line,
        (w, h),
        &image.row_valid,
        rs,
    );
    // background: a grey-level closing (dilation then erosion with a square of side
    // 2r + 1, r larger than the largest marker's half-width). It fills dark features
    // smaller than the square (the markers) and keeps what is larger (the shell, the
    // notch) and any monotone shading (vignetting, the metal darkening towards the
    // silhouette), so a pixel is dark only against its own surround.
    // Computed on a grid pooled by `p` (max over p × p cells, which keeps the
    // background and drops thin dark features) so it costs the same at any
    // resolution, then read back per pixel from the cell it falls in.
    let p = ((2.0 * scale).round() as usize).max(1);
    let (pw, ph) = (w.div_ceil(p), h.div_ceil(p));
    s.pooled.clear();
    s.pooled.resize(pw * ph, 0.0);
    for v in 0..h {
        let row = &s.smooth[v * w..(v + 1) * w];
        let out = &mut s.pooled[(v / p) * pw..(v / p + 1) * pw];
        for (o, cell) in out.iter_mut().zip(row.chunks(p)) {
            for &x in cell {
                if x > *o {
                    *o = x;
                }
            }
        }
    }
    let rb = ((cfg.background_radius * scale) / p as f64)
        .round()
        .max(1.0) as usize;
    closing(&mut s.pooled, &mut s.line, &mut s.line2, pw, ph, rb);
    // bilinear read-back between cell centres: a blocky background would cut
    // staircase blobs out of every smooth shading gradient
    let inv = 1.0 / p as f32;
    let half = (p as f32 - 1.0) / 2.0;
    // each column's two cells and weight, the same on every row (measured: the
    // read-back was a fifth of the blob stage with them worked out per pixel)
    s.columns.clear();
    s.columns.extend((0..w).map(|u| {
        let fx = ((u as f32 - half) * inv).clamp(0.0, (pw - 1) as f32);
        let x0 = fx as usize;
        (x0 as u32, (x0 + 1).min(pw - 1) as u32, fx - x0 as f32)
    }));
    for v in 0..h {
        let fy = ((v as f32 - half) * inv).clamp(0.0, (ph - 1) as f32);
        let y0 = fy as usize;
        let y1 = (y0 + 1).min(ph - 1);
        let ty = fy - y0 as f32;
        let (r0, r1) = (
            &s.pooled[y0 * pw..(y0 + 1) * pw],
            &s.pooled[y1 * pw..(y1 + 1) * pw],
        );
        for (o, &(x0, x1, tx)) in s.background[v * w..(v + 1) * w].iter_mut().zip(&s.columns) {
            let (x0, x1) = (x0 as usize, x1 as usize);
            let top = r0[x0] + tx * (r0[x1] - r0[x0]);
            let bottom = r1[x0] + tx * (r1[x1] - r1[x0]);
            *o = top + ty * (bottom - top);
        }
    }
    // Sensor noise: the closing is a maximum filter, so in dim regions it sits a
    // couple of noise σ above the true level and a pure ratio would call the noisy
    // dim metal dark. The smoothed image's noise σ_s comes from the median
    // deviation of the raw pixels from their box mean (valid pixels, sampled), and
    // a pixel must be darker than the ratio threshold by 3 σ_s.
    let mut devs: Vec<f32> = (0..n)
        .step_by(7)
        .filter(|&i| valid[i])
        .map(|i| (data[i] - s.smooth[i]).abs())
        .collect();
    let sigma_raw = if devs.is_empty() {
        0.0
    } else {
        let mid = devs.len() / 2;
        let box_n = ((2 * rs + 1) * (2 * rs + 1)) as f32;
        // I − mean has variance σ²(1 − 1/n); the median of |N(0, σ)| is 0.6745 σ
        *devs.select_nth_unstable_by(mid, f32::total_cmp).1 / 0.6745 / (1.0 - 1.0 / box_n).sqrt()
    };
    let sigma_s = sigma_raw / (2 * rs + 1) as f32;
    let thr = cfg.threshold as f32;
    // the mask in one pass of its own, which vectorises, ahead of the labelling's
    // branches
    s.dark.clear();
    s.dark.extend(
        valid
            .iter()
            .zip(&s.smooth)
            .zip(&s.background)
            .map(|((&ok, &x), &b)| ok && (x < thr * b - 3.0 * sigma_s)),
    );
    let dark = |i: usize| s.dark[i];

    // two-pass 8-connected labelling with union-find
    s.labels.clear();
    s.labels.resize(n, 0);
    s.parent.clear();
    s.parent.push(0);
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if !dark(i) {
                continue;
            }
            let mut neigh = [0u32; 4];
            let mut k = 0;
            if u > 0 && s.labels[i - 1] != 0 {
                neigh[k] = s.labels[i - 1];
                k += 1;
            }
            // the row above, across up to [`BRIDGED_LOST_ROWS`] lost rows: a
            // marker a lost row runs through is one region either side of it
            let mut above = v.checked_sub(1);
            for _ in 0..BRIDGED_LOST_ROWS {
                match above {
                    Some(r) if r > FORCE_ROWS && !image.row_valid[r] => above = Some(r - 1),
                    _ => break,
                }
            }
            if let Some(a) = above {
                let base = a * w + u;
                if u > 0 && s.labels[base - 1] != 0 {
                    neigh[k] = s.labels[base - 1];
                    k += 1;
                }
                if s.labels[base] != 0 {
                    neigh[k] = s.labels[base];
                    k += 1;
                }
                if u + 1 < w && s.labels[base + 1] != 0 {
                    neigh[k] = s.labels[base + 1];
                    k += 1;
                }
            }
            if k == 0 {
                let l = s.parent.len() as u32;
                s.parent.push(l);
                s.labels[i] = l;
            } else {
                let mut root = find(&mut s.parent, neigh[0]);
                for &l in &neigh[1..k] {
                    let r2 = find(&mut s.parent, l);
                    if r2 != root {
                        let (lo, hi) = if r2 < root { (r2, root) } else { (root, r2) };
                        s.parent[hi as usize] = lo;
                        root = lo;
                    }
                }
                s.labels[i] = root;
            }
        }
    }
    // resolve to compact region indices (1-based), gather region statistics
    let mut compact = vec![0u32; s.parent.len()];
    let mut regions: Vec<Region> = Vec::new();
    for l in 1..s.parent.len() as u32 {
        let r = find(&mut s.parent, l);
        if r == l {
            regions.push(Region {
                pixels: 0,
                bbox: [usize::MAX, usize::MAX, 0, 0],
                touches_invalid: false,
                darkest: f32::MAX,
            });
            compact[l as usize] = regions.len() as u32;
        }
    }
    for l in 1..s.parent.len() {
        let r = find(&mut s.parent, l as u32);
        compact[l] = compact[r as usize];
    }
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let l = s.labels[i];
            if l == 0 {
                continue;
            }
            let c = compact[l as usize];
            s.labels[i] = c;
            let reg = &mut regions[c as usize - 1];
            reg.pixels += 1;
            reg.bbox[0] = reg.bbox[0].min(u);
            reg.bbox[1] = reg.bbox[1].min(v);
            reg.bbox[2] = reg.bbox[2].max(u);
            reg.bbox[3] = reg.bbox[3].max(v);
            reg.darkest = reg.darkest.min(s.smooth[i]);
            if !reg.touches_invalid {
                // the image's edge, the force rows and the image circle cut a
                // marker; a lost row only hides some of its rows (counted below)
                let inside = |k: usize| k >= FORCE_ROWS * w && circle[k];
                let edge = u == 0 || v == 0 || u + 1 == w || v + 1 == h;
                reg.touches_invalid = edge
                    || !inside(i - 1)
                    || !inside(i + 1)
                    || !inside(i - w)
                    || !inside(i + w)
                    || !inside(i - w - 1)
                    || !inside(i - w + 1)
                    || !inside(i + w - 1)
                    || !inside(i + w + 1);
            }
        }
    }

    let margin = (cfg.margin * scale).ceil() as usize;
    let (min_px, max_px) = (
        cfg.min_pixels * scale * scale,
        cfg.max_pixels * scale * scale,
    );
    let max_extent = cfg.max_extent * scale;
    let mut noise_samples: Vec<f64> = Vec::new();
    let mut blobs = Vec::with_capacity(regions.len());
    for (k, reg) in regions.iter().enumerate() {
        let label = k as u32 + 1;
        let extent = (reg.bbox[2] - reg.bbox[0]).max(reg.bbox[3] - reg.bbox[1]) as f64 + 1.0;
        // the lost rows through the region or next to it, against the rows of
        // it that arrived
        let (r0, r1) = (reg.bbox[1].saturating_sub(1), (reg.bbox[3] + 1).min(h - 1));
        let lost = (r0..=r1).filter(|&r| !image.row_valid[r]).count();
        let arrived = (reg.bbox[1]..=reg.bbox[3])
            .filter(|&r| image.row_valid[r])
            .count();
        let mut rejected =
            if reg.touches_invalid || (lost > 0 && LOST_ROW_SHARE * lost as f64 > arrived as f64) {
                Some(Rejection::Cut)
            } else if (reg.pixels as f64) < min_px {
                Some(Rejection::TooSmall)
            } else if reg.pixels as f64 > max_px || extent > max_extent {
                Some(Rejection::TooLarge)
            } else {
                None
            };
        let mut blob = Blob {
            pixels: reg.pixels,
            bbox: reg.bbox,
            centroid: Vector2::new(
                (reg.bbox[0] + reg.bbox[2]) as f64 / 2.0,
                (reg.bbox[1] + reg.bbox[3]) as f64 / 2.0,
            ),
            area: reg.pixels as f64,
            cov: Matrix2::zeros(),
            m3: [0.0; 4],
            contrast: 0.0,
            sigma_px: f64::NAN,
            rejected,
            half_level: Vec::new(),
            unmeasurable: Vec::new(),
        };
        if rejected.is_none() {
            match measure(
                image,
                valid,
                &s.labels,
                label,
                reg,
                margin,
                1.0 - cfg.threshold + 0.1,
                &mut noise_samples,
            ) {
                Some(m) => {
                    blob.centroid = m.centroid;
                    blob.area = m.area;
                    blob.cov = m.cov;
                    blob.m3 = m.m3;
                    blob.half_level = m.half_level;
                    blob.unmeasurable = m.unmeasurable;
                    blob.contrast = m.contrast;
                    blob.sigma_px = m.sigma_rel;
                    if m.contrast < cfg.min_contrast {
                        rejected = Some(Rejection::Faint);
                    } else if !(m.cov[(0, 0)] > 0.0 && m.cov.determinant() > 0.0) {
                        rejected = Some(Rejection::Irregular);
                    }
                }
                None => rejected = Some(Rejection::Cut),
            }
            blob.rejected = rejected;
        }
        blobs.push(blob);
    }
    // noise from the background-plane residuals of all measured blobs (MAD)
    let noise = if noise_samples.is_empty() {
        2.0 / 255.0
    } else {
        let mid = noise_samples.len() / 2;
        noise_samples.select_nth_unstable_by(mid, f64::total_cmp);
        (1.4826 * noise_samples[mid]).max(0.5 / 255.0)
    };
    for b in &mut blobs {
        b.sigma_px *= noise;
    }
    BlobStage { blobs, noise }
}

struct Measured {
    centroid: Vector2<f64>,
    area: f64,
    cov: Matrix2<f64>,
    m3: [f64; 4],
    half_level: Vec<(u16, u16)>,
    unmeasurable: Vec<(u16, u16)>,
    contrast: f64,
    /// centroid standard error per unit of noise σ
    sigma_rel: f64,
}

/// Sub-pixel measurement of one region: a background plane `B = a + b u + c v` fitted
/// robustly to the border of the region's window (valid pixels of no region), then
/// darkness `d = B − I` over the window (pixels of other regions left out). The
/// centroid of `d / B` is the coverage centroid when the marker's contrast scales
/// with the local lighting (both surfaces are lit by the same LEDs).
#[allow(clippy::too_many_arguments)] // the frame, its masks, one region and its tuning
fn measure(
    image: &GrayImage,
    valid: &[bool],
    labels: &[u32],
    label: u32,
    reg: &Region,
    margin: usize,
    foreign_darkness: f64,
    noise_samples: &mut Vec<f64>,
) -> Option<Measured> {
    let (w, h) = (image.width, image.height);
    let u0 = reg.bbox[0].checked_sub(margin)?;
    let v0 = reg.bbox[1].checked_sub(margin)?;
    let u1 = reg.bbox[2] + margin;
    let v1 = reg.bbox[3] + margin;
    if u1 >= w || v1 >= h {
        return None;
    }
    let (uc, vc) = ((u0 + u1) as f64 / 2.0, (v0 + v1) as f64 / 2.0);
    // chessboard distance to the region inside the window (two-pass chamfer), so
    // the support is the region dilated by `margin`, not its whole bounding box
    let (ww, wh) = (u1 - u0 + 1, v1 - v0 + 1);
    let mut dist = vec![u16::MAX; ww * wh];
    for y in 0..wh {
        for x in 0..ww {
            if labels[(v0 + y) * w + u0 + x] == label {
                dist[y * ww + x] = 0;
            }
        }
    }
    for y in 0..wh {
        for x in 0..ww {
            let mut d = dist[y * ww + x];
            if x > 0 {
                d = d.min(dist[y * ww + x - 1].saturating_add(1));
            }
            if y > 0 {
                for dx in [-1i64, 0, 1] {
                    let xx = x as i64 + dx;
                    if xx >= 0 && (xx as usize) < ww {
                        d = d.min(dist[(y - 1) * ww + xx as usize].saturating_add(1));
                    }
                }
            }
            dist[y * ww + x] = d;
        }
    }
    for y in (0..wh).rev() {
        for x in (0..ww).rev() {
            let mut d = dist[y * ww + x];
            if x + 1 < ww {
                d = d.min(dist[y * ww + x + 1].saturating_add(1));
            }
            if y + 1 < wh {
                for dx in [-1i64, 0, 1] {
                    let xx = x as i64 + dx;
                    if xx >= 0 && (xx as usize) < ww {
                        d = d.min(dist[(y + 1) * ww + xx as usize].saturating_add(1));
                    }
                }
            }
            dist[y * ww + x] = d;
        }
    }
    let m16 = margin as u16;
    // the outer two layers of the support, for the background plane
    let mut ring: Vec<(f64, f64, f64)> = Vec::new();
    for y in 0..wh {
        for x in 0..ww {
            let d = dist[y * ww + x];
            let i = (v0 + y) * w + u0 + x;
            if d + 1 >= m16 && d <= m16 && valid[i] && labels[i] == 0 {
                ring.push((
                    (u0 + x) as f64 - uc,
                    (v0 + y) as f64 - vc,
                    f64::from(image.data[i]),
                ));
            }
        }
    }
    if ring.len() < 12 {
        return None;
    }
    // quadratic background surface (the lit metal curves away towards the
    // silhouette, which a plane does not follow), in coordinates scaled to ~1
    let sc = 1.0 / ((u1 - u0).max(v1 - v0) as f64 / 2.0).max(1.0);
    let basis = |x: f64, y: f64| {
        let (x, y) = (x * sc, y * sc);
        Vector6::new(1.0, x, y, x * x, x * y, y * y)
    };
    let fit = |pts: &[(f64, f64, f64)]| -> Option<Vector6<f64>> {
        let mut a = Matrix6::zeros();
        let mut b = Vector6::zeros();
        for &(x, y, z) in pts {
            let r = basis(x, y);
            a += r * r.transpose();
            b += r * z;
        }
        for k in 3..6 {
            a[(k, k)] += 1e-6;
        }
        a.cholesky().map(|c| c.solve(&b))
    };
    let mut surface = fit(&ring)?;
    let resid = |p: &Vector6<f64>, q: &(f64, f64, f64)| q.2 - p.dot(&basis(q.0, q.1));
    let mut abs: Vec<f64> = ring.iter().map(|q| resid(&surface, q).abs()).collect();
    let mid = abs.len() / 2;
    abs.select_nth_unstable_by(mid, f64::total_cmp);
    let mad = abs[mid].max(1e-4);
    let kept: Vec<_> = ring
        .iter()
        .copied()
        .filter(|q| resid(&surface, q).abs() < 3.0 * 1.4826 * mad)
        .collect();
    if kept.len() >= 12 {
        surface = fit(&kept)?;
    }
    noise_samples.extend(kept.iter().map(|q| resid(&surface, q).abs()));

    let bg = |u: usize, v: usize| surface.dot(&basis(u as f64 - uc, v as f64 - vc));
    // samples (x, y, I, B) over the support
    let mut samples: Vec<[f64; 4]> = Vec::with_capacity((u1 - u0 + 1) * (v1 - v0 + 1));
    let mut own: Vec<(f64, f64)> = Vec::with_capacity(reg.pixels);
    // the support's pixels in lost rows: nothing of the marker can be told there
    let mut lost: Vec<(u16, u16)> = Vec::new();
    for v in v0..=v1 {
        for u in u0..=u1 {
            let i = v * w + u;
            if !image.row_valid[v] && dist[(v - v0) * ww + u - u0] <= m16 {
                lost.push((u as u16, v as u16));
            }
            if dist[(v - v0) * ww + u - u0] > m16
                || !valid[i]
                || (labels[i] != 0 && labels[i] != label)
            {
                continue;
            }
            let b = bg(u, v);
            if b <= 1e-6 {
                continue;
            }
            let x = f64::from(image.data[i]);
            // an unlabelled pixel far darker than its background is not this
            // marker's blur but something else dark (the shell, the notch)
            if labels[i] == 0 && (b - x) / b > foreign_darkness {
                continue;
            }
            samples.push([u as f64 - uc, v as f64 - vc, x, b]);
            if labels[i] == label {
                own.push((x, b));
            }
        }
    }
    if own.is_empty() {
        return None;
    }
    // The marker's own level M: printed matt black, it is lit mostly by the light
    // scattered in the shell, so it is nearly uniform while the metal round it is
    // not. M is the first quartile of the region's pixels (robust to noise); B_c the
    // median background over the region.
    own.sort_by(|a, b| a.0.total_cmp(&b.0));
    let marker_level = own[own.len() / 4].0;
    let mut bs: Vec<f64> = own.iter().map(|o| o.1).collect();
    let mid = bs.len() / 2;
    let b_core = *bs.select_nth_unstable_by(mid, f64::total_cmp).1;
    let contrast_core = (b_core - marker_level).max(1e-4);
    // coverage estimate f = (B − I) / (B − M): 1 inside, 0 on bare metal, the
    // covered fraction in between, blur or not; where B − M is small (the metal as
    // dark as the marker) the pixel says little and is floored
    let floor = 0.25 * contrast_core;
    let (mut s0, mut su, mut sv) = (0.0, 0.0, 0.0);
    let mut s_var = 0.0;
    let mut half_level: Vec<(u16, u16)> = Vec::new();
    let mut unmeasurable: Vec<(u16, u16)> = Vec::new();
    for q in &samples {
        let [x, y, i, b] = *q;
        let c = b - marker_level;
        let f = (b - i) / c.max(floor);
        s0 += f;
        su += f * x;
        sv += f * y;
        s_var += 1.0 / (c.max(floor) * c.max(floor));
        let px = ((x + uc).round() as u16, (y + vc).round() as u16);
        if c < 0.5 * contrast_core {
            unmeasurable.push(px);
        } else if f >= 0.5 {
            half_level.push(px);
        }
    }
    if s0 <= 0.0 {
        return None;
    }
    unmeasurable.extend(lost);
    let (mx, my) = (su / s0, sv / s0);
    let (mut cxx, mut cyy, mut cxy) = (0.0, 0.0, 0.0);
    let mut m3 = [0.0; 4];
    let mut spread = 0.0;
    for q in &samples {
        let [x, y, i, b] = *q;
        let f = (b - i) / (b - marker_level).max(floor);
        let (x, y) = (x - mx, y - my);
        cxx += f * x * x;
        cyy += f * y * y;
        cxy += f * x * y;
        m3[0] += f * x * x * x;
        m3[1] += f * x * x * y;
        m3[2] += f * x * y * y;
        m3[3] += f * y * y * y;
        spread += 0.5 * (x * x + y * y);
    }
    let cov = Matrix2::new(cxx, cxy, cxy, cyy) / s0;
    for m in &mut m3 {
        *m /= s0;
    }
    let contrast = (contrast_core / b_core).clamp(0.0, 1.0);
    // centroid error per unit of pixel noise σ: Σ (x − c)² / (B − M)² / (Σ f)²,
    // averaged over the two axes
    let sigma_rel = (spread * s_var / samples.len() as f64).sqrt() / s0;
    Some(Measured {
        centroid: Vector2::new(uc + mx, vc + my),
        area: s0,
        cov,
        m3,
        half_level,
        unmeasurable,
        contrast,
        sigma_rel,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closing against a direct (2r+1)² max-then-min, on a small random image.
    #[test]
    fn closing_matches_the_direct_definition() {
        let (w, h, r) = (23usize, 17usize, 3usize);
        let img: Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919) % 101) as f32 / 100.0)
            .collect();
        let direct = |src: &[f32], max: bool| -> Vec<f32> {
            let mut out = vec![0.0; w * h];
            for v in 0..h {
                for u in 0..w {
                    let mut e = if max { 0.0f32 } else { f32::MAX };
                    for dv in -(r as i64)..=r as i64 {
                        for du in -(r as i64)..=r as i64 {
                            let (uu, vv) = (u as i64 + du, v as i64 + dv);
                            if uu >= 0 && vv >= 0 && (uu as usize) < w && (vv as usize) < h {
                                let x = src[vv as usize * w + uu as usize];
                                e = if max { e.max(x) } else { e.min(x) };
                            }
                        }
                    }
                    out[v * w + u] = e;
                }
            }
            out
        };
        let want = direct(&direct(&img, true), false);
        let mut got = img.clone();
        closing(&mut got, &mut Vec::new(), &mut Vec::new(), w, h, r);
        assert_eq!(got, want);
        // a closing never darkens
        assert!(got.iter().zip(&img).all(|(c, x)| c >= x));
    }
}
