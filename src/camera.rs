//! The spacer camera's projection models (`reference-device.md` §2).
//!
//! Pixel centres are at integer coordinates, `u` along `X_C`, `v` along `Y_C`, and
//! the principal point is given in full-frame coordinates (counting the force rows).
//!
//! - **Kannala-Brandt** (OpenCV `fisheye`): `ϑ = atan r`,
//!   `ϑ_d = ϑ (1 + k1 ϑ² + k2 ϑ⁴ + k3 ϑ⁶ + k4 ϑ⁸)`, `u = fx ϑ_d/r · a + cx`.
//! - **Brown-Conrady** (OpenCV `calibrateCamera`): radial `k1, k2, k3` and tangential
//!   `p1, p2` on the normalised coordinates `a = x/z, b = y/z`.
//!
//! Both project points with `z > 0` only; [`Camera::unproject`] inverts exactly (to
//! 1e-12 by Newton iteration), which is what the pose solver works with.

use nalgebra::{Matrix2, Matrix2x3, Vector2, Vector3};

/// Lens distortion of one of the two supported models.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    /// OpenCV fisheye: `[k1, k2, k3, k4]` on the angle from the axis.
    KannalaBrandt([f64; 4]),
    /// OpenCV pinhole: radial `k1, k2, k3`, tangential `p1, p2`.
    BrownConrady {
        /// radial r²
        k1: f64,
        /// radial r⁴
        k2: f64,
        /// tangential
        p1: f64,
        /// tangential
        p2: f64,
        /// radial r⁶
        k3: f64,
    },
}

/// A calibrated camera at one resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// image width, px
    pub width: u32,
    /// image height, px
    pub height: u32,
    /// focal length along u, px
    pub fx: f64,
    /// focal length along v, px
    pub fy: f64,
    /// principal point u, px (full frame)
    pub cx: f64,
    /// principal point v, px (full frame)
    pub cy: f64,
    /// the lens model
    pub distortion: Distortion,
}

