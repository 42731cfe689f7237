//! The paper's analytic coplanar P4P (Sections 4.2–4.3, equations 10–26, Appendix A).
//!
//! Four control points `C1 C2 C3 C4` forming a rectangle (`C1C2 = D1`, `C1C4 = D2`,
//! `C1C3` the diagonal) are seen along unit rays `r1..r4` from the centre of projection
//! `O`. With `x = |OC1|`, `γ1, γ2, γ3` the angles between `r1` and `r2, r3, r4`, and the
//! feet `H_i` of the perpendiculars from `C1` onto the rays `OC2, OC3, OC4`, the paper
//! writes `|H_i C_{i+1}| = k_i x` (its text calls these `C1H_i`; `C1H_i` is `x sin γ_i`).
//! Then `OC2 = x (cos γ1 + k1) r2` and so on (equation 24).
//!
//! Corrections made here to the printed text (each checked on exact synthetic
//! projections by `tests/pose/p4p.rs`):
//! - (A1) `b1 = cos γ2 − cos γ1 (r2·r3)`: the text prints `cos² γ2`; (A4) likewise
//!   `b2 = cos γ2 − cos γ3 (r4·r3)`.
//! - (A4) `a2 = D2² / (D1² + D2²)`: the text repeats `D1²`; the angle at `C1` in the
//!   triangle `C1C4C3` has cosine `D2 / √(D1² + D2²)`.
//! - (A7) re-derived from (21): `m k1 k3 + n3 k1 + p k3 + q = 0` with `m = r2·r4`,
//!   `n3 = cos γ3 m − cos γ1`, `p = cos γ1 m − cos γ3`,
//!   `q = cos γ1 cos γ3 m − cos² γ1 + sin² γ3`: as printed.
//! - (A8) re-derived by substituting `k1 = (a1 k² + b1 k + c1)/(d1 k + e1)` and
//!   `k3 = (a2 k² + b2 k + c2)/(d2 k + e2)` into (A7) and multiplying by both
//!   denominators: `g3 = m (a1 b2 + a2 b1) + n3 a1 d2 + p a2 d1`; the text prints
//!   `n3 (a1 d2 + a2 d1)`. `f3, h3, i3, j3` are as printed.
//! - (23) has a null space of dimension two (three equations, five unknowns), so "the
//!   unique solution" needs a choice: among the combinations of the two null vectors
//!   we take the one of the form `(k⁴, k³, k², k, 1)`. Writing the null space with
//!   components 3 and 4 as free coordinates `(k, 1)` makes component 2 linear in `k`,
//!   and `v2 = k²` is a quadratic; of its (at most two) roots we keep the one that also
//!   best satisfies `v1 = k³`, `v0 = k⁴` and the three quartics, with positive depths.
//!   With noise the discriminant may dip below zero: we then take the double root.
//! - (26) gives the axes of A in C as columns; in the convention of (8)
//!   (`C_A = R_CA (C_C − t_CA)`) that matrix is `R_CAᵀ`. With noise `C1C2` and `C1C4`
//!   are not exactly orthogonal, so the second column is made orthogonal to the first
//!   (Gram-Schmidt) to keep `R_CF` a rotation.

use nalgebra::{Matrix3, Matrix3x5, Matrix5, Vector3, Vector5};

use super::{Error, Result};

/// The paper's coefficients of one frame (Appendix A), kept for inspection in tests.
#[derive(Debug, Clone, Copy)]
pub struct Coefficients {
    /// rows `(f_i, g_i, h_i, i_i, j_i)` of equation (23)
    pub rows: [[f64; 5]; 3],
    /// `(a1, b1, c1, d1, e1)` of (A1)
    pub t1: [f64; 5],
    /// `(a2, b2, c2, d2, e2)` of (A4)
    pub t2: [f64; 5],
}

