#![allow(clippy::float_cmp)] // signs and areas are exact multiples: they compare exactly
use super::*;
use crate::geometry::rotation_from_euler;
use nalgebra::Vector3;

fn pose(pitch: f64, yaw: f64, roll: f64, t: [f64; 3]) -> Pose {
    Pose {
        rotation: rotation_from_euler(pitch.to_radians(), yaw.to_radians(), roll.to_radians()),
        translation: Vector3::from(t),
    }
}

/// A compartment as the spec's table prints it: area, centroid, gap to 2 places.
fn printed(c: &Compartment) -> String {
    let centroid = c
        .centroid_mm
        .map_or("–".to_owned(), |(x, y)| format!("({x:.2}, {y:.2})"));
    let gap = c.gap_mm.map_or(String::new(), |g| format!("{g:.2}"));
    // the spec prints an area without contact as 0
    let area = if c.cells == 0 {
        "0".to_owned()
    } else {
        format!("{:.2}", c.area_mm2)
    };
    format!("{area}, {centroid}, {gap}").replace("-0.00", "0.00")
}

#[test]
fn the_grid_is_the_specs() {
    let m = ContactModel::reference();
    let g = m.grid();
    assert_eq!((g.nx, g.ny, g.cells()), (120, 112, 13_440));
    assert!((g.abs_x[0] - 4.125).abs() < 1e-12 && (g.abs_x[119] - 33.875).abs() < 1e-12);
    assert!((g.y[0] + 13.875).abs() < 1e-12 && (g.y[111] - 13.875).abs() < 1e-12);
    assert_eq!(
        m.signs(),
        [-1.0, 1.0],
        "x < 0 is medial on the reference device"
    );
    let s = m.surface();
    assert!((s.z(-19.0, 0.0) - 17.0).abs() < 1e-12);
    assert!((s.z(19.0, 14.0) - (17.0 + 40.0 - (1600.0f64 - 196.0).sqrt())).abs() < 1e-12);
}

/// `contact.md` §2's table, to the printed digits.
#[test]
fn reference_values_to_the_printed_digits() {
    let m = ContactModel::reference();
    for (p, medial, lateral) in [
        (
            pose(0.0, 0.0, 0.0, [0.0, 0.0, 37.0]),
            "151.75, (-19.00, 0.00), 0.00",
            "151.75, (19.00, 0.00), 0.00",
        ),
        (
            pose(0.0, 0.0, 2.0, [0.0, 0.0, 37.0]),
            "344.12, (-20.65, 0.00), -0.71",
            "0, –, 0.61",
        ),
        (
            pose(0.0, 0.0, 0.0, [0.0, 0.0, 37.3]),
            "61.25, (-19.00, 0.00), 0.30",
            "61.25, (19.00, 0.00), 0.30",
        ),
        (
            pose(0.0, 15.0, 0.0, [0.0, 0.0, 37.0]),
            "233.69, (-19.74, 7.69), -0.94",
            "233.69, (19.74, -7.69), -0.94",
        ),
    ] {
        let c = m.contact(&p);
        assert_eq!(printed(&c[0]), medial, "{p:?}");
        assert_eq!(printed(&c[1]), lateral, "{p:?}");
        // the map and its summary say the same
        let map = m.map(&p);
        assert_eq!(m.summarise(&map.compartments[0]), c[0]);
        assert_eq!(m.summarise(&map.compartments[1]), c[1]);
    }
    // 344.125 mm² is 5506 cells: the table's 344.12 is that number's print
    let rolled = m.contact(&pose(0.0, 0.0, 2.0, [0.0, 0.0, 37.0]));
    assert_eq!(rolled[0].cells, 5506);
}

#[test]
fn a_lifted_condyle_has_a_positive_gap_and_no_contact() {
    let m = ContactModel::reference();
    let c = m.contact(&pose(40.0, 0.0, 0.0, [0.0, 0.0, 38.0]));
    for k in c {
        assert_eq!((k.cells, k.centroid_mm), (0, None));
        assert!((k.gap_mm.unwrap() - 1.0).abs() < 0.01, "{k:?}");
    }
    // the component far off to the side: no cell meets a condyle
    let c = m.contact(&pose(0.0, 0.0, 0.0, [80.0, 0.0, 37.0]));
    assert_eq!(c[0].gap_mm, None);
}

#[test]
fn centre_of_pressure_is_the_force_weighted_mean() {
    let m = ContactModel::reference();
    let (load, cop) = m.centre_of_pressure(&[10.0, 5.0, 5.0, 0.3, 0.3, 0.3]);
    assert!((load[0] - 20.0).abs() < 1e-12 && (load[1] - 0.9).abs() < 1e-12);
    let (x, y) = cop[0].unwrap();
    assert!((x - (-200.0 - 130.0 - 70.0) / 20.0).abs() < 1e-12);
    assert!((y - (100.0 - 30.0 - 30.0) / 20.0).abs() < 1e-12);
    assert_eq!(cop[1], None, "under 1 N there is no centre of pressure");
}

