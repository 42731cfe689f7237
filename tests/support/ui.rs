//! Shared by the console tests: a capture made on the fly with the protocol encoders,
//! and fixed states built by hand.
#![allow(dead_code)]

use std::path::Path;
use std::sync::Arc;

use kneebench::analysis::{
    Forces, FrameRecord, GroundTruth, KineticOutcome, KineticVerdict, LinkStats, PoseOutcome,
    PoseRecord, SweepSummary, WindowStats,
};
use kneebench::capture::{CaptureWriter, Compression};
use kneebench::link::LinkState;
use kneebench::live::{FrameImage, Snapshot};
use kneebench::pose::trajectory::TrajectoryReport;
use kneebench::profile::{ControlPointId, Profile};
use kneebench::protocol::force::{ForceBlock, ForceSample};
use kneebench::protocol::frame::{self, FrameHeader, bitmap_with_lost};
use kneebench::protocol::rgb565::pack_rgb8;
use kneebench::protocol::{Annotation, Info, Setting, Status};
use kneebench::ui::App;
use kneebench::vision::GrayImage;

/// Frame period of the synthetic device, µs (8 fps).
pub const PERIOD_US: u64 = 125_000;

/// The ADC codes of frame `seq`: each channel ramps at its own rate, so every frame's
/// forces differ.
pub fn codes(seq: u32, k: u32) -> [i32; 6] {
    let s = (seq * 4 + k) as i32;
    [
        10240 + 40_000 + s * 900,
        -8192 + 20_000 + s * 500,
        15360 + 10_000 + s * 300,
        4096 + 30_000 + s * 700,
        -2048 + 5_000 + s * 200,
        12288 + 60_000 - s * 100,
    ]
}

/// One 240² FRAME: a diagonal gradient with a bright square that moves with `seq`.
pub fn frame_packet(seq: u32, out: &mut Vec<u8>) {
    let w = 240usize;
    let mut px = vec![0u8; w * w * 2];
    for y in 0..w {
        for x in 0..w {
            let bright = (x / 30 == (seq as usize % 8)) && (y / 30 == 3);
            let g = if bright { 255 } else { x.midpoint(y) as u8 };
            let [a, b] = pack_rgb8(g / 2, g, g / 2);
            px[(y * w + x) * 2] = a;
            px[(y * w + x) * 2 + 1] = b;
        }
    }
    let samples: Vec<ForceSample> = (0..4)
        .map(|k| ForceSample {
            sample_seq: (seq * 4 + k) as u16,
            codes: codes(seq, k),
        })
        .collect();
    assert!(ForceBlock::encode_into(&samples, &mut px[..4 * w * 2]));
    let h = FrameHeader {
        frame_seq: seq,
        device_time_us: u64::from(seq) * PERIOD_US,
        width: 240,
        height: 240,
        pixel_format: 1,
        rssi_dbm: -50 - (seq % 10) as i8,
        radio_expected: 480,
        radio_received: 480 - (seq % 3) as u16,
    };
    frame::encode(&h, &bitmap_with_lost(w, []), &px, out).unwrap();
}

/// A capture of `n` frames: INFO, a STATUS every 8 frames, a setting annotation
/// before frame 2.
pub fn write_capture(path: &Path, n: u32) {
    write_capture_with(path, n, true);
}

/// As [`write_capture`], with or without the annotation (without: a plain dump of a
/// receiver, whose ground truth the operator gives).
pub fn write_capture_with(path: &Path, n: u32, annotated: bool) {
    let mut w = CaptureWriter::create(path, Compression::Raw, false).unwrap();
    let mut bytes = Vec::new();
    Info {
        serial: "KBRX-TEST".into(),
        firmware: [1, 2, 3],
        device_id: 42,
    }
    .encode(&mut bytes);
    w.received(&bytes).unwrap();
    for seq in 0..n {
        let mut b = Vec::new();
        if seq % 8 == 0 {
            Status {
                receiver_time_us: u64::from(seq) * PERIOD_US,
                rssi_dbm: -52,
                frames_forwarded: seq,
                ..Status::default()
            }
            .encode(&mut b);
        }
        if seq == 2 && annotated {
            w.annotate(&Annotation::Setting(Setting {
                pitch_deg: Some(30.0),
                yaw_deg: Some(-5.0),
                tx_mm: Some(10.0),
                label: Some("p30 y-5 t10".into()),
                ..Setting::default()
            }));
        }
        frame_packet(seq, &mut b);
        w.received_at(&b, Some(1_700_000_000_000_000 + u64::from(seq) * PERIOD_US))
            .unwrap();
    }
    w.finish().unwrap();
}

