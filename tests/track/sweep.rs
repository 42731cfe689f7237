//! The tracker on the bench: simulated sweeps over a spread of the reference grid,
//! with the bench platform's prior (the seat as measured), without it (every frame
//! its free pose), with the rig's seat off the nominal one, and on the harsh
//! preset. The errors are read from the sweeps' `summary.csv` and `frames.csv`.

use crate::support::logs;
use crate::support::sweeps;

use std::collections::HashMap;
use std::path::Path;

type Row = HashMap<String, String>;

/// A simulated sweep of the plan: its `summary.csv` by quantity, and its rows of
/// `frames.csv` under settings.
fn sweep(dir: &Path, name: &str, extra: &[&str]) -> (HashMap<String, Row>, Vec<Row>) {
    let out = dir.join(name);
    // every seventh setting of the reference grid: 70 settings
    sweeps::sweep(&sweeps::grid_plan(dir, 7), 2, &out, extra);
    let summary = logs::rows(&out.join("summary.csv"))
        .into_iter()
        .map(|r| (r["quantity"].clone(), r))
        .collect();
    let frames = logs::rows(&out.join("frames.csv"))
        .into_iter()
        .filter(|r| r["gt_kind"] == "setting")
        .collect();
    (summary, frames)
}

fn max_abs(s: &HashMap<String, HashMap<String, String>>, q: &str) -> f64 {
    s[q]["max_abs"].parse().unwrap()
}

/// Frames under settings with a pose, of all of them.
fn posed(frames: &[HashMap<String, String>]) -> (usize, usize) {
    (
        frames.iter().filter(|r| r["status"] == "ok").count(),
        frames.len(),
    )
}