impl Camera {
    /// Normalised coordinates `(a, b) = (x/z, y/z)` to distorted normalised coordinates
    /// `(m_x, m_y)`, such that `u = fx m_x + cx`.
    #[must_use]
    pub fn distort(&self, a: f64, b: f64) -> (f64, f64) {
        match self.distortion {
            Distortion::KannalaBrandt(k) => {
                let r = a.hypot(b);
                if r < 1e-12 {
                    // ϑ_d / r → 1 + k1·0 … as r → 0
                    return (a, b);
                }
                let t = r.atan();
                let s = kb_theta_d(k, t) / r;
                (s * a, s * b)
            }
            Distortion::BrownConrady { k1, k2, p1, p2, k3 } => {
                let r2 = a * a + b * b;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                (
                    a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a),
                    b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b,
                )
            }
        }
    }

    /// Projects a point of the camera frame; `None` behind the camera (`z ≤ 0`) or
    /// for non-finite input.
    #[must_use]
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        if !(p.z > 0.0) || !p.x.is_finite() || !p.y.is_finite() || !p.z.is_finite() {
            return None;
        }
        let (mx, my) = self.distort(p.x / p.z, p.y / p.z);
        Some(Vector2::new(self.fx * mx + self.cx, self.fy * my + self.cy))
    }

    /// Projects and gives the 2×3 Jacobian `∂(u, v)/∂(x, y, z)` (for Gauss-Newton).
    #[must_use]
    pub fn project_with_jacobian(
        &self,
        p: &Vector3<f64>,
    ) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
        let uv = self.project(p)?;
        let (a, b) = (p.x / p.z, p.y / p.z);
        let dd = self.distortion_jacobian(a, b);
        // ∂(a, b)/∂(x, y, z)
        let iz = 1.0 / p.z;
        let dab = Matrix2x3::new(iz, 0.0, -a * iz, 0.0, iz, -b * iz);
        let f = Matrix2::new(self.fx, 0.0, 0.0, self.fy);
        Some((uv, f * dd * dab))
    }

    /// Same as [`Self::project_with_jacobian`], in one pass for Kannala-Brandt (one `atan`
    /// and one polynomial instead of two): the pose refinement calls it for every point
    /// of every iteration (`cargo bench --bench pose`, `parts_normal_equations_six_points`).
    #[must_use]
    pub fn project_with_jacobian_fused(
        &self,
        p: &Vector3<f64>,
    ) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
        let Distortion::KannalaBrandt(k) = self.distortion else {
            return self.project_with_jacobian(p);
        };
        if p.z <= 0.0 || !p.x.is_finite() || !p.y.is_finite() || !p.z.is_finite() {
            return None;
        }
        let iz = 1.0 / p.z;
        let (a, b) = (p.x * iz, p.y * iz);
        let (s, dd) = kb_scale_and_jacobian(k, a, b);
        let uv = Vector2::new(self.fx * s * a + self.cx, self.fy * s * b + self.cy);
        let dab = Matrix2x3::new(iz, 0.0, -a * iz, 0.0, iz, -b * iz);
        let f = Matrix2::new(self.fx, 0.0, 0.0, self.fy);
        Some((uv, f * dd * dab))
    }

    /// `∂(m_x, m_y)/∂(a, b)` of [`Self::distort`].
    #[must_use]
    pub fn distortion_jacobian(&self, a: f64, b: f64) -> Matrix2<f64> {
        match self.distortion {
            Distortion::KannalaBrandt(k) => kb_scale_and_jacobian(k, a, b).1,
            Distortion::BrownConrady { k1, k2, p1, p2, k3 } => {
                let r2 = a * a + b * b;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                let dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2); // ∂radial/∂(r²)
                Matrix2::new(
                    radial + 2.0 * a * a * dradial + 2.0 * p1 * b + 6.0 * p2 * a,
                    2.0 * a * b * dradial + 2.0 * p1 * a + 2.0 * p2 * b,
                    2.0 * a * b * dradial + 2.0 * p1 * a + 2.0 * p2 * b,
                    radial + 2.0 * b * b * dradial + 6.0 * p1 * b + 2.0 * p2 * a,
                )
            }
        }
    }

    /// The unit ray through pixel `(u, v)`; `None` where the model cannot be inverted
    /// (beyond the lens's image circle, or non-finite input).
    #[must_use]
    pub fn unproject(&self, u: f64, v: f64) -> Option<Vector3<f64>> {
        let (a, b) = self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)?;
        Some(Vector3::new(a, b, 1.0).normalize())
    }

    /// Inverts [`Self::distort`]: distorted normalised coordinates to `(x/z, y/z)`.
    #[must_use]
    pub fn undistort(&self, mx: f64, my: f64) -> Option<(f64, f64)> {
        if !mx.is_finite() || !my.is_finite() {
            return None;
        }
        match self.distortion {
            Distortion::KannalaBrandt(k) => {
                let td = mx.hypot(my);
                if td < 1e-12 {
                    return Some((mx, my));
                }
                // Newton on ϑ_d(ϑ) = td over [0, π/2); ϑ_d is increasing there for any
                // physical lens, and we refuse a solution where it is not.
                let mut t = td.min(1.5);
                for _ in 0..30 {
                    let f = kb_theta_d(k, t) - td;
                    let d = kb_theta_d_derivative(k, t);
                    if d <= 0.0 {
                        return None;
                    }
                    let step = f / d;
                    t = (t - step).clamp(0.0, std::f64::consts::FRAC_PI_2 - 1e-9);
                    if step.abs() < 1e-14 {
                        break;
                    }
                }
                if (kb_theta_d(k, t) - td).abs() > 1e-9 || t >= std::f64::consts::FRAC_PI_2 - 1e-6 {
                    return None;
                }
                let r = t.tan();
                Some((mx * r / td, my * r / td))
            }
            Distortion::BrownConrady { .. } => {
                let (mut a, mut b) = (mx, my);
                for _ in 0..50 {
                    let (dx, dy) = self.distort(a, b);
                    let (ex, ey) = (dx - mx, dy - my);
                    if ex.hypot(ey) < 1e-14 {
                        break;
                    }
                    let j = self.distortion_jacobian(a, b);
                    let step = j.try_inverse()? * Vector2::new(ex, ey);
                    a -= step.x;
                    b -= step.y;
                    if !a.is_finite() || !b.is_finite() {
                        return None;
                    }
                }
                let (dx, dy) = self.distort(a, b);
                ((dx - mx).hypot(dy - my) < 1e-9).then_some((a, b))
            }
        }
    }
}

/// Kannala-Brandt's scale `s(r) = ϑ_d(atan r) / r` at the normalised point `(a, b)`
/// (`r = |(a, b)|`) and the Jacobian `∂m/∂(a, b)` of `m = s·(a, b)`.
#[inline]
fn kb_scale_and_jacobian(k: [f64; 4], a: f64, b: f64) -> (f64, Matrix2<f64>) {
    let r2 = a * a + b * b;
    let r = r2.sqrt();
    if r < 1e-9 {
        return (1.0, Matrix2::identity());
    }
    let t = r.atan();
    let s = kb_theta_d(k, t) / r;
    // ds/dr = (ϑ_d' /(1+r²) − s) / r; ∂m/∂a = s e_a + (a, b)ᵀ ds/dr · a/r
    let ds_dr = (kb_theta_d_derivative(k, t) / (1.0 + r2) - s) / r;
    let (ar, br) = (a / r, b / r);
    (
        s,
        Matrix2::new(
            s + a * ds_dr * ar,
            a * ds_dr * br,
            b * ds_dr * ar,
            s + b * ds_dr * br,
        ),
    )
}

