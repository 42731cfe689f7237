//! Pose speed per frame (targets from issue 5: analytic P4P ≤ 2 µs, refinement ≤ 50 µs).
//! Run: `cargo bench --bench pose`.

use divan::{Bencher, black_box};
use kneebench::geometry::Pose;
use kneebench::pose::{self, ImagePoint, Method, PoseInput, p4p};
use kneebench::profile::Profile;
use nalgebra::{Vector2, Vector3};

fn main() {
    divan::main();
}

/// A frame at pitch 30° with its visible control points (three whole pairs), perturbed
/// by up to `noise_px` (so the refinement has work to do).
fn frame(width: u32, noise_px: f64) -> (Profile, kneebench::camera::Camera, Vec<ImagePoint>) {
    let profile = Profile::reference();
    let camera = profile.camera(width, width).unwrap();
    let truth = Pose::from_setting(30.0, 5.0, 3.0, 37.0);
    let points: Vec<ImagePoint> = profile
        .control_points()
        .iter()
        .enumerate()
        .filter_map(|(i, c)| {
            let p = truth.femoral_to_spacer(&c.position_f);
            let normal =
                truth.rotation.transpose() * Vector3::new(0.0, c.alpha.sin(), -c.alpha.cos());
            if normal.dot(&(-p)) <= 0.26 * p.norm() {
                return None;
            }
            let uv = camera.project(&p)?
                + Vector2::new(
                    noise_px * ((i as f64) * 1.7).sin(),
                    noise_px * ((i as f64) * 2.3).cos(),
                );
            Some(ImagePoint {
                id: c.id,
                uv,
                sigma_px: 0.3,
                cov_px: None,
                footprint_width_px: None,
            })
        })
        .collect();
    (profile, camera, points)
}

#[divan::bench(args = [240, 480])]
fn paper_p4p_solve(bencher: Bencher, width: u32) {
    // exact points: the paper's chain refuses many noisy frames (tests/pose/noise.rs)
    let (profile, camera, points) = frame(width, 0.0);
    bencher.bench(|| {
        pose::solve(black_box(&PoseInput::free(
            &points,
            &camera,
            &profile,
            Method::PaperP4p,
        )))
        .unwrap()
    });
}

#[divan::bench]
fn paper_p4p_solve_noisy_240(bencher: Bencher) {
    // 0.1 px: the misfit polish of the P4P takes about twice the steps of exact points
    let (profile, camera, points) = frame(240, 0.1);
    bencher.bench(|| {
        pose::solve(black_box(&PoseInput::free(
            &points,
            &camera,
            &profile,
            Method::PaperP4p,
        )))
        .unwrap()
    });
}

/// The ratio reference: a fixed workload outside this crate (nalgebra's SVD of a 3×5
/// matrix, what equation (23)'s null space cost before), to compare runs on a shared
/// machine.
#[divan::bench]
fn reference_svd_3x5(bencher: Bencher) {
    let a = nalgebra::Matrix3x5::from_fn(|i, j| ((i * 5 + j) as f64 * 0.7).sin());
    bencher.bench(|| {
        black_box(&a)
            .svd_unordered(false, true)
            .singular_values
            .sum()
    });
}

#[divan::bench]
fn paper_p4p_core(bencher: Bencher) {
    // equations (11)–(24) alone, on four rays
    p4p_core(bencher, 0.0);
}

#[divan::bench]
fn paper_p4p_core_noisy_240(bencher: Bencher) {
    // with the misfit polish's work of paper_p4p_solve_noisy_240
    p4p_core(bencher, 0.1);
}

fn p4p_core(bencher: Bencher, noise_px: f64) {
    let (profile, camera, points) = frame(240, noise_px);
    let cps = profile.control_points();
    let get = |pair: u8, right: bool| {
        let p = points
            .iter()
            .find(|p| p.id.pair == pair && p.id.right == right)
            .unwrap();
        let f = cps.iter().find(|c| c.id == p.id).unwrap().position_f;
        (camera.unproject(p.uv.x, p.uv.y).unwrap(), f)
    };
    let c = [get(2, false), get(2, true), get(4, true), get(4, false)];
    let rays = c.map(|(r, _)| r);
    let (d1, d2) = ((c[1].1 - c[0].1).norm(), (c[3].1 - c[0].1).norm());
    bencher.bench(|| p4p::solve_rectangle(black_box(&rays), black_box(d1), black_box(d2)).unwrap());
}

#[divan::bench(args = [240, 480])]
fn refined_solve(bencher: Bencher, width: u32) {
    let (profile, camera, points) = frame(width, 0.3);
    bencher.bench(|| {
        pose::solve(black_box(&PoseInput::free(
            &points,
            &camera,
            &profile,
            Method::Refined,
        )))
        .unwrap()
    });
}

#[divan::bench]
fn parts_unproject_six_points(bencher: Bencher) {
    let (_, camera, points) = frame(240, 0.0);
    bencher.bench(|| {
        points
            .iter()
            .map(|p| camera.unproject(black_box(p.uv.x), p.uv.y).unwrap().z)
            .sum::<f64>()
    });
}

/// The points as the refinement takes them (σ 0.3 px each).
fn observations(profile: &Profile, points: &[ImagePoint]) -> Vec<pose::refine::Observation> {
    let cps = profile.control_points();
    points
        .iter()
        .map(|p| {
            pose::refine::Observation::isotropic(
                cps.iter().find(|c| c.id == p.id).unwrap().position_f,
                p.uv,
                0.3,
            )
        })
        .collect()
}

#[divan::bench]
fn parts_normal_equations_six_points(bencher: Bencher) {
    let (profile, camera, points) = frame(240, 0.0);
    let obs = observations(&profile, &points);
    let q = pose::refine::params_of(&Pose::from_setting(30.0, 5.0, 3.0, 37.0));
    bencher.bench(|| {
        pose::refine::normal_equations(&camera, black_box(&obs), &q)
            .unwrap()
            .2
    });
}

#[divan::bench]
fn parts_control_points(bencher: Bencher) {
    let profile = Profile::reference();
    bencher.bench(|| black_box(&profile).control_points().len());
}

#[divan::bench]
fn parts_p4p_sigma(bencher: Bencher) {
    // the P4P's σ and residual: H over the rectangle's four points, χ² over all
    let (profile, camera, points) = frame(240, 0.1);
    let obs = observations(&profile, &points);
    let q = pose::refine::params_of(&Pose::from_setting(30.0, 5.0, 3.0, 37.0));
    bencher.bench(|| {
        pose::refine::p4p_variance(&camera, black_box(&obs), &q, [0, 1, 3, 2])
            .unwrap()
            .0
            .unwrap()
    });
}

#[divan::bench]
fn parts_project_six_points(bencher: Bencher) {
    // the floor of parts_p4p_sigma: the residuals need every point's projection
    let (profile, camera, points) = frame(240, 0.0);
    let truth = Pose::from_setting(30.0, 5.0, 3.0, 37.0);
    let cps = profile.control_points();
    let pc: Vec<Vector3<f64>> = points
        .iter()
        .map(|p| truth.femoral_to_spacer(&cps.iter().find(|c| c.id == p.id).unwrap().position_f))
        .collect();
    bencher.bench(|| {
        black_box(&pc)
            .iter()
            .map(|p| camera.project_with_jacobian_fused(p).unwrap().0.x)
            .sum::<f64>()
    });
}
