//! The kinetic trajectory checks on synthetic flexion sweeps.

use crate::support::pose as pose_common;

use kneebench::geometry::{Pose, rotation_from_euler};
use kneebench::pose::trajectory::{TrajectorySample, analyze};
use kneebench::pose::{self, Error, Method, PoseInput};
use kneebench::profile::{Profile, TrajectorySection};
use nalgebra::Vector3;
use pose_common::{visible_points, with_noise};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A slow flexion from 0° to 90° over 6 s at 30 Hz; `disturb(t)` gives extra
/// `(yaw°, tx mm, ty mm, tz mm)`.
fn sweep(disturb: impl Fn(f64) -> [f64; 4]) -> Vec<(f64, Pose)> {
    (0..180)
        .map(|i| {
            let t = f64::from(i) / 30.0;
            let pitch = 45.0 * (1.0 - (std::f64::consts::PI * t / 6.0).cos());
            let [yaw, tx, ty, tz] = disturb(t);
            let pose = Pose {
                rotation: rotation_from_euler(pitch.to_radians(), yaw.to_radians(), 0.0),
                translation: Vector3::new(tx, ty, 37.0 + tz),
            };
            (t, pose)
        })
        .collect()
}

fn samples(poses: &[(f64, Pose)], noise_mm: f64, rng: &mut impl Rng) -> Vec<TrajectorySample> {
    let p_f = Profile::reference().trajectory_point();
    let normal = rand_distr::Normal::new(0.0, noise_mm.max(1e-12)).unwrap();
    poses
        .iter()
        .map(|(t, pose)| TrajectorySample {
            time_s: *t,
            p_c: pose.femoral_to_spacer(&p_f) + Vector3::from_fn(|_, _| rng.sample(normal)),
        })
        .collect()
}

#[test]
fn smooth_symmetric_sweep_is_ok_and_fluctuations_or_drift_are_flagged() {
    let limits = Profile::reference().trajectory;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let good = analyze(&samples(&sweep(|_| [0.0; 4]), 0.05, &mut rng), &limits).unwrap();
    assert!(good.ok(), "{good:?}");
    assert!(
        good.smoothness_rms_mm < 0.1 && good.symmetry_max_abs_x_mm < 0.2,
        "{good:?}"
    );

    // catching: a 3 Hz judder of ±1 mm in the contact point
    let judder = |t: f64| {
        let w = (2.0 * std::f64::consts::PI * 3.0 * t).sin();
        [0.0, 0.0, 1.0 * w, 0.8 * w]
    };
    let rough = analyze(&samples(&sweep(judder), 0.05, &mut rng), &limits).unwrap();
    assert!(rough.symmetric && !rough.smooth, "{rough:?}");
    assert!(
        rough.reasons.iter().any(|r| r.starts_with("not smooth")),
        "{:?}",
        rough.reasons
    );

    // a loose spacer: P drifts 4 mm to one side as the knee flexes
    let drift = |t: f64| [0.0, 4.0 * t / 6.0, 0.0, 0.0];
    let lopsided = analyze(&samples(&sweep(drift), 0.05, &mut rng), &limits).unwrap();
    assert!(!lopsided.symmetric && lopsided.smooth, "{lopsided:?}");
    assert!(lopsided.symmetry_mean_x_mm > 1.0);
    assert!(
        lopsided.reasons[0].contains("YOZ plane"),
        "{:?}",
        lopsided.reasons
    );

    // the jerk check, when the profile sets one
    let with_jerk = TrajectorySection {
        jerk_max_mm_s3: Some(good.jerk_rms_mm_s3 * 3.0),
        ..limits
    };
    assert!(
        analyze(&samples(&sweep(|_| [0.0; 4]), 0.05, &mut rng), &with_jerk)
            .unwrap()
            .ok()
    );
    let jerky = analyze(&samples(&sweep(judder), 0.0, &mut rng), &with_jerk).unwrap();
    assert!(
        jerky.jerk_rms_mm_s3 > 5.0 * good.jerk_rms_mm_s3,
        "{} vs {}",
        jerky.jerk_rms_mm_s3,
        good.jerk_rms_mm_s3
    );
    assert!(
        !jerky.smooth && jerky.reasons.iter().any(|r| r.contains("jerk")),
        "{:?}",
        jerky.reasons
    );
}

