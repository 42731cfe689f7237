//! Noisy synthetic points: the reported σ is calibrated, the refinement beats the
//! paper's P4P, and the planar ambiguity is chosen by residual and flagged when close.

use crate::support::pose as pose_common;

use kneebench::pose::{self, ImagePoint, Method, PoseInput, PoseSolution};
use kneebench::profile::Profile;
use pose_common::{pose_error, random_pose, visible_points, whole_pairs, with_noise};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Per parameter `(θ, ψ, φ, t_x, t_y, t_z)`: RMS of error / reported σ, over `trials`
/// frames with at least `min_pairs` whole pairs.
fn normalised_rms(
    method: Method,
    width: u32,
    sigma_px: f64,
    min_pairs: usize,
    trials: usize,
    seed: u64,
) -> ([f64; 6], [f64; 6]) {
    let profile = Profile::reference();
    let camera = profile.camera(width, width).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut sum = [0.0; 6];
    let mut abs_err = [0.0f64; 6];
    let mut done = 0;
    while done < trials {
        let truth = random_pose(&mut rng);
        let exact = visible_points(&profile, &camera, &truth, sigma_px);
        if whole_pairs(&exact) < min_pairs {
            continue;
        }
        let points = with_noise(&exact, sigma_px, &mut rng);
        let input = PoseInput::free(&points, &camera, &profile, method);
        let s: PoseSolution =
            pose::solve(&input).unwrap_or_else(|e| panic!("{:?}: {e}", truth.euler()));
        let (e, t) = (truth.euler(), truth.translation);
        let err = [
            s.euler.pitch - e.pitch,
            s.euler.yaw - e.yaw,
            s.euler.roll - e.roll,
            s.pose.translation.x - t.x,
            s.pose.translation.y - t.y,
            s.pose.translation.z - t.z,
        ];
        for k in 0..6 {
            sum[k] += (err[k] / s.sigma[k]).powi(2);
            abs_err[k] = abs_err[k].max(err[k].abs());
        }
        done += 1;
    }
    (sum.map(|v| (v / trials as f64).sqrt()), abs_err)
}

#[test]
fn reported_sigma_is_calibrated_for_the_refined_pose() {
    // every frame (two whole pairs or more), and frames with three or more
    for (width, min_pairs, seed) in [(240, 2, 11), (480, 2, 12), (240, 3, 13)] {
        let (ratio, worst) = normalised_rms(Method::Refined, width, 0.5, min_pairs, 400, seed);
        eprintln!("{width}, ≥{min_pairs} pairs: rms(error/σ) {ratio:.3?}, worst {worst:.3?}");
        for (k, r) in ratio.iter().enumerate() {
            assert!(
                (1.0 / 1.5..=1.5).contains(r),
                "{width}: parameter {k}: rms(error/σ) = {r:.3}"
            );
        }
    }
}

/// Every `step`-th setting of the reference sweep with two whole pairs in view at
/// `camera`, with its exact points.
fn settings_with_two_pairs(
    profile: &Profile,
    camera: &kneebench::camera::Camera,
    step: usize,
) -> Vec<((f64, f64, f64), Vec<ImagePoint>)> {
    profile
        .sweep_grid()
        .into_iter()
        .step_by(step)
        .filter_map(|(pitch, yaw, tx)| {
            let truth = kneebench::geometry::Pose::from_setting(
                pitch,
                yaw,
                tx,
                profile.platform.seated_height_mm,
            );
            let exact = visible_points(profile, camera, &truth, 1.0);
            (whole_pairs(&exact) >= 2).then_some(((pitch, yaw, tx), exact))
        })
        .collect()
}

/// The index of the most oblique of `points`: the farthest from the image centre.
fn most_oblique(points: &[ImagePoint], camera: &kneebench::camera::Camera) -> usize {
    let centre = nalgebra::Vector2::new(camera.cx, camera.cy);
    (0..points.len())
        .max_by(|&a, &b| {
            (points[a].uv - centre)
                .norm()
                .total_cmp(&(points[b].uv - centre).norm())
        })
        .unwrap()
}

/// The refined pose of `points` under the bench platform's constraint; a failure
/// panics naming the setting.
fn solve_on_the_bench(
    profile: &Profile,
    camera: &kneebench::camera::Camera,
    points: &[ImagePoint],
    (pitch, yaw, tx): (f64, f64, f64),
) -> PoseSolution {
    let constraint =
        kneebench::pose::PosePrior::bench_platform(profile.platform.seated_height_mm, 0.05, 0.05);
    let input = PoseInput {
        points,
        camera,
        profile,
        method: Method::Refined,
        prior: None,
        constraint: Some(&constraint),
    };
    pose::solve(&input).unwrap_or_else(|e| panic!("p{pitch} y{yaw} t{tx}: {e}"))
}

