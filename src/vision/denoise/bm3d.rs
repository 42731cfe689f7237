//! BM3D (Dabov, Foi, Katkovnik, Egiazarian 2007, the paper's ref. 23): both stages.
//!
//! 1. **Hard thresholding.** For reference blocks on a grid ([`Bm3dParams::step`]),
//!    the most similar 8×8 blocks in a search window (up to [`Bm3dParams::stack_ht`],
//!    cut to a power of two) are stacked; the stack is transformed
//!    (2-D DCT of each block, 1-D Haar across the stack), coefficients below
//!    `λ_3D σ` are zeroed, the stack is transformed back and every block is added
//!    into the image with weight `1 / (σ² N_nonzero)` times a Kaiser window.
//! 2. **Wiener filtering.** Blocks are matched again on the basic estimate of stage 1,
//!    stacks of up to [`Bm3dParams::stack_wiener`] are built from both images, and
//!    the noisy stack's spectrum is shrunk by the empirical Wiener gain
//!    `|B|² / (|B|² + μ² σ²)` of the basic stack's; weight `1 / (σ² Σ gain²)`.
//!
//! Parameters follow the reference implementation (Python package `bm3d` 4.0, profile `np`,
//! which for white noise uses `λ_3D = 3.0`): 8×8 blocks, Kaiser β = 2, `τ_match` 3000
//! and 400, Haar across the stack. Where this differs, measured on the cross-check
//! frames (`tests/scripts/bm3d_crosscheck.py`, table in `tests/vision/bm3d.md`):
//! - the stage-1 block transform is the DCT rather than bior1.5 (both orthonormal;
//!   the DCT lets both stages share the noisy image's precomputed block spectra);
//! - the Wiener gain uses μ² = 1 (the 2007 paper), not the reference's 0.4, which
//!   cost 0.7 dB here;
//! - search window 17 px (not 39: in a trial the wider window gained 0.04–0.13 dB
//!   on the spacer frames for about 5× the matching cost; it matters for textures
//!   of longer period, the cross-check's `textured` row), reference step 4 (not 3)
//!   and stacks of 32 / 64 (not 16 / 32): the larger stacks gain about 0.3 dB on
//!   smooth spacer images and the coarser step pays for them, so one 240² frame
//!   takes about 100 ms of one core.
//!
//! How it is fast:
//! - every 8×8 block's 2-D spectrum is computed once per image, separably (row
//!   transforms shared by overlapping blocks), so grouping is copying;
//! - block distances (sum of squared differences; the transform is orthonormal, so
//!   this equals the spectra's distance) are computed per search offset for every
//!   block at once: squared-difference image, then an 8×8 box sum by running sums,
//!   all loops contiguous and vectorised; offsets ±δ share one image;
//! - each reference keeps its best candidates in a small max-heap (no sort of the
//!   whole window);
//! - the inner loops work on fixed-size arrays in small non-inlined functions,
//!   where the compiler vectorises them (baseline SSE2; `unsafe` is forbidden).
//!
//! Written here rather than taken from `bm3d_core` 0.12, which takes 273 ms per 240²
//! frame (`crates.md`).

use super::super::{Error, Result};

/// Block side (the transforms below are for 8).
pub const BLOCK: usize = 8;
const B2: usize = BLOCK * BLOCK;

/// BM3D parameters; σ in the image's units (1 = full scale).
#[derive(Debug, Clone, PartialEq)]
pub struct Bm3dParams {
    /// standard deviation of the additive white Gaussian noise
    pub sigma: f32,
    /// half-width of the block-matching search window, px
    pub search_radius: usize,
    /// reference-block step, px
    pub step: usize,
    /// maximum stack size, stage 1 (a power of two)
    pub stack_ht: usize,
    /// maximum stack size, stage 2 (a power of two)
    pub stack_wiener: usize,
    /// hard threshold in units of σ, stage 1
    pub lambda_3d: f32,
    /// noise-variance factor μ² of the Wiener gain `|B|² / (|B|² + μ² σ²)`, stage 2
    pub wiener_mu2: f32,
    /// block-distance threshold of stage 1, in the paper's units (8-bit squared, per pixel)
    pub tau_match_ht: f32,
    /// block-distance threshold of stage 2, same units
    pub tau_match_wiener: f32,
    /// Kaiser window β of the aggregation
    pub kaiser_beta: f32,
    /// run stage 2 (false: return the basic estimate)
    pub wiener: bool,
}