/// One triangle's `(a, b, c, d, e)` of (A1) (or (A4)) and its row of (23) by (A2)–(A3)
/// (or (A5)–(A6)), from its `a` and `d = r_k · r_3` and the cosines and sines² of the
/// angles at C1: `cg`, `s` of its own side's ray, `cg2`, `s2` of the diagonal's.
fn triangle(a: f64, dd: f64, cg: f64, cg2: f64, s2: f64, s: f64) -> ([f64; 5], [f64; 5]) {
    let b = cg2 - cg * dd; // corrected: the text prints cos² γ2
    let c = a * s2 - cg * cg2 * dd + cg2 * cg2 + cg * cg - 1.0;
    let e = cg2 * dd - cg;
    // (A2): k1² = a k2² + n, from (11)/(12)
    let n = a * s2 - s;
    // (A3): square (17) and use (A2)
    let row = [
        a * a - a * dd * dd,
        2.0 * (a * b - a * dd * e),
        b * b + 2.0 * a * c - a * e * e - n * dd * dd,
        2.0 * (b * c - n * dd * e),
        c * c - n * e * e,
    ];
    ([a, b, c, dd, e], row)
}

/// Appendix A: the coefficients of (17)–(22) from the rays and the rectangle's sides.
#[must_use]
pub fn coefficients(r: &[Vector3<f64>; 4], d1_mm: f64, d2_mm: f64) -> Coefficients {
    let (cg1, cg2, cg3) = (r[0].dot(&r[1]), r[0].dot(&r[2]), r[0].dot(&r[3]));
    let (s1, s2, s3) = (1.0 - cg1 * cg1, 1.0 - cg2 * cg2, 1.0 - cg3 * cg3); // sin²
    let diag2 = d1_mm * d1_mm + d2_mm * d2_mm;
    // (A1)–(A3): triangle C1C2C3, from (16)
    let (t1, row1) = triangle(d1_mm * d1_mm / diag2, r[1].dot(&r[2]), cg1, cg2, s2, s1);
    // (A4)–(A6): triangle C1C4C3
    // corrected: the text prints D1² in a2
    let (t2, row2) = triangle(d2_mm * d2_mm / diag2, r[3].dot(&r[2]), cg3, cg2, s2, s3);
    let [a1, b1, c1, dd1, e1] = t1;
    let [a2, b2, c2, dd2, e2] = t2;
    // (A7), re-derived from (21)
    let m = r[1].dot(&r[3]);
    let n3 = cg3 * m - cg1;
    let p = cg1 * m - cg3;
    let q = cg1 * cg3 * m - cg1 * cg1 + s3;
    // (A8), re-derived; g3 corrected
    let row3 = [
        a1 * a2 * m,
        m * (a1 * b2 + a2 * b1) + n3 * a1 * dd2 + p * a2 * dd1,
        m * (a1 * c2 + a2 * c1 + b1 * b2)
            + n3 * (a1 * e2 + b1 * dd2)
            + p * (a2 * e1 + b2 * dd1)
            + q * dd1 * dd2,
        m * (b1 * c2 + b2 * c1)
            + n3 * (c1 * dd2 + b1 * e2)
            + p * (c2 * dd1 + b2 * e1)
            + q * (e1 * dd2 + dd1 * e2),
        m * c1 * c2 + n3 * c1 * e2 + p * e1 * c2 + q * e1 * e2,
    ];
    Coefficients {
        rows: [row1, row2, row3],
        t1,
        t2,
    }
}

/// Solves the coplanar P4P: the positions `OC1..OC4` in the camera frame (equation 24).
///
/// `rays` are unit vectors towards `C1..C4` in the order `C1C2 = D1`, `C1C4 = D2`.
pub fn solve_rectangle(
    rays: &[Vector3<f64>; 4],
    d1_mm: f64,
    d2_mm: f64,
) -> Result<[Vector3<f64>; 4]> {
    let start = start_of_polish(rays, d1_mm, d2_mm)?;
    // The quartics' common root is sensitive to pixel noise (the three are nearly
    // tangent there): a 0.1 px error can move the corners by millimetres while the true
    // k2 would leave them within 0.1 mm. So k2 is finally polished on the rectangle
    // misfit itself, by safeguarded Newton steps with the misfit's first and second
    // derivatives carried through (17), (19), (11), (24) ([`Jet`]). They replaced
    // central differences (three misfit evaluations per step; perf put the polish at
    // over a third of `paper_p4p_solve_noisy_240`'s 2.3 µs): one evaluation per step
    // (three steps and a last unchecked one on the noisy bench frame). Where the
    // differences' polish had reached the minimum, this one ends at the same one
    // (`tests` below); where rounding of the misfit had stopped it short (on the noisy
    // bench frame 2e-11 in k2, 2e-8° in pitch), this one goes on to the minimum.
    let k2 = start
        .best
        .map(|(k2, at)| polish_misfit(&start.sides, k2, at));
    k2.and_then(|k2| points_of_k2(rays, start.cos_gamma, &start.co, k2, d1_mm))
        .ok_or_else(no_positive_root)
}

