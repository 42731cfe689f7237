//! `kneebench report DIR` makes valid PNGs from a frames.csv with poses, loads and a
//! trajectory.

use std::process::Command;

use kneebench::analysis::{Forces, FrameRecord, GroundTruth, PoseOutcome, PoseRecord};
use kneebench::protocol::{FrameHeader, Setting};
use kneebench::report::FramesLog;

fn record(seq: u32, pitch: f64, yaw: f64, tx: f64, err: f64) -> FrameRecord {
    let pose = PoseRecord {
        pairs: vec![2, 3],
        pitch_deg: pitch + err,
        yaw_deg: yaw - err / 2.0,
        roll_deg: 0.0,
        t_mm: [tx + err, 0.0, 37.0],
        p_mm: [
            err,
            20.0 * pitch.to_radians().sin(),
            37.0 - 20.0 * pitch.to_radians().cos(),
        ],
        sigma: None,
        rms_px: Some(0.1),
        points: Vec::new(),
        seat: None,
    };
    let medial = 30.0 + f64::from(seq % 7);
    let model = kneebench::contact::ContactModel::reference();
    let truth = kneebench::geometry::Pose::from_setting(pitch, yaw, tx, 37.0);
    let contact = model.frame(Some(&pose.pose()), Some(&[medial / 3.0; 6]), Some(&truth));
    FrameRecord {
        header: FrameHeader {
            frame_seq: seq,
            width: 240,
            height: 240,
            pixel_format: 1,
            ..FrameHeader::default()
        },
        host_time_us: None,
        offset: 0,
        outcome: PoseOutcome::Pose(pose),
        forces: Some(Forces {
            channel_n: [medial / 3.0; 6],
            medial_n: medial + err,
            lateral_n: 25.0,
            samples: 4,
        }),
        force_block_error: None,
        missing_samples: 0,
        lost_rows: 0,
        truth: GroundTruth::Setting(Setting {
            pitch_deg: Some(pitch),
            yaw_deg: Some(yaw),
            tx_mm: Some(tx),
            medial_n: Some(medial),
            lateral_n: Some(25.0),
            label: Some(format!("p{pitch} y{yaw} t{tx}")),
            channel_n: None,
        }),
        contact,
    }
}

#[test]
fn report_writes_labelled_pngs() {
    let dir = tempfile::tempdir().unwrap();
    let mut log = FramesLog::create(&dir.path().join("frames.csv"), false).unwrap();
    let mut seq = 0;
    for p in [0.0, 30.0, 60.0, 90.0] {
        for y in [-15.0, 0.0, 15.0] {
            for t in [-15.0, 0.0, 15.0] {
                let err = 0.01 * (p / 30.0 + y / 15.0 + t / 15.0);
                log.write(&record(seq, p, y, t, err)).unwrap();
                seq += 1;
            }
        }
    }
    drop(log);
    let o = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(["report", dir.path().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for name in [
        "errors_vs_setting.png",
        "imbalance.png",
        "trajectory.png",
        "heatmap_pitch_tx.png",
        "heatmap_pitch_yaw.png",
        "contact.png",
    ] {
        let img = image::open(dir.path().join(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .to_rgb8();
        assert!(img.width() >= 600 && img.height() >= 450, "{name}");
        let ink = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(ink > 2000, "{name} has content ({ink} non-white pixels)");
    }
    // the contact plot draws both series: centroids blue, centres of pressure red
    let img = image::open(dir.path().join("contact.png"))
        .unwrap()
        .to_rgb8();
    let blue = img
        .pixels()
        .filter(|p| p.0[2] > 150 && p.0[0] < 120)
        .count();
    let red = img
        .pixels()
        .filter(|p| p.0[0] > 150 && p.0[2] < 120)
        .count();
    assert!(blue > 200 && red > 200, "blue {blue}, red {red}");
    if let Ok(keep) = std::env::var("KNEEBENCH_KEEP_PLOTS") {
        for e in std::fs::read_dir(dir.path()).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), std::path::Path::new(&keep).join(e.file_name())).unwrap();
        }
    }
    // a directory without frames.csv is a one-line error
    let empty = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(["report", empty.path().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert_eq!(String::from_utf8_lossy(&o.stderr).lines().count(), 1);
}

/// The contact columns of `frames.csv` (`contact.md` §5) read back as written.
#[test]
fn contact_columns_round_trip_through_frames_csv() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frames.csv");
    let mut log = FramesLog::create(&path, false).unwrap();
    let written: Vec<FrameRecord> = (0..4)
        .map(|k| record(k, 30.0 * f64::from(k), 5.0, -5.0, 0.2))
        .collect();
    for r in &written {
        log.write(r).unwrap();
    }
    drop(log);
    let text = std::fs::read_to_string(&path).unwrap();
    let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    for col in [
        "contact_medial_mm2",
        "contact_medial_x_mm",
        "contact_medial_y_mm",
        "gap_medial_mm",
        "contact_lateral_mm2",
        "contact_lateral_x_mm",
        "contact_lateral_y_mm",
        "gap_lateral_mm",
        "cop_medial_x_mm",
        "cop_medial_y_mm",
        "cop_lateral_x_mm",
        "cop_lateral_y_mm",
        "cross_check_medial",
        "cross_check_lateral",
    ] {
        assert!(head.contains(&col), "{col} missing from {head:?}");
    }
    let read = kneebench::report::resume::records(&path).unwrap();
    for (w, r) in written.iter().zip(&read) {
        let (wc, rc) = (w.contact.contact.unwrap(), r.contact.contact.unwrap());
        for k in 0..2 {
            assert_eq!(wc[k].cells, rc[k].cells);
            assert!((wc[k].gap_mm.unwrap() - rc[k].gap_mm.unwrap()).abs() < 1e-6);
            let (a, b) = (wc[k].centroid_mm.unwrap(), rc[k].centroid_mm.unwrap());
            assert!((a.0 - b.0).abs() < 1e-6 && (a.1 - b.1).abs() < 1e-6);
            let (a, b) = (w.contact.cop_mm[k].unwrap(), r.contact.cop_mm[k].unwrap());
            assert!((a.0 - b.0).abs() < 1e-6 && (a.1 - b.1).abs() < 1e-6);
        }
        assert_eq!(w.contact.cross_check, r.contact.cross_check);
        assert_eq!(
            w.contact.truth.unwrap()[0].cells,
            r.contact.truth.unwrap()[0].cells
        );
    }
    // the summary's contact rows: estimate against the setting's contact
    let s = kneebench::report::resume::summary_from_frames(&path, 37.0).unwrap();
    let area = s
        .get(kneebench::analysis::Quantity::ContactMedialArea)
        .summary()
        .unwrap();
    assert_eq!(area.n, 4);
    assert!(
        area.max_abs > 0.0,
        "a 0.2° / 0.2 mm pose error moves the area"
    );
}
