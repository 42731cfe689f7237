//! Gaussian filtering in O(1) per pixel whatever σ: stacked box filters (Kovesi's
//! "fast almost-Gaussian filtering", 3 passes per axis, box widths chosen so the
//! variances add up to σ²), with half-sample symmetric (reflect) edges.
//!
//! Why our own: the Multi-Scale Retinex needs σ up to 250/√2 ≈ 177 px on a 240-px
//! image, where `imageproc::filter::gaussian_blur_f32` is a direct convolution
//! (68.7 ms on 240², `crates.md`) and libblur's box approximation costs ≈ 0.3 ms per
//! scale and needs explicit padding at σ near the image size. A box pass here is a
//! running sum over whole rows (vectorised across the columns), the window's
//! reflected indices computed once per row, so the window may be wider than the
//! image: the reflection is periodic with period `2n`.
//!
//! Small σ (< [`BOX_MIN_SIGMA`]) is filtered with a direct separable kernel instead,
//! where three boxes would be a poor Gaussian and a 7-tap kernel is cheaper anyway.

/// Below this σ the direct separable kernel is used.
pub const BOX_MIN_SIGMA: f32 = 2.0;

/// Box passes per axis.
const PASSES: usize = 3;

/// Reusable buffers so repeated filtering allocates nothing.
#[derive(Debug, Default, Clone)]
pub struct BlurScratch {
    a: Vec<f32>,
    b: Vec<f32>,
    acc: Vec<f32>,
}

/// Index `i` (any integer) reflected into `0..n`: `… c b a | a b c … | … c b a`.
#[inline]
#[must_use]
pub fn reflect(i: isize, n: usize) -> usize {
    let p = 2 * n as isize;
    let m = i.rem_euclid(p) as usize;
    if m < n { m } else { 2 * n - 1 - m }
}

/// The box radii for `PASSES` boxes whose variances sum to σ² (Kovesi 2010):
/// `m` boxes of width `wl` and the rest `wl + 2`.
#[must_use]
pub fn box_radii(sigma: f32) -> [usize; PASSES] {
    let n = PASSES as f64;
    let s2 = f64::from(sigma).powi(2);
    let w_ideal = (12.0 * s2 / n + 1.0).sqrt();
    let mut wl = w_ideal.floor() as i64;
    if wl % 2 == 0 {
        wl -= 1;
    }
    let wl = wl.max(1);
    let wlf = wl as f64;
    let m = ((12.0 * s2 - n * wlf * wlf - 4.0 * n * wlf - 3.0 * n) / (-4.0 * wlf - 4.0)).round();
    let m = m.clamp(0.0, n) as usize;
    let mut r = [0usize; PASSES];
    for (k, rk) in r.iter_mut().enumerate() {
        let w = if k < m { wl } else { wl + 2 };
        *rk = (w as usize - 1) / 2;
    }
    r
}

/// Gaussian blur of a `width × height` row-major image into `out` (resized).
pub fn gaussian_blur(
    src: &[f32],
    width: usize,
    height: usize,
    sigma: f32,
    out: &mut Vec<f32>,
    scratch: &mut BlurScratch,
) {
    assert_eq!(src.len(), width * height, "image length");
    out.clear();
    out.extend_from_slice(src);
    if !(sigma > 0.0) {
        return;
    }
    if sigma < BOX_MIN_SIGMA {
        let k = gaussian_kernel(sigma);
        scratch.a.resize(src.len(), 0.0);
        convolve_rows(out, width, height, &k, &mut scratch.a);
        convolve_cols(&scratch.a, width, height, &k, out);
        return;
    }
    let radii = box_radii(sigma);
    let BlurScratch { a, b, acc } = scratch;
    a.resize(src.len(), 0.0);
    b.resize(src.len(), 0.0);
    // vertical passes on the image, ping-ponging between `out` and `a`
    for &r in &radii {
        box_cols(out, width, height, r, a, acc);
        std::mem::swap(out, a);
    }
    // horizontal passes as vertical ones on the transpose
    transpose(out, width, height, b);
    for &r in &radii {
        box_cols(b, height, width, r, a, acc);
        std::mem::swap(b, a);
    }
    transpose(b, height, width, out);
}

