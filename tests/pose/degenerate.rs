//! Degenerate input gives a reason, never a NaN pose or a panic.

use crate::support::pose as pose_common;

use kneebench::geometry::Pose;
use kneebench::pose::{self, Error, ImagePoint, Method, PoseInput};
use kneebench::profile::{ControlPointId, Profile};
use nalgebra::Vector2;
use pose_common::visible_points;
use proptest::prelude::*;

fn frame() -> (Profile, kneebench::camera::Camera, Vec<ImagePoint>) {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let points = visible_points(
        &profile,
        &camera,
        &Pose::from_setting(30.0, 5.0, 3.0, 37.0),
        0.5,
    );
    assert!(points.len() >= 6);
    (profile, camera, points)
}

fn solve(
    points: &[ImagePoint],
    method: Method,
    prior: Option<&Pose>,
) -> Result<pose::PoseSolution, Error> {
    let (profile, camera, _) = frame();
    pose::solve(&PoseInput {
        points,
        camera: &camera,
        profile: &profile,
        method,
        prior,
        constraint: None,
    })
}

const METHODS: [Method; 2] = [Method::PaperP4p, Method::Refined];

#[test]
fn too_few_points() {
    let (.., points) = frame();
    for m in METHODS {
        for n in 0..4 {
            let e = solve(&points[..n], m, None).unwrap_err();
            assert!(
                matches!(e, Error::TooFewPoints { found, .. } if found == n),
                "{m:?} {n}: {e}"
            );
        }
    }
    // one whole pair and two single points: the refinement needs a prior to start
    let one_pair: Vec<ImagePoint> = points
        .iter()
        .filter(|p| p.id.pair == 2 || !p.id.right)
        .copied()
        .collect();
    let e = solve(&one_pair, Method::Refined, None).unwrap_err();
    assert!(e.to_string().contains("two whole pairs"), "{e}");
    let prior = Pose::from_setting(28.0, 3.0, 2.0, 37.0);
    let s = solve(&one_pair, Method::Refined, Some(&prior)).unwrap();
    assert!((s.euler.pitch - 30.0).abs() < 1e-6, "{:?}", s.euler);
}

#[test]
fn non_finite_and_bad_sigma() {
    let (.., points) = frame();
    for m in METHODS {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut p = points.clone();
            p[1].uv.y = bad;
            let e = solve(&p, m, None).unwrap_err();
            assert!(
                matches!(e, Error::NonFinite { id, .. } if id == points[1].id),
                "{e}"
            );
            assert!(e.to_string().contains(&points[1].id.to_string()), "{e}");
            let mut p = points.clone();
            p[0].sigma_px = bad;
            assert!(matches!(
                solve(&p, m, None).unwrap_err(),
                Error::BadSigma { .. }
            ));
        }
        // a covariance that is no covariance (negative, or |c_uv| beyond the axes')
        for cov in [
            [-0.01, 0.0, 0.01],
            [0.01, 0.02, 0.01],
            [f64::NAN, 0.0, 0.01],
        ] {
            let mut p = points.clone();
            p[3].cov_px = Some(cov);
            let e = solve(&p, m, None).unwrap_err();
            assert!(
                matches!(e, Error::BadCovariance { id, .. } if id == points[3].id),
                "{m:?}: {e}"
            );
            assert!(e.to_string().contains("covariance-px"), "{e}");
        }
        let mut p = points.clone();
        p[2].sigma_px = 0.0;
        assert_eq!(
            solve(&p, m, None).unwrap_err().to_string(),
            format!(
                "pose: point {} has sigma-px '0', needs a positive finite value",
                p[2].id
            )
        );
    }
}

#[test]
fn unknown_and_duplicate_points() {
    let (.., points) = frame();
    let mut p = points.clone();
    p[0].id = ControlPointId {
        pair: 7,
        right: false,
    };
    assert_eq!(
        solve(&p, Method::Refined, None).unwrap_err().to_string(),
        "pose: point 7L is not a control point of profile 'reference'"
    );
    let mut p = points.clone();
    p.push(points[0]);
    assert!(
        matches!(solve(&p, Method::PaperP4p, None).unwrap_err(), Error::Duplicate { id } if id == points[0].id)
    );
}

