//! The paper's modified Multi-Scale Retinex (Section 4.1, equations (1)–(4)), on the
//! G channel only.
//!
//! - (1) `R = S / (F ∗ S)`, (3) `r = ln S − ln(F ∗ S)`;
//! - (2) `F(x, y) = exp(−(x² + y²)/c²)`. The OCR text prints the surround without its
//!   normalising constant; as in Jobson et al. (the paper's ref. 24) `F` is scaled so
//!   `∬F = 1`, otherwise `r` would carry an arbitrary offset per scale. `exp(−r²/c²)`
//!   is a Gaussian of standard deviation `σ = c/√2` (not `c`): 10.6, 56.6 and 176.8 px
//!   for `c = 15, 80, 250`;
//! - (4) `R = exp(Σ_k W_k r_k)` with `W_k = 1/3`;
//! - then the channel is normalised on its own (the paper: "the R, G and B channels
//!   after the MSR processing are normalized separately"): linearly to `[0, 1]`
//!   between its minimum and maximum over the valid rows, optionally after clipping a
//!   small fraction of the histogram's tails (specular highlights would otherwise set
//!   the maximum).
//!
//! With `Σ W_k = 1`, (4) is `R = S / Π_k (F_k ∗ S)^{W_k}`: for equal weights a cube
//! root per pixel (a vectorisable Newton iteration) instead of four logarithms and an
//! exponential — the same number, about ten times cheaper.
//!
//! `S` is offset by [`MsrParams::offset`] (1/255 by default) so that black pixels
//! (outside the lens's image circle) have a finite logarithm.

use super::blur::{BlurScratch, gaussian_blur};
use super::image::GrayImage;
use super::{Error, Result};

/// Parameters of the Multi-Scale Retinex.
#[derive(Debug, Clone, PartialEq)]
pub struct MsrParams {
    /// the scale factors `c_k` of equation (2), px at 240² (scaled with the image width)
    pub scales: Vec<f32>,
    /// the weights `W_k` of equation (4)
    pub weights: Vec<f32>,
    /// added to `S` before the logarithms
    pub offset: f32,
    /// fraction of pixels clipped at each end of the histogram before normalising
    pub clip_fraction: f32,
}

impl Default for MsrParams {
    /// The paper's values: `c = 15, 80, 250`, `W = 1/3`.
    fn default() -> Self {
        Self {
            scales: vec![15.0, 80.0, 250.0],
            weights: vec![1.0 / 3.0; 3],
            offset: 1.0 / 255.0,
            clip_fraction: 0.0,
        }
    }
}

impl MsrParams {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.scales.is_empty() || self.scales.len() != self.weights.len() {
            return Err(Error::Parameter(format!(
                "msr needs as many weights as scales, got {} scales and {} weights",
                self.scales.len(),
                self.weights.len()
            )));
        }
        if let Some(c) = self.scales.iter().find(|c| !c.is_finite() || **c <= 0.0) {
            return Err(Error::Parameter(format!(
                "msr scale {c} is not a positive number"
            )));
        }
        if self.offset.is_nan() || self.offset <= 0.0 {
            return Err(Error::Parameter(format!(
                "msr offset {} must be positive",
                self.offset
            )));
        }
        if !(0.0..0.5).contains(&self.clip_fraction) {
            return Err(Error::Parameter(format!(
                "msr clip fraction {} is outside [0, 0.5)",
                self.clip_fraction
            )));
        }
        Ok(())
    }
}

/// Reusable buffers for [`Retinex::apply`].
#[derive(Debug, Default, Clone)]
pub struct Retinex {
    src: Vec<f32>,
    surround: Vec<f32>,
    product: Vec<f32>,
    blur: BlurScratch,
}

impl Retinex {
    /// Equations (1)–(4) on `img` into `out` (same size), normalised to `[0, 1]`.
    pub fn apply(&mut self, img: &GrayImage, p: &MsrParams, out: &mut GrayImage) -> Result<()> {
        p.validate()?;
        let (w, h) = (img.width, img.height);
        let n = w * h;
        // scales are given for the 240-px frame (the paper's camera); keep the surround
        // the same fraction of the view at 480
        let scale_px = w as f32 / 240.0;
        self.src.clear();
        self.src
            .extend(img.data.iter().map(|v| v.max(0.0) + p.offset));
        let equal = p.weights.iter().all(|wk| (wk - p.weights[0]).abs() < 1e-6)
            && (p.weights.iter().sum::<f32>() - 1.0).abs() < 1e-5;
        self.product.clear();
        self.product.resize(n, if equal { 1.0 } else { 0.0 });
        for (c, wk) in p.scales.iter().zip(&p.weights) {
            let sigma = c * scale_px / std::f32::consts::SQRT_2;
            gaussian_blur(&self.src, w, h, sigma, &mut self.surround, &mut self.blur);
            if equal {
                for (a, s) in self.product.iter_mut().zip(&self.surround) {
                    *a *= s;
                }
            } else {
                // Σ W_k ln(F_k ∗ S)
                for (a, s) in self.product.iter_mut().zip(&self.surround) {
                    *a += wk * s.ln();
                }
            }
        }
        out.width = w;
        out.height = h;
        out.origin_row = img.origin_row;
        out.row_valid.clone_from(&img.row_valid);
        out.data.resize(n, 0.0);
        if equal && p.scales.len() == 3 {
            // the paper's case, in its own loop so it vectorises
            for ((o, s), m) in out.data.iter_mut().zip(&self.src).zip(&self.product) {
                *o = s * inv_cbrt(*m);
            }
        } else if equal {
            let k = p.scales.len();
            for ((o, s), m) in out.data.iter_mut().zip(&self.src).zip(&self.product) {
                *o = s * inv_root(*m, k);
            }
        } else {
            let wsum: f32 = p.weights.iter().sum();
            for ((o, s), m) in out.data.iter_mut().zip(&self.src).zip(&self.product) {
                *o = (wsum * s.ln() - m).exp();
            }
        }
        normalise(out, p.clip_fraction);
        Ok(())
    }
}

