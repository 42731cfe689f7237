//! Levenberg-Marquardt on the reprojection error in the camera model, with analytic
//! Jacobians, and the covariance of the pose parameters.
//!
//! The parameters are the pose's own quantities `q = (θ, ψ, φ, t_x, t_y, t_z)` so the
//! covariance needs no change of variables: `R_CF = R_x(θ) R_y(φ) R_z(ψ)` (equation 5)
//! and a control point is at `p_C = R_CFᵀ p_F + t_CF` (equation 6 inverted). Its pixel
//! is `u(p_C)` with `∂u/∂p_C` from [`Camera::project_with_jacobian_fused`]; `∂p_C/∂θ =
//! (R_x' R_y R_z)ᵀ p_F` and likewise for `φ, ψ`; `∂p_C/∂t = I`. Gimbal lock (`φ = ±90°`)
//! is far outside a knee's range.
//!
//! The LM itself is the crate's one damped least-squares core, [`lsq`], on the 6×6
//! normal equations here.

use nalgebra::allocator::Allocator;
use nalgebra::{
    DefaultAllocator, Dim, Matrix2x3, Matrix3, Matrix6, SMatrix, Vector2, Vector3, Vector6,
};

use crate::camera::Camera;
use crate::geometry::{EulerDeg, Pose, rotation_from_euler};
use crate::lsq::{self, Normal};

/// One observation: a control point in F, its measured pixel and its 1σ (px).
#[derive(Debug, Clone, Copy)]
pub struct Observation {
    /// position in F, mm
    pub position_f: Vector3<f64>,
    /// measured raw (distorted) pixel
    pub uv: Vector2<f64>,
    /// 1σ of each pixel coordinate, px (the RMS of the two axes' when
    /// [`Self::whiten`] is anisotropic); the P4P's σ weighs by it
    pub sigma_px: f64,
    /// the pixel's covariance `C` = `[c_uu, c_uv, c_vv]`, px²
    pub cov: [f64; 3],
    /// `[l_uu, l_uv, l_vv]`: the upper-triangular `L` with `LᵀL = C_w⁻¹` of the
    /// covariance the refinement weighs by, `C_w` (`C` itself, or `C` with a floor:
    /// [`Self::with_weight_floor`]), which whitens its residual (`L r`);
    /// `[1/σ, 0, 1/σ]` for an isotropic σ
    pub whiten: [f64; 3],
}

/// The upper-triangular `L` with `LᵀL = C⁻¹`; `None` unless `C` is finite and
/// positive definite.
fn whitening_of(cov: [f64; 3]) -> Option<[f64; 3]> {
    let [a, b, c] = cov;
    let det = a * c - b * b;
    if !(cov.iter().all(|v| v.is_finite()) && a > 0.0 && det > 0.0) {
        return None;
    }
    // C⁻¹ = [c, −b; −b, a] / det, and its Cholesky factor, upper
    let (p11, p12, p22) = (c / det, -b / det, a / det);
    let l11 = p11.sqrt();
    let l12 = p12 / l11;
    let l22 = (p22 - l12 * l12).sqrt();
    Some([l11, l12, l22])
}

impl Observation {
    /// An observation with the same σ on both axes.
    #[must_use]
    pub fn isotropic(position_f: Vector3<f64>, uv: Vector2<f64>, sigma_px: f64) -> Self {
        Self {
            position_f,
            uv,
            sigma_px,
            cov: [sigma_px * sigma_px, 0.0, sigma_px * sigma_px],
            whiten: [1.0 / sigma_px, 0.0, 1.0 / sigma_px],
        }
    }

    /// An observation with the pixel covariance `[c_uu, c_uv, c_vv]` (px²);
    /// `None` unless it is finite and positive definite.
    #[must_use]
    pub fn with_covariance(
        position_f: Vector3<f64>,
        uv: Vector2<f64>,
        cov: [f64; 3],
    ) -> Option<Self> {
        Some(Self {
            position_f,
            uv,
            sigma_px: (0.5 * (cov[0] + cov[2])).sqrt(),
            cov,
            whiten: whitening_of(cov)?,
        })
    }

    /// The same observation weighed as if its covariance had `floor_px`² more on
    /// each axis (its own covariance, what the pose's σ propagates, kept).
    #[must_use]
    pub fn with_weight_floor(self, floor_px: f64) -> Self {
        let f2 = floor_px * floor_px;
        let [a, b, c] = self.cov;
        Self {
            whiten: whitening_of([a + f2, b, c + f2]).unwrap_or(self.whiten),
            ..self
        }
    }

