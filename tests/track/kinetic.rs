//! The femoral component tracked in free motion, through the console's chain:
//! the simulator's kinetic plans (flexion 0° → 110° → 0° with rocking, sliding and
//! lift-off, well and ill fitted) at 240² and 480², and the trajectory verdict that
//! `kneebench replay` writes for them.

use crate::support::logs;
use crate::support::sweeps;

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

fn kneebench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
}

fn run(args: &[&str]) {
    let o = kneebench().args(args).output().unwrap();
    assert!(
        o.status.success(),
        "kneebench {args:?}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `kneebench accuracy --kinetic` for one preset, both resolutions, two seeds each:
/// its `kinetic.csv` rows.
fn kinetic(preset: &str, dir: &Path) -> Vec<HashMap<String, String>> {
    let out = dir.join(preset);
    run(&[
        "accuracy",
        "--kinetic",
        "--out",
        out.to_str().unwrap(),
        "--resolution",
        "240,480",
        "--method",
        "refined",
        "--preset",
        preset,
        "--seeds",
        "2",
        "--jobs",
        "2",
    ]);
    logs::rows(&out.join("kinetic.csv"))
}

/// Checks every run of `rows` (each fit and resolution): a pose on at least
/// `min_posed` of the frames showing two pairs whole, no pose a pair off, and
/// every error within `angle` (°) and `length` (mm) at 240², half that at 480².
fn check(rows: &[HashMap<String, String>], min_posed: f64, angle: f64, length: f64) {
    assert!(
        rows.len() >= 24,
        "two fits, two resolutions, six quantities"
    );
    for r in rows {
        let f = |k: &str| r[k].parse::<f64>().unwrap();
        let what = format!("{}² {} {}", r["resolution"], r["fit"], r["quantity"]);
        assert!(
            f("viewable") >= 40.0,
            "{what}: the plan shows two pairs most of the time"
        );
        assert!(
            f("posed") >= min_posed * f("viewable"),
            "{what}: {} of {} posed",
            r["posed"],
            r["viewable"]
        );
        assert_eq!(r["wrong_pairs"], "0", "{what}");
        let half = if r["resolution"] == "480" { 0.5 } else { 1.0 };
        let limit = if r["unit"] == "°" { angle } else { length } * half;
        assert!(
            f("max_abs") <= limit,
            "{what}: max |error| {} over {limit}",
            r["max_abs"]
        );
    }
}

#[test]
fn free_motion_is_tracked_on_every_frame_within_the_accuracy_asked() {
    let dir = tempfile::tempdir().unwrap();
    // issue 22's acceptance: ≥ 98 % posed, no wrong pair, 0.5° and 0.3 mm at 240²,
    // half that at 480²
    for preset in ["clean", "bench"] {
        check(&kinetic(preset, dir.path()), 0.98, 0.5, 0.3);
    }
    // on the harsh preset (noise σ 6/255, heavy vignetting, highlights, defocus,
    // rows lost) the errors come to the limits (`README.md`, "Measured")
    check(&kinetic("harsh", dir.path()), 0.98, 0.55, 0.3);
}

/// The trajectory verdict of a replayed capture: `(verdict, frames, poses)` of
/// its one kinetic segment.
fn verdict(capture: &Path, out: &Path) -> (String, usize, usize) {
    sweeps::replay(capture, out);
    let r = logs::rows(&out.join("trajectory.csv"));
    assert_eq!(r.len(), 1, "one kinetic segment: {r:?}");
    let n = |k: &str| r[0][k].parse::<usize>().unwrap();
    // every value is given with its limit
    for k in [
        "symmetry_max_abs_x_mm",
        "symmetry_limit_mm",
        "smoothness_rms_mm",
        "smoothness_limit_mm",
    ] {
        assert!(r[0][k].parse::<f64>().is_ok(), "{k}: {:?}", r[0]);
    }
    (r[0]["verdict"].clone(), n("frames"), n("poses"))
}

#[test]
fn the_well_fitted_spacer_passes_and_the_ill_fitted_one_fails_at_both_resolutions() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (fit, want) in [("good", "PASS"), ("bad", "FAIL")] {
        // the example capture at 240²
        let capture = root.join(format!("captures/kinetic-{fit}-240.kcap.zst"));
        let (v, frames, poses) = verdict(&capture, &dir.path().join(format!("{fit}-240")));
        assert_eq!((v.as_str(), poses), (want, frames), "{fit} at 240²");
        // the same plan at 480² (3 fps)
        let capture = dir.path().join(format!("kinetic-{fit}-480.kcap.zst"));
        run(&[
            "sim",
            "--plan",
            &format!("kinetic-{fit}"),
            "--resolution",
            "480",
            "--fps",
            "3",
            "--frames-per-setting",
            "2",
            "--seed",
            "1",
            "--out",
            capture.to_str().unwrap(),
        ]);
        let (v, frames, poses) = verdict(&capture, &dir.path().join(format!("{fit}-480")));
        assert_eq!(v, want, "{fit} at 480²");
        assert!(
            poses >= frames - 1,
            "{fit} at 480²: {poses} poses of {frames} frames"
        );
    }
}

#[test]
fn harsh_frames_are_posed_where_a_pair_turns_out_of_view_and_where_free_motion_follows_a_setting() {
    // seeds 7 and 8 on `harsh`: at 480² the ill-fitted knee flexes past 107° at 3
    // fps, pair 4 leaves the view in one frame interval (the track's fit keeps a
    // third of the last frame's marker edges, and the global search alone finds
    // too few); at 240² the well-fitted knee's first frame of free motion after
    // its seated setting cannot tell the pairs apart on its own
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("harsh");
    run(&[
        "accuracy",
        "--kinetic",
        "--out",
        out.to_str().unwrap(),
        "--resolution",
        "240,480",
        "--method",
        "refined",
        "--preset",
        "harsh",
        "--seed",
        "7",
        "--seeds",
        "2",
        "--jobs",
        "2",
    ]);
    let rows = logs::rows(&out.join("kinetic.csv"));
    assert!(
        rows.len() >= 24,
        "two fits, two resolutions, six quantities"
    );
    for r in &rows {
        let what = format!("{}² {} {}", r["resolution"], r["fit"], r["quantity"]);
        assert_eq!(r["posed"], r["viewable"], "{what}: posed of viewable");
        assert_eq!(r["wrong_pairs"], "0", "{what}");
    }
}

#[test]
fn on_dim_noisy_frames_free_motion_is_posed_once_its_first_frames_together_tell_the_pairs_apart() {
    // the well-fitted knee on `harsh` frames at the spec's worst noise (8/255)
    // and half `harsh`'s light: at extension no frame alone tells the pairs apart
    // (margins of 10–23 against the 25 asked), two together do
    let dir = tempfile::tempdir().unwrap();
    let capture = dir.path().join("dim.kcap");
    run(&[
        "sim",
        "--preset",
        "harsh",
        "--noise",
        "8",
        "--exposure",
        "0.35",
        "--seed",
        "3",
        "--plan",
        "kinetic-good",
        "--out",
        capture.to_str().unwrap(),
    ]);
    let out = dir.path().join("replay");
    sweeps::replay(&capture, &out);
    let frames = logs::rows(&out.join("frames.csv"));
    // flexion 0° → 110° at 30°/s, 8 frames a second: the first 24 frames
    // before the markers thin out near the turn
    let pitch: Vec<Option<f64>> = frames[..24]
        .iter()
        .map(|r| r["pitch_deg"].parse().ok())
        .collect();
    let unposed: Vec<usize> = (1..24).filter(|&i| pitch[i].is_none()).collect();
    assert!(unposed.is_empty(), "frames {unposed:?} without a pose");
    let first = pitch[1].unwrap();
    assert!(
        first.abs() < 2.0,
        "the second frame at {first}°, near extension"
    );
    for i in 2..24 {
        let (a, b) = (pitch[i - 1].unwrap(), pitch[i].unwrap());
        // 3.75° a frame; a pair off would be 30°
        assert!((b - a).abs() < 10.0, "frame {i}: {a}° → {b}°");
    }
}
