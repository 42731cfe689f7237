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
        contact: kneebench::contact::FrameContact::default(),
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
    ] {
        let img = image::open(dir.path().join(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .to_rgb8();
        assert!(img.width() >= 600 && img.height() >= 450, "{name}");
        let ink = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(ink > 2000, "{name} has content ({ink} non-white pixels)");
    }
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
