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

/// Coarse pixels of σ kept when decimating: from σ = 2·this on, the blur runs on a
/// grid decimated by [`decimation`] (2, 4 or 8). A surround this wide has no detail
/// a coarse grid cannot carry, and the MSR's scales (σ = 10.6, 56.6 and 176.8 px at
/// 240²) then cost a fraction of full-resolution passes. The cell average
/// (variance `(f² − 1)/12`) and the bilinear upsampling (variance `f²/6`) are
/// subtracted from σ² so the total is still σ²; `tests/vision/preprocess.rs`
/// checks the result against a direct convolution.
pub const DECIMATE_KEEP_SIGMA: f32 = 5.0;

/// Reusable buffers so repeated filtering allocates nothing.
#[derive(Debug, Default, Clone)]
pub struct BlurScratch {
    a: Vec<f32>,
    b: Vec<f32>,
    acc: Vec<f32>,
    coarse: Vec<f32>,
    coarse_out: Vec<f32>,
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
    if sigma.is_nan() || sigma <= 0.0 {
        return;
    }
    if sigma < BOX_MIN_SIGMA {
        let k = gaussian_kernel(sigma);
        scratch.a.resize(src.len(), 0.0);
        convolve_rows(out, width, height, &k, &mut scratch.a);
        convolve_cols(&scratch.a, width, height, &k, out);
        return;
    }
    if decimation(sigma) > 1 && width >= 32 && height >= 32 {
        decimated_blur(src, width, height, sigma, out, scratch);
        return;
    }
    box_blur(width, height, sigma, out, scratch);
}

/// The decimation factor for σ: the largest of 1, 2, 4, 8 that keeps at least
/// [`DECIMATE_KEEP_SIGMA`] coarse pixels of σ.
#[must_use]
pub fn decimation(sigma: f32) -> usize {
    let mut f = 1;
    while f < 8 && sigma / (2 * f) as f32 >= DECIMATE_KEEP_SIGMA {
        f *= 2;
    }
    f
}

/// Cell-average down by `f`, box-Gaussian on the coarse grid, bilinear up.
fn decimated_blur(
    src: &[f32],
    w: usize,
    h: usize,
    sigma: f32,
    out: &mut Vec<f32>,
    scratch: &mut BlurScratch,
) {
    let f = decimation(sigma);
    let (cw, ch) = (w.div_ceil(f), h.div_ceil(f));
    // cell averages (edge cells average the pixels they have)
    let mut coarse = std::mem::take(&mut scratch.coarse);
    coarse.clear();
    coarse.resize(cw * ch, 0.0);
    for y in 0..h {
        let crow = &mut coarse[(y / f) * cw..(y / f + 1) * cw];
        for (cx, chunk) in src[y * w..(y + 1) * w].chunks(f).enumerate() {
            crow[cx] += chunk.iter().sum::<f32>();
        }
    }
    for cy in 0..ch {
        let rows = (h - cy * f).min(f) as f32;
        for cx in 0..cw {
            let cols = (w - cx * f).min(f) as f32;
            coarse[cy * cw + cx] /= rows * cols;
        }
    }
    let ff = (f * f) as f32;
    let s2 = sigma * sigma - (ff - 1.0) / 12.0 - ff / 6.0;
    let coarse_sigma = s2.max(0.0).sqrt() / f as f32;
    let mut blurred = std::mem::take(&mut scratch.coarse_out);
    blurred.clear();
    blurred.extend_from_slice(&coarse);
    box_blur(cw, ch, coarse_sigma, &mut blurred, scratch);
    // bilinear taps: fine x at coarse coordinate (x + ½)/f − ½, clamped
    let taps = |n: usize, cn: usize| -> Vec<(usize, usize, f32)> {
        (0..n)
            .map(|x| {
                let c = ((x as f32 + 0.5) / f as f32 - 0.5).clamp(0.0, (cn - 1) as f32);
                let i0 = (c.floor() as usize).min(cn.saturating_sub(2));
                let i1 = (i0 + 1).min(cn - 1);
                (i0, i1, c - i0 as f32)
            })
            .collect()
    };
    let (tx, ty) = (taps(w, cw), taps(h, ch));
    // coarse rows upsampled along x, then fine rows as blends of two of those
    let mut wide = std::mem::take(&mut scratch.a);
    wide.clear();
    wide.resize(ch * w, 0.0);
    for cy in 0..ch {
        let crow = &blurred[cy * cw..(cy + 1) * cw];
        for (o, &(i0, i1, t)) in wide[cy * w..(cy + 1) * w].iter_mut().zip(&tx) {
            *o = crow[i0] + t * (crow[i1] - crow[i0]);
        }
    }
    out.resize(w * h, 0.0);
    for (y, &(j0, j1, t)) in ty.iter().enumerate() {
        let (r0, r1) = (&wide[j0 * w..(j0 + 1) * w], &wide[j1 * w..(j1 + 1) * w]);
        for ((o, a), b) in out[y * w..(y + 1) * w].iter_mut().zip(r0).zip(r1) {
            *o = a + t * (b - a);
        }
    }
    scratch.a = wide;
    scratch.coarse = coarse;
    scratch.coarse_out = blurred;
}

/// Box-Gaussian of `out` in place (3 box passes per axis).
fn box_blur(
    width: usize,
    height: usize,
    sigma: f32,
    out: &mut Vec<f32>,
    scratch: &mut BlurScratch,
) {
    if sigma.is_nan() || sigma <= 0.0 {
        return;
    }
    let radii = box_radii(sigma);
    let BlurScratch { a, b, acc, .. } = scratch;
    a.resize(width * height, 0.0);
    b.resize(width * height, 0.0);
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

/// Direct horizontal convolution with reflected edges; the interior as shifted
/// whole-row multiply-adds (vectorised), the `r` samples at each end by index.
pub fn convolve_rows(src: &[f32], w: usize, h: usize, k: &[f32], dst: &mut [f32]) {
    let r = k.len() / 2;
    for y in 0..h {
        let s = &src[y * w..(y + 1) * w];
        let d = &mut dst[y * w..(y + 1) * w];
        if w > 2 * r {
            let inner = &mut d[r..w - r];
            inner.fill(0.0);
            for (j, kv) in k.iter().enumerate() {
                for (o, v) in inner.iter_mut().zip(&s[j..j + w - 2 * r]) {
                    *o += kv * v;
                }
            }
        }
        for x in (0..r.min(w)).chain((w.saturating_sub(r)).max(r.min(w))..w) {
            let xi = x as isize;
            d[x] = k
                .iter()
                .enumerate()
                .map(|(j, kv)| kv * s[reflect(xi + j as isize - r as isize, w)])
                .sum();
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
    let wide: Vec<f64> = src.iter().map(|&v| f64::from(v)).collect();
    let rows = direct_pass(&wide, (w, h), &k, true);
    direct_pass(&rows, (w, h), &k, false)
        .into_iter()
        .map(|v| v as f32)
        .collect()
}

/// One pass of the centred kernel `k` along the rows (`along_x`) or the columns,
/// reflected edges.
fn direct_pass(src: &[f64], (w, h): (usize, usize), k: &[f64], along_x: bool) -> Vec<f64> {
    let r = (k.len() / 2) as isize;
    let mut out = vec![0.0f64; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(j, kv)| {
                    let o = j as isize - r;
                    let i = if along_x {
                        y * w + reflect(x as isize + o, w)
                    } else {
                        reflect(y as isize + o, h) * w + x
                    };
                    kv * src[i]
                })
                .sum();
        }
    }
    out
}