    /// `L v`.
    fn whitened(&self, v: Vector2<f64>) -> Vector2<f64> {
        let [l11, l12, l22] = self.whiten;
        Vector2::new(l11 * v.x + l12 * v.y, l22 * v.y)
    }

    /// `L m`, row by row.
    fn whitened_rows(&self, m: &Matrix2x3<f64>) -> Matrix2x3<f64> {
        let [l11, l12, l22] = self.whiten;
        Matrix2x3::from_rows(&[m.row(0) * l11 + m.row(1) * l12, m.row(1) * l22])
    }

    /// The whitened residual's Jacobian by `q`, from the projection's `∂u/∂p_C`
    /// (`jp`) and `∂R_CFᵀ/∂(θ, ψ, φ)`: `L [∂u/∂p_C · ∂p_C/∂angles, ∂u/∂p_C]`.
    fn whitened_jacobian(&self, jp: &Matrix2x3<f64>, d: [&Matrix3<f64>; 3]) -> SMatrix<f64, 2, 6> {
        let dq = Matrix3::from_columns(&[
            d[0] * self.position_f,
            d[1] * self.position_f,
            d[2] * self.position_f,
        ]);
        let jw = self.whitened_rows(jp);
        let mut j = SMatrix::<f64, 2, 6>::zeros();
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(jw * dq));
        j.fixed_view_mut::<2, 3>(0, 3).copy_from(&jw);
        j
    }
}

/// Pose parameters `(θ, ψ, φ, t_x, t_y, t_z)`, radians and mm.
pub type Params = Vector6<f64>;

/// The parameters of a pose.
#[must_use]
pub fn params_of(pose: &Pose) -> Params {
    params_of_parts(&pose.euler(), &pose.translation)
}

/// The parameters of a pose's angles and translation.
#[must_use]
pub fn params_of_parts(e: &EulerDeg, t: &Vector3<f64>) -> Params {
    Params::new(
        e.pitch.to_radians(),
        e.yaw.to_radians(),
        e.roll.to_radians(),
        t.x,
        t.y,
        t.z,
    )
}

/// The pose of parameters.
#[must_use]
pub fn pose_of(q: &Params) -> Pose {
    Pose {
        rotation: rotation_from_euler(q[0], q[1], q[2]),
        translation: Vector3::new(q[3], q[4], q[5]),
    }
}

/// `R_CFᵀ` and its derivatives by `θ, ψ, φ`, all transposed.
pub(crate) fn rotation_and_derivatives(q: &Params) -> [Matrix3<f64>; 4] {
    let (st, ct) = q[0].sin_cos();
    let (ss, cs) = q[1].sin_cos();
    let (sp, cp) = q[2].sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, ct, -st, 0.0, st, ct);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rz = Matrix3::new(cs, -ss, 0.0, ss, cs, 0.0, 0.0, 0.0, 1.0);
    let drx = Matrix3::new(0.0, 0.0, 0.0, 0.0, -st, -ct, 0.0, ct, -st);
    let dry = Matrix3::new(-sp, 0.0, cp, 0.0, 0.0, 0.0, -cp, 0.0, -sp);
    let drz = Matrix3::new(-ss, -cs, 0.0, cs, -ss, 0.0, 0.0, 0.0, 0.0);
    [
        (rx * ry * rz).transpose(),
        (drx * ry * rz).transpose(),
        (rx * ry * drz).transpose(),
        (rx * dry * rz).transpose(),
    ]
}

/// Normal equations at `q`: `H = JᵀJ`, `g = Jᵀr` and `χ² = rᵀr` of the whitened
/// residuals, plus the unweighted squared pixel error; `None` if a point leaves the
/// camera's domain.
#[must_use]
pub fn normal_equations(
    camera: &Camera,
    obs: &[Observation],
    q: &Params,
) -> Option<(Matrix6<f64>, Vector6<f64>, f64, f64)> {
    normal_equations_of_some(camera, obs, q, |_| true)
}

