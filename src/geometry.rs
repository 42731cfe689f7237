//! Pose conventions of `reference-device.md` §1 (the paper's equations 5, 6 and 27).
//!
//! `R_CF = R_x(θ) · R_y(φ) · R_z(ψ)`; a point maps as `C_F = R_CF (C_C − t_CF)`, so a
//! point of the femoral frame is at `C_C = R_CFᵀ C_F + t_CF` in the spacer frame.

use nalgebra::{Matrix3, Vector3};

/// A femoral pose: the rotation `R_CF` and the position `t_CF` of `O_F` in C (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// `R_CF`, maps spacer-frame offsets to femoral-frame ones
    pub rotation: Matrix3<f64>,
    /// `t_CF`, mm
    pub translation: Vector3<f64>,
}

/// Euler angles of a pose, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EulerDeg {
    /// θ, about X (flexion-extension)
    pub pitch: f64,
    /// ψ, about Z (internal-external)
    pub yaw: f64,
    /// φ, about Y
    pub roll: f64,
}

/// `R_x(θ) · R_y(φ) · R_z(ψ)`, the matrix of equation (5); angles in radians.
#[must_use]
pub fn rotation_from_euler(pitch: f64, yaw: f64, roll: f64) -> Matrix3<f64> {
    let (st, ct) = pitch.sin_cos();
    let (sp, cp) = roll.sin_cos();
    let (ss, cs) = yaw.sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, ct, -st, 0.0, st, ct);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rz = Matrix3::new(cs, -ss, 0.0, ss, cs, 0.0, 0.0, 0.0, 1.0);
    rx * ry * rz
}

/// `φ = asin R₀₂`, `θ = atan2(−R₁₂, R₂₂)`, `ψ = atan2(−R₀₁, R₀₀)`, in degrees.
#[must_use]
pub fn euler_from_rotation(r: &Matrix3<f64>) -> EulerDeg {
    EulerDeg {
        roll: r[(0, 2)].clamp(-1.0, 1.0).asin().to_degrees(),
        pitch: (-r[(1, 2)]).atan2(r[(2, 2)]).to_degrees(),
        yaw: (-r[(0, 1)]).atan2(r[(0, 0)]).to_degrees(),
    }
}

impl Pose {
    /// The pose of a platform setting: `φ = 0`, `θ`, `ψ`, `t_CF = [tx, 0, seated]`.
    #[must_use]
    pub fn from_setting(pitch_deg: f64, yaw_deg: f64, tx_mm: f64, seated_height_mm: f64) -> Self {
        Self {
            rotation: rotation_from_euler(pitch_deg.to_radians(), yaw_deg.to_radians(), 0.0),
            translation: Vector3::new(tx_mm, 0.0, seated_height_mm),
        }
    }

    /// A point given in F, in spacer coordinates (equation 6 inverted, equation 27).
    #[must_use]
    pub fn femoral_to_spacer(&self, p_f: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * p_f + self.translation
    }

    /// A point given in C, in femoral coordinates (equation 6).
    #[must_use]
    pub fn spacer_to_femoral(&self, p_c: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * (p_c - self.translation)
    }

    /// Its Euler angles.
    #[must_use]
    pub fn euler(&self) -> EulerDeg {
        euler_from_rotation(&self.rotation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trip_and_spec_formulas() {
        for &(p, y, r) in &[
            (0.0, 0.0, 0.0),
            (30.0, -5.0, 2.0),
            (90.0, 15.0, -3.0),
            (-20.0, 40.0, 10.0),
        ] {
            let m = rotation_from_euler(f64::to_radians(p), f64::to_radians(y), f64::to_radians(r));
            let e = euler_from_rotation(&m);
            assert!(
                (e.pitch - p).abs() < 1e-9 && (e.yaw - y).abs() < 1e-9 && (e.roll - r).abs() < 1e-9
            );
            assert!((m.determinant() - 1.0).abs() < 1e-12);
        }
        // pure pitch about X: Y goes towards Z
        let m = rotation_from_euler(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        assert!((m * Vector3::y() - Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn aligned_pose_puts_femoral_origin_above_spacer() {
        let pose = Pose::from_setting(0.0, 0.0, 0.0, 37.0);
        let p = pose.femoral_to_spacer(&Vector3::new(0.0, 0.0, -20.0));
        assert_eq!(p, Vector3::new(0.0, 0.0, 17.0));
        let back = pose.spacer_to_femoral(&p);
        assert!((back - Vector3::new(0.0, 0.0, -20.0)).norm() < 1e-12);
    }
}
