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

use crate::vision::GrayImage;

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

/// Read access to a frame for the edge search, in full-frame pixel coordinates
/// (the camera's): the image rows of a [`GrayImage`] and which of them may be
/// read ([`usable_rows`]: per image row, how many rows from it on may be read).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pixels<'a> {
    image: &'a GrayImage,
    usable: &'a [u32],
}

impl<'a> Pixels<'a> {
    pub(crate) fn new(image: &'a GrayImage, usable: &'a [u32]) -> Self {
        Self { image, usable }
    }

    /// Whether every bilinear read inside the full-frame box `u0..=u1`,
    /// `v0..=v1`, widened by [`BOX_MARGIN_PX`], is on the image and on rows
    /// that may be read.
    #[inline]
    fn box_readable(&self, u0: f64, u1: f64, v0: f64, v1: f64) -> bool {
        const EPS: f64 = BOX_MARGIN_PX;
        let img = self.image;
        let (y0, y1) = (v0 - img.origin_row as f64, v1 - img.origin_row as f64);
        // `u0 <= u1` also refuses the box of non-finite corners (whose minimum
        // and maximum stay at their starting extremes)
        if !(u0 <= u1
            && y0 <= y1
            && u0 >= EPS
            && y0 >= EPS
            && u1 + EPS < (img.width - 1) as f64
            && y1 + EPS < (img.height - 1) as f64)
        {
            return false;
        }
        // the rows read are at most ⌊y0 − ε⌋ … ⌊y1 + ε⌋ + 1
        let (first, last) = ((y0 - EPS) as usize, (y1 + EPS) as usize + 1);
        self.usable[first] as usize > last - first
    }

    /// The means of `reads` bilinear reads one pixel apart along `tangent`
    /// (centred on each point) at `steps` points one pixel apart along `normal`
    /// from `start` (full frame), into `out`; `false`, with nothing read, unless
    /// every read is known readable.
    ///
    /// The reads walk the image in 16.16 fixed point: a profile's positions are
    /// sums of its start and its two unit steps, and the floor and fraction of
    /// each read are then a shift and a mask. Callgrind counted the saturating
    /// float-to-integer casts of a read's own floor at about a third of the edge
    /// search's instructions. The fixed-point steps carry at most 2⁻¹⁶ px of
    /// truncation each, under 10⁻³ px over the longest profile, which the box's
    /// margin covers.
    #[inline]
    fn box_means(
        &self,
        start: Vector2<f64>,
        normal: Vector2<f64>,
        tangent: Vector2<f64>,
        steps: usize,
        reads: usize,
        out: &mut [f32],
    ) -> bool {
        const ONE: f64 = 65_536.0;
        const FRACTION: f32 = 1.0 / 65_536.0;
        let first = -0.5 * (reads as f64 - 1.0);
        let (a, b) = (normal * (steps as f64 - 1.0), tangent * first);
        let corners = [start + b, start - b, start + a + b, start + a - b];
        let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for c in &corners {
            u0 = u0.min(c.x);
            u1 = u1.max(c.x);
            v0 = v0.min(c.y);
            v1 = v1.max(c.y);
        }
        if !self.box_readable(u0, u1, v0, v1) {
            return false;
        }
        let img = self.image;
        let w = img.width;
        // the first read of the first point, image rows
        let p0 = start + b;
        let (su, sv) = (
            (p0.x * ONE) as i32,
            ((p0.y - img.origin_row as f64) * ONE) as i32,
        );
        let (nu, nv) = ((normal.x * ONE) as i32, (normal.y * ONE) as i32);
        let (tu, tv) = ((tangent.x * ONE) as i32, (tangent.y * ONE) as i32);
        let inv = 1.0 / reads as f32;
        let (mut pu, mut pv) = (su, sv);
        for slot in out.iter_mut().take(steps) {
            let (mut ru, mut rv) = (pu, pv);
            let mut sum = 0.0;
            for _ in 0..reads {
                // non-negative inside the box: the shift is the floor
                let (iu, iy) = ((ru >> 16) as usize, (rv >> 16) as usize);
                let fu = (ru & 0xffff) as f32 * FRACTION;
                let fy = (rv & 0xffff) as f32 * FRACTION;
                sum += self.bilinear(iy * w + iu, fu, fy);
                ru += tu;
                rv += tv;
            }
            *slot = sum * inv;
            pu += nu;
            pv += nv;
        }
        true
    }

