//! The paper's analytic P4P and the refinement on exact synthetic projections.

use crate::support::pose as pose_common;

use kneebench::geometry::Pose;
use kneebench::pose::{self, Method, PoseInput, p4p};
use kneebench::profile::Profile;
use nalgebra::Vector3;
use pose_common::{pose_error, random_pose, visible_points, whole_pairs};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Corners `C1..C4` of a 24 × 10 mm rectangle turned by Euler angles and moved.
fn tilted_rectangle(a: f64, b: f64, c: f64, t: Vector3<f64>) -> [Vector3<f64>; 4] {
    let r = kneebench::geometry::rotation_from_euler(a, b, c);
    [(-12.0, -5.0), (12.0, -5.0), (12.0, 5.0), (-12.0, 5.0)]
        .map(|(x, y)| r * Vector3::new(x, y, 0.0) + t)
}

#[test]
fn corrected_appendix_a_quartics_vanish_at_the_true_k2() {
    // A rectangle D1 = 24, D2 = 10 seen obliquely; the true k2 from the geometry.
    let c = tilted_rectangle(0.5, 0.3, 0.2, Vector3::new(1.0, 2.0, 40.0));
    let (d1, d2) = ((c[1] - c[0]).norm(), (c[3] - c[0]).norm());
    let rays = c.map(|p| p.normalize());
    let x = c[0].norm();
    let cg2 = rays[0].dot(&rays[2]);
    let k2 = c[2].norm() / x - cg2; // OC3 = x (cos γ2 + k2) r3, equation (24)
    let co = p4p::coefficients(&rays, d1, d2);
    for (i, row) in co.rows.iter().enumerate() {
        let q =
            row[0] * k2.powi(4) + row[1] * k2.powi(3) + row[2] * k2.powi(2) + row[3] * k2 + row[4];
        let scale = row.iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(
            q.abs() < 1e-12 * scale.max(1e-300),
            "quartic {} = {q:e} at the true k2",
            i + 1
        );
    }
    let solved = p4p::solve_rectangle(&rays, d1, d2).unwrap();
    for (s, t) in solved.iter().zip(&c) {
        assert!((s - t).norm() < 1e-9, "{s} vs {t}");
    }
}

#[test]
fn printed_g3_does_not_vanish_where_the_corrected_one_does() {
    // The erratum matters: with the text's g3 = m(a1 b2 + a2 b1) + n3 (a1 d2 + a2 d1),
    // quartic 3 is not zero at the true k2.
    let c = tilted_rectangle(-0.4, 0.2, 0.1, Vector3::new(-3.0, 1.0, 38.0));
    let d1 = (c[1] - c[0]).norm();
    let d2 = (c[3] - c[0]).norm();
    let rays = c.map(|p| p.normalize());
    let k2 = c[2].norm() / c[0].norm() - rays[0].dot(&rays[2]);
    let co = p4p::coefficients(&rays, d1, d2);
    let [a1, b1, _, dd1, _] = co.t1;
    let [a2, b2, _, dd2, _] = co.t2;
    let (cg1, cg3) = (rays[0].dot(&rays[1]), rays[0].dot(&rays[3]));
    let m = rays[1].dot(&rays[3]);
    let n3 = cg3 * m - cg1;
    let printed_g3 = m * (a1 * b2 + a2 * b1) + n3 * (a1 * dd2 + a2 * dd1);
    let mut printed = co.rows[2];
    printed[1] = printed_g3;
    // residual relative to the size of the quartic's terms
    let q = |r: [f64; 5]| {
        let terms = [
            r[0] * k2.powi(4),
            r[1] * k2.powi(3),
            r[2] * k2.powi(2),
            r[3] * k2,
            r[4],
        ];
        terms.iter().sum::<f64>().abs() / terms.iter().map(|t| t.abs()).sum::<f64>()
    };
    assert!(
        q(co.rows[2]) < 1e-9,
        "corrected g3 relative residual {:e}",
        q(co.rows[2])
    );
    assert!(
        q(printed) > 1e-5,
        "printed g3 relative residual {:e}",
        q(printed)
    );
}

fn recovers_exact(method: Method, width: u32, trials: usize, seed: u64) {
    let profile = Profile::reference();
    let camera = profile.camera(width, width).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut solved = 0;
    while solved < trials {
        let truth = random_pose(&mut rng);
        let points = visible_points(&profile, &camera, &truth, 0.5);
        if whole_pairs(&points) < 2 {
            continue;
        }
        let input = PoseInput::free(&points, &camera, &profile, method);
        let s = pose::solve(&input).unwrap_or_else(|e| panic!("{truth:?}: {e}"));
        let (ang, mm) = pose_error(&s.pose, &truth);
        assert!(
            ang < 1e-6 && mm < 1e-6,
            "{method:?} {width}: error {ang:e}° {mm:e} mm at {:?}",
            truth.euler()
        );
        let p = truth.femoral_to_spacer(&profile.trajectory_point());
        assert!((s.trajectory_point_c - p).norm() < 1e-6);
        assert!(s.rms_px < 1e-6, "rms {}", s.rms_px);
        solved += 1;
    }
}

#[test]
fn paper_p4p_recovers_exact_poses_at_240() {
    recovers_exact(Method::PaperP4p, 240, 300, 1);
}

#[test]
fn paper_p4p_recovers_exact_poses_at_480() {
    recovers_exact(Method::PaperP4p, 480, 300, 2);
}

#[test]
fn refined_recovers_exact_poses_at_240_and_480() {
    recovers_exact(Method::Refined, 240, 200, 3);
    recovers_exact(Method::Refined, 480, 200, 4);
}

#[test]
fn p4p_uses_the_biggest_rectangle_and_reports_its_pairs() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let truth = Pose::from_setting(30.0, 0.0, 0.0, 37.0);
    let points = visible_points(&profile, &camera, &truth, 0.5);
    let s = pose::solve(&PoseInput::free(
        &points,
        &camera,
        &profile,
        Method::PaperP4p,
    ))
    .unwrap();
    // the biggest image quadrilateral over all whole pairs, computed here independently
    let mut best = (0.0, (0, 0));
    for i in 1..=5u8 {
        for j in i + 1..=5u8 {
            let get = |k: u8, r: bool| {
                points
                    .iter()
                    .find(|p| p.id.pair == k && p.id.right == r)
                    .map(|p| p.uv)
            };
            let (Some(a), Some(b), Some(c), Some(d)) =
                (get(i, false), get(i, true), get(j, true), get(j, false))
            else {
                continue;
            };
            let area = 0.5
                * ((a.x * b.y - b.x * a.y)
                    + (b.x * c.y - c.x * b.y)
                    + (c.x * d.y - d.x * c.y)
                    + (d.x * a.y - a.x * d.y))
                    .abs();
            if area > best.0 {
                best = (area, (i, j));
            }
        }
    }
    assert!(best.0 > 0.0);
    assert_eq!(s.rectangle, Some(best.1));
    assert_eq!(s.pairs_used, vec![best.1.0, best.1.1]);
}