impl Default for Bm3dParams {
    /// For σ = 10/255; see the module documentation for the choices.
    fn default() -> Self {
        Self {
            sigma: 10.0 / 255.0,
            search_radius: 8,
            step: 4,
            stack_ht: 32,
            stack_wiener: 64,
            // the reference's λ for white noise (`bm4d`'s fallback for a flat PSD);
            // its μ² = 0.4 measured 0.7 dB worse here than the 2007 paper's 1
            lambda_3d: 3.0,
            wiener_mu2: 1.0,
            tau_match_ht: 3000.0,
            tau_match_wiener: 400.0,
            kaiser_beta: 2.0,
            wiener: true,
        }
    }
}

impl Bm3dParams {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| Err(Error::Parameter(what));
        if !self.sigma.is_finite() || self.sigma <= 0.0 {
            return bad(format!("bm3d sigma {} must be positive", self.sigma));
        }
        if self.step == 0 || self.step > BLOCK {
            return bad(format!("bm3d step {} is outside 1..=8", self.step));
        }
        for (name, k) in [
            ("stack_ht", self.stack_ht),
            ("stack_wiener", self.stack_wiener),
        ] {
            if !k.is_power_of_two() || k > 64 {
                return bad(format!("bm3d {name} {k} is not a power of two up to 64"));
            }
        }
        if self.search_radius > 32 {
            return bad(format!(
                "bm3d search radius {} is above 32",
                self.search_radius
            ));
        }
        Ok(())
    }
}

/// The orthonormal 8-point DCT-II, `D[u][i]`.
fn dct_matrix() -> [[f32; BLOCK]; BLOCK] {
    let mut d = [[0.0; BLOCK]; BLOCK];
    for (u, row) in d.iter_mut().enumerate() {
        let a = if u == 0 {
            (1.0 / BLOCK as f64).sqrt()
        } else {
            (2.0 / BLOCK as f64).sqrt()
        };
        for (i, v) in row.iter_mut().enumerate() {
            *v = (a
                * (std::f64::consts::PI * (2 * i + 1) as f64 * u as f64 / (2 * BLOCK) as f64).cos())
                as f32;
        }
    }
    d
}

/// The separable 8×8 Kaiser window.
fn kaiser_window(beta: f32) -> [f32; B2] {
    fn i0(x: f64) -> f64 {
        // modified Bessel function of the first kind, order 0, by its power series
        let (mut sum, mut term) = (1.0, 1.0);
        for k in 1..50 {
            term *= (x / 2.0 / k as f64).powi(2);
            sum += term;
        }
        sum
    }
    let b = f64::from(beta);
    let n = BLOCK as f64 - 1.0;
    let k1: Vec<f64> = (0..BLOCK)
        .map(|i| {
            let t = 2.0 * i as f64 / n - 1.0;
            i0(b * (1.0 - t * t).max(0.0).sqrt()) / i0(b)
        })
        .collect();
    let mut w = [0.0; B2];
    for i in 0..BLOCK {
        for j in 0..BLOCK {
            w[i * BLOCK + j] = (k1[i] * k1[j]) as f32;
        }
    }
    w
}

/// The 2-D DCT spectra of every 8×8 block of an image, indexed by the block's
/// top-left corner `py · pw + px`.
struct Spectra {
    coef: Vec<[f32; B2]>,
}