    /// As [`Self::box_means`], each mean `None` where one of its reads is not
    /// readable: the box's fixed-point walk where the whole box is readable
    /// (most profiles lie well inside the image), else read by read.
    pub(crate) fn means(
        &self,
        start: Vector2<f64>,
        normal: Vector2<f64>,
        tangent: Vector2<f64>,
        steps: usize,
        reads: usize,
        out: &mut [Option<f32>],
    ) {
        let mut box_out = [0.0; MAX_MEANS];
        let steps = steps.min(MAX_MEANS).min(out.len());
        if self.box_means(start, normal, tangent, steps, reads, &mut box_out) {
            for (slot, &m) in out.iter_mut().zip(&box_out).take(steps) {
                *slot = Some(m);
            }
            return;
        }
        let first = -0.5 * (reads as f64 - 1.0);
        let inv = 1.0 / reads as f32;
        for (i, slot) in out.iter_mut().enumerate().take(steps) {
            let c = start + normal * i as f64;
            *slot = (0..reads)
                .map(|j| {
                    let p = c + tangent * (first + j as f64);
                    self.at(p.x, p.y)
                })
                .sum::<Option<f32>>()
                .map(|sum| sum * inv);
        }
    }

    /// Bilinear intensity at full-frame `(u, v)` known to be readable
    /// ([`Self::box_readable`], or [`Self::at`]'s tests).
    #[inline]
    fn at_readable(&self, u: f64, v: f64) -> f32 {
        let img = self.image;
        let y = v - img.origin_row as f64;
        // through `i32`: truncation is the floor of these non-negative values,
        // and the signed conversions are single instructions where the
        // unsigned `usize` ones are not (callgrind counted these casts at
        // about a third of the edge search's instructions)
        let (iu, iy) = (u as i32, y as i32);
        let (fu, fy) = ((u - f64::from(iu)) as f32, (y - f64::from(iy)) as f32);
        self.bilinear(iy as usize * img.width + iu as usize, fu, fy)
    }

    /// The bilinear interpolation at fractions `(fu, fy)` between the pixel at
    /// index `i` of the image's data, its right neighbour and the two below.
    #[inline]
    fn bilinear(&self, i: usize, fu: f32, fy: f32) -> f32 {
        let (data, w) = (&self.image.data, self.image.width);
        let (a, b, c, d) = (data[i], data[i + 1], data[i + w], data[i + w + 1]);
        let top = a + fu * (b - a);
        let bottom = c + fu * (d - c);
        top + fy * (bottom - top)
    }

    /// Bilinear intensity at full-frame `(u, v)`; `None` off the image or on a
    /// row that may not be read.
    #[inline]
    pub(crate) fn at(&self, u: f64, v: f64) -> Option<f32> {
        let img = self.image;
        let y = v - img.origin_row as f64;
        if !(u >= 0.0 && y >= 0.0) {
            return None;
        }
        // both are non-negative here, so truncation is the floor (and a cast is
        // far cheaper than `f64::floor` on a baseline x86-64 target)
        let (iu, iy) = (u as i32 as usize, y as i32 as usize);
        if iu + 1 >= img.width || iy + 1 >= img.height || self.usable[iy] < 2 {
            return None;
        }
        Some(self.at_readable(u, v))
    }

    /// The pixel at full-frame `(u, v)`, if its row may be read.
    #[inline]
    pub(crate) fn pixel(&self, u: usize, v: usize) -> Option<f32> {
        let img = self.image;
        let y = v.checked_sub(img.origin_row)?;
        (u < img.width && y < img.height && self.usable[y] > 0).then(|| img.data[y * img.width + u])
    }

    /// The full-frame size: width, and height counting the rows above the image.
    pub(crate) fn frame_size(&self) -> (usize, usize) {
        (self.image.width, self.image.height + self.image.origin_row)
    }
}

/// Which image rows the searches may read: the valid ones, and those of runs of
/// at most `max_gap` lost rows, which [`GrayImage::from_frame`] filled from the
/// valid rows either side. A harsh link loses a row in twenty or more, often
/// every third row over a stretch, and an edge search or a profile across one
/// would otherwise be lost whole; a filled row is only as sharp as its
/// neighbours, which the fits' robust weights absorb. Longer runs (and rows
/// filled from one side only) may not be read.
///
/// `out[y]` is how many consecutive rows from image row `y` on may be read (0:
/// row `y` may not), so a read spanning rows `a ..= b` is allowed when
/// `out[a] > b − a`.
pub(crate) fn usable_rows(image: &GrayImage, max_gap: usize, out: &mut Vec<u32>) {
    out.clear();
    out.extend(image.row_valid.iter().map(|&v| u32::from(v)));
    let h = image.height;
    let mut y = 0;
    while y < h {
        if image.row_valid[y] {
            y += 1;
            continue;
        }
        let start = y;
        while y < h && !image.row_valid[y] {
            y += 1;
        }
        if start > 0 && y < h && y - start <= max_gap {
            out[start..y].fill(1);
        }
    }
    // the runs, from the bottom up
    let mut run = 0;
    for r in out.iter_mut().rev() {
        run = if *r > 0 { run + 1 } else { 0 };
        *r = run;
    }
}

