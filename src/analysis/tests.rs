use super::*;
use crate::protocol::force::ForceSample;
use crate::protocol::frame::{self, bitmap_with_lost};
use crate::protocol::parser::parse_all;

fn frame_bytes(seq: u32, t_us: u64, codes: &[[i32; 6]], first_sample: u16, out: &mut Vec<u8>) {
    let w = 240usize;
    let mut px = vec![0u8; w * w * 2];
    let samples: Vec<ForceSample> = codes
        .iter()
        .enumerate()
        .map(|(k, c)| ForceSample {
            sample_seq: first_sample + k as u16,
            codes: *c,
        })
        .collect();
    assert!(ForceBlock::encode_into(&samples, &mut px[..4 * w * 2]));
    let h = FrameHeader {
        frame_seq: seq,
        device_time_us: t_us,
        width: 240,
        height: 240,
        pixel_format: 1,
        rssi_dbm: -50,
        radio_expected: 480,
        radio_received: 470,
    };
    frame::encode(&h, &bitmap_with_lost(w, [10]), &px, out).unwrap();
}

/// ADC codes that give `n` newtons on every channel of the reference device.
fn codes_for(p: &Profile, n: f64) -> [i32; 6] {
    std::array::from_fn(|i| {
        let c = &p.force.channel[i];
        (c.offset + n / c.gain_n_per_code).round() as i32
    })
}

fn run(stream: &[u8]) -> (Analyzer, Vec<FrameRecord>) {
    let mut a = Analyzer::new(Profile::reference());
    let mut recs = Vec::new();
    parse_all(stream, |raw| {
        if let Event::Frame(r) = a.packet(&raw, None) {
            recs.push(*r);
        }
    });
    (a, recs)
}