/// RMS of (error / reported σ) for pitch, yaw and t_x over the reference sweep's
/// settings with two whole pairs, under the bench platform's constraint, each
/// point's noise σ drawn by `sigma_of` (px at `width`), and how many settings.
fn calibration_under_the_bench_constraint(
    width: u32,
    seed: u64,
    mut sigma_of: impl FnMut(&mut ChaCha8Rng) -> f64,
) -> ([f64; 3], u32) {
    let profile = Profile::reference();
    let camera = profile.camera(width, width).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut sum, mut n) = ([0.0; 3], 0);
    for (setting, exact) in settings_with_two_pairs(&profile, &camera, 1) {
        let (pitch, yaw, tx) = setting;
        let points: Vec<ImagePoint> = exact
            .iter()
            .map(|p| {
                let sigma = sigma_of(&mut rng);
                with_noise(std::slice::from_ref(p), sigma, &mut rng)[0]
            })
            .collect();
        let s = solve_on_the_bench(&profile, &camera, &points, setting);
        let err = [
            s.euler.pitch - pitch,
            s.euler.yaw - yaw,
            s.pose.translation.x - tx,
        ];
        for (k, sd) in [s.sigma[0], s.sigma[1], s.sigma[3]].into_iter().enumerate() {
            sum[k] += (err[k] / sd).powi(2);
        }
        n += 1;
    }
    (sum.map(|v| (v / f64::from(n)).sqrt()), n)
}

/// Under the bench platform's constraint (`φ = 0`, `t_y = 0`, `t_z` seated, as a
/// setting is defined) over the reference sweep: the free parameters' σ are
/// calibrated too. Counting the constraint's σ as an error of its own (`H⁻¹`)
/// gave 0.87, 0.94 and 0.73.
#[test]
fn reported_sigma_is_calibrated_under_the_bench_constraint() {
    let (ratio, n) = calibration_under_the_bench_constraint(240, 5, |_| 0.05);
    assert!(n > 400, "{n} settings with two whole pairs");
    for (r, name) in ratio.into_iter().zip(["pitch", "yaw", "t_x"]) {
        assert!(
            (0.85..=1.15).contains(&r),
            "{name}: rms(error/σ) = {r:.3} over {n}"
        );
    }
}

/// Centres of unequal σ (0.02–0.2 px, as a frame's frontal and oblique markers),
/// under the bench constraint: the refinement weighs them with its weight floor
/// (`Limits::weight_floor_px_at_240`) and its σ, propagated from the centres' own
/// σ (the sandwich), stay calibrated.
#[test]
fn reported_sigma_is_calibrated_with_the_weight_floor() {
    use rand::Rng;
    for width in [240, 480] {
        let scale = f64::from(width) / 240.0;
        let (ratio, n) = calibration_under_the_bench_constraint(width, 17, |rng| {
            rng.random_range(0.02..0.2) * scale
        });
        for (r, name) in ratio.into_iter().zip(["pitch", "yaw", "t_x"]) {
            assert!(
                (0.85..=1.15).contains(&r),
                "{width}: {name}: rms(error/σ) = {r:.3} over {n}"
            );
        }
    }
}

/// Two whole pairs only: four coplanar points, where a plane's two-fold ambiguity lives.
fn two_pairs_only(points: &[ImagePoint]) -> Option<Vec<ImagePoint>> {
    let mut pairs: Vec<u8> = (1..=5)
        .filter(|&k| points.iter().filter(|p| p.id.pair == k).count() == 2)
        .collect();
    pairs.truncate(2);
    (pairs.len() == 2).then(|| {
        points
            .iter()
            .filter(|p| pairs.contains(&p.id.pair))
            .copied()
            .collect()
    })
}

