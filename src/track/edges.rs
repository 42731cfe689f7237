//! The 1-D edge search of a moving-edge tracker: from a contour sample's predicted
//! image, along its normal, for the step from dark to bright that the contour
//! predicts.
//!
//! The profile along the normal is read at whole-pixel steps by bilinear
//! interpolation, each step the mean of three reads spread along the contour (the
//! contour's own direction smooths the noise without blurring the edge). The edge
//! is the strongest local maximum of the profile's derivative (central
//! differences) with the predicted polarity, above a multiple of the derivative's
//! noise, placed to a fraction of a pixel by the parabola through its neighbours.
//! Reads on a row the radio lost (or on the force rows) make the step unknown; an
//! edge next to an unknown step is not reported.

use nalgebra::Vector2;

use crate::detect::GrayImage;
use crate::protocol::frame::FORCE_ROWS;

/// The longest search the tracker makes, each side, px (the profile buffers'
/// size).
pub(crate) const MAX_REACH_PX: usize = 24;

/// An edge found along a sample's normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Edge {
    /// signed distance from the predicted image along the normal, px
    pub(crate) offset: f64,
    /// the profile's derivative there, intensity per px (positive: the
    /// predicted polarity)
    pub(crate) strength: f64,
}

/// Read access to a frame for the edge search.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pixels<'a> {
    image: &'a GrayImage,
}

impl<'a> Pixels<'a> {
    pub(crate) fn new(image: &'a GrayImage) -> Self {
        Self { image }
    }

    /// Bilinear intensity at `(u, v)`; `None` off the image or on an invalid row.
    #[inline]
    pub(crate) fn at(&self, u: f64, v: f64) -> Option<f32> {
        let img = self.image;
        if !(u >= 0.0 && v >= FORCE_ROWS as f64) {
            return None;
        }
        let (u0, v0) = (u.floor(), v.floor());
        let (iu, iv) = (u0 as usize, v0 as usize);
        if iu + 1 >= img.width || iv + 1 >= img.height {
            return None;
        }
        if !img.row_valid[iv] || !img.row_valid[iv + 1] {
            return None;
        }
        let (fu, fv) = ((u - u0) as f32, (v - v0) as f32);
        let w = img.width;
        let row0 = &img.data[iv * w + iu..iv * w + iu + 2];
        let row1 = &img.data[(iv + 1) * w + iu..(iv + 1) * w + iu + 2];
        let top = row0[0] + fu * (row0[1] - row0[0]);
        let bottom = row1[0] + fu * (row1[1] - row1[0]);
        Some(top + fv * (bottom - top))
    }

    /// The image.
    pub(crate) fn image(&self) -> &GrayImage {
        self.image
    }
}

/// How the profile along a normal is read and differentiated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Kernel {
    /// reads per step, spread one pixel apart along the contour
    pub(crate) reads: usize,
    /// the derivative at step `k` is the slope of the steps `k ± 1 … k ± span`
    /// (`Σ_j (P[k+j] − P[k−j]) / (span (span + 1))`, exact on a ramp)
    pub(crate) span: usize,
}

impl Kernel {
    /// The noise σ of the derivative for an image noise `sigma` (bilinear reads
    /// between pixels average a little more, which this leaves out).
    pub(crate) fn derivative_noise(self, sigma: f64) -> f64 {
        let j = self.span as f64;
        // Σ_j 2 σ_P² over j = 1…span, divided by (span (span + 1))²
        let sigma_p = sigma / (self.reads as f64).sqrt();
        sigma_p * (2.0 * j).sqrt() / (j * (j + 1.0))
    }
}

/// The intensity profile along a normal: `reach + span` steps each side of the
/// predicted point (the derivative's support beyond the search).
fn profile(
    px: &Pixels<'_>,
    uv: Vector2<f64>,
    normal: Vector2<f64>,
    half: usize,
    kernel: Kernel,
    out: &mut [Option<f32>; PROFILE_LEN],
) {
    let tangent = Vector2::new(-normal.y, normal.x);
    let first = -0.5 * (kernel.reads as f64 - 1.0);
    let inv = 1.0 / kernel.reads as f32;
    for (i, slot) in out.iter_mut().enumerate().take(2 * half + 1) {
        let k = i as f64 - half as f64;
        let c = uv + normal * k;
        let mut sum = 0.0;
        let mut ok = true;
        for j in 0..kernel.reads {
            let p = c + tangent * (first + j as f64);
            match px.at(p.x, p.y) {
                Some(v) => sum += v,
                None => {
                    ok = false;
                    break;
                }
            }
        }
        *slot = ok.then_some(sum * inv);
    }
}