fn no_positive_root() -> Error {
    Error::Degenerate {
        reason: "no root of equation (23) gives positive depths for all four points".into(),
    }
}

/// Where the misfit polish of [`solve_rectangle`] starts.
struct PolishStart {
    co: Coefficients,
    /// `cos γ1..3` of (24)
    cos_gamma: [f64; 3],
    sides: RaySides,
    /// the candidate root of (23) with the smallest misfit, if any has positive depths,
    /// and its misfit with derivatives
    best: Option<(f64, Jet)>,
}

/// (23) and its candidate roots, each also polished on the quartics.
fn start_of_polish(rays: &[Vector3<f64>; 4], d1_mm: f64, d2_mm: f64) -> Result<PolishStart> {
    let co = coefficients(rays, d1_mm, d2_mm);
    // (23): the null space of the 3×5 matrix, with components 3 and 4 as its
    // coordinates. (Rows are scaled to unit norm first, which leaves the null space
    // unchanged.)
    let mut a = Matrix3x5::zeros();
    for (i, row) in co.rows.iter().enumerate() {
        let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(Error::Degenerate {
                reason: format!("equation (23) row {} is {row:?}", i + 1),
            });
        }
        for (j, v) in row.iter().enumerate() {
            a[(i, j)] = v / norm;
        }
    }
    let (pa, pb) = null_space_with_k_tail(&a)?;
    // v2 = k²: k² − pa2 k − pb2 = 0
    let disc = pa[2] * pa[2] + 4.0 * pb[2];
    let (roots, n_roots) = if disc > 0.0 {
        let s = disc.sqrt();
        ([0.5 * (pa[2] + s), 0.5 * (pa[2] - s)], 2)
    } else {
        ([0.5 * pa[2], 0.0], 1)
    };
    // With noise the three quartics have no common root: each root is also polished
    // to the least-squares common root of the (row-normalised) quartics by Newton steps,
    // and among all candidates the one whose four points best form the profile's
    // rectangle (the sides not used by (11)–(21): C2C3, C3C4, and the right angle at C1)
    // is kept.
    let rows: [[f64; 5]; 3] = [0, 1, 2].map(|i| [0, 1, 2, 3, 4].map(|j| a[(i, j)]));
    // the ray angles of (24), once for all evaluations of the misfit
    let cos_gamma = [
        rays[0].dot(&rays[1]),
        rays[0].dot(&rays[2]),
        rays[0].dot(&rays[3]),
    ];
    let sides = RaySides::new(rays, cos_gamma, &co, d1_mm, d2_mm);
    // The roots' misfits (with the derivatives the polish starts from) are evaluated
    // before the quartics' polish: they do not depend on it, and the processor overlaps
    // them with its chain of dependent steps.
    let at_roots = roots.map(|k2| sides.misfit_jet(k2));
    let polished = polish_common_roots(&rows, roots);
    let mut best: Option<(f64, Jet)> = None;
    for i in 0..n_roots {
        for (k2, at) in [
            (roots[i], at_roots[i]),
            (polished[i], sides.misfit_jet(polished[i])),
        ] {
            let Some(at) = at else {
                continue;
            };
            if best.is_none_or(|(_, b)| at.v < b.v) {
                best = Some((k2, at));
            }
        }
    }
    Ok(PolishStart {
        co,
        cos_gamma,
        sides,
        best,
    })
}

