//! Levenberg-Marquardt over every intrinsic and every view's pose.
//!
//! Unknowns: `fx, fy, cx, cy` and the distortion (`k1..k4` for Kannala-Brandt; `k1, k2,
//! p1, p2, k3` for Brown-Conrady), then six per view: a rotation increment `δ` applied as
//! `R ← exp([δ]×) R` (so no Euler singularity) and the translation. Residuals are the
//! reprojection errors in pixels, two per corner. The Jacobian is analytic: the camera's
//! own `∂(u, v)/∂P` ([`Camera::project_with_jacobian`]) times `∂P/∂δ = −[R p]×` and
//! `∂P/∂t = I`, and the derivatives of [`Camera::distort`] with respect to each
//! coefficient, written out below (tested against finite differences). The fit is the
//! crate's one damped least-squares core ([`lsq::minimise`], Marquardt's `λ · diag(JᵀJ)`
//! damping) on the normal equations summed here, and the parameters' standard deviations come from
//! `(JᵀJ)⁻¹ σ²` with `σ² = Σr² / (residuals − unknowns)` at the solution.

use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3};

use super::{Board, BoardPose, Error, Result, rotation_exp};
use crate::camera::{Camera, Distortion};
use crate::lsq;

/// The most Levenberg-Marquardt steps a calibration tries (it converges in tens).
const MAX_ITERATIONS: usize = 300;

/// The result of a bundle adjustment.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// the calibrated camera
    pub camera: Camera,
    /// every view's pose
    pub poses: Vec<BoardPose>,
    /// RMS reprojection error over every corner of every view, px
    pub rms_px: f64,
    /// RMS reprojection error of each view, px
    pub view_rms_px: Vec<f64>,
    /// standard deviation of each intrinsic, by name (`fx`, `fy`, `cx`, `cy`, `k1`…)
    pub std_dev: Vec<(&'static str, f64)>,
    /// Levenberg-Marquardt steps tried
    pub iterations: usize,
}

/// Names of the intrinsics of a model, in parameter order.
#[must_use]
pub fn parameter_names(d: &Distortion) -> &'static [&'static str] {
    match d {
        Distortion::KannalaBrandt(_) => &["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"],
        Distortion::BrownConrady { .. } => &["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"],
    }
}

fn intrinsics(cam: &Camera) -> Vec<f64> {
    let mut v = vec![cam.fx, cam.fy, cam.cx, cam.cy];
    match cam.distortion {
        Distortion::KannalaBrandt(k) => v.extend_from_slice(&k),
        Distortion::BrownConrady { k1, k2, p1, p2, k3 } => {
            v.extend_from_slice(&[k1, k2, p1, p2, k3]);
        }
    }
    v
}

fn with_intrinsics(cam: &Camera, v: &[f64]) -> Camera {
    Camera {
        fx: v[0],
        fy: v[1],
        cx: v[2],
        cy: v[3],
        distortion: match cam.distortion {
            Distortion::KannalaBrandt(_) => Distortion::KannalaBrandt([v[4], v[5], v[6], v[7]]),
            Distortion::BrownConrady { .. } => Distortion::BrownConrady {
                k1: v[4],
                k2: v[5],
                p1: v[6],
                p2: v[7],
                k3: v[8],
            },
        },
        ..*cam
    }
}

/// `∂(m_x, m_y)/∂(coefficient)` of [`Camera::distort`] at normalised `(a, b)`.
#[must_use]
pub fn distortion_coefficient_jacobian(d: &Distortion, a: f64, b: f64) -> Vec<[f64; 2]> {
    match d {
        Distortion::KannalaBrandt(_) => {
            let r = a.hypot(b);
            if r < 1e-12 {
                return vec![[0.0; 2]; 4];
            }
            let t = r.atan();
            let t2 = t * t;
            // ∂ϑ_d/∂k_i = ϑ^(2i+1), and m = ϑ_d / r · (a, b)
            let mut p = t * t2;
            (0..4)
                .map(|_| {
                    let s = p / r;
                    p *= t2;
                    [s * a, s * b]
                })
                .collect()
        }
        Distortion::BrownConrady { .. } => {
            let r2 = a * a + b * b;
            vec![
                [a * r2, b * r2],
                [a * r2 * r2, b * r2 * r2],
                [2.0 * a * b, r2 + 2.0 * b * b],
                [r2 + 2.0 * a * a, 2.0 * a * b],
                [a * r2 * r2 * r2, b * r2 * r2 * r2],
            ]
        }
    }
}