/// The longest derivative span.
pub(crate) const MAX_SPAN: usize = 4;
const PROFILE_LEN: usize = 2 * (MAX_REACH_PX + MAX_SPAN + 1) + 1;

/// The strongest edge of the predicted polarity within `reach` px of `uv` along
/// `normal`, stronger than `min_strength`.
pub(crate) fn search(
    px: &Pixels<'_>,
    uv: Vector2<f64>,
    normal: Vector2<f64>,
    reach: usize,
    kernel: Kernel,
    min_strength: f64,
) -> Option<Edge> {
    let reach = reach.clamp(1, MAX_REACH_PX);
    let span = kernel.span.clamp(1, MAX_SPAN);
    let mut p = [None; PROFILE_LEN];
    // steps −n … n, index i ↔ step i − n; derivatives at −(reach+1) … reach+1
    let n = reach + 1 + span;
    profile(px, uv, normal, n, kernel, &mut p);
    let norm = 1.0 / (span * (span + 1)) as f64;
    let deriv = |i: usize| -> Option<f64> {
        let mut acc = 0.0;
        for j in 1..=span {
            let (Some(a), Some(b)) = (p[i - j], p[i + j]) else {
                return None;
            };
            acc += f64::from(b - a);
        }
        Some(acc * norm)
    };
    let mut best: Option<(usize, f64)> = None;
    for i in n - reach..=n + reach {
        let (Some(g), Some(gl), Some(gr)) = (deriv(i), deriv(i - 1), deriv(i + 1)) else {
            continue;
        };
        if g > min_strength && g >= gl && g > gr && best.is_none_or(|(_, b)| g > b) {
            best = Some((i, g));
        }
    }
    let (i, g) = best?;
    let (gl, gr) = (deriv(i - 1)?, deriv(i + 1)?);
    let den = gl - 2.0 * g + gr;
    let frac = if den < 0.0 {
        (0.5 * (gl - gr) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some(Edge {
        offset: i as f64 - n as f64 + frac,
        strength: g,
    })
}

/// The frame with its short runs of lost rows filled in: each row of a run of at
/// most `max_gap` rows the radio lost is the linear blend of the valid rows
/// either side, and counts as valid. A harsh link loses a row in twenty or more,
/// often every third row over a stretch, and an edge search or a profile that
/// crosses one would otherwise be lost whole; a filled row is only as sharp
/// as its neighbours, which the fits' robust weights absorb. Longer runs stay
/// invalid, and so do rows 0–3 (the force block).
pub(crate) fn fill_lost_rows(image: &GrayImage, max_gap: usize, out: &mut GrayImage) {
    out.width = image.width;
    out.height = image.height;
    out.data.clear();
    out.data.extend_from_slice(&image.data);
    out.row_valid.clear();
    out.row_valid.extend_from_slice(&image.row_valid);
    let (w, h) = (image.width, image.height);
    let mut r = FORCE_ROWS;
    while r < h {
        if image.row_valid[r] {
            r += 1;
            continue;
        }
        let start = r;
        while r < h && !image.row_valid[r] {
            r += 1;
        }
        // rows start..r are lost; start − 1 and r are the valid ones either side
        if start <= FORCE_ROWS || r >= h || r - start > max_gap {
            continue;
        }
        let (a, b) = (start - 1, r);
        for row in start..r {
            let f = (row - a) as f32 / (b - a) as f32;
            for u in 0..w {
                let (ya, yb) = (image.data[a * w + u], image.data[b * w + u]);
                out.data[row * w + u] = ya + f * (yb - ya);
            }
            out.row_valid[row] = true;
        }
    }
}

/// The image noise σ (intensity units), from the differences of horizontal
/// neighbours on every third valid row inside `mask` (the lens's image circle): the
/// RMS of the smallest 80 % of them, divided by what that trimming leaves of a
/// Gaussian's (0.6616), and by √2 (a difference of two pixels). Trimmed rather than
/// a median: RMS over many differences is not stuck to the quantisation step
/// (the G channel has 6 bits, 1/63 a step), and the differences across edges are
/// among the largest fifth.
pub(crate) fn noise_sigma(image: &GrayImage, mask: &[bool], scratch: &mut Vec<f32>) -> f64 {
    const KEEP: f64 = 0.8;
    const TRIMMED_RMS: f64 = 0.6616;
    scratch.clear();
    let w = image.width;
    for v in (FORCE_ROWS..image.height).step_by(3) {
        if !image.row_valid[v] {
            continue;
        }
        let row = &image.data[v * w..(v + 1) * w];
        let m = &mask[v * w..(v + 1) * w];
        for u in 0..w - 1 {
            if m[u] && m[u + 1] {
                scratch.push((row[u + 1] - row[u]).abs());
            }
        }
    }
    if scratch.is_empty() {
        return 0.0;
    }
    let k = ((scratch.len() as f64 * KEEP) as usize).min(scratch.len() - 1);
    let (low, _, _) = scratch.select_nth_unstable_by(k, f32::total_cmp);
    if low.is_empty() {
        return 0.0;
    }
    let ms = low
        .iter()
        .map(|&d| f64::from(d) * f64::from(d))
        .sum::<f64>()
        / low.len() as f64;
    ms.sqrt() / TRIMMED_RMS / std::f64::consts::SQRT_2
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step_image(edge_u: f64, blur: f64, lost_row: Option<usize>) -> GrayImage {
        let (w, h) = (40, 40);
        let mut data = Vec::with_capacity(w * h);
        for _v in 0..h {
            for u in 0..w {
                // a blurred step from 0.1 to 0.6 at edge_u (pixel areas integrated)
                let x = (u as f64 - edge_u) / blur;
                let f = 0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2));
                data.push((0.1 + 0.5 * f) as f32);
            }
        }
        let mut valid = vec![true; h];
        if let Some(r) = lost_row {
            valid[r] = false;
        }
        GrayImage::new(w, h, data, valid).unwrap()
    }

    fn erf(x: f64) -> f64 {
        // Abramowitz & Stegun 7.1.26, enough for a test image
        let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
        let y = 1.0
            - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736)
                * t
                + 0.254_829_592)
                * t
                * (-x * x).exp();
        if x < 0.0 { -y } else { y }
    }

    const K: Kernel = Kernel { reads: 3, span: 1 };

    #[test]
    fn finds_a_blurred_step_to_a_fraction_of_a_pixel_with_its_polarity() {
        for edge in [18.3, 19.0, 20.75] {
            let img = step_image(edge, 1.0, None);
            let px = Pixels::new(&img);
            let start = Vector2::new(20.0, 20.0);
            let e = search(&px, start, Vector2::new(1.0, 0.0), 6, K, 0.01).unwrap();
            assert!((start.x + e.offset - edge).abs() < 0.08, "{edge}: {e:?}");
            // the opposite polarity finds nothing
            assert!(search(&px, start, Vector2::new(-1.0, 0.0), 6, K, 0.01).is_none());
        }
    }

    #[test]
    fn an_edge_beyond_reach_or_on_a_lost_row_is_not_reported() {
        let img = step_image(30.0, 1.0, None);
        let px = Pixels::new(&img);
        assert!(
            search(
                &px,
                Vector2::new(20.0, 20.0),
                Vector2::new(1.0, 0.0),
                4,
                K,
                0.01
            )
            .is_none()
        );
        let img = step_image(20.0, 1.0, Some(20));
        let px = Pixels::new(&img);
        // a search along the lost row reads it on every step
        assert!(
            search(
                &px,
                Vector2::new(20.0, 20.0),
                Vector2::new(1.0, 0.0),
                4,
                K,
                0.01
            )
            .is_none()
        );
        // one two rows away is whole
        assert!(
            search(
                &px,
                Vector2::new(20.0, 23.0),
                Vector2::new(1.0, 0.0),
                4,
                K,
                0.01
            )
            .is_some()
        );
    }

    #[test]
    fn noise_is_measured_from_neighbour_differences() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (w, h) = (120, 120);
        let data: Vec<f32> = (0..w * h)
            .map(|_| 0.4 + 0.02 * rng.sample::<f32, _>(rand_distr::StandardNormal))
            .collect();
        let img = GrayImage::new(w, h, data, vec![true; h]).unwrap();
        let mask = vec![true; w * h];
        let s = noise_sigma(&img, &mask, &mut Vec::new());
        assert!((s - 0.02).abs() < 0.002, "{s}");
    }
}