/// Safeguarded Newton on the rectangle misfit from `k2`: a step is taken only if it
/// lowers the misfit (halved up to four times), and the search stops when it no longer
/// can or the step is at rounding level.
fn polish_misfit(sides: &RaySides, mut k2: f64, mut at: Jet) -> f64 {
    // the misfit's rounding: sides of tens of mm from square roots of sums of squares
    let rounding = 1e-15 * (sides.d1_mm * sides.d1_mm + sides.d2_mm * sides.d2_mm);
    // the last step taken whole (not halved), for the rate of convergence
    let mut last_whole: Option<f64> = None;
    // six evaluated steps (as the central differences had), then a last unchecked one
    for evaluated in 0..=6 {
        if !(at.dd > 0.0) {
            break;
        }
        let mut step = at.d / at.dd;
        // Converging quadratically, the error after this step is about
        // step³ / last_whole² (the step after a whole one is about C · last², the error
        // after it C · step²): when that is far below rounding, or the step itself is,
        // it is taken without an evaluation to check it (one evaluation of the three
        // to five of a noisy frame).
        let scale = 1.0 + k2.abs();
        let converged = step.abs() < 1e-9 * scale
            || last_whole.is_some_and(|last| {
                step.abs() < 1e-6 * scale && step.abs().powi(3) < 1e-13 * scale * last * last
            });
        if converged {
            return k2 - step;
        }
        if evaluated == 6 {
            break;
        }
        let mut improved = false;
        last_whole = None;
        for halving in 0..4 {
            // Near the minimum the decrease (½ f'' step²) sinks below the misfit's
            // rounding: a step that flattens the slope without raising the
            // misfit beyond that rounding is taken too, so the polish ends at the minimum rather
            // than where rounding first hides the decrease (the central differences'
            // polish stopped up to 2e-11 in k2 short, 2e-8° on the noisy bench frame).
            let better = |j: &Jet| j.v < at.v || (j.d.abs() < at.d.abs() && j.v <= at.v + rounding);
            if let Some(next) = sides.misfit_jet(k2 - step).filter(better) {
                (k2, at) = (k2 - step, next);
                improved = true;
                if halving == 0 {
                    last_whole = Some(step);
                }
                break;
            }
            step *= 0.5;
        }
        if !improved || step.abs() < 1e-12 * (1.0 + k2.abs()) {
            break;
        }
    }
    k2
}

/// The null space of (23) as `v(k) = k p_a + p_b` with `v3 = k`, `v4 = 1`.
///
/// With the rows of `a` of full rank, that is `p_a = (−M⁻¹ a₃, 1, 0)`,
/// `p_b = (−M⁻¹ a₄, 0, 1)` for `M` the first three columns: a 3×3 inverse instead of
/// the SVD, which took 0.6 µs of the 1.2 µs P4P (`cargo bench --bench pose`). The
/// SVD's refusal test, `det` of the projector's tail `= det(M)² / det(a aᵀ)` (the tail
/// of an orthonormal null basis has `|det| = |det M| / √det(a aᵀ)`), is computed the
/// same way; near its threshold, or with the rows nearly dependent, the SVD decides.
fn null_space_with_k_tail(a: &Matrix3x5<f64>) -> Result<(Vector5<f64>, Vector5<f64>)> {
    let m: Matrix3<f64> = a.fixed_columns::<3>(0).into_owned();
    let gram_det = (a * a.transpose()).determinant();
    let det_m = m.determinant();
    let tail_det = det_m * det_m / gram_det;
    if gram_det > 1e-6 && tail_det > 1e-6 {
        if let Some(inv) = m.try_inverse() {
            let x3 = -(inv * a.column(3));
            let x4 = -(inv * a.column(4));
            return Ok((
                Vector5::new(x3[0], x3[1], x3[2], 1.0, 0.0),
                Vector5::new(x4[0], x4[1], x4[2], 0.0, 1.0),
            ));
        }
    }
    null_space_by_svd(a)
}

/// [`null_space_with_k_tail`] by SVD, for rows near rank deficiency. The thin SVD gives
/// the row space (right singular vectors of the non-zero singular values); the null
/// space is its orthogonal complement, spanned by the columns of the projector
/// `P = I − VᵀV`. Its columns 3 and 4 are the two null vectors, re-expressed with
/// `(v3, v4)` as coordinates: `p = N B⁻¹`.
fn null_space_by_svd(a: &Matrix3x5<f64>) -> Result<(Vector5<f64>, Vector5<f64>)> {
    let svd = a.svd_unordered(false, true);
    let vt = svd.v_t.ok_or_else(|| Error::Degenerate {
        reason: "svd of equation (23) failed".into(),
    })?;
    let largest = svd.singular_values.max();
    let mut projector = Matrix5::identity();
    for (i, sv) in svd.singular_values.iter().enumerate() {
        if *sv > 1e-12 * largest {
            let v = vt.row(i).transpose();
            projector -= v * v.transpose();
        }
    }
    let (na, nb) = (
        projector.column(3).into_owned(),
        projector.column(4).into_owned(),
    );
    let det = na[3] * nb[4] - nb[3] * na[4];
    if det.is_nan() || det.abs() <= 1e-12 {
        return Err(Error::Degenerate {
            reason: format!("null space of (23) has no (k, 1) tail (det {det:.3e})"),
        });
    }
    let pa = (na * nb[4] - nb * na[4]) / det;
    let pb = (nb * na[3] - na * nb[3]) / det;
    Ok((pa, pb))
}

