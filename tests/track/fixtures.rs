//! The harsh frames kept under `captures/` (`captures/README.md`): each cut from a
//! simulated harsh stream with its setting, the hardest of their kind (markers
//! crossed by lost rows, a condyle nearly dark, broad dim markers a kind off).
//! Replayed, no frame may take a wrong pair, and the poses must be as accurate as
//! the harsh preset allows.

use crate::support::logs;
use crate::support::sweeps;

use std::collections::HashMap;
use std::path::Path;

const FIXTURES: [&str; 5] = [
    "harsh-cut-markers-240",
    "harsh-one-pair-off-240",
    "harsh-two-rounds-a-pair-off-240",
    "harsh-centres-off-their-pose-240",
    "harsh-one-blob-pitch-beyond-a-knee-240",
];

fn frames(capture: &Path, out: &Path) -> Vec<HashMap<String, String>> {
    sweeps::replay(capture, out);
    logs::rows(&out.join("frames.csv"))
}

#[test]
fn the_harsh_fixtures_take_no_wrong_pair_and_keep_their_accuracy() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("captures");
    let dir = tempfile::tempdir().unwrap();
    let (mut seen, mut posed) = (0, 0);
    for name in FIXTURES {
        let rows = frames(
            &root.join(format!("{name}.kcap.zst")),
            &dir.path().join(name),
        );
        assert!(!rows.is_empty(), "{name}");
        for r in &rows {
            // every frame is under its setting, and each is found on its own
            assert_eq!(r["gt_kind"], "setting", "{name} {}", r["frame_seq"]);
            seen += 1;
            let Ok(pitch) = r["pitch_deg"].parse::<f64>() else {
                // no pose: only for a frame whose labellings do not separate
                assert!(
                    r["reason"].contains("ambiguous"),
                    "{name} {}: {}",
                    r["frame_seq"],
                    r["reason"]
                );
                continue;
            };
            posed += 1;
            let f = |k: &str| r[k].parse::<f64>().unwrap();
            let what = format!("{name} frame {} ({})", r["frame_seq"], r["gt_label"]);
            assert!(
                (pitch - f("gt_pitch_deg")).abs() < 0.5,
                "{what}: pitch {pitch}"
            );
            assert!(
                (f("yaw_deg") - f("gt_yaw_deg")).abs() < 0.5,
                "{what}: yaw {}",
                r["yaw_deg"]
            );
            assert!(
                (f("tx_mm") - f("gt_tx_mm")).abs() < 0.3,
                "{what}: tx {}",
                r["tx_mm"]
            );
        }
    }
    assert_eq!(seen, 18);
    assert!(posed >= 17, "{posed} of {seen} posed");
}