/// Over noisy two-pair frames with the component at `tz_mm`: (frames, frames with a
/// distinct second minimum, flagged frames). Asserts on the way that both candidates
/// are kept with the better residual winning, and that every frame where the other
/// candidate was nearer the truth is flagged.
fn ambiguity_counts(tz_mm: f64, trials: usize, seed: u64) -> (usize, usize, usize) {
    let profile = Profile::reference();
    let camera = profile.camera(480, 480).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut n, mut with_alternative, mut flagged) = (0, 0, 0);
    while n < trials {
        let mut truth = random_pose(&mut rng);
        truth.translation.z = tz_mm;
        let Some(exact) = two_pairs_only(&visible_points(&profile, &camera, &truth, 0.5)) else {
            continue;
        };
        n += 1;
        let points = with_noise(&exact, 0.5, &mut rng);
        let input = PoseInput::free(&points, &camera, &profile, Method::Refined);
        let s = pose::solve(&input).unwrap_or_else(|e| panic!("{:?}: {e}", truth.euler()));
        flagged += usize::from(s.ambiguity_flag);
        let Some(alt) = s.alternative else {
            assert!(!s.ambiguity_flag);
            continue;
        };
        with_alternative += 1;
        assert!(s.chi2 <= alt.chi2);
        if pose_error(&alt.pose, &truth).0 < pose_error(&s.pose, &truth).0 {
            assert!(
                s.ambiguity_flag,
                "{:?}: the mirror was nearer the truth but the frame is not flagged",
                truth.euler()
            );
        }
    }
    (n, with_alternative, flagged)
}

#[test]
fn planar_ambiguity_is_flagged_whenever_the_wrong_candidate_wins() {
    // Far away (weak perspective) a rectangle's mirror pose fits almost as well.
    let (n, alt, flagged) = ambiguity_counts(200.0, 200, 5);
    eprintln!("tz 200 mm: {n} two-pair frames, {alt} with a mirror minimum, {flagged} flagged");
    assert!(alt > n / 2 && flagged > n / 4, "{n} {alt} {flagged}");
    // At the spacer's 37 mm the fisheye's strong perspective tells them apart.
    let (n, alt, flagged) = ambiguity_counts(37.0, 200, 6);
    eprintln!("tz 37 mm: {n} two-pair frames, {alt} with a mirror minimum, {flagged} flagged");
    assert!(flagged * 20 < n, "{n} {alt} {flagged}");
}

#[test]
fn refinement_is_more_accurate_than_the_papers_p4p() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (mut paper, mut refined) = (Vec::new(), Vec::new());
    for _ in 0..300 {
        let truth = random_pose(&mut rng);
        let points = with_noise(
            &visible_points(&profile, &camera, &truth, 0.3),
            0.3,
            &mut rng,
        );
        for (method, out) in [
            (Method::PaperP4p, &mut paper),
            (Method::Refined, &mut refined),
        ] {
            // the paper's chain may refuse a noisy frame; count it as a 90° error
            let e = pose::solve(&PoseInput::free(&points, &camera, &profile, method))
                .map_or(90.0, |s| pose_error(&s.pose, &truth).0);
            out.push(e);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (p, r) = (median(&mut paper), median(&mut refined));
    eprintln!("median largest angle error at 0.3 px: paper P4P {p:.3}°, refined {r:.3}°");
    assert!(r < 0.5 * p, "refined {r} vs paper {p}");
}

#[test]
fn a_wrong_pair_identity_is_refused() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut tried = 0;
    while tried < 100 {
        let truth = random_pose(&mut rng);
        let exact = visible_points(&profile, &camera, &truth, 0.3);
        if whole_pairs(&exact) < 3 {
            continue;
        }
        tried += 1;
        // the vision stage swapped two adjacent pairs' numbers
        let present: Vec<u8> = (1..=5)
            .filter(|&k| exact.iter().filter(|p| p.id.pair == k).count() == 2)
            .collect();
        let (a, b) = (present[0], present[1]);
        let mut points = with_noise(&exact, 0.3, &mut rng);
        for p in &mut points {
            p.id.pair = if p.id.pair == a {
                b
            } else if p.id.pair == b {
                a
            } else {
                p.id.pair
            };
        }
        for method in [Method::PaperP4p, Method::Refined] {
            let r = pose::solve(&PoseInput::free(&points, &camera, &profile, method));
            assert!(
                r.is_err(),
                "{method:?} {:?}, pairs {a}<->{b} swapped: got a pose {:?}",
                truth.euler(),
                r.map(|s| s.euler)
            );
        }
    }
}

#[test]
fn per_point_sigma_weights_the_refinement() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let truth = kneebench::geometry::Pose::from_setting(40.0, 5.0, -3.0, 37.0);
    let mut points = visible_points(&profile, &camera, &truth, 0.3);
    assert!(whole_pairs(&points) >= 3);
    // one point off by 2 px
    let last = points.len() - 1;
    points[last].uv.x += 2.0;
    let solve_with_sigma = |sigma: f64, points: &mut Vec<ImagePoint>| {
        points[last].sigma_px = sigma;
        let input = PoseInput::free(points, &camera, &profile, Method::Refined);
        let s = pose::solve(&input).unwrap();
        pose_error(&s.pose, &truth)
    };
    let (trusted, _) = solve_with_sigma(0.3, &mut points);
    let (distrusted, _) = solve_with_sigma(30.0, &mut points);
    assert!(
        distrusted < 0.02 * trusted && distrusted < 0.01,
        "σ 30 px: {distrusted}°, σ 0.3 px: {trusted}°"
    );
}