/// Minimises `Σ q_i(k)²` over the three quartics of (23) by Newton steps from each of
/// the two roots. The two are interleaved, each with its own steps and stop, so the
/// processor overlaps their chains of dependent operations (each root alone was a
/// tenth of the noisy frame's P4P; the spurious root often takes all eight steps).
fn polish_common_roots(rows: &[[f64; 5]; 3], mut k: [f64; 2]) -> [f64; 2] {
    let mut done = [false; 2];
    for _ in 0..8 {
        for (k, done) in k.iter_mut().zip(&mut done) {
            if *done {
                continue;
            }
            let (mut d1, mut d2) = (0.0, 0.0);
            for r in rows {
                let q = (((r[0] * *k + r[1]) * *k + r[2]) * *k + r[3]) * *k + r[4];
                let dq = ((4.0 * r[0] * *k + 3.0 * r[1]) * *k + 2.0 * r[2]) * *k + r[3];
                let ddq = (12.0 * r[0] * *k + 6.0 * r[1]) * *k + 2.0 * r[2];
                d1 += q * dq;
                d2 += dq * dq + q * ddq;
            }
            if !(d2 > 0.0) {
                *done = true;
                continue;
            }
            let step = d1 / d2;
            *k -= step;
            // Newton converges quadratically: after a step of 1e-12 the next is at
            // rounding (the bound was 1e-15, which rounding kept most steps from
            // reaching)
            *done = step.abs() < 1e-12 * (1.0 + k.abs());
        }
        if done == [true; 2] {
            break;
        }
    }
    k
}

/// A function of `k2` with its first and second derivatives (forward mode, second
/// order): the misfit's Newton steps need `f'` and `f''` exactly.
#[derive(Debug, Clone, Copy)]
struct Jet {
    v: f64,
    d: f64,
    dd: f64,
}

impl Jet {
    const fn constant(v: f64) -> Self {
        Self { v, d: 0.0, dd: 0.0 }
    }

    /// `c / √a`: with `u = a'/a`, `g' = −½ g u`, `g'' = g (¾ u² − ½ a''/a)`; the square
    /// root and `1/a` run side by side.
    fn scaled_inverse_sqrt(self, c: f64) -> Self {
        let (root, inv) = (self.v.sqrt(), 1.0 / self.v);
        let v = c * root * inv;
        let u = self.d * inv;
        Self {
            v,
            d: -0.5 * v * u,
            dd: v * (0.75 * u * u - 0.5 * self.dd * inv),
        }
    }

    fn add(self, o: Self) -> Self {
        Self {
            v: self.v + o.v,
            d: self.d + o.d,
            dd: self.dd + o.dd,
        }
    }

    fn sub(self, o: Self) -> Self {
        Self {
            v: self.v - o.v,
            d: self.d - o.d,
            dd: self.dd - o.dd,
        }
    }

    fn scale(self, c: f64) -> Self {
        Self {
            v: self.v * c,
            d: self.d * c,
            dd: self.dd * c,
        }
    }

    fn mul(self, o: Self) -> Self {
        Self {
            v: self.v * o.v,
            d: self.d * o.v + self.v * o.d,
            dd: self.dd * o.v + 2.0 * self.d * o.d + self.v * o.dd,
        }
    }

    /// `self / o`: from `q o = self`, `q' = (a' − q o') / o`, `q'' = (a'' − 2 q' o' − q o'') / o`.
    fn div(self, o: Self) -> Self {
        // one division (their latency chained the misfit's evaluation)
        let r = 1.0 / o.v;
        let v = self.v * r;
        let d = (self.d - v * o.d) * r;
        Self {
            v,
            d,
            dd: (self.dd - 2.0 * d * o.d - v * o.dd) * r,
        }
    }

    /// From `s² = a`: `s' = a' / 2s`, `s'' = (a'' − 2 s'²) / 2s`.
    fn sqrt(self) -> Self {
        // 1/2s as s/2a: the square root and the division run side by side
        let v = self.v.sqrt();
        let half_over = 0.5 * v * (1.0 / self.v);
        let d = self.d * half_over;
        Self {
            v,
            d,
            dd: (self.dd - 2.0 * d * d) * half_over,
        }
    }
}