#[test]
fn on_the_bench_with_and_without_the_prior_and_off_the_nominal_seat() {
    let dir = tempfile::tempdir().unwrap();
    // with the bench prior: the errors of the detector and point pose before the
    // tracker (0.20°, 0.20°, 0.06 mm on the whole grid) or better
    let (s, frames) = sweep(dir.path(), "prior", &[]);
    assert_eq!(posed(&frames), (140, 140));
    // each frame's free pose measured the seat
    assert!(frames.iter().all(|r| {
        r["seat_tz_mm"]
            .parse::<f64>()
            .is_ok_and(|z| (z - 37.0).abs() < 0.3)
    }));
    assert!(
        max_abs(&s, "pitch") <= 0.2 && max_abs(&s, "yaw") <= 0.2 && max_abs(&s, "tx") <= 0.06,
        "{s:?}"
    );
    // every frame its free pose: issue 22's 0.75°, 0.5°, 0.3 mm
    let (s, frames) = sweep(dir.path(), "free", &["--bench-prior", "off"]);
    let (n, all) = posed(&frames);
    assert!(n * 100 >= all * 99, "{n} of {all}");
    assert!(
        max_abs(&s, "pitch") <= 0.75 && max_abs(&s, "yaw") <= 0.5 && max_abs(&s, "tx") <= 0.3,
        "{s:?}"
    );
    // the seat 0.5 mm high, t_y 0.3 mm off and a 0.3° roll: still every frame, and
    // the seat measured
    let (s, frames) = sweep(dir.path(), "offset", &["--rig-offset", "0.3,0.3,0.5"]);
    let (n, all) = posed(&frames);
    assert!(n * 100 >= all * 99, "{n} of {all}");
    assert!(
        max_abs(&s, "pitch") <= 0.25 && max_abs(&s, "tx") <= 0.08,
        "{s:?}"
    );
    let mean = |k: &str| {
        let v: Vec<f64> = frames.iter().filter_map(|r| r[k].parse().ok()).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    // the poses sit on the rig's seat, not on the nominal one
    assert!((mean("tz_mm") - 37.5).abs() < 0.05, "t_z {}", mean("tz_mm"));
    assert!((mean("ty_mm") - 0.3).abs() < 0.05, "t_y {}", mean("ty_mm"));
    assert!(
        (mean("roll_deg") - 0.3).abs() < 0.1,
        "roll {}",
        mean("roll_deg")
    );
}

#[test]
fn no_frame_of_a_harsh_sweep_takes_a_wrong_pair() {
    let dir = tempfile::tempdir().unwrap();
    let (s, frames) = sweep(dir.path(), "harsh", &["--preset", "harsh"]);
    let (n, all) = posed(&frames);
    assert!(n * 100 >= all * 98, "{n} of {all}");
    // a pair off would be 30° of pitch
    assert!(max_abs(&s, "pitch") < 1.0, "{s:?}");
    for r in &frames {
        if let (Ok(p), Ok(g)) = (
            r["pitch_deg"].parse::<f64>(),
            r["gt_pitch_deg"].parse::<f64>(),
        ) {
            assert!(
                (p - g).abs() < 15.0,
                "frame {}: pitch {p} under {g}",
                r["frame_seq"]
            );
        }
    }
}

#[test]
fn a_noiseless_sweep_poses_every_frame_where_a_far_marker_images_small() {
    // settings whose far-side squares image as a few pixels at 240²: without
    // noise, the residuals are the footprint model's own error, and a kind that
    // may drop the pixels against it (a square's corners under the round) would
    // pass for the marker there
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.csv");
    std::fs::write(
        &plan,
        "pitch_deg,yaw_deg,tx_mm\n30,5,-15\n30,-5,15\n40,5,15\n60,-15,15\n60,5,-15\n\
         60,15,-15\n70,5,15\n80,-5,15\n90,0,15\n90,0,-15\n",
    )
    .unwrap();
    let out = dir.path().join("clean");
    sweeps::sweep(&plan, 2, &out, &["--preset", "clean"]);
    let frames: Vec<Row> = logs::rows(&out.join("frames.csv"))
        .into_iter()
        .filter(|r| r["gt_kind"] == "setting")
        .collect();
    let refused: Vec<(&str, &str)> = frames
        .iter()
        .filter(|r| r["status"] != "ok")
        .map(|r| (r["gt_label"].as_str(), r["reason"].as_str()))
        .collect();
    assert_eq!(frames.len(), 20);
    assert!(refused.is_empty(), "{refused:?}");
}

#[test]
fn at_extension_on_a_bad_day_every_frame_takes_its_own_pairs() {
    // the seated knee at 0° of pitch, where the triangles at −30° are seen
    // obliquely and a side of each projects bowed into its footprint: with the
    // spec's worst sensor noise (8/255) and more defocus than `harsh`'s, the
    // identity check must still tell the triangles from the rounds beside them
    let dir = tempfile::tempdir().unwrap();
    for seed in ["1", "6"] {
        let capture = dir.path().join(format!("extension-{seed}.kcap"));
        let o = sweeps::kneebench(&[
            "sim",
            "--preset",
            "harsh",
            "--noise",
            "8",
            "--defocus",
            "1.6",
            "--seed",
            seed,
            "--plan",
            "list",
            "--settings",
            "0,-10,0;0,-5,0;0,0,0;0,5,0;0,10,0;0,0,-15;0,0,15",
            "--out",
            capture.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = dir.path().join(format!("replay-{seed}"));
        let o = sweeps::replay(&capture, &out);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let frames: Vec<Row> = logs::rows(&out.join("frames.csv"))
            .into_iter()
            .filter(|r| r["gt_kind"] == "setting")
            .collect();
        assert_eq!(
            frames.len(),
            21,
            "seed {seed}: seven settings, three frames each"
        );
        for r in &frames {
            let what = format!("seed {seed}, {}, frame {}", r["gt_label"], r["frame_seq"]);
            assert_eq!(r["status"], "ok", "{what}: {}", r["reason"]);
            let (p, g): (f64, f64) = (
                r["pitch_deg"].parse().unwrap(),
                r["gt_pitch_deg"].parse().unwrap(),
            );
            // a pair off would be 30° of pitch
            assert!((p - g).abs() < 1.5, "{what}: pitch {p} under {g}");
        }
    }
}