/// One centre of a frame far off, with a σ that does not own up to it, is left
/// out under the bench constraint, also where it is one of a whole pair (the
/// frame solved again without it once left the paper's rectangle undefined, and
/// the bad centre stayed). Over the reference sweep at 240², the other centres
/// at σ 0.05 px: the most oblique centre 1.8 px off along `v`, σ 0.2 px. Before:
/// p40 y15 t−5 kept it, `χ²` 71 over 7 degrees of freedom, pitch 0.17° off.
#[test]
fn a_centre_far_off_is_left_out_under_the_bench_constraint() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut frames = 0;
    for (setting, exact) in settings_with_two_pairs(&profile, &camera, 3) {
        let (pitch, yaw, tx) = setting;
        if exact.len() < 5 {
            continue;
        }
        let mut points = with_noise(&exact, 0.05, &mut rng);
        let bad = most_oblique(&points, &camera);
        points[bad].uv.y += 1.8;
        points[bad].sigma_px = 0.2;
        let s = solve_on_the_bench(&profile, &camera, &points, setting);
        // the others' χ² (three free parameters): the bad centre alone adds ~70
        let dof = 2 * (points.len() - 1) - 3;
        assert!(
            s.chi2 < 3.0 * dof as f64,
            "p{pitch} y{yaw} t{tx}: χ² {:.1} over {dof}: {} kept",
            s.chi2,
            points[bad].id
        );
        let err = (s.euler.pitch - pitch).abs();
        assert!(
            err < 4.0 * s.sigma[0],
            "p{pitch} y{yaw} t{tx}: pitch {err:.3}° off, σ {:.3}°",
            s.sigma[0]
        );
        frames += 1;
    }
    assert!(frames >= 100, "{frames} frames");
}

/// A sliver is weighed by its width, not only by its σ (`Limits::sliver_weight`):
/// a centre 5 px (at 240²) wide, fitted 0.3 px off with a σ of 0.06 px (what
/// the footprint model leaves across so narrow a marker, which the fit's σ does
/// not hold), bends the pose far less when the refinement is told its width;
/// on exact points the width changes nothing.
#[test]
fn a_sliver_is_weighed_by_its_width() {
    let profile = Profile::reference();
    let camera = profile.camera(480, 480).unwrap();
    let scale = 2.0;
    let mut rng = ChaCha8Rng::seed_from_u64(47);
    let centre = nalgebra::Vector2::new(camera.cx, camera.cy);
    let (mut told, mut untold, mut frames) = (0.0, 0.0, 0);
    for (setting, exact) in settings_with_two_pairs(&profile, &camera, 3) {
        if exact.len() < 5 {
            continue;
        }
        let sliver = most_oblique(&exact, &camera);
        let widths = |points: &[ImagePoint], known: bool| -> Vec<ImagePoint> {
            points
                .iter()
                .enumerate()
                .map(|(i, p)| ImagePoint {
                    footprint_width_px: known
                        .then_some(if i == sliver { 5.0 } else { 20.0 } * scale),
                    ..*p
                })
                .collect()
        };
        let a = solve_on_the_bench(&profile, &camera, &widths(&exact, true), setting);
        let b = solve_on_the_bench(&profile, &camera, &widths(&exact, false), setting);
        assert!(
            (a.euler.pitch - b.euler.pitch).abs() < 1e-6
                && (a.euler.yaw - b.euler.yaw).abs() < 1e-6,
            "{setting:?}: exact points, pitch {} against {}",
            a.euler.pitch,
            b.euler.pitch
        );
        let mut points = with_noise(&exact, 0.03 * scale, &mut rng);
        let away = (points[sliver].uv - centre).normalize();
        points[sliver].uv += away * 0.3 * scale;
        points[sliver].sigma_px = 0.06 * scale;
        let a = solve_on_the_bench(&profile, &camera, &widths(&points, true), setting);
        let b = solve_on_the_bench(&profile, &camera, &widths(&points, false), setting);
        told += (a.euler.pitch - setting.0).powi(2);
        untold += (b.euler.pitch - setting.0).powi(2);
        frames += 1;
    }
    assert!(frames >= 100, "{frames} frames");
    let (told, untold) = (
        (told / f64::from(frames)).sqrt(),
        (untold / f64::from(frames)).sqrt(),
    );
    assert!(
        told < 0.6 * untold,
        "pitch RMS {told:.3}° told the sliver's width, {untold:.3}° not"
    );
}
