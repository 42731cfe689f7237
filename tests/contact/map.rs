//! The contact map of `contact.md` §2: pitch changes no contact quantity (a property
//! test), and an independent re-computation (`tests/scripts/contact_check.py`)
//! agrees with it cell for cell on random poses.

use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

use kneebench::contact::{CONTACT_MM, ContactModel};
use kneebench::geometry::{Pose, rotation_from_euler};
use nalgebra::Vector3;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

fn pose(pitch: f64, yaw: f64, roll: f64, t: [f64; 3]) -> Pose {
    Pose {
        rotation: rotation_from_euler(pitch.to_radians(), yaw.to_radians(), roll.to_radians()),
        translation: Vector3::from(t),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Pitch turns the cylinder about its own axis (§2): the same cells, area,
    /// centroid and smallest gap at any pitch.
    #[test]
    fn pitch_changes_no_contact_quantity(
        pitch_a in -40.0f64..130.0,
        pitch_b in -40.0f64..130.0,
        yaw in -20.0f64..20.0,
        roll in -5.0f64..5.0,
        tx in -16.0f64..16.0,
        ty in -3.0f64..3.0,
        tz in 35.5f64..39.0,
    ) {
        let m = ContactModel::reference();
        let a = m.map(&pose(pitch_a, yaw, roll, [tx, ty, tz]));
        let b = m.map(&pose(pitch_b, yaw, roll, [tx, ty, tz]));
        for k in 0..2 {
            let (ga, gb) = (&a.compartments[k].gaps, &b.compartments[k].gaps);
            // a cell within rounding of the threshold could fall either way
            prop_assume!(ga.iter().all(|g| (g - CONTACT_MM).abs() > 1e-9));
            for (x, y) in ga.iter().zip(gb) {
                // +∞ (no gap) on both, or the same gap
                prop_assert!(x.is_infinite() && y.is_infinite() && (x > &0.0) == (y > &0.0) || (x - y).abs() < 1e-9, "{x} vs {y}");
            }
            let (ca, cb) = (m.summarise(&a.compartments[k]), m.summarise(&b.compartments[k]));
            prop_assert_eq!(ca.cells, cb.cells);
            prop_assert!((ca.area_mm2 - cb.area_mm2).abs() < 1e-12);
            match (ca.centroid_mm, cb.centroid_mm) {
                (Some(p), Some(q)) => {
                    prop_assert!((p.0 - q.0).abs() < 1e-9 && (p.1 - q.1).abs() < 1e-9);
                }
                (None, None) => {}
                other => prop_assert!(false, "{other:?}"),
            }
            match (ca.gap_mm, cb.gap_mm) {
                (Some(p), Some(q)) => prop_assert!((p - q).abs() < 1e-9),
                (None, None) => {}
                other => prop_assert!(false, "{other:?}"),
            }
        }
    }
}

/// The maps of the spec's reference poses and of random ones, recomputed by
/// `contact_check.py` from the spec alone, cell for cell.
#[test]
fn an_independent_recomputation_agrees_cell_for_cell() {
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("python3 missing: contact_check.py skipped");
        return;
    }
    let m = ContactModel::reference();
    let mut poses = vec![
        [0.0, 0.0, 0.0, 0.0, 0.0, 37.0],
        [0.0, 0.0, 2.0, 0.0, 0.0, 37.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 37.3],
        [0.0, 15.0, 0.0, 0.0, 0.0, 37.0],
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
    for _ in 0..6 {
        poses.push([
            rng.random_range(0.0..110.0),
            rng.random_range(-15.0..15.0),
            rng.random_range(-4.0..4.0),
            rng.random_range(-15.0..15.0),
            rng.random_range(-2.5..2.5),
            rng.random_range(36.0..38.5),
        ]);
    }
    let mut text = String::new();
    let mut contact_cells = 0;
    for p in &poses {
        let map = m.map(&pose(p[0], p[1], p[2], [p[3], p[4], p[5]]));
        writeln!(
            text,
            "pose {} {} {} {} {} {}",
            p[0], p[1], p[2], p[3], p[4], p[5]
        )
        .unwrap();
        for (k, side) in ["medial", "lateral"].iter().enumerate() {
            text.push_str(side);
            for g in &map.compartments[k].gaps {
                // full precision: `{:?}` prints the shortest exact form
                write!(text, " {g:?}").unwrap();
            }
            text.push('\n');
            contact_cells += map.compartments[k]
                .gaps
                .iter()
                .filter(|&&g| g <= CONTACT_MM)
                .count();
        }
    }
    assert!(
        contact_cells > 10_000,
        "the poses touch: {contact_cells} contact cells"
    );
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("maps.txt");
    std::fs::write(&file, text).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/contact_check.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("agree cell for cell: 10 poses, 268800 cells"),
        "{stdout}"
    );
}
