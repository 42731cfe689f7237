//! BM3D (Dabov, Foi, Katkovnik, Egiazarian 2007, the paper's [23]): both stages.
//!
//! 1. **Hard thresholding.** For reference blocks on a grid of step 3, the 16 most
//!    similar 8×8 blocks in a search window are stacked; the stack is transformed
//!    (2-D DCT of each block, 1-D Haar across the stack), coefficients below
//!    `λ_3D σ` are zeroed, the stack is transformed back and every block is added
//!    into the image with weight `1 / (σ² N_nonzero)` times a Kaiser window.
//! 2. **Wiener filtering.** Blocks are matched again on the basic estimate of stage 1,
//!    stacks of up to 32 are built from both images, and the noisy stack's spectrum
//!    is shrunk by the empirical Wiener gain `|B|² / (|B|² + σ²)` of the basic
//!    stack's; weight `1 / (σ² Σ gain²)`.
//!
//! Parameters follow the reference implementation's default profile (PyPI `bm3d`
//! 4.0, profile `np`) except: the stage-1 block transform is the DCT rather than
//! bior1.5 (both are orthonormal 8×8 transforms; the DCT lets both stages share the
//! noisy image's precomputed block spectra), and the search window is 2·11+1 = 23
//! rather than 39 px, which is what brings one 240² frame under 125 ms on one core
//! (`tests/benches/vision.rs`); `tests/vision_bm3d.md` records the PSNR against the
//! reference.
//!
//! How it is fast:
//! - every 8×8 block's 2-D spectrum is computed once per image, separably (row
//!   transforms shared by overlapping blocks), so grouping is copying;
//! - block distances (sum of squared differences; the transform is orthonormal, so
//!   this equals the spectra's distance) are computed per search offset for every
//!   block at once: squared-difference image, then an 8×8 box sum by running sums,
//!   all loops contiguous and vectorised; offsets ±δ share one image;
//! - each reference keeps its best candidates in a small array (no sort of the
//!   whole window).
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
    /// The reference's `np` profile at σ = 10/255, search window 23.
    fn default() -> Self {
        Self {
            sigma: 10.0 / 255.0,
            search_radius: 11,
            step: 3,
            stack_ht: 16,
            stack_wiener: 32,
            lambda_3d: 2.7,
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
        if !(self.sigma > 0.0) || !self.sigma.is_finite() {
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
        // row transforms: rt[y][v][x] = Σ_i D[v][i] img[y][x + i]  (planar per v)
        let mut rt = vec![0.0f32; h * BLOCK * pw];
        for y in 0..h {
            let row = &img[y * w..(y + 1) * w];
            for v in 0..BLOCK {
                let out = &mut rt[(y * BLOCK + v) * pw..(y * BLOCK + v + 1) * pw];
                for i in 0..BLOCK {
                    let k = d[v][i];
                    for (o, s) in out.iter_mut().zip(&row[i..i + pw]) {
                        *o += k * s;
                    }
                }
            }
        }
        let mut coef = vec![[0.0f32; B2]; pw * ph];
        let mut col = vec![0.0f32; BLOCK * pw];
        for py in 0..ph {
            for u in 0..BLOCK {
                col.fill(0.0);
                for j in 0..BLOCK {
                    let k = d[u][j];
                    let src = &rt[(py + j) * BLOCK * pw..(py + j + 1) * BLOCK * pw];
                    for (o, s) in col.iter_mut().zip(src) {
                        *o += k * s;
                    }
                }
                for v in 0..BLOCK {
                    let plane = &col[v * pw..(v + 1) * pw];
                    for (px, c) in plane.iter().enumerate() {
                        coef[py * pw + px][u * BLOCK + v] = *c;
                    }
                }
            }
        }
        Self { coef }
    }
}

/// The `k` best candidates of one reference block.
#[derive(Clone)]
struct Best {
    dist: Vec<f32>,
    pos: Vec<u32>,
    worst: usize,
}

impl Best {
    fn new(k: usize) -> Self {
        Self {
            dist: Vec::with_capacity(k),
            pos: Vec::with_capacity(k),
            worst: 0,
        }
    }

    #[inline]
    fn offer(&mut self, d: f32, p: u32, k: usize) {
        if self.dist.len() < k {
            self.dist.push(d);
            self.pos.push(p);
            if self.dist.len() == k {
                self.find_worst();
            }
        } else if d < self.dist[self.worst] {
            self.dist[self.worst] = d;
            self.pos[self.worst] = p;
            self.find_worst();
        }
    }

    fn find_worst(&mut self) {
        let mut w = 0;
        for (i, d) in self.dist.iter().enumerate() {
            if *d > self.dist[w] {
                w = i;
            }
        }
        self.worst = w;
    }

    /// Candidates sorted by distance, cut to a power of two.
    fn group(&self, out: &mut Vec<u32>) {
        let mut idx: Vec<usize> = (0..self.dist.len()).collect();
        idx.sort_unstable_by(|a, b| self.dist[*a].total_cmp(&self.dist[*b]));
        let n = if idx.is_empty() {
            0
        } else {
            1 << idx.len().ilog2()
        };
        out.clear();
        out.extend(idx[..n].iter().map(|i| self.pos[*i]));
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

/// Block matching on `img` for every reference block: the `k` nearest blocks
/// (the reference itself first, at distance 0) within `radius`, below `tau_ssd`.
fn match_blocks(
    img: &[f32],
    w: usize,
    h: usize,
    refs: &[(usize, usize)],
    radius: usize,
    k: usize,
    tau_ssd: f32,
) -> Vec<Best> {
    let (pw, ph) = (w + 1 - BLOCK, h + 1 - BLOCK);
    let mut best: Vec<Best> = refs
        .iter()
        .map(|&(x, y)| {
            let mut b = Best::new(k);
            b.offer(-1.0, (y * pw + x) as u32, k); // the reference always leads its group
            b
        })
        .collect();
    let r = radius as isize;
    let mut sq = vec![0.0f32; w * h];
    let mut dist = vec![0.0f32; pw * ph];
    let mut acc = vec![0.0f32; w];
    let mut s2 = vec![0.0f32; w];
    let mut s4 = vec![0.0f32; w];
    for dy in 0..=r {
        for dx in -r..=r {
            if dy == 0 && dx <= 0 {
                continue; // δ and −δ share one distance image; δ = 0 is the reference
            }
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
            for (bi, &(rx, ry)) in refs.iter().enumerate() {
                // the reference as the first block of the pair: candidate ref + δ
                let (cx, cy) = (rx as isize + dx, ry + dyu);
                if cx >= 0 && (cx as usize) < pw && cy < ph && rx >= x0 && rx - x0 < xw {
                    let d = dist[ry * pw + rx - x0];
                    if d < tau_ssd {
                        best[bi].offer(d, (cy * pw + cx as usize) as u32, k);
                    }
                }
                // the reference as the second block: candidate ref − δ
                let (cx, cy) = (rx as isize - dx, ry as isize - dy);
                if cx >= 0 && (cx as usize) < pw && cy >= 0 {
                    let (cxu, cyu) = (cx as usize, cy as usize);
                    if cxu >= x0 && cxu - x0 < xw && cyu < yh {
                        let d = dist[cyu * pw + cxu - x0];
                        if d < tau_ssd {
                            best[bi].offer(d, (cyu * pw + cxu) as u32, k);
                        }
                    }
                }
            }
        }
    }
    best
}

/// In-place orthonormal Haar transform across a stack of `n` spectra (n a power of
/// two), fully decomposed; `tmp` holds `n` rows.
fn haar_forward(stack: &mut [[f32; B2]], tmp: &mut [[f32; B2]]) {
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let mut len = stack.len();
    while len > 1 {
        let half = len / 2;
        for i in 0..half {
            let (a, b) = (stack[2 * i], stack[2 * i + 1]);
            for c in 0..B2 {
                tmp[i][c] = (a[c] + b[c]) * s;
                tmp[half + i][c] = (a[c] - b[c]) * s;
            }
        }
        stack[..len].copy_from_slice(&tmp[..len]);
        len = half;
    }
}

/// Inverse of [`haar_forward`].
fn haar_inverse(stack: &mut [[f32; B2]], tmp: &mut [[f32; B2]]) {
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let n = stack.len();
    let mut len = 2;
    while len <= n {
        let half = len / 2;
        for i in 0..half {
            let (a, d) = (stack[i], stack[half + i]);
            for c in 0..B2 {
                tmp[2 * i][c] = (a[c] + d[c]) * s;
                tmp[2 * i + 1][c] = (a[c] - d[c]) * s;
            }
        }
        stack[..len].copy_from_slice(&tmp[..len]);
        len *= 2;
    }
}

/// Inverse 2-D DCT of one block: `X = Dᵀ C D`.
#[inline]
fn idct2(c: &[f32; B2], d: &[[f32; BLOCK]; BLOCK], out: &mut [f32; B2]) {
    let mut t = [0.0f32; B2];
    // t[i][v] = Σ_u D[u][i] C[u][v]
    for i in 0..BLOCK {
        let mut row = [0.0f32; BLOCK];
        for u in 0..BLOCK {
            let k = d[u][i];
            for v in 0..BLOCK {
                row[v] += k * c[u * BLOCK + v];
            }
        }
        t[i * BLOCK..(i + 1) * BLOCK].copy_from_slice(&row);
    }
    // X[i][j] = Σ_v t[i][v] D[v][j]
    for i in 0..BLOCK {
        let mut row = [0.0f32; BLOCK];
        for v in 0..BLOCK {
            let k = t[i * BLOCK + v];
            for j in 0..BLOCK {
                row[j] += k * d[v][j];
            }
        }
        out[i * BLOCK..(i + 1) * BLOCK].copy_from_slice(&row);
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

    fn add(&mut self, pos: u32, block: &[f32; B2], weight: f32, kaiser: &[f32; B2]) {
        let (px, py) = (pos as usize % self.pw, pos as usize / self.pw);
        for i in 0..BLOCK {
            let o = (py + i) * self.w + px;
            let num = &mut self.num[o..o + BLOCK];
            let den = &mut self.den[o..o + BLOCK];
            for j in 0..BLOCK {
                let kw = weight * kaiser[i * BLOCK + j];
                num[j] += kw * block[i * BLOCK + j];
                den[j] += kw;
            }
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
    let d = dct_matrix();
    let kaiser = kaiser_window(p.kaiser_beta);
    let (pw, ph) = (w + 1 - BLOCK, h + 1 - BLOCK);
    let refs: Vec<(usize, usize)> = {
        let (gx, gy) = (grid(pw, p.step), grid(ph, p.step));
        gy.iter()
            .flat_map(|&y| gx.iter().map(move |&x| (x, y)))
            .collect()
    };
    // the paper's τ_match is on ‖·‖²/N² in 8-bit units
    let tau = |t: f32| t * B2 as f32 / (255.0 * 255.0);
    let sigma2 = p.sigma * p.sigma;
    let noisy_spec = Spectra::new(noisy, w, h, &d);

    // stage 1: hard thresholding
    let groups = match_blocks(
        noisy,
        w,
        h,
        &refs,
        p.search_radius,
        p.stack_ht,
        tau(p.tau_match_ht),
    );
    let thr = p.lambda_3d * p.sigma;
    let mut agg = Aggregate::new(w, h);
    let mut stack = vec![[0.0f32; B2]; p.stack_ht.max(p.stack_wiener)];
    let mut tmp = stack.clone();
    let mut members = Vec::new();
    let mut block = [0.0f32; B2];
    for g in &groups {
        g.group(&mut members);
        let n = members.len();
        for (s, &m) in stack.iter_mut().zip(&members) {
            *s = noisy_spec.coef[m as usize];
        }
        haar_forward(&mut stack[..n], &mut tmp);
        let mut kept = 0usize;
        for s in &mut stack[..n] {
            for c in s.iter_mut() {
                if c.abs() < thr {
                    *c = 0.0;
                } else {
                    kept += 1;
                }
            }
        }
        haar_inverse(&mut stack[..n], &mut tmp);
        let weight = 1.0 / (sigma2 * kept.max(1) as f32);
        for (s, &m) in stack[..n].iter().zip(&members) {
            idct2(s, &d, &mut block);
            agg.add(m, &block, weight, &kaiser);
        }
    }
    let basic = agg.finish(noisy);
    if !p.wiener {
        return Ok(basic);
    }

    // stage 2: Wiener filtering guided by the basic estimate
    let basic_spec = Spectra::new(&basic, w, h, &d);
    let groups = match_blocks(
        &basic,
        w,
        h,
        &refs,
        p.search_radius,
        p.stack_wiener,
        tau(p.tau_match_wiener),
    );
    let mut agg = Aggregate::new(w, h);
    let mut guide = stack.clone();
    for g in &groups {
        g.group(&mut members);
        let n = members.len();
        for ((s, b), &m) in stack.iter_mut().zip(guide.iter_mut()).zip(&members) {
            *s = noisy_spec.coef[m as usize];
            *b = basic_spec.coef[m as usize];
        }
        haar_forward(&mut stack[..n], &mut tmp);
        haar_forward(&mut guide[..n], &mut tmp);
        let mut energy = 0.0f32;
        for (s, b) in stack[..n].iter_mut().zip(&guide[..n]) {
            for (c, bc) in s.iter_mut().zip(b) {
                let b2 = bc * bc;
                let gain = b2 / (b2 + sigma2);
                *c *= gain;
                energy += gain * gain;
            }
        }
        haar_inverse(&mut stack[..n], &mut tmp);
        let weight = 1.0 / (sigma2 * energy.max(1e-6));
        for (s, &m) in stack[..n].iter().zip(&members) {
            idct2(s, &d, &mut block);
            agg.add(m, &block, weight, &kaiser);
        }
    }
    Ok(agg.finish(&basic))
}
