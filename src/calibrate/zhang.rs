//! First estimates of the intrinsics and of every view's pose (Zhang 2000, "A flexible
//! new technique for camera calibration").
//!
//! Each view's homography `H ~ K [r1 r2 t]` from the board plane to the image is found by
//! the normalised DLT. For the pinhole part, `ω = K⁻ᵀK⁻¹` satisfies two linear
//! constraints per view, `h1ᵀωh2 = 0` and `h1ᵀωh1 = h2ᵀωh2` (Zhang's equations 3–4);
//! with zero skew, ω has five unknowns up to scale, solved by SVD from three or more
//! views, and `K` follows from it in closed form (Zhang's Appendix B). The pose of each
//! view is then `r1 = λK⁻¹h1`, `r2 = λK⁻¹h2`, `r3 = r1 × r2`, `t = λK⁻¹h3`, made a proper
//! rotation by SVD.
//!
//! A fisheye breaks the homography far from the axis, so for Kannala-Brandt the pixels
//! are first unwrapped with the equidistant model `ϑ = r / f` about the image centre
//! (what a fisheye's `ϑ_d(ϑ)` is to first order), `f` chosen from a scan as the one
//! under which the unwrapped views are most nearly homographies of the board; Zhang's
//! closed form is applied to the unwrapped points. Distortion starts at zero, and the
//! bundle adjustment takes it from there. Brown-Conrady starts from Zhang's closed form
//! on the pixels themselves (the distortion is small enough near the centre).

use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};

use super::{Board, BoardPose, Error, Result};
use crate::camera::{Camera, Distortion};
use crate::profile::CameraModel;

/// A homography by the normalised DLT (Hartley), board `(x, y)` to image `(u, v)`.
#[must_use]
pub fn homography(board: &[Vector2<f64>], image: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    if board.len() < 4 || board.len() != image.len() {
        return None;
    }
    let (tb, nb) = normaliser(board);
    let (ti, ni) = normaliser(image);
    let mut a = DMatrix::<f64>::zeros(2 * board.len(), 9);
    for (k, (p, q)) in nb.iter().zip(&ni).enumerate() {
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        let r = 2 * k;
        a.row_mut(r)
            .copy_from_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
        a.row_mut(r + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
    }
    let h = smallest_right_singular(&a)?;
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let out = ti.try_inverse()? * hn * tb;
    let s = out[(2, 2)];
    (s.abs() > 1e-15).then(|| out / s)
}

fn smallest_right_singular(a: &DMatrix<f64>) -> Option<Vec<f64>> {
    // the eigenvector of AᵀA with the smallest eigenvalue
    let ata = a.transpose() * a;
    let eig = nalgebra::SymmetricEigen::new(ata);
    let (k, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))?;
    Some(eig.eigenvectors.column(k).iter().copied().collect())
}

/// Moves points to their centroid and scales them to a mean distance of √2.
fn normaliser(pts: &[Vector2<f64>]) -> (Matrix3<f64>, Vec<Vector2<f64>>) {
    let c = pts.iter().sum::<Vector2<f64>>() / pts.len() as f64;
    let mean = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / pts.len() as f64;
    let s = if mean > 1e-12 {
        2f64.sqrt() / mean
    } else {
        1.0
    };
    let t = Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0);
    (t, pts.iter().map(|p| (p - c) * s).collect())
}

/// Zhang's closed form for `K` (zero skew) from three or more homographies.
#[must_use]
pub fn intrinsics_from_homographies(hs: &[Matrix3<f64>]) -> Option<(f64, f64, f64, f64)> {
    if hs.len() < 3 {
        return None;
    }
    // ω = [[B11, 0, B13], [0, B22, B23], [B13, B23, B33]] (zero skew: B12 = 0)
    let v = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (a, b) = (h.column(i), h.column(j));
        [
            a[0] * b[0],
            a[1] * b[1],
            a[2] * b[0] + a[0] * b[2],
            a[2] * b[1] + a[1] * b[2],
            a[2] * b[2],
        ]
    };
    let mut m = DMatrix::<f64>::zeros(2 * hs.len(), 5);
    for (k, h) in hs.iter().enumerate() {
        // scale each homography to unit norm so that every view weighs alike
        let h = h / h.norm();
        let v12 = v(&h, 0, 1);
        let v11 = v(&h, 0, 0);
        let v22 = v(&h, 1, 1);
        m.row_mut(2 * k).copy_from_slice(&v12);
        let d: Vec<f64> = v11.iter().zip(&v22).map(|(a, b)| a - b).collect();
        m.row_mut(2 * k + 1).copy_from_slice(&d);
    }
    let b = smallest_right_singular(&m)?;
    let (b11, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4]);
    // Appendix B with B12 = 0
    let cy = -b23 / b22;
    let lambda = b33 - b13 * b13 / b11 + cy * b23;
    let cx = -b13 / b11;
    let fx2 = lambda / b11;
    let fy2 = lambda / b22;
    (fx2 > 0.0 && fy2 > 0.0 && fx2.is_finite() && fy2.is_finite())
        .then(|| (fx2.sqrt(), fy2.sqrt(), cx, cy))
}