#[test]
fn forces_truth_and_host_time_per_frame() {
    let p = Profile::reference();
    let mut s = Vec::new();
    Annotation::Setting(Setting {
        pitch_deg: Some(10.0),
        medial_n: Some(30.0),
        lateral_n: Some(27.0),
        label: Some("a".into()),
        ..Setting::default()
    })
    .encode(&mut s)
    .unwrap();
    packet::encode_host_time(42, &mut s);
    frame_bytes(
        0,
        1_000_000,
        &[codes_for(&p, 10.0), codes_for(&p, 12.0)],
        0,
        &mut s,
    );
    frame_bytes(1, 1_125_000, &[codes_for(&p, 9.0)], 5, &mut s); // samples 2..4 missing
    Annotation::Moving { label: None }.encode(&mut s).unwrap();
    frame_bytes(2, 1_250_000, &[codes_for(&p, 9.0)], 6, &mut s);
    packet::encode_raw(0x81, 0, br#"{"kind":"teleport"}"#, &mut s).unwrap();
    frame_bytes(3, 1_375_000, &[codes_for(&p, 9.0)], 7, &mut s);
    let (a, recs) = run(&s);
    assert_eq!(recs.len(), 4);
    let f = recs[0].forces.unwrap();
    assert!(
        f.channel_n.iter().all(|&n| (n - 11.0).abs() < 1e-4),
        "{f:?}"
    );
    assert!((f.medial_n - 33.0).abs() < 1e-3 && (f.imbalance_n()).abs() < 1e-3);
    assert_eq!(recs[0].host_time_us, Some(42));
    assert_eq!(
        recs[1].host_time_us, None,
        "HOST_TIME belongs to the next packet only"
    );
    assert_eq!(recs[1].missing_samples, 3);
    assert_eq!(recs[0].lost_rows, 1);
    assert_eq!(recs[0].status(), FrameStatus::NoPose);
    assert!(matches!(recs[2].truth, GroundTruth::Moving(None)));
    assert_eq!(
        recs[3].truth,
        GroundTruth::None,
        "an unknown annotation leaves no setting in force"
    );
    assert_eq!(a.bad_annotations, 1);
    // summary: 2 frames under the setting, both without pose; the moving one in nothing
    assert_eq!(
        (
            a.summary.frames_under_settings,
            a.summary.no_pose,
            a.summary.frames_moving
        ),
        (2, 2, 1)
    );
    let m = a.summary.get(Quantity::Medial).summary().unwrap();
    assert_eq!(m.n, 2);
    assert!((m.worst - 3.0).abs() < 1e-3, "33 − 30 then 27 − 30: {m:?}");
    assert!((a.summary.get(Quantity::Imbalance).summary().unwrap().mean - -3.0).abs() < 1e-3);
    // link statistics
    assert_eq!(a.link.frames, 4);
    assert_eq!(a.link.missing_samples, 3);
    assert!((a.link.mean_device_fps().unwrap() - 8.0).abs() < 1e-9);
    assert!((a.link.window.device_fps.unwrap() - 8.0).abs() < 1e-9);
    assert!((a.link.radio_loss_pct().unwrap() - 100.0 * 10.0 / 480.0).abs() < 1e-9);
}

#[test]
fn unsupported_frames_are_bad_frames() {
    let mut s = Vec::new();
    let h = FrameHeader {
        width: 16,
        height: 16,
        pixel_format: 1,
        ..FrameHeader::default()
    };
    frame::encode(&h, &bitmap_with_lost(16, []), &[0u8; 16 * 16 * 2], &mut s).unwrap();
    let h = FrameHeader {
        width: 240,
        height: 240,
        pixel_format: 2,
        ..FrameHeader::default()
    };
    frame::encode(
        &h,
        &bitmap_with_lost(240, []),
        &vec![0u8; 240 * 240 * 2],
        &mut s,
    )
    .unwrap();
    let (_, recs) = run(&s);
    assert_eq!(
        recs.iter().map(FrameRecord::status).collect::<Vec<_>>(),
        [FrameStatus::BadFrame; 2]
    );
    assert_eq!(recs[0].force_block_error, Some(ForceBlockError::Magic));
}

#[test]
fn pose_errors_are_estimate_minus_setting() {
    struct Fixed;
    impl FrameSolver for Fixed {
        fn solve(&mut self, _: &FrameView<'_>, _: &Profile, _: &SolveContext) -> PoseOutcome {
            PoseOutcome::Pose(PoseRecord {
                pairs: vec![2, 3],
                pitch_deg: 31.0,
                yaw_deg: -4.5,
                roll_deg: 0.2,
                t_mm: [9.0, 0.1, 37.5],
                sigma: Some([0.5, 0.25, 0.1, 2.0, 0.1, 0.0]),
                ..PoseRecord::default()
            })
        }
    }
    let mut s = Vec::new();
    Annotation::Setting(Setting {
        pitch_deg: Some(30.0),
        yaw_deg: Some(-5.0),
        tx_mm: Some(10.0),
        ..Setting::default()
    })
    .encode(&mut s)
    .unwrap();
    frame_bytes(0, 0, &[], 0, &mut s);
    let mut a = Analyzer::new(Profile::reference()).with_solver(Box::new(Fixed));
    parse_all(&s, |raw| {
        a.packet(&raw, None);
    });
    let get = |q| a.summary.get(q).summary().unwrap().worst;
    assert!((get(Quantity::Pitch) - 1.0).abs() < 1e-12);
    assert!((get(Quantity::Yaw) - 0.5).abs() < 1e-12);
    assert!((get(Quantity::Tx) - -1.0).abs() < 1e-12);
    assert!((get(Quantity::Tz) - 0.5).abs() < 1e-12);
    assert_eq!(a.summary.no_pose, 0);
    assert!(!a.summary.settings_with_loads);
    // |error| / σ: 1 / 0.5, 0.5 / 0.25, 1 / 2; a σ of 0 says nothing
    let z = |q| a.summary.sigma_calibration(q).unwrap();
    assert!((z(Quantity::Pitch) - 2.0).abs() < 1e-12);
    assert!((z(Quantity::Yaw) - 2.0).abs() < 1e-12);
    assert!((z(Quantity::Tx) - 0.5).abs() < 1e-12);
    assert_eq!(a.summary.sigma_calibration(Quantity::Tz), None);
    assert_eq!(a.summary.sigma_calibration(Quantity::Medial), None);
}