#[test]
fn collinear_points() {
    let (.., points) = frame();
    for m in METHODS {
        // all on one image line
        let p: Vec<ImagePoint> = points
            .iter()
            .enumerate()
            .map(|(i, p)| ImagePoint {
                uv: Vector2::new(60.0 + 10.0 * i as f64, 80.0 + 5.0 * i as f64),
                ..*p
            })
            .collect();
        let e = solve(&p, m, None).unwrap_err();
        assert!(
            matches!(e, Error::Degenerate { .. }) && e.to_string().contains("collinear"),
            "{m:?}: {e}"
        );
        // all in one spot
        let p: Vec<ImagePoint> = points
            .iter()
            .map(|p| ImagePoint {
                uv: Vector2::new(100.0, 100.0),
                ..*p
            })
            .collect();
        assert!(matches!(
            solve(&p, m, None).unwrap_err(),
            Error::Degenerate { .. }
        ));
    }
}

#[test]
fn outside_the_lens_and_behind_the_camera() {
    let (.., points) = frame();
    for m in METHODS {
        let mut p = points.clone();
        p[0].uv = Vector2::new(1000.0, -900.0);
        let e = solve(&p, m, None).unwrap_err();
        assert!(
            matches!(e, Error::OutsideLens { id, .. } if id == points[0].id),
            "{m:?}: {e}"
        );
        assert!(e.to_string().contains("outside the lens"), "{e}");
    }
    // one whole pair: the refinement starts from the prior only; a prior with the
    // femoral component below the camera cannot be evaluated, and says why
    let one_pair: Vec<ImagePoint> = points
        .iter()
        .filter(|p| p.id.pair == 2 || !p.id.right)
        .copied()
        .collect();
    let below = Pose::from_setting(30.0, 0.0, 0.0, -37.0);
    let e = solve(&one_pair, Method::Refined, Some(&below)).unwrap_err();
    assert!(
        e.to_string().contains("behind the camera") || matches!(e, Error::NoConvergence { .. }),
        "{e}"
    );
}

#[test]
fn mirrored_image_is_refused() {
    // The image mirrored left-right: a pose would need the points to face away.
    let (profile, camera, points) = frame();
    let p: Vec<ImagePoint> = points
        .iter()
        .map(|p| ImagePoint {
            uv: Vector2::new(2.0 * camera.cx - p.uv.x, p.uv.y),
            ..*p
        })
        .collect();
    for m in METHODS {
        let r = pose::solve(&PoseInput::free(&p, &camera, &profile, m));
        assert!(r.is_err(), "{m:?}: {:?}", r.map(|s| s.euler));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
    /// Arbitrary pixel coordinates (the labels of a real frame, positions garbage): an
    /// error or a finite pose, never a panic or NaN.
    #[test]
    fn arbitrary_pixels_never_give_nan(coords in proptest::collection::vec((-50.0f64..300.0, -50.0f64..300.0), 10), sigma in 0.05f64..3.0, paper in any::<bool>()) {
        let (.., points) = frame();
        let p: Vec<ImagePoint> = points.iter().zip(&coords).map(|(p, &(u, v))| ImagePoint { uv: Vector2::new(u, v), sigma_px: sigma, ..*p }).collect();
        let m = if paper { Method::PaperP4p } else { Method::Refined };
        if let Ok(s) = solve(&p, m, None) {
            prop_assert!(s.pose.rotation.iter().chain(s.pose.translation.iter()).all(|v| v.is_finite()));
            prop_assert!(s.euler.pitch.is_finite() && s.rms_px.is_finite() && s.trajectory_point_c.iter().all(|v| v.is_finite()));
            prop_assert!(s.sigma.iter().all(|v| !v.is_nan()));
        }
    }
}