impl Spectra {
    fn new(img: &[f32], w: usize, h: usize, d: &[[f32; BLOCK]; BLOCK]) -> Self {
        let (pw, ph) = (w + 1 - BLOCK, h + 1 - BLOCK);
        // dcols[i][v] = D[v][i]: the contribution of input sample i to each output v
        let mut dcols = [[0.0f32; BLOCK]; BLOCK];
        for (v, row) in d.iter().enumerate() {
            for (i, k) in row.iter().enumerate() {
                dcols[i][v] = *k;
            }
        }
        // row transforms, interleaved: rt[y·pw + x][v] = Σ_i D[v][i] img[y][x + i]
        let mut rt = vec![[0.0f32; BLOCK]; h * pw];
        for y in 0..h {
            let row = &img[y * w..(y + 1) * w];
            for (x, out) in rt[y * pw..(y + 1) * pw].iter_mut().enumerate() {
                let mut acc = [0.0f32; BLOCK];
                for (s, dc) in row[x..x + BLOCK].iter().zip(&dcols) {
                    for v in 0..BLOCK {
                        acc[v] += s * dc[v];
                    }
                }
                *out = acc;
            }
        }
        // column transforms: coef[u][v] = Σ_j D[u][j] rt[py + j][v]
        let mut coef = vec![[0.0f32; B2]; pw * ph];
        for py in 0..ph {
            for px in 0..pw {
                let c = &mut coef[py * pw + px];
                for (u, du) in d.iter().enumerate() {
                    let mut acc = [0.0f32; BLOCK];
                    for (j, k) in du.iter().enumerate() {
                        let r = &rt[(py + j) * pw + px];
                        for v in 0..BLOCK {
                            acc[v] += k * r[v];
                        }
                    }
                    c[u * BLOCK..(u + 1) * BLOCK].copy_from_slice(&acc);
                }
            }
        }
        Self { coef }
    }
}

/// The `k` best candidates of every reference block, in flat arrays; the current
/// worst distance of each reference is kept apart so the scan over all references
/// for one search offset touches only that.
struct Matches {
    k: usize,
    len: Vec<u8>,
    worst: Vec<f32>,
    dist: Vec<f32>,
    pos: Vec<u32>,
}

impl Matches {
    fn new(refs: usize, k: usize, tau_ssd: f32) -> Self {
        Self {
            k,
            len: vec![0; refs],
            // until the list is full, anything under τ is taken
            worst: vec![tau_ssd; refs],
            dist: vec![0.0; refs * k],
            pos: vec![0; refs * k],
        }
    }

    /// Offers candidate `p` at distance `d` to reference `r`; the common rejection is
    /// inlined, the insertion is not.
    #[allow(clippy::inline_always)] // measured: the call overhead was 15 % of BM3D
    #[inline(always)]
    fn offer(&mut self, r: usize, d: f32, p: u32) {
        if d < self.worst[r] {
            self.insert(r, d, p);
        }
    }

    /// Inserts into reference `r`'s list, a binary max-heap on distance (root = the
    /// worst kept), so a replacement costs `log k`, not a scan.
    #[inline(never)]
    fn insert(&mut self, r: usize, d: f32, p: u32) {
        let k = self.k;
        let base = r * k;
        let dist = &mut self.dist[base..base + k];
        let pos = &mut self.pos[base..base + k];
        let n = usize::from(self.len[r]);
        if n < k {
            // push and sift up
            let mut i = n;
            while i > 0 {
                let parent = (i - 1) / 2;
                if dist[parent] >= d {
                    break;
                }
                dist[i] = dist[parent];
                pos[i] = pos[parent];
                i = parent;
            }
            dist[i] = d;
            pos[i] = p;
            self.len[r] += 1;
            if n + 1 == k {
                self.worst[r] = dist[0];
            }
            return;
        }
        // replace the root and sift down
        let mut i = 0;
        loop {
            let l = 2 * i + 1;
            if l >= k {
                break;
            }
            let c = if l + 1 < k && dist[l + 1] > dist[l] {
                l + 1
            } else {
                l
            };
            if dist[c] <= d {
                break;
            }
            dist[i] = dist[c];
            pos[i] = pos[c];
            i = c;
        }
        dist[i] = d;
        pos[i] = p;
        self.worst[r] = dist[0];
    }

    /// Reference `r`'s group, sorted by distance, cut to a power of two.
    fn group(&self, r: usize, order: &mut Vec<(f32, u32)>, out: &mut Vec<u32>) {
        let base = r * self.k;
        let n = usize::from(self.len[r]);
        order.clear();
        order.extend(
            self.dist[base..base + n]
                .iter()
                .copied()
                .zip(self.pos[base..base + n].iter().copied()),
        );
        order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let m = if n == 0 { 0 } else { 1 << n.ilog2() };
        out.clear();
        out.extend(order[..m].iter().map(|o| o.1));
    }
}

/// Reference-block coordinates along one axis: every `step`, plus the last.
fn grid(n_pos: usize, step: usize) -> Vec<usize> {
    let mut g: Vec<usize> = (0..n_pos).step_by(step).collect();
    if g.last() != Some(&(n_pos - 1)) {
        g.push(n_pos - 1);
    }
    g
}