/// A solved frame, built by hand.
/// The fixed frames' forces, N.
pub const FIXED_FORCES_N: [f64; 6] = [12.5, 8.25, 4.0, 30.75, 2.5, 41.0];

/// The pose of the fixed picture's contact map.
pub fn contact_pose() -> kneebench::geometry::Pose {
    kneebench::geometry::Pose {
        rotation: kneebench::geometry::rotation_from_euler(
            20f64.to_radians(),
            (-4.87f64).to_radians(),
            2.5f64.to_radians(),
        ),
        translation: nalgebra::Vector3::new(1.0, -0.42, 37.0),
    }
}

pub fn fixed_frame(seq: u32, pitch: f64) -> FrameRecord {
    let profile = Profile::reference();
    let channel_n = FIXED_FORCES_N;
    let medial_n: f64 = (0..6)
        .filter(|&c| profile.is_medial(c))
        .map(|c| channel_n[c])
        .sum();
    let lateral_n: f64 = (0..6)
        .filter(|&c| !profile.is_medial(c))
        .map(|c| channel_n[c])
        .sum();
    FrameRecord {
        header: FrameHeader {
            frame_seq: seq,
            device_time_us: u64::from(seq) * PERIOD_US,
            width: 240,
            height: 240,
            pixel_format: 1,
            rssi_dbm: -61,
            radio_expected: 480,
            radio_received: 478,
        },
        host_time_us: Some(1_700_000_000_000_000),
        offset: 0,
        outcome: PoseOutcome::Pose(PoseRecord {
            pairs: vec![2, 3, 4],
            pitch_deg: pitch,
            yaw_deg: -4.87,
            roll_deg: 0.12,
            t_mm: [10.31, -0.42, 38.05],
            p_mm: [1.0 + pitch * 0.1, 20.0 - pitch * 0.3, 35.0 + pitch * 0.05],
            sigma: Some([0.05, 0.07, 0.04, 0.11, 0.09, 0.2]),
            rms_px: Some(0.42),
            points: Vec::new(),
            seat: None,
        }),
        forces: Some(Forces {
            channel_n,
            medial_n,
            lateral_n,
            samples: 4,
        }),
        force_block_error: None,
        missing_samples: 0,
        lost_rows: 0,
        truth: GroundTruth::None,
        contact: kneebench::contact::FrameContact::default(),
    }
}

/// A trajectory verdict built by hand: passed, or failed on symmetry.
pub fn fixed_verdict(pass: bool) -> KineticVerdict {
    let x = if pass { 0.42 } else { 3.17 };
    KineticVerdict {
        label: Some("kinetic flexion 0-130 deg".into()),
        frames: 40,
        poses: 38,
        span_s: 4.75,
        window_s: 1.125,
        ended: false,
        outcome: KineticOutcome::Report(TrajectoryReport {
            samples: 38,
            symmetry_max_abs_x_mm: x,
            symmetry_mean_x_mm: -x / 2.0,
            smoothness_rms_mm: 0.034,
            jerk_rms_mm_s3: 1234.5,
            symmetric: pass,
            smooth: true,
            reasons: Vec::new(),
        }),
        // a flexion arc in YOZ, leaning to x < 0 when it fails
        points: (0..38)
            .map(|i| {
                let a = f64::from(i) * 0.06;
                [
                    -x * f64::from(i) / 38.0,
                    25.0 * a.sin(),
                    40.0 - 25.0 * a.cos(),
                ]
            })
            .collect(),
    }
}