/// One corner's residual and its Jacobian columns: intrinsics, then the view's six.
fn corner_terms(
    cam: &Camera,
    pose: &BoardPose,
    p: &Vector3<f64>,
    obs: &Vector2<f64>,
) -> Option<(Vector2<f64>, Vec<[f64; 2]>)> {
    let rp = pose.rotation * p;
    let pc = rp + pose.translation;
    let (uv, duv_dp) = cam.project_with_jacobian(&pc)?;
    let (a, b) = (pc.x / pc.z, pc.y / pc.z);
    let (mx, my) = cam.distort(a, b);
    let mut cols = vec![[mx, 0.0], [0.0, my], [1.0, 0.0], [0.0, 1.0]];
    for d in distortion_coefficient_jacobian(&cam.distortion, a, b) {
        cols.push([cam.fx * d[0], cam.fy * d[1]]);
    }
    // ∂P/∂δ = −[R p]×
    let skew = Matrix3::new(0.0, -rp.z, rp.y, rp.z, 0.0, -rp.x, -rp.y, rp.x, 0.0);
    let drot = duv_dp * (-skew);
    for k in 0..3 {
        cols.push([drot[(0, k)], drot[(1, k)]]);
    }
    for k in 0..3 {
        cols.push([duv_dp[(0, k)], duv_dp[(1, k)]]);
    }
    Some((uv - obs, cols))
}

fn cost(
    cam: &Camera,
    poses: &[BoardPose],
    pts: &[Vector3<f64>],
    views: &[Vec<Vector2<f64>>],
) -> Option<f64> {
    let mut c = 0.0;
    for (pose, obs) in poses.iter().zip(views) {
        for (p, o) in pts.iter().zip(obs) {
            let q = cam.project(&pose.apply(p))?;
            c += (q - o).norm_squared();
        }
    }
    Some(c)
}

/// Refines the initial camera and poses over all views (corners in board order).
pub fn refine(
    initial: &Camera,
    poses: &[BoardPose],
    board: &Board,
    views: &[Vec<Vector2<f64>>],
) -> Result<Solution> {
    let pts = board.corners();
    if views.len() != poses.len() || views.iter().any(|v| v.len() != pts.len()) {
        return Err(Error::Numerical(
            "views and poses do not match the board".into(),
        ));
    }
    let ni = intrinsics(initial).len();
    let n = ni + 6 * views.len();
    let m = 2 * pts.len() * views.len();
    if m <= n {
        return Err(Error::TooFewViews {
            found: views.len(),
            need: n / (2 * pts.len()) + 1,
        });
    }
    let pts = &pts;
    // χ² from the projections themselves, the normal equations alongside
    let evaluate = |(cam, poses): &(Camera, Vec<BoardPose>)| {
        let (h, g) = normal_equations(cam, poses, pts, views, ni, n)?;
        let chi2 = cost(cam, poses, pts, views)?;
        Some((lsq::Normal { h, g, chi2 }, ()))
    };
    let apply = |(cam, poses): &(Camera, Vec<BoardPose>), step: &DVector<f64>| {
        let mut v = intrinsics(cam);
        for (k, x) in v.iter_mut().enumerate() {
            *x += step[k];
        }
        let poses = poses
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let o = ni + 6 * k;
                let w = Vector3::new(step[o], step[o + 1], step[o + 2]);
                BoardPose {
                    rotation: rotation_exp(&w) * p.rotation,
                    translation: p.translation
                        + Vector3::new(step[o + 3], step[o + 4], step[o + 5]),
                }
            })
            .collect();
        (with_intrinsics(cam, &v), poses)
    };
    // converged when χ² or the step no longer moves
    let converged = |step: &DVector<f64>, before: f64, after: f64| {
        (before - after) / before.max(1e-300) <= 1e-14 || step.norm() <= 1e-12
    };
    let solution = lsq::minimise(
        (*initial, poses.to_vec()),
        MAX_ITERATIONS,
        evaluate,
        apply,
        converged,
    )
    .ok_or_else(|| {
        Error::Numerical("a corner does not project with the initial estimate".into())
    })?;
    let ((cam, poses), jtj, current) = (solution.x, solution.normal.h, solution.normal.chi2);
    let iterations = solution.iterations;
    let sigma2 = current / (m - n) as f64;
    let cov = jtj
        .clone()
        .try_inverse()
        .or_else(|| jtj.pseudo_inverse(1e-18).ok())
        .ok_or_else(|| Error::Numerical("the normal equations are singular".into()))?;
    let names = parameter_names(&cam.distortion);
    let std_dev = names
        .iter()
        .enumerate()
        .map(|(k, &name)| (name, (cov[(k, k)].max(0.0) * sigma2).sqrt()))
        .collect();
    let view_rms_px = poses
        .iter()
        .zip(views)
        .map(|(pose, obs)| {
            let s: f64 = pts
                .iter()
                .zip(obs)
                .map(|(p, o)| {
                    cam.project(&pose.apply(p))
                        .map_or(f64::INFINITY, |q| (q - o).norm_squared())
                })
                .sum();
            (s / pts.len() as f64).sqrt()
        })
        .collect();
    Ok(Solution {
        camera: cam,
        poses,
        rms_px: (current / (m / 2) as f64).sqrt(),
        view_rms_px,
        std_dev,
        iterations,
    })
}

