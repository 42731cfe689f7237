#![allow(clippy::float_cmp)] // exact values copied from the spec must compare exactly
use super::*;

#[test]
fn reference_has_the_spec_values() {
    let p = Profile::reference();
    let c = p.camera(240, 240).unwrap();
    assert_eq!((c.fx, c.fy, c.cx, c.cy), (96.0, 96.0, 119.5, 119.5));
    assert_eq!(
        c.distortion,
        Distortion::KannalaBrandt([-0.012, 0.0025, -0.0004, 0.0])
    );
    let c = p.camera(480, 480).unwrap();
    assert_eq!((c.fx, c.cx), (192.0, 239.5));
    assert!(p.camera(320, 320).is_none());
    let cps = p.control_points();
    assert_eq!(cps.len(), 10);
    let p3r = cps.iter().find(|c| c.id.to_string() == "3R").unwrap();
    let a = 30f64.to_radians();
    assert!((p3r.position_f - Vector3::new(12.0, 20.0 * a.sin(), -20.0 * a.cos())).norm() < 1e-12);
    assert_eq!(p3r.marker, MarkerShape::Round);
    let p1l = cps.iter().find(|c| c.id.to_string() == "1L").unwrap();
    assert_eq!(
        (p1l.position_f.x, p1l.marker, p1l.size_mm),
        (-12.0, MarkerShape::Triangle, 6.0)
    );
    let offsets: Vec<f64> = p.force.channel.iter().map(|c| c.offset).collect();
    assert_eq!(
        offsets,
        [10240.0, -8192.0, 15360.0, 4096.0, -2048.0, 12288.0]
    );
    assert_eq!(p.force.channel[2].gain_n_per_code, 5.95e-6);
    assert!((0..3).all(|i| p.is_medial(i)) && (3..6).all(|i| !p.is_medial(i)));
    assert!((p.force_n(0, 10240.0 + 1e6) - 6.0).abs() < 1e-12);
    assert_eq!(p.trajectory_point(), Vector3::new(0.0, 0.0, -20.0));
    assert_eq!(p.platform.seated_height_mm, 37.0);
    let grid = p.sweep_grid();
    assert_eq!(grid.len(), 490);
    assert_eq!(grid[0], (0.0, -15.0, -15.0));
    assert_eq!(*grid.last().unwrap(), (90.0, 15.0, 15.0));
}

#[test]
fn template_parses_to_the_reference_device() {
    let t = Profile::from_toml(TEMPLATE, Path::new("template")).unwrap();
    let r = Profile::reference();
    assert_eq!(t.femoral, r.femoral);
    assert_eq!(t.force, r.force);
    assert_eq!(t.camera.calibration[0], r.camera.calibration[0]);
    assert_eq!((t.platform, t.sweep), (r.platform, r.sweep));
    assert_eq!((t.insert, t.contact), (r.insert, r.contact));
    assert_eq!(t.acceptance, r.acceptance);
    assert_eq!(t.acceptance, crate::profile::AcceptanceSection::default());
}

