//! What the console's screen costs the processing thread (issue 8): the picture
//! (denoise + Multi-Scale Retinex + undistorted view, 8-bit layers) and the trajectory
//! verdict are made only when the screen asks; the frame's numbers go out first.
//!
//! - `frame_to_numbers_with_screen_240`: a frame's last byte → its record in the
//!   screen state, with the screen asking for a picture every frame; against
//!   `frame_to_numbers_no_screen_240`, where nobody asks (no recorder, no logs in
//!   either: `cargo bench --bench live` has those);
//! - `frame_to_picture_240`: the same frame → its pre-processed picture;
//! - `display_layers`: the picture alone, 240² and 480²;
//! - `kinetic_verdict_30s_at_30fps`: the verdict over a full window (900 poses).
//!
//! `cargo bench --bench screen`

use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use kneebench::analysis::{FrameRecord, GroundTruth, KineticWindow, PoseOutcome, PoseRecord};
use kneebench::live::{KINETIC_SPAN_S, Live, LiveOptions, VIEW_ZOOM};
use kneebench::profile::Profile;
use kneebench::protocol::FrameHeader;
use kneebench::sim::{Emitted, SimConfig, Simulator};
use kneebench::vision::{GrayImage, PreprocessConfig, Preprocessed, Preprocessor};

fn main() {
    divan::main();
}

#[path = "support/channel.rs"]
mod channel;
use channel::ChannelConnector;

/// Simulated frames (whole FRAME packets) of the reference sweep.
fn frames(n: usize, resolution: u32) -> Vec<Vec<u8>> {
    let profile = Profile::reference();
    let config = SimConfig {
        plan: kneebench::sim::platform::Plan::grid(&profile),
        frames_per_setting: 1,
        resolution,
        fps: if resolution == 480 { 3.0 } else { 8.0 },
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&profile, &config).unwrap();
    let mut out = Vec::new();
    let mut frames = Vec::new();
    while frames.len() < n && !sim.finished() {
        sim.step(&mut out);
        for e in out.drain(..) {
            if let Emitted::Receiver(b) = e {
                if b.len() > 100_000 {
                    frames.push(b);
                }
            }
        }
    }
    frames
}

/// Sends one frame per sample, the screen having asked just before (the worst case:
/// the previous frame's picture is rendered first), and waits until `done`; with
/// `keep_asking` the wait asks again every half millisecond, as a screen waiting for
/// the picture would.
fn through_live(
    bencher: divan::Bencher,
    screen: bool,
    keep_asking: bool,
    done: fn(&kneebench::live::Snapshot, u64) -> bool,
) {
    let (tx, rx) = mpsc::channel();
    let options = LiveOptions::new(Profile::reference());
    let live = Live::start(Box::new(ChannelConnector(Some(rx))), options).unwrap();
    let watch = live.watch();
    let frames = frames(40, 240);
    let mut i = 0;
    bencher.bench_local(|| {
        let before = if screen {
            live.snapshot().frames
        } else {
            watch.borrow().frames
        };
        tx.send(frames[i % frames.len()].clone()).unwrap();
        i += 1;
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let s = if keep_asking {
                std::thread::sleep(Duration::from_micros(500));
                live.snapshot()
            } else {
                std::thread::yield_now();
                watch.borrow().clone()
            };
            if done(&s, before) || Instant::now() > deadline {
                break;
            }
        }
    });
    drop(tx);
    let _ = live.stop();
}

#[divan::bench(sample_count = 40, sample_size = 1)]
fn frame_to_numbers_no_screen_240(bencher: divan::Bencher) {
    through_live(bencher, false, false, |s, before| s.frames > before);
}

#[divan::bench(sample_count = 40, sample_size = 1)]
fn frame_to_numbers_with_screen_240(bencher: divan::Bencher) {
    through_live(bencher, true, false, |s, before| s.frames > before);
}

#[divan::bench(sample_count = 40, sample_size = 1)]
fn frame_to_picture_240(bencher: divan::Bencher) {
    through_live(bencher, true, true, |s, before| {
        s.frames > before
            && s.image.as_ref().map(|i| i.frame_seq)
                == s.last_frame.as_ref().map(|f| f.header.frame_seq)
    });
}

#[divan::bench(args = [240, 480], sample_count = 30)]
fn display_layers(bencher: divan::Bencher, resolution: u32) {
    let frame = frames(1, resolution).remove(0);
    let mut gray = None;
    kneebench::protocol::parser::parse_all(&frame, |p| {
        let view = kneebench::protocol::FrameView::parse(p.payload).unwrap();
        gray = Some(GrayImage::from_frame(&view).unwrap());
    });
    let gray = gray.unwrap();
    let camera = Profile::reference().camera(resolution, resolution).unwrap();
    let mut pre = Preprocessor::new(PreprocessConfig {
        undistorted_view: true,
        view_zoom: VIEW_ZOOM,
        ..PreprocessConfig::default()
    })
    .unwrap();
    let mut out = Preprocessed::default();
    bencher.bench_local(|| {
        pre.run(&gray, Some(&camera), &mut out).unwrap();
        let layers = (
            out.gray.clone(),
            out.enhanced.clone(),
            out.undistorted.clone(),
        );
        divan::black_box(layers);
    });
}

#[divan::bench(sample_count = 30)]
fn kinetic_verdict_30s_at_30fps(bencher: divan::Bencher) {
    let profile = Profile::reference();
    let mut w = KineticWindow::new(profile.trajectory, KINETIC_SPAN_S);
    for i in 0..900u32 {
        let t = f64::from(i) / 30.0;
        let a = (30.0 * t).to_radians();
        let record = FrameRecord {
            header: FrameHeader {
                frame_seq: i,
                device_time_us: (t * 1e6) as u64,
                width: 240,
                height: 240,
                pixel_format: 1,
                rssi_dbm: -60,
                radio_expected: 240,
                radio_received: 240,
            },
            host_time_us: None,
            offset: 0,
            outcome: PoseOutcome::Pose(PoseRecord {
                pairs: vec![2, 3],
                pitch_deg: a.to_degrees(),
                yaw_deg: 0.0,
                roll_deg: 0.0,
                t_mm: [0.0, 0.0, 37.0],
                p_mm: [0.0, 20.0 * a.sin(), 40.0 - 20.0 * a.cos()],
                sigma: None,
                rms_px: None,
                points: Vec::new(),
                seat: None,
            }),
            forces: None,
            force_block_error: None,
            missing_samples: 0,
            lost_rows: 0,
            truth: GroundTruth::Moving(None),
            contact: kneebench::contact::FrameContact::default(),
        };
        w.push(&record);
    }
    let v = w.verdict();
    assert!(v.poses > 800 && v.passed().is_some(), "{v:?}");
    bencher.bench_local(|| divan::black_box(Arc::new(w.verdict())));
}