fn kb_theta_d(k: [f64; 4], t: f64) -> f64 {
    let t2 = t * t;
    t * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
}

fn kb_theta_d_derivative(k: [f64; 4], t: f64) -> f64 {
    let t2 = t * t;
    1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference_240() -> Camera {
        Camera {
            width: 240,
            height: 240,
            fx: 96.0,
            fy: 96.0,
            cx: 119.5,
            cy: 119.5,
            distortion: Distortion::KannalaBrandt([-0.012, 0.0025, -0.0004, 0.0]),
        }
    }

    fn brown() -> Camera {
        Camera {
            distortion: Distortion::BrownConrady {
                k1: -0.2,
                k2: 0.05,
                p1: 0.001,
                p2: -0.0005,
                k3: -0.004,
            },
            ..reference_240()
        }
    }

    #[test]
    fn kannala_brandt_by_hand() {
        // A point 45° off axis along X: ϑ = π/4, r = 1.
        let c = reference_240();
        let t = std::f64::consts::FRAC_PI_4;
        let td = t * (1.0 - 0.012 * t.powi(2) + 0.0025 * t.powi(4) - 0.0004 * t.powi(6));
        let uv = c.project(&Vector3::new(10.0, 0.0, 10.0)).unwrap();
        assert!((uv.x - (96.0 * td + 119.5)).abs() < 1e-12);
        assert!((uv.y - 119.5).abs() < 1e-12);
        assert_eq!(
            c.project(&Vector3::new(0.0, 0.0, 5.0)).unwrap(),
            Vector2::new(119.5, 119.5)
        );
        assert!(c.project(&Vector3::new(1.0, 0.0, 0.0)).is_none());
        assert!(c.project(&Vector3::new(f64::NAN, 0.0, 1.0)).is_none());
    }

    #[test]
    fn unproject_inverts_project() {
        for cam in [reference_240(), brown()] {
            for &(x, y) in &[
                (0.0, 0.0),
                (0.3, -0.2),
                (-1.1, 0.7),
                (2.0, 1.5),
                (-0.01, 0.02),
            ] {
                if matches!(cam.distortion, Distortion::BrownConrady { .. }) && x * x + y * y > 1.0
                {
                    continue; // outside where the polynomial is monotonic
                }
                let p = Vector3::new(x, y, 1.0);
                let uv = cam.project(&p).unwrap();
                let ray = cam.unproject(uv.x, uv.y).unwrap();
                let err = (ray - p.normalize()).norm();
                assert!(err < 1e-10, "{cam:?} {x} {y}: {err}");
            }
        }
    }

    #[test]
    fn fused_projection_matches_the_two_pass_one() {
        for cam in [reference_240(), brown()] {
            for p in [
                Vector3::new(3.0, -4.0, 11.0),
                Vector3::new(0.0, 0.0, 5.0),
                Vector3::new(-30.0, 12.0, 9.0),
                Vector3::new(1e-12, 0.0, 3.0),
            ] {
                let (uv, j) = cam.project_with_jacobian(&p).unwrap();
                let (uv2, j2) = cam.project_with_jacobian_fused(&p).unwrap();
                assert!(
                    (uv - uv2).norm() < 1e-12 && (j - j2).norm() < 1e-9,
                    "{cam:?} {p}"
                );
            }
            assert!(
                cam.project_with_jacobian_fused(&Vector3::new(1.0, 0.0, -1.0))
                    .is_none()
            );
            assert!(
                cam.project_with_jacobian_fused(&Vector3::new(f64::NAN, 0.0, 1.0))
                    .is_none()
            );
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for cam in [reference_240(), brown()] {
            let p = Vector3::new(3.0, -4.0, 11.0);
            let (_, j) = cam.project_with_jacobian(&p).unwrap();
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = 1e-6;
                let num = (cam.project(&(p + d)).unwrap() - cam.project(&(p - d)).unwrap()) / 2e-6;
                for r in 0..2 {
                    assert!((num[r] - j[(r, k)]).abs() < 1e-5, "{cam:?} {r}{k}");
                }
            }
        }
    }
}