#[test]
fn acceptance_limits_are_checked_and_unknown_keys_refused() {
    let text = TEMPLATE.replace("pitch-rms-deg = 0.25", "pitch-rms-deg = -1.0");
    let e = Profile::from_toml(&text, Path::new("a.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("acceptance.pitch-rms-deg") && e.contains("'-1'"),
        "{e}"
    );
    let text = TEMPLATE.replace("posed-min-percent = 99.0", "posed-min-percent = 120.0");
    let e = Profile::from_toml(&text, Path::new("a.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("acceptance.posed-min-percent"), "{e}");
    let text = TEMPLATE.replace("tx-rms-mm = 0.1", "tx-rms-mm = 0.1\ntx-rms-um = 3.0");
    let e = Profile::from_toml(&text, Path::new("a.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("tx-rms-um"), "{e}");
}

#[test]
fn found_by_name_and_path() {
    assert_eq!(Profile::find("reference").unwrap(), Profile::reference());
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/reference.toml");
    assert_eq!(Profile::find(path).unwrap(), Profile::reference());
    let e = Profile::find("no-such-spacer").unwrap_err().to_string();
    assert!(e.starts_with("profile \"no-such-spacer\" not found"), "{e}");
}

fn error_of(text: &str) -> String {
    Profile::from_toml(text, Path::new("bad.toml"))
        .unwrap_err()
        .to_string()
}

#[test]
fn errors_name_file_line_and_allowed_values() {
    let e = error_of(&REFERENCE.replace("condyle-radius-mm", "condyle-radius"));
    assert!(
        e.starts_with("profile \"bad.toml\", line 35, column 1: unknown field `condyle-radius`"),
        "{e}"
    );
    assert!(e.contains("condyle-radius-mm"), "lists allowed keys: {e}");
    assert!(!e.contains('\n'));
    let e = error_of(&REFERENCE.replacen("\"kannala-brandt\"", "\"fisheye\"", 1));
    assert!(
        e.contains("line 11") && e.contains("fisheye") && e.contains("kannala-brandt"),
        "{e}"
    );
    let e = error_of(&REFERENCE.replacen("fx = 96.0", "fx = -96.0", 1));
    assert_eq!(
        e,
        "profile \"bad.toml\", key `camera.calibration[0].fx`: '-96' must be a positive focal length in px"
    );
    let e = error_of(&REFERENCE.replacen("offset = 10240", "offset = \"x\"", 1));
    assert!(e.contains("line 83"), "{e}");
    let e = error_of("name = 3");
    assert!(e.contains("line 1"), "{e}");
}

#[test]
fn sixth_channel_required() {
    let cut = REFERENCE.rfind("[[force.channel]]").unwrap();
    let end = REFERENCE.find("[platform]").unwrap();
    let text = format!("{}{}", &REFERENCE[..cut], &REFERENCE[end..]);
    assert_eq!(
        error_of(&text),
        "profile \"bad.toml\", key `force.channel`: needs exactly 6 channels, found 5"
    );
}

#[test]
fn a_malformed_insert_is_refused_with_the_key_and_the_reason() {
    let e = error_of(&REFERENCE.replace("sagittal-radius-mm = 40.0", "sagittal-radius-mm = 12.5"));
    assert_eq!(
        e,
        "profile \"bad.toml\", key `insert.sagittal-radius-mm`: '12.5' is below the footprint's half-depth 14 mm (the dish needs R_s ≥ |y|)"
    );
    let e = error_of(&REFERENCE.replace("crown-radius-mm = 60.0", "crown-radius-mm = 14.0"));
    assert_eq!(
        e,
        "profile \"bad.toml\", key `insert.crown-radius-mm`: '14' is below the footprint's reach 15 mm from the crown line (the crown needs R_c ≥ ||x| − crown-x|)"
    );
    let e = error_of(&REFERENCE.replace(
        "footprint-x-mm = [4.0, 34.0]",
        "footprint-x-mm = [4.0, 70.0]",
    ));
    assert!(
        e.contains("key `insert.height-mm`") && e.contains("below the spacer's bottom plane"),
        "{e}"
    );
    let e = error_of(&REFERENCE.replace(
        "footprint-x-mm = [4.0, 34.0]",
        "footprint-x-mm = [-6.0, 34.0]",
    ));
    assert!(
        e.starts_with(
            "profile \"bad.toml\", key `insert.footprint-x-mm`: [-6, 34] leaves the spacer"
        ),
        "{e}"
    );
    let e =
        error_of(&REFERENCE.replace("cross-check-limit-mm = 3.0", "cross-check-limit-mm = -1.0"));
    assert_eq!(
        e,
        "profile \"bad.toml\", key `contact.cross-check-limit-mm`: '-1' must be a positive distance in mm"
    );
    let e = error_of(&REFERENCE.replace("crown-x-mm = 19.0", "crown-z-mm = 19.0"));
    assert!(e.contains("unknown field `crown-z-mm`"), "{e}");
    // without the sections a profile has the reference insert and limit
    let cut = REFERENCE.find("[insert]").unwrap();
    let p = Profile::from_toml(&REFERENCE[..cut], Path::new("old.toml")).unwrap();
    assert_eq!(
        (p.insert, p.contact),
        (Profile::reference().insert, Profile::reference().contact)
    );
}