/// `JᵀJ` and `Jᵀr`, accumulated corner by corner (each touches the intrinsics and its
/// own view's six columns only).
fn normal_equations(
    cam: &Camera,
    poses: &[BoardPose],
    pts: &[Vector3<f64>],
    views: &[Vec<Vector2<f64>>],
    ni: usize,
    n: usize,
) -> Option<(DMatrix<f64>, DVector<f64>)> {
    let mut a = DMatrix::<f64>::zeros(n, n);
    let mut g = DVector::<f64>::zeros(n);
    let mut idx = Vec::with_capacity(ni + 6);
    for (v, (pose, obs)) in poses.iter().zip(views).enumerate() {
        idx.clear();
        idx.extend(0..ni);
        idx.extend(ni + 6 * v..ni + 6 * v + 6);
        for (p, o) in pts.iter().zip(obs) {
            let (r, cols) = corner_terms(cam, pose, p, o)?;
            for (ci, &i) in idx.iter().enumerate() {
                let ji = cols[ci];
                g[i] += ji[0] * r.x + ji[1] * r.y;
                for (cj, &j) in idx.iter().enumerate().skip(ci) {
                    let jj = cols[cj];
                    let s = ji[0] * jj[0] + ji[1] * jj[1];
                    a[(i, j)] += s;
                    if i != j {
                        a[(j, i)] += s;
                    }
                }
            }
        }
    }
    Some((a, g))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficient_jacobian_matches_finite_differences() {
        let cams = [
            Distortion::KannalaBrandt([-0.012, 0.0025, -0.0004, 0.0001]),
            Distortion::BrownConrady {
                k1: -0.2,
                k2: 0.05,
                p1: 0.001,
                p2: -0.0005,
                k3: -0.004,
            },
        ];
        for d in cams {
            let cam = Camera {
                width: 240,
                height: 240,
                fx: 100.0,
                fy: 100.0,
                cx: 120.0,
                cy: 120.0,
                distortion: d,
            };
            let (a, b) = (0.7, -0.4);
            let j = distortion_coefficient_jacobian(&d, a, b);
            let v = intrinsics(&cam);
            for (k, col) in j.iter().enumerate() {
                let mut hi = v.clone();
                let mut lo = v.clone();
                hi[4 + k] += 1e-6;
                lo[4 + k] -= 1e-6;
                let (h, l) = (
                    with_intrinsics(&cam, &hi).distort(a, b),
                    with_intrinsics(&cam, &lo).distort(a, b),
                );
                assert!(((h.0 - l.0) / 2e-6 - col[0]).abs() < 1e-7, "{d:?} {k}");
                assert!(((h.1 - l.1) / 2e-6 - col[1]).abs() < 1e-7, "{d:?} {k}");
            }
        }
    }
}