/// The pose of a view from its homography and `K`.
#[must_use]
pub fn pose_from_homography(h: &Matrix3<f64>, k: &Matrix3<f64>) -> Option<BoardPose> {
    let m = k.try_inverse()? * h;
    let (h1, h2, h3) = (m.column(0), m.column(1), m.column(2));
    let mut lambda = 2.0 / (h1.norm() + h2.norm());
    // the board lies in front of the camera
    if h3[2] * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = h1 * lambda;
    let r2 = h2 * lambda;
    let r3 = r1.cross(&r2);
    let r = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = r.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut rot = u * vt;
    if rot.determinant() < 0.0 {
        rot = -rot;
    }
    Some(BoardPose {
        rotation: rot,
        translation: h3 * lambda,
    })
}

/// Mean distance between the points and the homography's images of the board.
fn homography_residual(h: &Matrix3<f64>, board: &[Vector2<f64>], image: &[Vector2<f64>]) -> f64 {
    board
        .iter()
        .zip(image)
        .map(|(b, q)| {
            let p = h * Vector3::new(b.x, b.y, 1.0);
            (p.xy() / p.z - q).norm()
        })
        .sum::<f64>()
        / board.len() as f64
}

/// First intrinsics and view poses for `model`, from each view's corners in board order.
pub fn initialise(
    model: CameraModel,
    width: u32,
    height: u32,
    board: &Board,
    views: &[Vec<Vector2<f64>>],
) -> Result<(Camera, Vec<BoardPose>)> {
    if views.len() < 3 {
        return Err(Error::TooFewViews {
            found: views.len(),
            need: 3,
        });
    }
    let flat: Vec<Vector2<f64>> = board.corners().iter().map(nalgebra::Matrix::xy).collect();
    let (cx0, cy0) = (
        (f64::from(width) - 1.0) / 2.0,
        (f64::from(height) - 1.0) / 2.0,
    );
    let numerical = |what: &str| Error::Numerical(format!("initial estimate failed: {what}"));
    // the pixels the pinhole part sees: unwrapped for a fisheye
    let (pinhole_views, f_unwrap): (Vec<Vec<Vector2<f64>>>, Option<f64>) = match model {
        CameraModel::BrownConrady => (views.to_vec(), None),
        CameraModel::KannalaBrandt => {
            let unwrap = |f: f64, v: &[Vector2<f64>]| -> Option<Vec<Vector2<f64>>> {
                v.iter()
                    .map(|q| {
                        let (dx, dy) = (q.x - cx0, q.y - cy0);
                        let rd = dx.hypot(dy);
                        let theta = rd / f;
                        if theta >= 1.45 {
                            return None;
                        }
                        let s = if rd < 1e-12 {
                            1.0
                        } else {
                            f * theta.tan() / rd
                        };
                        Some(Vector2::new(cx0 + dx * s, cy0 + dy * s))
                    })
                    .collect()
            };
            let diag = f64::from(width).hypot(f64::from(height));
            let mut best: Option<(f64, f64)> = None;
            for k in 0..60 {
                // f from a fifth to twice the diagonal, geometrically
                let f = diag * 0.08 * (2.0f64 / 0.08).powf(f64::from(k) / 59.0);
                let mut cost = 0.0;
                let mut ok = true;
                for v in views {
                    let Some(u) = unwrap(f, v) else {
                        ok = false;
                        break;
                    };
                    let Some(h) = homography(&flat, &u) else {
                        ok = false;
                        break;
                    };
                    // in normalised units, so that different f compare
                    cost += homography_residual(&h, &flat, &u) / f;
                }
                if ok && best.is_none_or(|(_, c)| cost < c) {
                    best = Some((f, cost));
                }
            }
            let (f, _) = best.ok_or_else(|| numerical("no focal length unwraps the views"))?;
            let unwrapped = views
                .iter()
                .map(|v| unwrap(f, v).expect("checked in the scan"))
                .collect();
            (unwrapped, Some(f))
        }
    };
    let hs: Vec<Matrix3<f64>> = pinhole_views
        .iter()
        .map(|v| homography(&flat, v))
        .collect::<Option<_>>()
        .ok_or_else(|| numerical("a view's homography is degenerate"))?;
    // Zhang's closed form; where it gives nonsense (too little perspective in the
    // views), the scan's focal length or half the width about the centre
    let fallback = f_unwrap.unwrap_or(f64::from(width) / 2.0);
    let (fx, fy, cx, cy) = match intrinsics_from_homographies(&hs) {
        Some((fx, fy, cx, cy))
            if (fx / fallback - 1.0).abs() < 0.5
                && (fy / fx - 1.0).abs() < 0.2
                && (cx - cx0).abs() < 0.25 * f64::from(width)
                && (cy - cy0).abs() < 0.25 * f64::from(height) =>
        {
            (fx, fy, cx, cy)
        }
        _ => (fallback, fallback, cx0, cy0),
    };
    // with a fisheye the unwrapping assumed the image centre: keep it consistent
    let (cx, cy) = if f_unwrap.is_some() {
        (cx0, cy0)
    } else {
        (cx, cy)
    };
    let (fx, fy) = if let Some(f) = f_unwrap {
        (f, f * fy / fx)
    } else {
        (fx, fy)
    };
    let k = Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0);
    let poses = hs
        .iter()
        .map(|h| pose_from_homography(h, &k))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| numerical("a view's pose is degenerate"))?;
    let distortion = match model {
        CameraModel::KannalaBrandt => Distortion::KannalaBrandt([0.0; 4]),
        CameraModel::BrownConrady => Distortion::BrownConrady {
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        },
    };
    Ok((
        Camera {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion,
        },
        poses,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zhang_recovers_a_pinhole_camera() {
        let k = Matrix3::new(300.0, 0.0, 160.0, 0.0, 290.0, 120.0, 0.0, 0.0, 1.0);
        let board: Vec<Vector2<f64>> = (0..6)
            .flat_map(|j| {
                (0..8).map(move |i| Vector2::new(f64::from(i) * 10.0, f64::from(j) * 10.0))
            })
            .collect();
        let mut hs = Vec::new();
        for (a, b, c) in [
            (0.3, 0.1, 0.0),
            (-0.2, 0.4, 0.3),
            (0.1, -0.5, -0.2),
            (0.5, 0.2, 1.0),
        ] {
            let r = super::super::rotation_exp(&Vector3::new(a, b, c));
            let t = Vector3::new(-30.0, -20.0, 250.0);
            let img: Vec<Vector2<f64>> = board
                .iter()
                .map(|p| {
                    let q = k * (r * Vector3::new(p.x, p.y, 0.0) + t);
                    q.xy() / q.z
                })
                .collect();
            let h = homography(&board, &img).unwrap();
            assert!(homography_residual(&h, &board, &img) < 1e-8);
            let pose = pose_from_homography(&h, &k).unwrap();
            assert!((pose.rotation - r).norm() < 1e-8 && (pose.translation - t).norm() < 1e-6);
            hs.push(h);
        }
        let (fx, fy, cx, cy) = intrinsics_from_homographies(&hs).unwrap();
        assert!(
            (fx - 300.0).abs() < 1e-5 && (fy - 290.0).abs() < 1e-5,
            "{fx} {fy}"
        );
        assert!(
            (cx - 160.0).abs() < 1e-5 && (cy - 120.0).abs() < 1e-5,
            "{cx} {cy}"
        );
    }

    #[test]
    fn first_estimates_of_both_models_are_close_enough_for_the_bundle() {
        use crate::sim::chessboard::{survey_views, test_camera, true_corners};
        let board = Board::parse("7x5", 5.0).unwrap();
        for kb in [true, false] {
            let cam = test_camera(kb, 240);
            let poses = survey_views(&cam, &board, 8, 2);
            let views: Vec<Vec<Vector2<f64>>> = poses
                .iter()
                .map(|p| {
                    true_corners(&cam, &board, p)
                        .into_iter()
                        .map(Option::unwrap)
                        .collect()
                })
                .collect();
            let model = if kb {
                CameraModel::KannalaBrandt
            } else {
                CameraModel::BrownConrady
            };
            let (init, est) = initialise(model, 240, 240, &board, &views).unwrap();
            eprintln!("{kb}: {init:?}");
            assert!((init.fx / cam.fx - 1.0).abs() < 0.1, "{init:?}");
            assert!(
                (init.cx - cam.cx).abs() < 10.0 && (init.cy - cam.cy).abs() < 10.0,
                "{init:?}"
            );
            // the poses put the board in front of the camera, about where it is
            for (e, t) in est.iter().zip(&poses) {
                assert!(e.translation.z > 0.0);
                assert!((e.translation - t.translation).norm() < 0.25 * t.translation.norm());
            }
        }
    }
}