/// [`normal_equations`] with `H` and `g` summed over the observations `in_h` selects
/// only (`χ²` and the pixel error still over all): one pass for the P4P's σ from its
/// four points and its residual over all points.
pub fn normal_equations_of_some(
    camera: &Camera,
    obs: &[Observation],
    q: &Params,
    in_h: impl Fn(usize) -> bool,
) -> Option<(Matrix6<f64>, Vector6<f64>, f64, f64)> {
    let [rt, dth, dps, dph] = rotation_and_derivatives(q);
    let t = Vector3::new(q[3], q[4], q[5]);
    let mut n = Normal::zeros(nalgebra::U6);
    let mut sq_px = 0.0;
    for (i, o) in obs.iter().enumerate() {
        let p = rt * o.position_f + t;
        let (uv, jp): (Vector2<f64>, Matrix2x3<f64>) = camera.project_with_jacobian_fused(&p)?;
        let r = o.whitened(uv - o.uv);
        sq_px += (uv - o.uv).norm_squared();
        if in_h(i) {
            n.add_block(&o.whitened_jacobian(&jp, [&dth, &dps, &dph]), &r);
        } else {
            n.chi2 += r.norm_squared();
        }
    }
    Some((n.h, n.g, n.chi2, sq_px))
}

/// The paper P4P's σ and residual in one pass: the diagonal of `H⁻¹` (the variance of
/// the parameters, as [`covariance_diagonal`] with `χ² = 0`; `None` when `H` is
/// singular) for `H = JᵀJ` of the whitened residuals of the four `corners` only, and
/// `χ²` and the unweighted squared pixel error over all observations; `None` if a
/// point leaves the camera's domain.
///
/// The numbers of [`normal_equations_of_some`] selecting `corners` and then
/// [`covariance_diagonal`] (tested to 1e-12), written for the P4P's 2 µs budget
/// (issue 5): no gradient, each corner's 2×6 Jacobian written out and only the upper
/// triangle of `H` summed, all projections before the sums, and `diag(H⁻¹)` by `L D Lᵀ`
/// (`cargo bench --bench pose`, `parts_p4p_sigma`: the general pair 570 ns, this 386 ns;
/// the paper's pose on a noisy 240² frame 1.96 → 1.81 µs with the P4P path's fixed arrays).
#[must_use]
pub fn p4p_variance(
    camera: &Camera,
    obs: &[Observation],
    q: &Params,
    corners: [usize; 4],
) -> Option<(Option<Vector6<f64>>, f64, f64)> {
    const CHUNK: usize = 16;
    let [rt, dth, dps, dph] = rotation_and_derivatives(q);
    let t = Vector3::new(q[3], q[4], q[5]);
    // upper triangle of H, row-major
    let mut h = [[0.0; 6]; 6];
    let mut chi2 = 0.0;
    let mut sq_px = 0.0;
    // all projections first, then the sums: back to back, the points' projections
    // overlap in the CPU instead of each waiting for the previous point's sums
    let mut projected = [(Vector2::zeros(), Matrix2x3::zeros()); CHUNK];
    for (c, chunk) in obs.chunks(CHUNK).enumerate() {
        for (pr, o) in projected.iter_mut().zip(chunk) {
            *pr = camera.project_with_jacobian_fused(&(rt * o.position_f + t))?;
        }
        for (k, (o, &(uv, jp))) in chunk.iter().zip(&projected).enumerate() {
            let w = 1.0 / o.sigma_px;
            let r = (uv - o.uv) * w;
            chi2 += r.norm_squared();
            sq_px += (uv - o.uv).norm_squared();
            if !corners.contains(&(c * CHUNK + k)) {
                continue;
            }
            let dq = Matrix3::from_columns(&[
                dth * o.position_f,
                dps * o.position_f,
                dph * o.position_f,
            ]);
            let ja = jp * dq * w;
            let jt = jp * w;
            let j: [[f64; 6]; 2] = std::array::from_fn(|row| {
                [
                    ja[(row, 0)],
                    ja[(row, 1)],
                    ja[(row, 2)],
                    jt[(row, 0)],
                    jt[(row, 1)],
                    jt[(row, 2)],
                ]
            });
            for a in 0..6 {
                for b in a..6 {
                    h[a][b] += j[0][a] * j[0][b] + j[1][a] * j[1][b];
                }
            }
        }
    }
    Some((variance_of_upper(&h), chi2, sq_px))
}

