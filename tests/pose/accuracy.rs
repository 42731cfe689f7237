#![allow(clippy::float_cmp)] // exact statistics of exact inputs
//! The accuracy harness (`pose::accuracy`), and the accuracy table on the reference
//! sweep with synthetic detections, checked (`cargo test --release --test
//! pose_accuracy -- --nocapture` prints it).

use crate::support::pose as pose_common;

use kneebench::geometry::Pose;
use kneebench::pose::accuracy::{SettingPose, evaluate, report};
use kneebench::pose::{self, Error, ImagePoint, Method, PoseInput, PosePrior};
use kneebench::profile::Profile;
use kneebench::stats::Summary;
use pose_common::{visible_points, with_noise};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn statistics_by_hand() {
    let s = Summary::of(&[1.0, -3.0, 2.0]);
    assert_eq!(
        (s.n, s.max_abs, s.mean_abs, s.mean, s.worst),
        (3, 3.0, 2.0, 0.0, -3.0)
    );
    assert!((s.std.unwrap() - 7f64.sqrt()).abs() < 1e-12);
    assert!((s.rms - (14.0f64 / 3.0).sqrt()).abs() < 1e-12);
    assert_eq!(Summary::of(&[]), Summary::default());
    assert_eq!(Summary::of(&[-0.5]).std, None);
}

#[test]
fn report_takes_estimate_minus_setting_and_counts_missing_poses() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let setting = SettingPose {
        pitch_deg: 40.0,
        yaw_deg: -5.0,
        tx_mm: 10.0,
    };
    // the component actually sits 1° further in pitch and 0.5 mm further in x
    let actual = Pose::from_setting(41.0, -5.0, 10.5, 37.0);
    let points = visible_points(&profile, &camera, &actual, 0.5);
    let ok = pose::solve(&PoseInput::free(
        &points,
        &camera,
        &profile,
        Method::Refined,
    ));
    let missing: Result<pose::PoseSolution, Error> = Err(Error::Degenerate {
        reason: "test".into(),
    });
    let r = report(
        [(setting, &ok), (setting, &missing)],
        profile.platform.seated_height_mm,
    );
    assert_eq!((r.no_pose, r.pitch.n, r.tx.n), (1, 1, 1));
    assert!(
        (r.pitch.worst - 1.0).abs() < 1e-6 && (r.tx.worst - 0.5).abs() < 1e-6,
        "{r:?}"
    );
    assert!(r.yaw.max_abs < 1e-6 && r.tz.max_abs < 1e-6);
    let table = r.table("t");
    assert!(table.contains("| pitch (deg) | 1 | 1.0000 |"), "{table}");
    assert!(table.contains("no pose: 1"), "{table}");
}

/// Every setting of the sweep grid at `width`, with the visible control points detected
/// with Gaussian noise of `sigma_px`.
fn sweep_frames(
    profile: &Profile,
    width: u32,
    sigma_px: f64,
    seed: u64,
) -> Vec<(SettingPose, Vec<ImagePoint>)> {
    let camera = profile.camera(width, width).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    profile
        .sweep_grid()
        .into_iter()
        .map(|(p, y, t)| {
            let pose = Pose::from_setting(p, y, t, profile.platform.seated_height_mm);
            let points = with_noise(
                &visible_points(profile, &camera, &pose, sigma_px),
                sigma_px,
                &mut rng,
            );
            (
                SettingPose {
                    pitch_deg: p,
                    yaw_deg: y,
                    tx_mm: t,
                },
                points,
            )
        })
        .collect()
}

#[test]
fn refined_sweep_with_little_noise_has_a_pose_everywhere() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let frames = sweep_frames(&profile, 240, 0.1, 7);
    assert_eq!(frames.len(), 490);
    let free = evaluate(&frames, &camera, &profile, Method::Refined, None);
    assert_eq!(free.no_pose, 0);
    assert_eq!(free.pitch.n, 490);
    assert!(
        free.yaw.max_abs < 0.5 && free.tx.max_abs < 0.5,
        "{}",
        free.table("refined")
    );
    // with the platform's constraints pitch is no longer traded against t_y, t_z
    let bench = PosePrior::bench_platform(profile.platform.seated_height_mm, 0.05, 0.05);
    let constrained = evaluate(&frames, &camera, &profile, Method::Refined, Some(&bench));
    assert_eq!(constrained.no_pose, 0);
    assert!(
        constrained.pitch.rms < 0.6 * free.pitch.rms,
        "{}\n{}",
        free.table("free"),
        constrained.table("bench")
    );
    let c = &constrained;
    assert!(
        c.pitch.max_abs < 0.5 && c.yaw.max_abs < 0.5 && c.tx.max_abs < 0.5,
        "{}",
        c.table("bench")
    );
}

/// The accuracy table on the reference sweep with synthetic detections (printed with
/// `--nocapture`): at every resolution and detection noise the refined pose poses
/// every frame and beats the paper's P4P in RMS, the bench prior helps it further,
/// and every error grows with the noise.
#[test]
fn accuracy_table_on_the_reference_sweep() {
    let profile = Profile::reference();
    for width in [240, 480] {
        let camera = profile.camera(width, width).unwrap();
        let mut last_rms: Option<[f64; 3]> = None;
        for sigma in [0.1, 0.3, 0.5] {
            let frames = sweep_frames(&profile, width, sigma, u64::from(width));
            let bench = PosePrior::bench_platform(profile.platform.seated_height_mm, 0.05, 0.05);
            let mut rms = [0.0; 3];
            let mut posed = [0u64; 3];
            for (k, (name, method, constraint)) in [
                ("paper P4P", Method::PaperP4p, None),
                ("refined", Method::Refined, None),
                (
                    "refined + bench-platform prior",
                    Method::Refined,
                    Some(&bench),
                ),
            ]
            .into_iter()
            .enumerate()
            {
                let r = evaluate(&frames, &camera, &profile, method, constraint);
                println!("{}", r.table(&format!("### {name}, {width}x{width}, synthetic detections with σ = {sigma} px, 490 settings")));
                rms[k] = r.pitch.rms;
                posed[k] = r.pitch.n;
            }
            let what = format!("{width}², σ {sigma} px: pitch RMS {rms:?}, posed {posed:?}");
            assert_eq!(posed[1], frames.len() as u64, "{what}");
            assert!(posed[0] <= posed[1], "{what}");
            assert!(rms[1] < rms[0] && rms[2] < rms[1], "{what}");
            if let Some(l) = last_rms {
                assert!((0..3).all(|k| rms[k] > l[k]), "{what}, at less noise {l:?}");
            }
            last_rms = Some(rms);
        }
    }
}