/// Block matching on `img` for the reference blocks `gx × gy` (index `iy·|gx| + ix`):
/// the `k` nearest blocks (the reference itself first) within `radius`, below `tau_ssd`.
// one loop nest over the search offsets; split up it would only pass its buffers around
#[allow(clippy::too_many_arguments, clippy::too_many_lines)]
fn match_blocks(
    img: &[f32],
    w: usize,
    h: usize,
    gx: &[usize],
    gy: &[usize],
    radius: usize,
    k: usize,
    tau_ssd: f32,
) -> Matches {
    let (pw, ph) = (w + 1 - BLOCK, h + 1 - BLOCK);
    let nx = gx.len();
    let mut best = Matches::new(nx * gy.len(), k, tau_ssd);
    for (iy, &y) in gy.iter().enumerate() {
        for (ix, &x) in gx.iter().enumerate() {
            // the reference always leads its group
            best.offer(iy * nx + ix, -1.0, (y * pw + x) as u32);
        }
    }
    let r = radius as isize;
    let mut sq = vec![0.0f32; w * h];
    let mut dist = vec![0.0f32; pw * ph];
    let mut acc = vec![0.0f32; w];
    let mut s2 = vec![0.0f32; w];
    let mut s4 = vec![0.0f32; w];
    // the reference columns in [lo, hi), as an index range of gx
    let cols = |lo: isize, hi: isize| {
        let a = gx.partition_point(|&x| (x as isize) < lo);
        let b = gx.partition_point(|&x| (x as isize) < hi);
        a..b.max(a)
    };
    // δ and −δ share one distance image; δ = 0 is the reference. Nearest offsets
    // first, so that among equally distant blocks (flat regions) the nearer win
    let mut offsets: Vec<(isize, isize)> = (0..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
        .filter(|&(dx, dy)| dy > 0 || dx > 0)
        .collect();
    offsets.sort_by_key(|&(dx, dy)| dx * dx + dy * dy);
    for (dx, dy) in offsets {
        {
            let (dxu, dyu) = (dx.unsigned_abs(), dy as usize);
            if dxu >= pw || dyu >= ph {
                continue;
            }
            // block p pairs with p + δ; both must be blocks. With x0 the leftmost p:
            let x0 = if dx < 0 { dxu } else { 0 };
            let xw = pw - dxu; // number of valid p columns
            let yh = ph - dyu;
            let span = xw + BLOCK - 1; // pixel columns those blocks cover
            // squared differences over the pixels the valid blocks cover
            for y in 0..yh + BLOCK - 1 {
                let a = &img[y * w + x0..y * w + x0 + span];
                let bx = (x0 as isize + dx) as usize;
                let b = &img[(y + dyu) * w + bx..(y + dyu) * w + bx + span];
                for ((s, p), q) in sq[y * w..y * w + span].iter_mut().zip(a).zip(b) {
                    let e = p - q;
                    *s = e * e;
                }
            }
            // 8-row running column sums, then 8-column sums by doubling
            acc[..span].fill(0.0);
            for j in 0..BLOCK {
                for (a, s) in acc[..span].iter_mut().zip(&sq[j * w..j * w + span]) {
                    *a += s;
                }
            }
            for y in 0..yh {
                if y > 0 {
                    let (add, sub) = ((y + BLOCK - 1) * w, (y - 1) * w);
                    for ((a, p), m) in acc[..span]
                        .iter_mut()
                        .zip(&sq[add..add + span])
                        .zip(&sq[sub..sub + span])
                    {
                        *a += p - m;
                    }
                }
                for ((o, a), b) in s2[..span - 1]
                    .iter_mut()
                    .zip(&acc[..span - 1])
                    .zip(&acc[1..span])
                {
                    *o = a + b;
                }
                for ((o, a), b) in s4[..span - 3]
                    .iter_mut()
                    .zip(&s2[..span - 3])
                    .zip(&s2[2..span - 1])
                {
                    *o = a + b;
                }
                let row = &mut dist[y * pw..y * pw + xw];
                for ((o, a), b) in row.iter_mut().zip(&s4[..xw]).zip(&s4[4..xw + 4]) {
                    *o = a + b;
                }
            }
            // dist[y·pw + i] is the distance between block (x0 + i, y) and (x0 + i + dx, y + dy)
            let (x0i, xwi) = (x0 as isize, xw as isize);
            // the reference as the first block of the pair: candidate ref + δ
            let plus = cols(x0i, x0i + xwi);
            // the reference as the second block: candidate ref − δ
            let minus = cols(x0i + dx, x0i + dx + xwi);
            for (iy, &ry) in gy.iter().enumerate() {
                if ry < yh {
                    let drow = &dist[ry * pw..ry * pw + pw];
                    let cy = ry + dyu;
                    for ix in plus.clone() {
                        let rx = gx[ix];
                        let cx = (rx as isize + dx) as usize;
                        best.offer(iy * nx + ix, drow[rx - x0], (cy * pw + cx) as u32);
                    }
                }
                if ry >= dyu && ry - dyu < yh {
                    let cy = ry - dyu;
                    let drow = &dist[cy * pw..cy * pw + pw];
                    for ix in minus.clone() {
                        let cx = (gx[ix] as isize - dx) as usize;
                        best.offer(iy * nx + ix, drow[cx - x0], (cy * pw + cx) as u32);
                    }
                }
            }
        }
    }
    best
}

/// One level of the orthonormal Haar butterfly between rows `i` and `i + stride`
/// for every `i` a multiple of `2·stride`. The butterfly is its own inverse.
fn haar_level(stack: &mut [[f32; B2]], stride: usize) {
    for i in (0..stack.len()).step_by(2 * stride) {
        let (lo, hi) = stack.split_at_mut(i + stride);
        butterfly(&mut lo[i], &mut hi[0]);
    }
}

/// `(a, b) ← ((a + b)/√2, (a − b)/√2)`. Not inlined: as a function of two `&mut`
/// arrays the compiler knows they do not overlap and vectorises it; inlined into the
/// level loop it went scalar (measured: a quarter of BM3D's time).
#[inline(never)]
fn butterfly(a: &mut [f32; B2], b: &mut [f32; B2]) {
    let s = std::f32::consts::FRAC_1_SQRT_2;
    for c in 0..B2 {
        let (p, q) = (a[c], b[c]);
        a[c] = (p + q) * s;
        b[c] = (p - q) * s;
    }
}

/// Gathers the members' spectra into `stack` and applies the Haar transform of
/// [`haar_forward`], its first level fused with the gathering (one pass over the
/// data instead of a copy and a pass).
fn gather_haar(stack: &mut [[f32; B2]], spectra: &Spectra, members: &[u32]) {
    let n = members.len();
    if n == 1 {
        stack[0] = spectra.coef[members[0] as usize];
        return;
    }
    let s = std::f32::consts::FRAC_1_SQRT_2;
    for (pair, out) in members.chunks_exact(2).zip(stack[..n].chunks_exact_mut(2)) {
        let (a, b) = (
            &spectra.coef[pair[0] as usize],
            &spectra.coef[pair[1] as usize],
        );
        let (lo, hi) = out.split_at_mut(1);
        butterfly_into(a, b, &mut lo[0], &mut hi[0], s);
    }
    let mut stride = 2;
    while stride < n {
        haar_level(&mut stack[..n], stride);
        stride *= 2;
    }
}

/// `(x, y) = ((a + b)·s, (a − b)·s)`; not inlined, for the reason of [`butterfly`].
#[inline(never)]
fn butterfly_into(a: &[f32; B2], b: &[f32; B2], x: &mut [f32; B2], y: &mut [f32; B2], s: f32) {
    for c in 0..B2 {
        x[c] = (a[c] + b[c]) * s;
        y[c] = (a[c] - b[c]) * s;
    }
}

/// In-place orthonormal Haar transform across a stack of `n` spectra (`n` a power
/// of two), fully decomposed. The coefficients stay in place (in-place lifting
/// order, not the textbook order), which is all the coefficient-wise shrinkage and
/// [`haar_inverse`] need. The filter uses [`gather_haar`]; this is its reference.
#[cfg(test)]
fn haar_forward(stack: &mut [[f32; B2]]) {
    let mut stride = 1;
    while stride < stack.len() {
        haar_level(stack, stride);
        stride *= 2;
    }
}

/// Inverse of [`haar_forward`]: the same levels in reverse order.
fn haar_inverse(stack: &mut [[f32; B2]]) {
    let mut stride = stack.len() / 2;
    while stride >= 1 {
        haar_level(stack, stride);
        stride /= 2;
    }
}

/// Inverse 2-D DCT of one block: `X = Dᵀ C D`.
///
/// Uses the DCT's symmetry `D[u][7 − i] = ±D[u][i]` (+ for even `u`): each pass
/// computes the even and odd halves for `i < 4` and forms `x[i] = E + O`,
/// `x[7 − i] = E − O`, half the multiplications of the plain product.
#[inline]
fn idct2(c: &[f32; B2], d: &[[f32; BLOCK]; BLOCK], out: &mut [f32; B2]) {
    const H: usize = BLOCK / 2;
    // pass 1, rows: t[i][:] = Σ_u D[u][i] C[u][:]
    let mut t = [[0.0f32; BLOCK]; BLOCK];
    for i in 0..H {
        let (mut e, mut o) = ([0.0f32; BLOCK], [0.0f32; BLOCK]);
        for u in (0..BLOCK).step_by(2) {
            let (ke, ko) = (d[u][i], d[u + 1][i]);
            let (ce, co) = (
                &c[u * BLOCK..(u + 1) * BLOCK],
                &c[(u + 1) * BLOCK..(u + 2) * BLOCK],
            );
            for v in 0..BLOCK {
                e[v] += ke * ce[v];
                o[v] += ko * co[v];
            }
        }
        for v in 0..BLOCK {
            t[i][v] = e[v] + o[v];
            t[BLOCK - 1 - i][v] = e[v] - o[v];
        }
    }
    // pass 2, columns: X[i][j] = Σ_v t[i][v] D[v][j], the same split over j
    for (i, ti) in t.iter().enumerate() {
        let (mut e, mut o) = ([0.0f32; H], [0.0f32; H]);
        for v in (0..BLOCK).step_by(2) {
            let (ke, ko) = (ti[v], ti[v + 1]);
            for j in 0..H {
                e[j] += ke * d[v][j];
                o[j] += ko * d[v + 1][j];
            }
        }
        let row = &mut out[i * BLOCK..(i + 1) * BLOCK];
        for j in 0..H {
            row[j] = e[j] + o[j];
            row[BLOCK - 1 - j] = e[j] - o[j];
        }
    }
}

/// `num += k·b`, `den += k` over one block row; a separate function over fixed-size
/// arrays so it vectorises (inlined into [`Aggregate::add`] it stayed scalar).
#[inline(never)]
fn add_row(num: &mut [f32; BLOCK], den: &mut [f32; BLOCK], b: &[f32; BLOCK], k: &[f32; BLOCK]) {
    for j in 0..BLOCK {
        num[j] += k[j] * b[j];
        den[j] += k[j];
    }
}

/// Accumulates the weighted, windowed blocks of a filtered stack.
struct Aggregate {
    w: usize,
    pw: usize,
    num: Vec<f32>,
    den: Vec<f32>,
}

impl Aggregate {
    fn new(w: usize, h: usize) -> Self {
        Self {
            w,
            pw: w + 1 - BLOCK,
            num: vec![0.0; w * h],
            den: vec![0.0; w * h],
        }
    }

    /// Adds `block` at `pos` with the per-pixel weights `win` (group weight × Kaiser).
    fn add(&mut self, pos: u32, block: &[f32; B2], win: &[f32; B2]) {
        let (px, py) = (pos as usize % self.pw, pos as usize / self.pw);
        for ((b, k), i) in block
            .chunks_exact(BLOCK)
            .zip(win.chunks_exact(BLOCK))
            .zip(0..)
        {
            let o = (py + i) * self.w + px;
            let num: &mut [f32; BLOCK] = (&mut self.num[o..o + BLOCK]).try_into().expect("8 wide");
            let den: &mut [f32; BLOCK] = (&mut self.den[o..o + BLOCK]).try_into().expect("8 wide");
            add_row(
                num,
                den,
                b.try_into().expect("8 wide"),
                k.try_into().expect("8 wide"),
            );
        }
    }

    fn finish(self, fallback: &[f32]) -> Vec<f32> {
        self.num
            .iter()
            .zip(&self.den)
            .zip(fallback)
            .map(|((n, d), f)| if *d > 0.0 { n / d } else { *f })
            .collect()
    }
}

/// What both stages share: geometry, transforms, reference grid.
struct Setup {
    w: usize,
    h: usize,
    d: [[f32; BLOCK]; BLOCK],
    kaiser: [f32; B2],
    gx: Vec<usize>,
    gy: Vec<usize>,
    sigma2: f32,
}

impl Setup {
    fn n_refs(&self) -> usize {
        self.gx.len() * self.gy.len()
    }

    /// Block matching on `img`; the paper's `τ_match` is on `‖·‖²/N²` in 8-bit units.
    fn matches(&self, img: &[f32], radius: usize, k: usize, tau_match: f32) -> Matches {
        let tau_ssd = tau_match * B2 as f32 / (255.0 * 255.0);
        match_blocks(img, self.w, self.h, &self.gx, &self.gy, radius, k, tau_ssd)
    }
}

/// Stage 1: hard thresholding of the noisy stacks; the basic estimate.
fn hard_threshold_stage(
    setup: &Setup,
    noisy: &[f32],
    noisy_spec: &Spectra,
    p: &Bm3dParams,
) -> Vec<f32> {
    let groups = setup.matches(noisy, p.search_radius, p.stack_ht, p.tau_match_ht);
    let thr = p.lambda_3d * p.sigma;
    let mut agg = Aggregate::new(setup.w, setup.h);
    let mut stack = vec![[0.0f32; B2]; p.stack_ht];
    let (mut members, mut order) = (Vec::new(), Vec::new());
    let mut block = [0.0f32; B2];
    for r in 0..setup.n_refs() {
        groups.group(r, &mut order, &mut members);
        let n = members.len();
        gather_haar(&mut stack, noisy_spec, &members);
        // branch-free so it vectorises; per-lane counts summed at the end
        let mut kept_lanes = [0u32; B2];
        for s in &mut stack[..n] {
            for (c, k) in s.iter_mut().zip(&mut kept_lanes) {
                let keep = c.abs() >= thr;
                *c = if keep { *c } else { 0.0 };
                *k += u32::from(keep);
            }
        }
        let kept: u32 = kept_lanes.iter().sum();
        haar_inverse(&mut stack[..n]);
        let weight = 1.0 / (setup.sigma2 * kept.max(1) as f32);
        let win: [f32; B2] = std::array::from_fn(|i| weight * setup.kaiser[i]);
        for (s, &m) in stack[..n].iter().zip(&members) {
            idct2(s, &setup.d, &mut block);
            agg.add(m, &block, &win);
        }
    }
    agg.finish(noisy)
}

/// Stage 2: Wiener filtering of the noisy stacks guided by the basic estimate's.
fn wiener_stage(setup: &Setup, noisy_spec: &Spectra, basic: &[f32], p: &Bm3dParams) -> Vec<f32> {
    let basic_spec = Spectra::new(basic, setup.w, setup.h, &setup.d);
    let groups = setup.matches(basic, p.search_radius, p.stack_wiener, p.tau_match_wiener);
    let mut agg = Aggregate::new(setup.w, setup.h);
    let mut stack = vec![[0.0f32; B2]; p.stack_wiener];
    let mut guide = stack.clone();
    let (mut members, mut order) = (Vec::new(), Vec::new());
    let mut block = [0.0f32; B2];
    let mu2_sigma2 = p.wiener_mu2 * setup.sigma2;
    for r in 0..setup.n_refs() {
        groups.group(r, &mut order, &mut members);
        let n = members.len();
        gather_haar(&mut stack, noisy_spec, &members);
        gather_haar(&mut guide, &basic_spec, &members);
        // per-lane sums: a single f32 accumulator would keep this loop scalar
        let mut energy_lanes = [0.0f32; B2];
        for (s, b) in stack[..n].iter_mut().zip(&guide[..n]) {
            for ((c, bc), e) in s.iter_mut().zip(b).zip(&mut energy_lanes) {
                let b2 = bc * bc;
                let gain = b2 / (b2 + mu2_sigma2);
                *c *= gain;
                *e += gain * gain;
            }
        }
        let energy: f32 = energy_lanes.iter().sum();
        haar_inverse(&mut stack[..n]);
        let weight = 1.0 / (setup.sigma2 * energy.max(1e-6));
        let win: [f32; B2] = std::array::from_fn(|i| weight * setup.kaiser[i]);
        for (s, &m) in stack[..n].iter().zip(&members) {
            idct2(s, &setup.d, &mut block);
            agg.add(m, &block, &win);
        }
    }
    agg.finish(basic)
}

/// Denoises a `w × h` image (both stages unless `p.wiener` is false).
pub fn bm3d(noisy: &[f32], w: usize, h: usize, p: &Bm3dParams) -> Result<Vec<f32>> {
    p.validate()?;
    if w < BLOCK || h < BLOCK || noisy.len() != w * h {
        return Err(Error::ImageSize {
            width: w,
            height: h,
            len: noisy.len(),
        });
    }
    let (pw, ph) = (w + 1 - BLOCK, h + 1 - BLOCK);
    let setup = Setup {
        w,
        h,
        d: dct_matrix(),
        kaiser: kaiser_window(p.kaiser_beta),
        gx: grid(pw, p.step),
        gy: grid(ph, p.step),
        sigma2: p.sigma * p.sigma,
    };
    let noisy_spec = Spectra::new(noisy, w, h, &setup.d);
    let basic = hard_threshold_stage(&setup, noisy, &noisy_spec, p);
    if !p.wiener {
        return Ok(basic);
    }
    Ok(wiener_stage(&setup, &noisy_spec, &basic, p))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pseudo_random(n: usize, seed: u32) -> Vec<f32> {
        let mut x = seed;
        (0..n)
            .map(|_| {
                x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (x >> 8) as f32 / (1u32 << 24) as f32 - 0.5
            })
            .collect()
    }

    #[test]
    fn block_spectra_invert_to_the_blocks() {
        let (w, h) = (13, 11);
        let img = pseudo_random(w * h, 1);
        let d = dct_matrix();
        let spec = Spectra::new(&img, w, h, &d);
        let pw = w + 1 - BLOCK;
        for (py, px) in [(0, 0), (3, 5), (h - BLOCK, w - BLOCK)] {
            let mut block = [0.0; B2];
            idct2(&spec.coef[py * pw + px], &d, &mut block);
            for i in 0..BLOCK {
                for j in 0..BLOCK {
                    let e = (block[i * BLOCK + j] - img[(py + i) * w + px + j]).abs();
                    assert!(e < 1e-5, "block ({px}, {py}) pixel ({j}, {i}) off by {e}");
                }
            }
            // orthonormal: the spectrum carries the block's energy
            let energy: f32 = spec.coef[py * pw + px].iter().map(|c| c * c).sum();
            let direct: f32 = (0..B2)
                .map(|k| img[(py + k / BLOCK) * w + px + k % BLOCK].powi(2))
                .sum();
            assert!((energy - direct).abs() < 1e-4 * direct.max(1.0));
        }
    }

    #[test]
    fn haar_is_orthonormal_and_gathering_fuses_its_first_level() {
        let (w, h) = (16, 16);
        let img = pseudo_random(w * h, 7);
        let spec = Spectra::new(&img, w, h, &dct_matrix());
        for n in [1usize, 2, 4, 16, 64] {
            let members: Vec<u32> = (0..n as u32)
                .map(|i| (i * 7) % spec.coef.len() as u32)
                .collect();
            let original: Vec<[f32; B2]> = members.iter().map(|&m| spec.coef[m as usize]).collect();
            let mut plain = original.clone();
            haar_forward(&mut plain);
            let mut fused = vec![[0.0; B2]; n];
            gather_haar(&mut fused, &spec, &members);
            let energy = |s: &[[f32; B2]]| s.iter().flatten().map(|c| c * c).sum::<f32>();
            assert!((energy(&plain) - energy(&original)).abs() < 1e-4 * energy(&original));
            for (a, b) in plain.iter().flatten().zip(fused.iter().flatten()) {
                assert!((a - b).abs() < 1e-6);
            }
            haar_inverse(&mut fused);
            for (a, b) in fused.iter().flatten().zip(original.iter().flatten()) {
                assert!((a - b).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn matches_keep_the_nearest_and_the_reference_first() {
        let mut m = Matches::new(1, 4, 10.0);
        m.offer(0, -1.0, 99);
        for (d, p) in [
            (5.0, 1),
            (3.0, 2),
            (8.0, 3),
            (1.0, 4),
            (12.0, 5),
            (2.0, 6),
            (4.0, 7),
        ] {
            m.offer(0, d, p);
        }
        let (mut order, mut out) = (Vec::new(), Vec::new());
        m.group(0, &mut order, &mut out);
        assert_eq!(out, vec![99, 4, 6, 2]);
    }
}