/// A fixed snapshot around `frame`.
pub fn fixed_snapshot(frame: FrameRecord, frames: u64) -> Snapshot {
    let mut summary = SweepSummary::default();
    for (i, e) in [0.12, -0.3, 0.05, 0.2].iter().enumerate() {
        summary.errors[0].push(*e);
        summary.errors[1].push(-e * 0.5);
        summary.errors[3].push(e * 2.0 + i as f64 * 0.01);
    }
    summary.frames_under_settings = 5;
    summary.no_pose = 1;
    // a rig registered over eight frames: seat 0.3° rolled, 0.3 mm back, 0.5 mm high;
    // pitch scale 0.1° off
    let mut rig = kneebench::pose::seat::RigEstimate::default();
    for i in 0..8 {
        let w = f64::from(i % 2) * 0.01;
        rig.push(
            [10.1 + w, -5.0 + w, 2.0 - w],
            [Some(10.0), Some(-5.0), Some(2.0)],
            [0.3 + w, 0.3 - w, 0.5 + w],
        );
    }
    // LinkStats keeps private marks: start from the default and set what shows
    let mut link = LinkStats::default();
    link.frames = frames;
    link.radio_expected = 48_000;
    link.radio_received = 47_520;
    link.lost_rows = 3;
    link.missing_samples = 2;
    link.last_rssi_dbm = Some(-61);
    link.last_status = Some(Status {
        radio_crc_fail: 17,
        frames_dropped: 1,
        ..Status::default()
    });
    link.window = WindowStats {
        frames: 8,
        device_fps: Some(8.0),
        host_fps: Some(7.96),
        radio_loss_pct: Some(0.4),
        rssi_dbm: Some(-60.6),
        lost_rows: 0,
        missing_samples: 0,
    };
    link.parse.bad_crc = 2;
    // a small gradient image with a bright block; the "pre-processed" layer is its
    // negative, so a snapshot shows which layer is drawn
    let (w, h) = (240usize, 236usize);
    let green: Vec<u8> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w + 4);
            if (100..140).contains(&x) && (100..140).contains(&y) {
                255
            } else {
                x.midpoint(y) as u8
            }
        })
        .collect();
    let enhanced: Vec<u8> = green.iter().map(|g| 255 - g).collect();
    // the picture's contact: the medial condyle pressed in (rolled 2.5°),
    // the lateral one lifting; the fixed forces' centres of pressure
    let contact = kneebench::contact::ContactModel::reference();
    let contact_pose = contact_pose();
    let id = |pair, right| ControlPointId { pair, right };
    Snapshot {
        link_state: LinkState::Streaming,
        source: "/dev/ttyACM0".into(),
        link,
        last_frame: Some(Arc::new(frame)),
        summary,
        rig: rig.rig(),
        info: Some(Info {
            serial: "KBRX-0001".into(),
            firmware: [1, 0, 3],
            device_id: 7,
        }),
        recorded_bytes: 12_345_678,
        losses: 0,
        frames,
        last_frame_read_at: None,
        image: Some(Arc::new(FrameImage {
            frame_seq: 120,
            green: image_rows(w, h, &green),
            enhanced: Some(image_rows(w, h, &enhanced)),
            undistorted: None,
            points: vec![(id(2, false), 60.0, 120.0), (id(3, true), 180.0, 124.0)],
            undistorted_points: Vec::new(),
            preprocess_error: None,
            no_pose: None,
            contact_map: Some(contact.map(&contact_pose)),
            contact: contact.frame(Some(&contact_pose), Some(&FIXED_FORCES_N), None),
        })),
        kinetic: Some(Arc::new(fixed_verdict(false))),
        source_annotates: false,
        annotations_refused: 0,
        recording: Some("captures/bench.kcap".into()),
        record_error: None,
    }
}

/// An App that has seen a short, fixed history of frames.
pub fn fixed_app() -> App {
    let first = Arc::new(fixed_snapshot(fixed_frame(100, 20.0), 100));
    let mut app = App::new(Profile::reference(), first, 100);
    for k in 1..=20u32 {
        let pitch = 20.0 + f64::from(k) * 0.5;
        let s = fixed_snapshot(fixed_frame(100 + k, pitch), 100 + u64::from(k));
        app.on_snapshot(Arc::new(s));
    }
    app
}

/// 8-bit pixels as a frame's image rows (full-frame rows 4 and down).
fn image_rows(w: usize, h: usize, pixels: &[u8]) -> GrayImage {
    GrayImage {
        origin_row: 4,
        ..GrayImage::from_gray8(w, h, pixels).expect("w × h pixels")
    }
}