/// The margin round a box of reads that [`Pixels::box_means`] asks to be
/// readable, px: far above the rounding of its fixed-point steps.
const BOX_MARGIN_PX: f64 = 1e-3;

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
    px.means(
        uv - normal * half as f64,
        normal,
        tangent,
        2 * half + 1,
        kernel.reads,
        out,
    );
}

/// The most means [`Pixels::means`] reads along one normal.
const MAX_MEANS: usize = 64;

/// The longest derivative span.
pub(crate) const MAX_SPAN: usize = 4;
const PROFILE_LEN: usize = 2 * (MAX_REACH_PX + MAX_SPAN + 1) + 1;
const _: () = assert!(PROFILE_LEN <= MAX_MEANS);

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
    // the derivative at every step the search and its parabola look at,
    // n − reach − 1 … n + reach + 1
    let mut d = [None; PROFILE_LEN];
    for (i, slot) in d
        .iter_mut()
        .enumerate()
        .take(n + reach + 2)
        .skip(n - reach - 1)
    {
        let mut acc = 0.0;
        let mut known = true;
        for j in 1..=span {
            if let (Some(a), Some(b)) = (p[i - j], p[i + j]) {
                acc += f64::from(b - a);
            } else {
                known = false;
                break;
            }
        }
        *slot = known.then_some(acc * norm);
    }
    let mut best: Option<(usize, f64, f64, f64)> = None;
    for i in n - reach..=n + reach {
        let (Some(g), Some(gl), Some(gr)) = (d[i], d[i - 1], d[i + 1]) else {
            continue;
        };
        if g > min_strength && g >= gl && g > gr && best.is_none_or(|(_, b, _, _)| g > b) {
            best = Some((i, g, gl, gr));
        }
    }
    let (i, g, gl, gr) = best?;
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
    for y in (0..image.height).step_by(3) {
        if !image.row_valid[y] {
            continue;
        }
        let v = y + image.origin_row;
        let row = &image.data[y * w..(y + 1) * w];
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

    /// A blurred vertical step from 0.1 to 0.6 at `edge_u`, full-frame rows from 4
    /// on (the force rows above), with `lost` image rows lost (and filled).
    fn step_image(edge_u: f64, blur: f64, lost: &[usize]) -> GrayImage {
        let (w, h) = (40, 40);
        let mut data = Vec::with_capacity(w * h);
        for _v in 0..h {
            for u in 0..w {
                let x = (u as f64 - edge_u) / blur;
                let f = 0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2));
                data.push((0.1 + 0.5 * f) as f32);
            }
        }
        let mut img = GrayImage::from_data(w, h, data).unwrap();
        img.origin_row = 4;
        img.mark_lost(lost.iter().copied());
        img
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
    const EAST: Vector2<f64> = Vector2::new(1.0, 0.0);

    fn find(
        img: &GrayImage,
        max_gap: usize,
        at: Vector2<f64>,
        normal: Vector2<f64>,
        reach: usize,
    ) -> Option<Edge> {
        let mut usable = Vec::new();
        usable_rows(img, max_gap, &mut usable);
        search(&Pixels::new(img, &usable), at, normal, reach, K, 0.01)
    }

    #[test]
    fn finds_a_blurred_step_to_a_fraction_of_a_pixel_with_its_polarity() {
        for edge in [18.3, 19.0, 20.75] {
            let img = step_image(edge, 1.0, &[]);
            let start = Vector2::new(20.0, 24.0);
            let e = find(&img, 0, start, EAST, 6).unwrap();
            assert!((start.x + e.offset - edge).abs() < 0.08, "{edge}: {e:?}");
            // the opposite polarity finds nothing
            assert!(find(&img, 0, start, -EAST, 6).is_none());
        }
    }

    #[test]
    fn an_edge_beyond_reach_or_on_a_row_not_to_be_read_is_not_reported() {
        let img = step_image(30.0, 1.0, &[]);
        assert!(find(&img, 0, Vector2::new(20.0, 24.0), EAST, 4).is_none());
        // image row 20 is full-frame row 24
        let img = step_image(20.0, 1.0, &[20]);
        assert!(
            find(&img, 0, Vector2::new(20.0, 24.0), EAST, 4).is_none(),
            "a lost row"
        );
        assert!(
            find(&img, 0, Vector2::new(20.0, 27.0), EAST, 4).is_some(),
            "rows away"
        );
        assert!(
            find(&img, 1, Vector2::new(20.0, 24.0), EAST, 4).is_some(),
            "a lost row filled"
        );
        // a run longer than the gap filled stays unread
        let img = step_image(20.0, 1.0, &[19, 20, 21]);
        assert!(find(&img, 2, Vector2::new(20.0, 24.0), EAST, 4).is_none());
        assert!(find(&img, 3, Vector2::new(20.0, 24.0), EAST, 4).is_some());
    }

    #[test]
    fn rows_filled_from_one_side_only_are_not_read() {
        let img = step_image(20.0, 1.0, &[0, 1, 39]);
        let mut usable = Vec::new();
        usable_rows(&img, 5, &mut usable);
        assert!(
            usable[0] == 0 && usable[1] == 0 && usable[39] == 0 && usable[2] > 0 && usable[38] > 0
        );
        // rows 2 … 38 may be read, counted from each
        assert_eq!((usable[2], usable[38]), (37, 1));
    }

    #[test]
    fn fixed_point_box_reads_equal_the_checked_reads_and_refuse_what_they_cannot_read() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (w, h) = (64, 60);
        let data: Vec<f32> = (0..w * h).map(|_| rng.random::<f32>()).collect();
        let mut img = GrayImage::from_data(w, h, data).unwrap();
        img.origin_row = 4;
        img.mark_lost([30]);
        let mut usable = Vec::new();
        usable_rows(&img, 0, &mut usable);
        let px = Pixels::new(&img, &usable);
        let (mut inside, mut refused) = (0, 0);
        for _ in 0..500 {
            let angle = rng.random::<f64>() * std::f64::consts::TAU;
            let normal = Vector2::new(angle.cos(), angle.sin());
            let tangent = Vector2::new(-normal.y, normal.x);
            let start = Vector2::new(rng.random::<f64>() * 70.0 - 3.0, rng.random::<f64>() * 70.0);
            let (steps, reads) = (1 + rng.random_range(0..25), 1 + rng.random_range(0..4));
            let mut out = [0.0f32; 32];
            // what the checked reads give, if every one is readable
            let first = -0.5 * (reads as f64 - 1.0);
            let checked: Option<Vec<f32>> = (0..steps)
                .map(|i| {
                    let c = start + normal * i as f64;
                    (0..reads)
                        .map(|j| {
                            let p = c + tangent * (first + j as f64);
                            px.at(p.x, p.y)
                        })
                        .sum::<Option<f32>>()
                        .map(|s| s / reads as f32)
                })
                .collect();
            if px.box_means(start, normal, tangent, steps, reads, &mut out) {
                inside += 1;
                let checked = checked.expect("a box read whole is readable read by read");
                // the fixed-point walk is off by under 2⁻¹⁶ px a step along
                // each axis, and these pixels change by at most 1 per pixel
                let tol = 2.0 * (steps + reads) as f32 / 65_536.0 + 1e-6;
                for (a, b) in out.iter().zip(&checked) {
                    assert!((a - b).abs() <= tol, "{a} {b}");
                }
            } else {
                refused += 1;
            }
        }
        // both kinds occur: the test reads across the edges and the lost row
        assert!(inside > 50 && refused > 50, "{inside} {refused}");
        // a position that is no number is refused, not read
        let mut out = [0.0f32; 8];
        let nan = Vector2::new(f64::NAN, 20.0);
        assert!(!px.box_means(nan, EAST, Vector2::new(0.0, 1.0), 5, 3, &mut out));
        assert!(!px.box_means(Vector2::new(20.0, 20.0), nan, EAST, 5, 3, &mut out));
    }

    #[test]
    fn noise_is_measured_from_neighbour_differences() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (w, h) = (120, 120);
        let data: Vec<f32> = (0..w * h)
            .map(|_| 0.4 + 0.02 * rng.sample::<f32, _>(rand_distr::StandardNormal))
            .collect();
        let img = GrayImage::from_data(w, h, data).unwrap();
        let mask = vec![true; w * h];
        let s = noise_sigma(&img, &mask, &mut Vec::new());
        assert!((s - 0.02).abs() < 0.002, "{s}");
    }
}
