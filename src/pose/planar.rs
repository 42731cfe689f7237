//! A planar start for the refinement, beyond the paper: the pose of one rectangle from
//! the homography between its plane and the normalised image (Zhang's decomposition).
//!
//! Why: the paper's chain (11)–(24) takes each corner's depth from a different subset of
//! the equations, so pixel noise is amplified (0.5 px at 240² moves corners by several
//! millimetres, `tests/pose/noise.rs`); the homography fits all four rays at once in a
//! linear least-squares sense and is a far better start.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use crate::geometry::Pose;

/// The pose of F from a rectangle's corners in F and unit rays towards them in C.
#[must_use]
pub fn homography_pose(rays: &[Vector3<f64>; 4], corners_f: &[Vector3<f64>; 4]) -> Option<Pose> {
    let (axes_f, origin_f) = super::p4p::rectangle_frame(corners_f).ok()?;
    // plane coordinates of the corners in A
    let plane: [(f64, f64); 4] = corners_f.map(|c| {
        let a = axes_f.transpose() * (c - origin_f);
        (a.x, a.y)
    });
    // DLT with h33 = 1: two equations per corner
    let mut m = SMatrix::<f64, 8, 8>::zeros();
    let mut rhs = SVector::<f64, 8>::zeros();
    for (k, ((x, y), r)) in plane.iter().zip(rays).enumerate() {
        if !(r.z > 1e-9) {
            return None;
        }
        let (u, v) = (r.x / r.z, r.y / r.z);
        let i = 2 * k;
        m.fixed_view_mut::<1, 8>(i, 0).copy_from_slice(&[
            *x,
            *y,
            1.0,
            0.0,
            0.0,
            0.0,
            -u * x,
            -u * y,
        ]);
        m.fixed_view_mut::<1, 8>(i + 1, 0).copy_from_slice(&[
            0.0,
            0.0,
            0.0,
            *x,
            *y,
            1.0,
            -v * x,
            -v * y,
        ]);
        rhs[i] = u;
        rhs[i + 1] = v;
    }
    let h = m.lu().solve(&rhs)?;
    let hm = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0);
    let (h1, h2, h3) = (
        hm.column(0).into_owned(),
        hm.column(1).into_owned(),
        hm.column(2).into_owned(),
    );
    let scale = 2.0 / (h1.norm() + h2.norm());
    // the plane is in front of the camera
    let sign = if h3.z * scale > 0.0 { 1.0 } else { -1.0 };
    let (r1, r2, t) = (h1 * scale * sign, h2 * scale * sign, h3 * scale * sign);
    let approx = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    // nearest rotation (polar decomposition by SVD)
    let svd = approx.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut axes_c = u * vt;
    if axes_c.determinant() < 0.0 {
        let mut u2 = u;
        u2.column_mut(2).neg_mut();
        axes_c = u2 * vt;
    }
    // A in C: C_C = axes_c C_A + t; F in A: C_A = axes_fᵀ (C_F − origin_f), equation (10)
    let rotation = axes_f * axes_c.transpose();
    let translation = t - axes_c * (axes_f.transpose() * origin_f);
    let pose = Pose {
        rotation,
        translation,
    };
    (pose
        .rotation
        .iter()
        .chain(pose.translation.iter())
        .all(|v| v.is_finite()))
    .then_some(pose)
}