/// `diag(H⁻¹)` from the upper triangle of `H` (row-major), by `H = L D Lᵀ` (`L` unit
/// lower triangular): `H⁻¹ = L⁻ᵀ D⁻¹ L⁻¹`, so `diag(H⁻¹)_i = Σ_k (L⁻¹)_{ki}² / D_k`; `None`
/// when `H` is not positive definite. Without the square roots of `H = L Lᵀ` (in
/// [`covariance_diagonal`]) the chain from one column to the next is one division.
fn variance_of_upper(h: &[[f64; 6]; 6]) -> Option<Vector6<f64>> {
    // l[i][k] for i > k; e[i][k] = l[i][k] d_k
    let mut l = [[0.0f64; 6]; 6];
    let mut e = [[0.0f64; 6]; 6];
    let mut reciprocal = [0.0f64; 6];
    for j in 0..6 {
        let mut d = h[j][j];
        for k in 0..j {
            d -= e[j][k] * l[j][k];
        }
        if !(d > 0.0) {
            return None;
        }
        reciprocal[j] = 1.0 / d;
        for i in j + 1..6 {
            let mut v = h[j][i];
            for k in 0..j {
                v -= e[i][k] * l[j][k];
            }
            e[i][j] = v;
            l[i][j] = v * reciprocal[j];
        }
    }
    // inv[c] is column c of L⁻¹ (unit lower triangular)
    let mut inv = [[0.0f64; 6]; 6];
    for (c, column) in inv.iter_mut().enumerate() {
        column[c] = 1.0;
        for r in c + 1..6 {
            let mut sum = 0.0;
            for k in c..r {
                sum += l[r][k] * column[k];
            }
            column[r] = -sum;
        }
    }
    let diag = Vector6::from_fn(|i, _| {
        inv[i]
            .iter()
            .zip(&reciprocal)
            .map(|(v, r)| v * v * r)
            .sum::<f64>()
    });
    diag.iter().all(|v| v.is_finite()).then_some(diag)
}

/// A Gaussian prior on some pose parameters (a MAP term in the refinement): the residual
/// `(q_k − mean_k) · weight_k` per parameter, `weight = 1/σ` (0 = free).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamPrior {
    /// prior mean, parameter units (rad, mm)
    pub mean: Params,
    /// `1/σ` per parameter, 0 where free
    pub weight: Params,
}

impl ParamPrior {
    /// How many parameters it holds (each adds one term to `χ²`).
    #[must_use]
    pub fn terms(&self) -> usize {
        self.weight.iter().filter(|w| **w > 0.0).count()
    }

    /// Adds the prior's terms at `q` to normal equations whose first six parameters
    /// are the pose's, its weights scaled by `scale` (a fit whose residuals are in
    /// units of a robust scale's σ gives that scale, so the prior weighs as its own
    /// σ says).
    pub(crate) fn add_to<D: Dim>(&self, q: &Params, n: &mut Normal<D>, scale: f64)
    where
        DefaultAllocator: Allocator<D, D> + Allocator<D>,
    {
        for k in 0..6 {
            let w = self.weight[k];
            if w > 0.0 {
                let mut d = q[k] - self.mean[k];
                if k < 3 {
                    // angles: the nearest turn
                    d = wrap_angle(d);
                }
                n.add_prior(k, d, w * scale);
            }
        }
    }
}

/// An angle in (−π, π].
#[must_use]
#[allow(clippy::float_cmp)] // −π exactly is the one value to move to the other end
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w == -std::f64::consts::PI {
        std::f64::consts::PI
    } else {
        w
    }
}

/// The result of one refinement.
#[derive(Debug, Clone, Copy)]
pub struct Refined {
    /// final parameters
    pub params: Params,
    /// `JᵀJ` of the whitened residuals at the solution
    pub information: Matrix6<f64>,
    /// `χ²` of the whitened residuals (with the prior's terms, if any)
    pub chi2: f64,
    /// RMS pixel error over the points (unweighted), px
    pub rms_px: f64,
    /// iterations taken
    pub iterations: usize,
}