/// One vertical box pass of radius `r`: `dst[y] = mean(src[reflect(y-r ..= y+r)])`.
fn box_cols(src: &[f32], w: usize, h: usize, r: usize, dst: &mut [f32], acc: &mut Vec<f32>) {
    acc.clear();
    acc.resize(w, 0.0);
    let row = |y: usize| &src[y * w..(y + 1) * w];
    for j in -(r as isize)..=(r as isize) {
        for (a, s) in acc.iter_mut().zip(row(reflect(j, h))) {
            *a += s;
        }
    }
    let inv = 1.0 / (2 * r + 1) as f32;
    for (d, a) in dst[..w].iter_mut().zip(acc.iter()) {
        *d = a * inv;
    }
    for y in 1..h {
        let add = row(reflect((y + r) as isize, h));
        let sub = row(reflect(y as isize - r as isize - 1, h));
        let d = &mut dst[y * w..(y + 1) * w];
        for (((d, a), p), m) in d.iter_mut().zip(acc.iter_mut()).zip(add).zip(sub) {
            *a += p - m;
            *d = *a * inv;
        }
    }
}

/// `dst` (h × w … as w' = h columns) = `srcᵀ`, in cache-sized tiles.
pub fn transpose(src: &[f32], w: usize, h: usize, dst: &mut Vec<f32>) {
    const T: usize = 16;
    dst.resize(w * h, 0.0);
    for y0 in (0..h).step_by(T) {
        for x0 in (0..w).step_by(T) {
            for y in y0..(y0 + T).min(h) {
                for x in x0..(x0 + T).min(w) {
                    dst[x * h + y] = src[y * w + x];
                }
            }
        }
    }
}

/// A normalised sampled Gaussian of radius `⌈3σ⌉`.
#[must_use]
pub fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    for v in &mut k {
        *v /= s;
    }
    k
}

/// Direct horizontal convolution with reflected edges.
pub fn convolve_rows(src: &[f32], w: usize, h: usize, k: &[f32], dst: &mut [f32]) {
    let r = (k.len() / 2) as isize;
    for y in 0..h {
        let s = &src[y * w..(y + 1) * w];
        let d = &mut dst[y * w..(y + 1) * w];
        for (x, dv) in d.iter_mut().enumerate() {
            let xi = x as isize;
            *dv = if xi >= r && xi + r < w as isize {
                let base = (xi - r) as usize;
                k.iter()
                    .zip(&s[base..base + k.len()])
                    .map(|(a, b)| a * b)
                    .sum()
            } else {
                k.iter()
                    .enumerate()
                    .map(|(j, kv)| kv * s[reflect(xi + j as isize - r, w)])
                    .sum()
            };
        }
    }
}

/// Direct vertical convolution with reflected edges (vectorised across columns).
pub fn convolve_cols(src: &[f32], w: usize, h: usize, k: &[f32], dst: &mut [f32]) {
    let r = (k.len() / 2) as isize;
    for y in 0..h {
        let d = &mut dst[y * w..(y + 1) * w];
        d.fill(0.0);
        for (j, kv) in k.iter().enumerate() {
            let sy = reflect(y as isize + j as isize - r, h);
            for (dv, sv) in d.iter_mut().zip(&src[sy * w..(sy + 1) * w]) {
                *dv += kv * sv;
            }
        }
    }
}

/// Reference: the direct 2-D convolution with a sampled Gaussian truncated at `4σ`,
/// reflected edges. O(σ) per pixel; for tests only.
#[must_use]
pub fn gaussian_blur_direct(src: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    let r = (4.0 * sigma).ceil() as isize;
    let mut k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * f64::from(sigma).powi(2))).exp())
        .collect();
    let s: f64 = k.iter().sum();
    for v in &mut k {
        *v /= s;
    }
    let mut tmp = vec![0.0f64; w * h];
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(j, kv)| kv * f64::from(src[y * w + reflect(x as isize + j as isize - r, w)]))
                .sum();
        }
    }
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(j, kv)| kv * tmp[reflect(y as isize + j as isize - r, h) * w + x])
                .sum::<f64>() as f32;
        }
    }
    out
}