/// What the rectangle misfit of one `k2` needs from the rays, computed once per frame:
/// with unit rays, `|λ_j r_j − λ_i r_i|² = λ_i² + λ_j² − 2 λ_i λ_j (r_i·r_j)`, so the
/// misfit is a function of the four depths of (24) and six ray dot products.
struct RaySides {
    /// `cos γ1..3` of (24), with `sin² γ1` of (11)
    cos_gamma: [f64; 3],
    sin2_gamma1: f64,
    /// (A1), (A4): `k1`, `k3` as rational functions of `k2`, (17) and (19)
    t1: [f64; 5],
    t2: [f64; 5],
    /// `r2·r3`, `r3·r4`, `r2·r4`
    dot12: f64,
    dot23: f64,
    dot13: f64,
    d1_mm: f64,
    d2_mm: f64,
    inv_d1_mm: f64,
}

impl RaySides {
    fn new(
        rays: &[Vector3<f64>; 4],
        cos_gamma: [f64; 3],
        co: &Coefficients,
        d1_mm: f64,
        d2_mm: f64,
    ) -> Self {
        Self {
            cos_gamma,
            sin2_gamma1: 1.0 - cos_gamma[0] * cos_gamma[0],
            t1: co.t1,
            t2: co.t2,
            dot12: rays[1].dot(&rays[2]),
            dot23: rays[2].dot(&rays[3]),
            dot13: rays[1].dot(&rays[3]),
            d1_mm,
            d2_mm,
            inv_d1_mm: 1.0 / d1_mm,
        }
    }

    /// [`rectangle_misfit`] of the points of `k2` ([`points_of_k2`]), mm², with its
    /// derivatives by `k2`; `None` where those points are `None`.
    fn misfit_jet(&self, k2: f64) -> Option<Jet> {
        self.misfit_of(Jet {
            v: k2,
            d: 1.0,
            dd: 0.0,
        })
    }

    fn misfit_of(&self, k2: Jet) -> Option<Jet> {
        let [a1, b1, c1, d1, e1] = self.t1;
        let [a2, b2, c2, d2, e2] = self.t2;
        let [cg1, cg2, cg3] = self.cos_gamma;
        let c = Jet::constant;
        let den1 = k2.scale(d1).add(c(e1));
        let den3 = k2.scale(d2).add(c(e2));
        if den1.v.abs() < 1e-15 || den3.v.abs() < 1e-15 {
            return None;
        }
        let quadratic = |a: f64, b: f64, cc: f64| k2.mul(k2.scale(a).add(c(b))).add(c(cc));
        let k1 = quadratic(a1, b1, c1).div(den1); // (17)
        let k3 = quadratic(a2, b2, c2).div(den3); // (19)
        let x = c(self.sin2_gamma1)
            .add(k1.mul(k1))
            .scaled_inverse_sqrt(self.d1_mm); // (11)
        // (24): depths along r1..r4
        let l0 = x;
        let l1 = x.mul(k1.add(c(cg1)));
        let l2 = x.mul(k2.add(c(cg2)));
        let l3 = x.mul(k3.add(c(cg3)));
        if ![l0, l1, l2, l3]
            .iter()
            .all(|d| d.v.is_finite() && d.v > 0.0)
        {
            return None;
        }
        let side = |li: Jet, lj: Jet, dot: f64| {
            li.mul(li)
                .add(lj.mul(lj))
                .sub(li.mul(lj).scale(2.0 * dot))
                .sqrt()
        };
        let off = |s: Jet, d: f64| {
            let e = s.sub(c(d));
            e.mul(e)
        };
        // (C2 − C1)·(C4 − C1) / D1, the right angle at C1
        let right_angle = l1
            .mul(l3)
            .scale(self.dot13)
            .sub(l0.mul(l1).scale(cg1))
            .sub(l0.mul(l3).scale(cg3))
            .add(l0.mul(l0))
            .scale(self.inv_d1_mm);
        Some(
            off(side(l1, l2, self.dot12), self.d2_mm)
                .add(off(side(l2, l3, self.dot23), self.d1_mm))
                .add(off(side(l0, l3, cg3), self.d2_mm))
                .add(right_angle.mul(right_angle)),
        )
    }
}