/// Levenberg-Marquardt ([`lsq::minimise`]) from `start`; `None` when it cannot even
/// evaluate the start.
#[must_use]
pub fn levenberg_marquardt(
    camera: &Camera,
    obs: &[Observation],
    start: &Params,
    max_iterations: usize,
    prior: Option<&ParamPrior>,
) -> Option<Refined> {
    // the cost: reprojection χ² plus the prior's, if any; the squared pixel error
    // kept alongside
    let evaluate = |q: &Params| {
        let (h, g, chi2, sq) = normal_equations(camera, obs, q)?;
        let mut n = Normal { h, g, chi2 };
        if let Some(p) = prior {
            p.add_to(q, &mut n, 1.0);
        }
        Some((n, sq))
    };
    // converged when the step is far below any accuracy of interest (1e-9 rad,
    // 1e-7 mm) or χ² no longer moves
    let converged = |step: &Params, before: f64, after: f64| {
        let small_step =
            step.fixed_rows::<3>(0).amax() < 1e-9 && step.fixed_rows::<3>(3).amax() < 1e-7;
        small_step || before - after <= 1e-12 * after.max(1e-300)
    };
    let m = lsq::minimise(*start, max_iterations, evaluate, |q, d| q + d, converged)?;
    let (mut q, mut h, mut chi2, mut sq) = (m.x, m.normal.h, m.normal.chi2, m.extra);
    // The canonical angles of the rotation (φ in [−90°, 90°], the others in (−180°,
    // 180°]), so candidates from different starts compare directly: (θ + π, π − φ,
    // ψ + π) is the same rotation. H is re-evaluated there (the φ column flips sign).
    let canonical = params_of(&pose_of(&q));
    let mut moved = canonical - q;
    for k in 0..3 {
        moved[k] = wrap_angle(moved[k]);
    }
    if moved.amax() > 1e-12 {
        q = canonical;
        let (n, s) = evaluate(&q)?;
        (h, chi2, sq) = (n.h, n.chi2, s);
    }
    Some(Refined {
        params: q,
        information: h,
        chi2,
        rms_px: (sq / obs.len() as f64).sqrt(),
        iterations: m.iterations,
    })
}

/// The covariance of the parameters fitted with each point weighed by its `C_w`
/// when its error is `C` ([`Observation`]): the sandwich `A⁻¹ B A⁻¹`, `A` the
/// information the fit used (`H`, with the constraint's `P` if any), `B = Σ J̃ᵀ
/// (L C Lᵀ) J̃` the spread the points' own errors give the fit's gradient. A
/// constraint's mean is the platform's, not a measurement, and adds nothing to `B`:
/// counted as one (`H⁻¹`), the bench platform's 0.05° and 0.05 mm over-reported σ
/// even for exact projections with independent noise of the σ given (RMS of
/// error/σ 0.87 pitch, 0.94 yaw, 0.73 `t_x` over the reference sweep; now 0.97,
/// 0.95, 0.97, `tests/pose/noise.rs`). Scaled by the reduced `χ²` of the
/// residuals whitened by `C`, when that exceeds 1. With `C_w = C` and no
/// constraint it is `H⁻¹`, [`covariance_diagonal`].
#[must_use]
pub fn weighted_covariance_diagonal(
    camera: &Camera,
    obs: &[Observation],
    q: &Params,
    information: &Matrix6<f64>,
    free: usize,
) -> Option<Vector6<f64>> {
    let [rt, dth, dps, dph] = rotation_and_derivatives(q);
    let t = Vector3::new(q[3], q[4], q[5]);
    let mut b = Matrix6::zeros();
    let mut chi2 = 0.0;
    for o in obs {
        let p = rt * o.position_f + t;
        let (uv, jp): (Vector2<f64>, Matrix2x3<f64>) = camera.project_with_jacobian_fused(&p)?;
        let own = Observation {
            whiten: whitening_of(o.cov)?,
            ..*o
        };
        chi2 += own.whitened(uv - o.uv).norm_squared();
        let j = o.whitened_jacobian(&jp, [&dth, &dps, &dph]);
        // L C Lᵀ: the whitened residual's own covariance (I when C_w = C)
        let [l11, l12, l22] = o.whiten;
        let l = nalgebra::Matrix2::new(l11, l12, 0.0, l22);
        let [a, bc, c] = o.cov;
        let s = l * nalgebra::Matrix2::new(a, bc, bc, c) * l.transpose();
        b += j.transpose() * s * j;
    }
    let inv = information.cholesky()?.inverse();
    let dof = (2 * obs.len()).saturating_sub(free);
    let scale = if dof > 0 {
        (chi2 / dof as f64).max(1.0)
    } else {
        1.0
    };
    let diag = (inv * b * inv).diagonal().map(|v| (v * scale).max(0.0));
    diag.iter().all(|v| v.is_finite()).then_some(diag)
}