/// `x^(−1/k)` for `x > 0`: exact `powf` except for the common `k = 3`, where a bit
/// trick and three Newton steps give 1e-7 relative error in plain arithmetic.
#[inline]
fn inv_root(x: f32, k: usize) -> f32 {
    match k {
        1 => 1.0 / x,
        3 => inv_cbrt(x),
        _ => x.powf(-1.0 / k as f32),
    }
}

/// `x^(−1/3)`: the exponent divided by −3 in the bit pattern, then Newton on
/// `y⁻³ = x`: `y ← y (4 − x y³) / 3`.
#[inline]
#[must_use]
pub fn inv_cbrt(x: f32) -> f32 {
    // 0x54aa_aaab = 4/3 · 0x3f80_0000 (the bits of 1.0), so 1.0 maps to 1.0; the
    // division by 3 as a multiply-high, which vectorises
    let third = ((u64::from(x.to_bits()) * 0xaaaa_aaab) >> 33) as u32;
    let mut y = f32::from_bits(0x54aa_aaab_u32.wrapping_sub(third));
    for _ in 0..3 {
        y = y * (4.0 - x * y * y * y) * (1.0 / 3.0);
    }
    y
}

/// Linear stretch to `[0, 1]` between the (clipped) extremes of the valid rows.
fn normalise(img: &mut GrayImage, clip: f32) {
    // lane-wise extremes: a scalar f32 min/max chain does not vectorise
    const L: usize = 8;
    let w = img.width;
    let valid = |y: usize| img.row_valid[y];
    let (mut lo8, mut hi8) = ([f32::INFINITY; L], [f32::NEG_INFINITY; L]);
    for y in (0..img.height).filter(|&y| valid(y)) {
        let row = &img.data[y * w..(y + 1) * w];
        let mut chunks = row.chunks_exact(L);
        for c in &mut chunks {
            for i in 0..L {
                lo8[i] = if c[i] < lo8[i] { c[i] } else { lo8[i] };
                hi8[i] = if c[i] > hi8[i] { c[i] } else { hi8[i] };
            }
        }
        for (i, &v) in chunks.remainder().iter().enumerate() {
            lo8[i] = lo8[i].min(v);
            hi8[i] = hi8[i].max(v);
        }
    }
    let mut lo = lo8.iter().copied().fold(f32::INFINITY, f32::min);
    let mut hi = hi8.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !lo.is_finite() || !hi.is_finite() {
        img.data.fill(0.0);
        return;
    }
    if clip > 0.0 && hi > lo {
        const BINS: usize = 1024;
        let mut hist = [0u32; BINS];
        let scale = (BINS - 1) as f32 / (hi - lo);
        let mut count = 0u32;
        for y in (0..img.height).filter(|&y| valid(y)) {
            for &v in &img.data[y * w..(y + 1) * w] {
                hist[((v - lo) * scale) as usize] += 1;
                count += 1;
            }
        }
        let cut = (clip * count as f32) as u32;
        let (mut acc, mut b_lo) = (0, 0);
        while b_lo < BINS - 1 && acc + hist[b_lo] <= cut {
            acc += hist[b_lo];
            b_lo += 1;
        }
        let (mut acc, mut b_hi) = (0, BINS - 1);
        while b_hi > b_lo && acc + hist[b_hi] <= cut {
            acc += hist[b_hi];
            b_hi -= 1;
        }
        let (nlo, nhi) = (lo + b_lo as f32 / scale, lo + (b_hi + 1) as f32 / scale);
        lo = nlo;
        hi = nhi.min(hi);
    }
    let inv = if hi > lo { 1.0 / (hi - lo) } else { 0.0 };
    for v in &mut img.data {
        *v = ((*v - lo) * inv).clamp(0.0, 1.0);
    }
}
