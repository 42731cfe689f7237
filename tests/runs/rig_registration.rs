//! The rig's registration on simulated sweeps over a spread of the reference grid:
//! on a perfect rig every offset is about zero; with the seat 0.5 mm high, 0.3 mm
//! back and rolled 0.3°, and the scales' zeros off by known amounts, `rig.csv`
//! finds each within 0.1 mm / 0.1°, the frames under settings keep their pose,
//! the scales' offsets leave the errors after registration, and those are no
//! worse than the perfect rig's up to the spread between two sets of views.
//! After registration an offset seat costs nothing beyond its views: its errors
//! are those of a rig built to that seat, whose nominal seat is the true one.

use crate::support::logs;
use crate::support::sweeps;

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

type Rows = HashMap<String, HashMap<String, String>>;

struct Run {
    rig: Rows,
    summary: Rows,
    registered: Rows,
    posed: usize,
    under_settings: usize,
}

fn by_quantity(path: &Path) -> Rows {
    logs::rows(path)
        .into_iter()
        .map(|r| (r["quantity"].clone(), r))
        .collect()
}

fn sweep(dir: &Path, name: &str, extra: &[&str]) -> Run {
    let out = dir.join(name);
    // every fourteenth setting of the reference grid: 35 settings
    sweeps::sweep(&sweeps::grid_plan(dir, 14), 2, &out, extra);
    let frames: Vec<_> = logs::rows(&out.join("frames.csv"))
        .into_iter()
        .filter(|r| r["gt_kind"] == "setting")
        .collect();
    Run {
        rig: by_quantity(&out.join("rig.csv")),
        summary: by_quantity(&out.join("summary.csv")),
        registered: by_quantity(&out.join("registered.csv")),
        posed: frames.iter().filter(|r| r["status"] == "ok").count(),
        under_settings: frames.len(),
    }
}

fn num(rows: &Rows, q: &str, col: &str) -> f64 {
    rows[q][col]
        .parse()
        .unwrap_or_else(|_| panic!("{q}/{col}: {:?}", rows[q][col]))
}

#[test]
fn the_rig_is_registered_and_its_errors_removed() {
    let dir = tempfile::tempdir().unwrap();
    let perfect = sweep(dir.path(), "perfect", &[]);
    let truth = [
        ("pitch0", 0.2),
        ("yaw0", -0.15),
        ("tx0", 0.1),
        ("roll", 0.3),
        ("ty", 0.3),
        ("tz", 0.5),
    ];
    let off = sweep(
        dir.path(),
        "offset",
        &[
            "--rig-offset",
            "0.3,0.3,0.5",
            "--scale-offset",
            "0.2,-0.15,0.1",
        ],
    );
    let mut report = String::new();
    for (q, t) in truth {
        let (e0, e) = (
            num(&perfect.rig, q, "estimate"),
            num(&off.rig, q, "estimate"),
        );
        let s = num(&off.rig, q, "sigma");
        writeln!(
            report,
            "{q}: perfect {e0:+.4}, offset {e:+.4} ± {s:.4} (truth {t:+})"
        )
        .unwrap();
        assert!(e0.abs() < 0.1, "{q} on a perfect rig: {e0}\n{report}");
        assert!((e - t).abs() < 0.1, "{q}: {e} for {t}\n{report}");
        assert!(s > 0.0 && s < 0.05, "{q} σ {s}\n{report}");
        assert!(num(&off.rig, q, "n") >= 0.99 * off.under_settings as f64);
    }
    eprintln!("{report}");
    for run in [&perfect, &off] {
        assert!(
            run.posed * 100 >= run.under_settings * 99,
            "{} of {} posed",
            run.posed,
            run.under_settings
        );
    }
    // the scales' zero offsets show in the raw errors and are gone after registration
    for (q, zero) in [("pitch", 0.2), ("yaw", -0.15), ("tx", 0.1)] {
        let raw = num(&off.summary, q, "mean");
        let reg = num(&off.registered, q, "mean");
        assert!((raw - zero).abs() < 0.1, "{q} raw mean {raw}");
        assert!(reg.abs() < 0.02, "{q} registered mean {reg}");
        // no worse than a perfect rig, up to the spread between two sets of 35
        // settings seen from other poses (the offsets move every view): the RMS
        // within 25 %, the largest error (one frame of 70) within 50 %
        for (col, within) in [("rms", 1.25), ("mean_abs", 1.25), ("max_abs", 1.5)] {
            let (a, b) = (num(&off.registered, q, col), num(&perfect.summary, q, col));
            eprintln!("{q} {col}: {a} after registration, {b} on a perfect rig");
            assert!(
                a <= within * b + 0.005,
                "{q} {col}: {a} after registration, {b} on a perfect rig"
            );
        }
    }
}

/// The reference profile with the seated height `mm`, as `dir/seated-MM.toml`.
fn profile_seated_at(dir: &Path, mm: f64) -> String {
    let reference = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/reference.toml");
    let text = std::fs::read_to_string(reference).unwrap();
    let line = "seated-height-mm = 37.0";
    assert_eq!(text.matches(line).count(), 1, "the reference seat's line");
    let path = dir.join(format!("seated-{mm}.toml"));
    std::fs::write(
        &path,
        text.replace(line, &format!("seated-height-mm = {mm:.1}")),
    )
    .unwrap();
    path.to_str().unwrap().to_owned()
}

#[test]
fn after_registration_a_seat_half_a_millimetre_high_errs_as_a_rig_built_to_it() {
    // The same views twice: the condyles 37.5 mm above the lens, 0.3 mm back,
    // rolled 0.3°, the scales' zeros off. Once on the reference rig, whose seat is
    // 0.5 mm high (the bench prior starts from 37 mm and takes the registered seat);
    // once on a rig whose nominal seat is 37.5 mm. Registration leaves nothing of the
    // wrong nominal seat: the errors agree to a hundredth. (Against the 37 mm
    // perfect rig the seat high images the markers 3 % smaller and 6 % dimmer, which
    // is the geometry's cost, not the registration's; without the registered seat
    // the free poses' errors are 3–5 % off these.)
    let dir = tempfile::tempdir().unwrap();
    let offsets = ["--scale-offset", "0.2,-0.15,0.1"];
    let high = sweep(
        dir.path(),
        "high",
        &[&["--rig-offset", "0.3,0.3,0.5"][..], &offsets[..]].concat(),
    );
    let profile = profile_seated_at(dir.path(), 37.5);
    let built = sweep(
        dir.path(),
        "built",
        &[
            &["--profile", profile.as_str(), "--rig-offset", "0.3,0.3,0"][..],
            &offsets[..],
        ]
        .concat(),
    );
    assert_eq!(high.under_settings, built.under_settings);
    assert_eq!(high.posed, built.posed, "posed frames under settings");
    let (tz_high, tz_built) = (
        num(&high.rig, "tz", "estimate"),
        num(&built.rig, "tz", "estimate"),
    );
    assert!(
        (tz_high - tz_built - 0.5).abs() < 0.01,
        "t_z off each rig's nominal seat: {tz_high} and {tz_built}"
    );
    for q in ["pitch", "yaw", "tx"] {
        for col in ["rms", "mean_abs", "max_abs", "std"] {
            let (a, b) = (
                num(&high.registered, q, col),
                num(&built.registered, q, col),
            );
            eprintln!("{q} {col}: seat high {a}, rig built to it {b}");
            assert!(
                (a - b).abs() <= 0.01 * b + 1e-5,
                "{q} {col}: {a} with the seat high, {b} on a rig built to it"
            );
        }
    }
}