/// `max(1, χ² / (equations − 6))`, 1 without degrees of freedom.
///
/// The prior's terms count: they are in `χ²`. Counting two per point alone (as
/// before) took the bench platform's three pinned parameters for none, and a
/// frame of four points had 2 degrees of freedom for its `χ²` of 5; measured on
/// the simulated bench sweep at 480² that over-reported σ by 1.5–2.3× (RMS of
/// error/σ 0.59 pitch, 0.66 yaw, 0.43 t_x).
pub(crate) fn reduced_chi2_scale(chi2: f64, equations: usize) -> f64 {
    let dof = equations.saturating_sub(6);
    if dof > 0 {
        (chi2 / dof as f64).max(1.0)
    } else {
        1.0
    }
}

/// The diagonal of the parameters' covariance `H⁻¹` (scaled by the reduced `χ²` when
/// that exceeds 1), which is all the reported σ need: `diag(H⁻¹)_i =
/// Σ_k (L⁻¹)_{ki}²` from the Cholesky factor `H = L Lᵀ`, one triangular inverse
/// instead of the full inverse (0.35 µs of the P4P's 3 µs, `cargo bench --bench pose`).
#[must_use]
pub fn covariance_diagonal(
    information: &Matrix6<f64>,
    chi2: f64,
    equations: usize,
) -> Option<Vector6<f64>> {
    // H = L Lᵀ, written out: nalgebra's generic Cholesky took as long as the rest of
    // this function (perf on `cargo bench --bench pose`, paper_p4p_solve)
    let mut l = Matrix6::<f64>::zeros();
    for j in 0..6 {
        let mut d = information[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if !(d > 0.0) {
            return None;
        }
        let ljj = d.sqrt();
        l[(j, j)] = ljj;
        for i in j + 1..6 {
            let mut v = information[(i, j)];
            for k in 0..j {
                v -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = v / ljj;
        }
    }
    // L⁻¹ by forward substitution, column by column (lower triangular)
    let mut inv = Matrix6::<f64>::zeros();
    for c in 0..6 {
        inv[(c, c)] = 1.0 / l[(c, c)];
        for r in c + 1..6 {
            let mut sum = 0.0;
            for k in c..r {
                sum += l[(r, k)] * inv[(k, c)];
            }
            inv[(r, c)] = -sum / l[(r, r)];
        }
    }
    let scale = reduced_chi2_scale(chi2, equations);
    let diag = Vector6::from_fn(|i, _| inv.column(i).norm_squared() * scale);
    diag.iter().all(|v| v.is_finite()).then_some(diag)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::Profile;
    use rand::{Rng, SeedableRng};

    /// The whitening of a covariance is its inverse's Cholesky factor (`LᵀL C = I`),
    /// and a matrix that is no covariance has none.
    #[test]
    fn a_covariance_whitens_its_residual() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let (a, c): (f64, f64) = (rng.random_range(1e-4..1.0), rng.random_range(1e-4..1.0));
            let b = rng.random_range(-0.99..0.99) * (a * c).sqrt();
            let o = Observation::with_covariance(Vector3::zeros(), Vector2::zeros(), [a, b, c])
                .unwrap();
            let [l11, l12, l22] = o.whiten;
            let l = nalgebra::Matrix2::new(l11, l12, 0.0, l22);
            let cov = nalgebra::Matrix2::new(a, b, b, c);
            let id = l.transpose() * l * cov;
            assert!((id - nalgebra::Matrix2::identity()).norm() < 1e-9, "{id}");
            assert!((o.sigma_px - (0.5 * (a + c)).sqrt()).abs() < 1e-15);
        }
        let iso = Observation::isotropic(Vector3::zeros(), Vector2::zeros(), 0.5);
        let same =
            Observation::with_covariance(Vector3::zeros(), Vector2::zeros(), [0.25, 0.0, 0.25]);
        assert_eq!(same.map(|o| o.whiten), Some(iso.whiten));
        for bad in [
            [0.0, 0.0, 1.0],
            [1.0, 1.0, 1.0],
            [1.0, 0.0, f64::NAN],
            [-1.0, 0.0, -1.0],
        ] {
            assert!(
                Observation::with_covariance(Vector3::zeros(), Vector2::zeros(), bad).is_none()
            );
        }
    }

    /// Weighed by the points' own covariance and unconstrained, the sandwich is
    /// `H⁻¹` (scaled alike); with a weight floor it stays at or above the σ of the
    /// best weights' fit, `H⁻¹` of the own covariance.
    #[test]
    fn the_sandwich_is_the_inverse_information_when_weighed_by_the_own_covariance() {
        let profile = Profile::reference();
        let camera = profile.camera(240, 240).unwrap();
        let pose = Pose::from_setting(30.0, 5.0, 2.0, profile.platform.seated_height_mm);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let obs: Vec<Observation> = profile
            .control_points()
            .iter()
            .filter_map(|c| {
                let uv = camera.project(&pose.femoral_to_spacer(&c.position_f))?;
                let s: f64 = rng.random_range(0.05..0.3);
                let noise = Vector2::new(rng.random_range(-s..s), rng.random_range(-s..s));
                Observation::with_covariance(
                    c.position_f,
                    uv + noise,
                    [s * s, 0.3 * s * s, 2.0 * s * s],
                )
            })
            .collect();
        assert!(obs.len() >= 6);
        let r = levenberg_marquardt(&camera, &obs, &params_of(&pose), 30, None).unwrap();
        let sandwich =
            weighted_covariance_diagonal(&camera, &obs, &r.params, &r.information, 6).unwrap();
        let plain = covariance_diagonal(&r.information, r.chi2, 2 * obs.len()).unwrap();
        for k in 0..6 {
            assert!(
                (sandwich[k] / plain[k] - 1.0).abs() < 1e-9,
                "{k}: {sandwich} {plain}"
            );
        }
        let floored: Vec<Observation> = obs.iter().map(|o| o.with_weight_floor(0.2)).collect();
        let r2 = levenberg_marquardt(&camera, &floored, &r.params, 30, None).unwrap();
        let wide = weighted_covariance_diagonal(&camera, &floored, &r2.params, &r2.information, 6)
            .unwrap();
        let best = covariance_diagonal(&r.information, 0.0, 2 * obs.len()).unwrap();
        for k in 0..6 {
            assert!(wide[k] >= best[k] * (1.0 - 1e-9), "{k}: {wide} {best}");
        }
    }

    /// [`p4p_variance`] gives the σ, `χ²` and pixel error of
    /// [`normal_equations_of_some`] on the same corners, on random poses and noise.
    #[test]
    fn p4p_variance_matches_the_normal_equations() {
        let profile = Profile::reference();
        let cps = profile.control_points();
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let mut compared = 0;
        for width in [240, 480] {
            let camera = profile.camera(width, width).unwrap();
            for _ in 0..200 {
                let pose = Pose::from_setting(
                    rng.random_range(-10.0..100.0),
                    rng.random_range(-15.0..15.0),
                    rng.random_range(-5.0..5.0),
                    rng.random_range(30.0..45.0),
                );
                let obs: Vec<Observation> = cps
                    .iter()
                    .filter_map(|c| {
                        let uv = camera.project(&pose.femoral_to_spacer(&c.position_f))?;
                        let noise =
                            Vector2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
                        Some(Observation::isotropic(
                            c.position_f,
                            uv + noise,
                            rng.random_range(0.05..1.0),
                        ))
                    })
                    .collect();
                if obs.len() < 4 {
                    continue;
                }
                let mut corners = [0, 1, 2, 3];
                for k in 0..4 {
                    corners[k] = rng.random_range(0..obs.len());
                    while corners[..k].contains(&corners[k]) {
                        corners[k] = rng.random_range(0..obs.len());
                    }
                }
                let q = params_of(&pose);
                let (h_old, _, chi2_old, sq_old) =
                    normal_equations_of_some(&camera, &obs, &q, |i| corners.contains(&i)).unwrap();
                let (v, chi2, sq) = p4p_variance(&camera, &obs, &q, corners).unwrap();
                let rel = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs());
                assert!(rel(chi2, chi2_old) && rel(sq, sq_old), "{chi2} {chi2_old}");
                let v_old = covariance_diagonal(&h_old, 0.0, 8);
                assert_eq!(v_old.is_some(), v.is_some());
                if let (Some(v_old), Some(v)) = (v_old, v) {
                    for k in 0..6 {
                        assert!(rel(v[k], v_old[k]), "σ² {k}: {} vs {}", v[k], v_old[k]);
                    }
                    compared += 1;
                }
            }
        }
        assert!(compared > 100, "only {compared} frames had a σ");
    }
}