/// How far four points are from the profile's rectangle, mm².
#[cfg(test)]
fn rectangle_misfit(c: &[Vector3<f64>; 4], d1_mm: f64, d2_mm: f64) -> f64 {
    let side = |i: usize, j: usize| (c[j] - c[i]).norm();
    let right_angle = (c[1] - c[0]).dot(&(c[3] - c[0])) / d1_mm;
    (side(1, 2) - d2_mm).powi(2)
        + (side(2, 3) - d1_mm).powi(2)
        + (side(0, 3) - d2_mm).powi(2)
        + right_angle * right_angle
}

/// `k1`, `k3` from (17) and (19), `x` from (11), the points from (24) for one `k2`; `None` when a
/// depth is not positive or a denominator vanishes.
#[must_use]
pub fn points_from_k2(
    rays: &[Vector3<f64>; 4],
    co: &Coefficients,
    k2: f64,
    d1_mm: f64,
) -> Option<[Vector3<f64>; 4]> {
    let cos_gamma = [
        rays[0].dot(&rays[1]),
        rays[0].dot(&rays[2]),
        rays[0].dot(&rays[3]),
    ];
    points_of_k2(rays, cos_gamma, co, k2, d1_mm)
}

/// [`points_from_k2`] with `cos γ1..3` given.
fn points_of_k2(
    rays: &[Vector3<f64>; 4],
    [cg1, cg2, cg3]: [f64; 3],
    co: &Coefficients,
    k2: f64,
    d1_mm: f64,
) -> Option<[Vector3<f64>; 4]> {
    let [a1, b1, c1, d1, e1] = co.t1;
    let [a2, b2, c2, d2, e2] = co.t2;
    let den1 = d1 * k2 + e1;
    let den3 = d2 * k2 + e2;
    if den1.abs() < 1e-15 || den3.abs() < 1e-15 {
        return None;
    }
    let k1 = (a1 * k2 * k2 + b1 * k2 + c1) / den1; // (17)
    let k3 = (a2 * k2 * k2 + b2 * k2 + c2) / den3; // (19)
    let x = d1_mm / ((1.0 - cg1 * cg1) + k1 * k1).sqrt(); // (11)
    let depths = [x, x * (cg1 + k1), x * (cg2 + k2), x * (cg3 + k3)]; // (24)
    if !depths.iter().all(|d| d.is_finite() && *d > 0.0) {
        return None;
    }
    Some([
        rays[0] * depths[0],
        rays[1] * depths[1],
        rays[2] * depths[2],
        rays[3] * depths[3],
    ])
}