#[test]
fn end_to_end_from_noisy_frames() {
    // Frames → pose → P: the well-fitted sweep passes, the juddering one is flagged.
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut run = |poses: &[(f64, Pose)]| {
        let mut prior: Option<Pose> = None;
        let mut out = Vec::new();
        for (t, truth) in poses {
            let points = with_noise(
                &visible_points(&profile, &camera, truth, 0.3),
                0.3,
                &mut rng,
            );
            let input = PoseInput {
                points: &points,
                camera: &camera,
                profile: &profile,
                method: Method::Refined,
                prior: prior.as_ref(),
                constraint: None,
            };
            let s = pose::solve(&input).unwrap();
            prior = Some(s.pose);
            out.push(TrajectorySample {
                time_s: *t,
                p_c: s.trajectory_point_c,
            });
        }
        analyze(&out, &profile.trajectory).unwrap()
    };
    let good = run(&sweep(|_| [0.0; 4]));
    assert!(good.ok(), "{good:?}");
    let judder = |t: f64| {
        let w = (2.0 * std::f64::consts::PI * 3.0 * t).sin();
        [1.5 * w, 1.5 * w, 1.0 * w, 0.8 * w]
    };
    let bad = run(&sweep(judder));
    assert!(!bad.ok(), "{bad:?}");
}

#[test]
fn bad_trajectories_give_reasons() {
    let limits = TrajectorySection::default();
    let mk = |n: usize| {
        (0..n)
            .map(|i| TrajectorySample {
                time_s: i as f64 * 0.1,
                p_c: Vector3::zeros(),
            })
            .collect::<Vec<_>>()
    };
    assert!(matches!(
        analyze(&mk(4), &limits),
        Err(Error::Trajectory { .. })
    ));
    assert!(analyze(&mk(20), &limits).unwrap().ok());
    let mut s = mk(20);
    s[4].p_c.y = f64::NAN;
    assert!(
        analyze(&s, &limits)
            .unwrap_err()
            .to_string()
            .contains("sample 4 is not finite")
    );
    let mut s = mk(20);
    s[7].time_s = s[6].time_s;
    assert!(
        analyze(&s, &limits)
            .unwrap_err()
            .to_string()
            .contains("sample 7")
    );
    let zero = TrajectorySection {
        smoothing_window_s: 0.0,
        ..limits
    };
    assert!(
        analyze(&mk(20), &zero)
            .unwrap_err()
            .to_string()
            .contains("smoothing-window-s '0'")
    );
    // a gap in the samples longer than the window
    let mut s = mk(20);
    for (i, x) in s.iter_mut().enumerate() {
        x.time_s = if i < 3 {
            i as f64 * 0.1
        } else {
            100.0 + i as f64 * 0.1
        };
    }
    assert!(
        analyze(&s, &limits)
            .unwrap_err()
            .to_string()
            .contains("the cubic fit needs 5")
    );
}

#[test]
fn profile_section_is_optional_and_checked() {
    let reference = Profile::reference();
    assert_eq!(reference.trajectory, TrajectorySection::default());
    let cut = kneebench::profile::REFERENCE.find("[trajectory]").unwrap();
    let without = Profile::from_toml(
        &kneebench::profile::REFERENCE[..cut],
        std::path::Path::new("x.toml"),
    )
    .unwrap();
    assert_eq!(without.trajectory, TrajectorySection::default());
    let typo = format!(
        "{}\n[trajectory]\nsymmetry-max = 1.0\n",
        &kneebench::profile::REFERENCE[..cut]
    );
    let e = Profile::from_toml(&typo, std::path::Path::new("x.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("symmetry-max") && e.contains("symmetry-max-mm"),
        "{e}"
    );
}