#[test]
fn the_cross_check_follows_section_3() {
    let m = ContactModel::reference();
    let touching = Compartment {
        cells: 10,
        area_mm2: 0.625,
        centroid_mm: Some((-20.0, 0.0)),
        gap_mm: Some(0.0),
    };
    let lifted = Compartment {
        cells: 0,
        area_mm2: 0.0,
        centroid_mm: None,
        gap_mm: Some(0.8),
    };
    let outside = Compartment {
        centroid_mm: Some((-20.0, -10.0)),
        ..touching
    };
    let check =
        |c: Option<&Compartment>, l: Option<f64>, p: Option<(f64, f64)>| m.cross_check(0, c, l, p);
    assert_eq!(
        check(Some(&touching), Some(20.0), Some((-21.0, 2.0))),
        CrossCheck::Ok
    );
    assert_eq!(
        check(Some(&touching), Some(20.0), Some((-20.0, 3.0))),
        CrossCheck::Ok
    );
    assert_eq!(
        check(Some(&touching), Some(20.0), Some((-20.0, 3.01))),
        CrossCheck::Disagree
    );
    assert_eq!(
        check(Some(&touching), Some(0.5), None),
        CrossCheck::Unchecked
    );
    assert_eq!(
        check(Some(&lifted), Some(5.0), Some((-20.0, 0.0))),
        CrossCheck::Disagree
    );
    assert_eq!(
        check(Some(&lifted), Some(4.9), Some((-20.0, 0.0))),
        CrossCheck::Unchecked
    );
    assert_eq!(
        check(Some(&outside), Some(20.0), Some((-20.0, -10.0))),
        CrossCheck::Unchecked
    );
    assert_eq!(
        check(None, Some(20.0), Some((-20.0, 0.0))),
        CrossCheck::Unchecked
    );
    assert_eq!(check(Some(&touching), None, None), CrossCheck::Unchecked);
    for c in [CrossCheck::Ok, CrossCheck::Disagree, CrossCheck::Unchecked] {
        assert_eq!(CrossCheck::parse(c.as_str()), Some(c));
    }
}

#[test]
fn forces_following_contact_put_the_centre_of_pressure_on_the_centroid() {
    let m = ContactModel::reference();
    let p = pose(20.0, 5.0, 0.0, [1.0, 1.0, 37.0]);
    let contact = m.contact(&p);
    let f = m.forces_following(&contact, [40.0, 30.0]);
    assert!(f.iter().all(|&v| v >= 0.0), "{f:?}");
    let (load, cop) = m.centre_of_pressure(&f);
    for k in 0..2 {
        let c = contact[k].centroid_mm.unwrap();
        assert!(m.inside_sensors(k, c));
        let q = cop[k].unwrap();
        assert!(
            (q.0 - c.0).abs() < 1e-9 && (q.1 - c.1).abs() < 1e-9,
            "{k}: {q:?} {c:?}"
        );
        assert_eq!(
            m.cross_check(k, Some(&contact[k]), Some(load[k]), cop[k]),
            CrossCheck::Ok
        );
    }
    // a centroid outside the triangle: the nearest the sensors can do, all on the
    // compartment, none negative
    let off = [
        Compartment {
            centroid_mm: Some((-20.0, -12.0)),
            cells: 1,
            ..Compartment::default()
        },
        Compartment::default(),
    ];
    let f = m.forces_following(&off, [40.0, 30.0]);
    assert!((f[0] + f[1] + f[2] - 40.0).abs() < 1e-9 && f.iter().all(|&v| v >= 0.0));
    assert_eq!(&f[3..], &[0.0; 3], "no contact carries nothing");
}

fn refused(edit: impl Fn(&mut InsertSection)) -> Error {
    let p = Profile::reference();
    let mut s = p.insert;
    edit(&mut s);
    let sensors: Vec<(f64, f64)> = p.force.channel.iter().map(|c| (c.x_mm, c.y_mm)).collect();
    Surface::new(&s, &sensors).unwrap_err()
}

#[test]
fn malformed_surfaces_are_refused_with_the_key_and_the_reason() {
    let e = refused(|s| s.sagittal_radius_mm = 10.0);
    assert_eq!(e.key(), "insert.sagittal-radius-mm");
    assert_eq!(
        e.to_string(),
        "insert `insert.sagittal-radius-mm`: '10' is below the footprint's half-depth 14 mm (the dish needs R_s ≥ |y|)"
    );
    let e = refused(|s| s.crown_radius_mm = 12.0);
    assert_eq!(e.key(), "insert.crown-radius-mm");
    assert!(
        e.reason()
            .starts_with("'12' is below the footprint's reach 15 mm"),
        "{e}"
    );
    let e = refused(|s| s.footprint_x_mm = [-2.0, 34.0]);
    assert_eq!(e.key(), "insert.footprint-x-mm");
    assert!(e.reason().starts_with("[-2, 34] leaves the spacer"), "{e}");
    let e = refused(|s| s.footprint_x_mm = [16.0, 34.0]);
    assert!(
        e.reason().contains(
            "leaves the spacer: force sensor 2 at (-14, -6) lies outside its compartment"
        ),
        "{e}"
    );
    let e = refused(|s| s.footprint_x_mm = [4.0, 34.1]);
    assert!(e.reason().contains("whole number of 0.25 mm cells"), "{e}");
    let e = refused(|s| s.height_mm = 1.0);
    assert_eq!(e.key(), "insert.height-mm");
    assert!(
        e.reason().contains("below the spacer's bottom plane"),
        "{e}"
    );
    let e = refused(|s| s.footprint_half_depth_mm = f64::NAN);
    assert!(e.reason().contains("'NaN' is not a number"), "{e}");
    for e in [
        refused(|s| s.sagittal_radius_mm = 1.0),
        refused(|s| s.footprint_x_mm = [40.0, 30.0]),
    ] {
        let m = e.to_string();
        assert!(
            !m.contains('\n') && m.chars().next().unwrap().is_lowercase(),
            "{m}"
        );
    }
}