/// The frame A of a rectangle from its four corners (any frame): origin at the centroid
/// (equation 25) and axes as columns (equation 26, `C1C2`, `C1C4` orthogonalised, and
/// their cross product).
pub fn rectangle_frame(c: &[Vector3<f64>; 4]) -> Result<(Matrix3<f64>, Vector3<f64>)> {
    let origin = (c[0] + c[1] + c[2] + c[3]) / 4.0; // (25)
    let x = c[1] - c[0];
    let y0 = c[3] - c[0];
    let xn = x.try_normalize(1e-12).ok_or_else(|| Error::Degenerate {
        reason: "rectangle side C1C2 has zero length".into(),
    })?;
    let y = y0 - xn * xn.dot(&y0);
    let yn = y
        .try_normalize(1e-9 * y0.norm().max(1e-300))
        .ok_or_else(|| Error::Degenerate {
            reason: "rectangle sides C1C2 and C1C4 are parallel".into(),
        })?;
    let z = xn.cross(&yn);
    Ok((Matrix3::from_columns(&[xn, yn, z]), origin))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The misfit polish before [`Jet`]: Newton steps with central differences on the
    /// misfit of the points (the code of session 2, kept as the reference).
    pub(super) fn polish_by_differences(
        start: &PolishStart,
        rays: &[Vector3<f64>; 4],
        d1: f64,
        d2: f64,
        k2: f64,
    ) -> f64 {
        let misfit = |k2: f64| {
            points_of_k2(rays, start.cos_gamma, &start.co, k2, d1)
                .map(|p| rectangle_misfit(&p, d1, d2))
        };
        let (mut k2, Some(mut score)) = (k2, misfit(k2)) else {
            return k2;
        };
        for _ in 0..6 {
            let h = 1e-6 * (1.0 + k2.abs());
            let (Some(fp), Some(fm)) = (misfit(k2 + h), misfit(k2 - h)) else {
                break;
            };
            let g = (fp - fm) / (2.0 * h);
            let c = (fp - 2.0 * score + fm) / (h * h);
            if !(c > 0.0) {
                break;
            }
            let mut step = g / c;
            let mut improved = false;
            for _ in 0..4 {
                if let Some(f) = misfit(k2 - step).filter(|f| *f < score) {
                    (score, k2) = (f, k2 - step);
                    improved = true;
                    break;
                }
                step *= 0.5;
            }
            if !improved || step.abs() < 1e-12 * (1.0 + k2.abs()) {
                break;
            }
        }
        k2
    }

    /// Rays to a 40 × 20 mm rectangle 30–45 mm from the camera, turned at random, each
    /// perturbed by `noise_rad`.
    fn noisy_rays(rng: &mut ChaCha8Rng, noise_rad: f64) -> ([Vector3<f64>; 4], f64, f64) {
        let (d1, d2) = (40.0, 20.0);
        let turn = Rotation3::from_euler_angles(
            rng.random_range(-0.6..0.6),
            rng.random_range(-0.6..0.6),
            rng.random_range(-3.0..3.0),
        );
        let centre = Vector3::new(
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(30.0..45.0),
        );
        let corners = [(0.0, 0.0), (d1, 0.0), (d1, d2), (0.0, d2)]
            .map(|(x, y)| turn * Vector3::new(x - d1 / 2.0, y - d2 / 2.0, 0.0) + centre);
        let rays = corners.map(|c| {
            let n = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            (c.normalize() + n * noise_rad).normalize()
        });
        (rays, d1, d2)
    }

    /// Where the differences' polish ended near a minimum (its Newton distance `|f'/f''|`
    /// below 1e-9), the analytic one ends at that minimum at least as closely (to 1e-12
    /// in `k2` or a slope at rounding, unless its six steps end further from a far
    /// start), the two within twice their distances, and its misfit is no higher.
    #[test]
    fn analytic_polish_ends_at_the_minimum_the_differences_approach() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (mut trials, mut near) = (0, 0);
        let mut worst_mm = 0.0f64;
        for trial in 0..2000 {
            let noise = [0.0, 1e-4, 3e-4, 1e-3][trial % 4];
            let (rays, d1, d2) = noisy_rays(&mut rng, noise);
            let Ok(start) = start_of_polish(&rays, d1, d2) else {
                continue;
            };
            let Some((k0, at0)) = start.best else {
                continue;
            };
            trials += 1;
            let k_old = polish_by_differences(&start, &rays, d1, d2, k0);
            let old = start.sides.misfit_jet(k_old).unwrap();
            let distance_old = (old.d / old.dd).abs();
            if !(old.dd > 0.0 && distance_old < 1e-9) {
                continue;
            }
            near += 1;
            let k_new = polish_misfit(&start.sides, k0, at0);
            let new = start.sides.misfit_jet(k_new).unwrap();
            let tolerance = 1e-12 * (1.0 + k_new.abs());
            assert!(
                (new.d / new.dd).abs() < tolerance.max(distance_old) || new.d.abs() < 1e-12,
                "{trial}: f' {:.3e} f'' {:.3e} at k2 {k_new}",
                new.d,
                new.dd
            );
            let distance_new = (new.d / new.dd).abs();
            assert!(
                (k_new - k_old).abs() <= 2.0 * (distance_old + distance_new) + tolerance,
                "{trial}: k2 {k_new} against {k_old} (Newton distance {distance_old:.3e})"
            );
            // no higher, up to the misfit's rounding (as in polish_misfit)
            let rounding = 1e-15 * (d1 * d1 + d2 * d2);
            assert!(
                new.v <= old.v + rounding,
                "{trial}: misfit {} against {}",
                new.v,
                old.v
            );
            let p_new = points_of_k2(&rays, start.cos_gamma, &start.co, k_new, d1).unwrap();
            let p_old = points_of_k2(&rays, start.cos_gamma, &start.co, k_old, d1).unwrap();
            let moved = (0..4)
                .map(|i| (p_new[i] - p_old[i]).norm())
                .fold(0.0, f64::max);
            worst_mm = worst_mm.max(moved);
        }
        eprintln!("{near} of {trials} near a minimum, corners moved up to {worst_mm:.3e} mm");
        assert!(near * 10 >= trials * 8, "only {near} of {trials}");
    }
}
