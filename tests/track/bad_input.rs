//! Frames that show no component: a black frame, a frame of noise and a frame of
//! bare, shaded background each get no pose and a reason, never a pose; the
//! frame after them, the component back in view, has its pose again.

use kneebench::profile::Profile;
use kneebench::protocol::{FrameView, PacketType, StreamParser};
use kneebench::sim::platform::{Fit, Plan};
use kneebench::sim::{Emitted, Preset, SimConfig, Simulator};
use kneebench::track::{FrameInput, TrackConfig, Tracked, Tracker};
use kneebench::vision::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Consecutive 240² frames of the ill-fitted kinetic plan with their times (s).
fn kinetic_frames(count: usize) -> Vec<(f64, GrayImage)> {
    let profile = Profile::reference();
    let config = SimConfig {
        preset: Preset::Bench,
        resolution: 240,
        fps: 8.0,
        plan: Plan::Kinetic(Fit::Bad),
        frames_per_setting: 2,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&profile, &config).expect("simulator");
    let mut parser = StreamParser::new();
    let (mut out, mut images) = (Vec::new(), Vec::new());
    while !sim.finished() && images.len() < count {
        sim.step(&mut out);
        for e in out.drain(..) {
            if let Emitted::Receiver(bytes) = e {
                parser.feed(&bytes, |raw| {
                    if raw.packet_type == PacketType::Frame {
                        let view = FrameView::parse(raw.payload).expect("a whole frame");
                        let img = GrayImage::from_frame(&view).expect("an image");
                        images.push((view.header.device_time_us as f64 * 1e-6, img));
                    }
                });
            }
        }
    }
    images
}

/// `like` with its samples replaced by `value(u, v)`, every row valid.
fn replaced(like: &GrayImage, value: impl Fn(usize, usize) -> f32) -> GrayImage {
    let mut img = like.clone();
    for v in 0..img.height {
        for u in 0..img.width {
            img.data[v * img.width + u] = value(u, v);
        }
    }
    img.row_valid.fill(true);
    img
}

fn track(tracker: &mut Tracker, image: &GrayImage, time_s: f64) -> Tracked {
    tracker
        .track(&FrameInput {
            image,
            time_s,
            prior: None,
        })
        .expect("a frame of the camera's size")
}

#[test]
fn frames_without_the_component_get_no_pose_and_the_track_comes_back() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).expect("reference camera");
    let mut tracker = Tracker::new(&profile, &camera, TrackConfig::default()).expect("tracker");
    let frames = kinetic_frames(12);
    assert_eq!(frames.len(), 12);
    // the flexion under way: the track holds
    for (t, img) in &frames[4..7] {
        let r = track(&mut tracker, img, *t);
        assert!(r.pose.is_ok(), "at {t} s: {:?}", r.pose.err());
    }
    let like = &frames[7].1;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let noise: Vec<f32> = (0..like.data.len()).map(|_| rng.random::<f32>()).collect();
    let (w, h) = (like.width as f64, like.height as f64);
    let bad = [
        ("black", replaced(like, |_, _| 0.0)),
        ("noise", replaced(like, |u, v| noise[v * like.width + u])),
        (
            "bare background",
            // the lens's vignetting over a metal-grey field, nothing on it
            replaced(like, |u, v| {
                let (x, y) = (u as f64 / w - 0.5, v as f64 / h - 0.5);
                (0.6 * (1.0 - 1.2 * (x * x + y * y))).max(0.0) as f32
            }),
        ),
    ];
    // in place of three frames of the flexion
    for ((name, img), (t, _)) in bad.iter().zip(&frames[7..10]) {
        let r = track(&mut tracker, img, *t);
        match r.pose {
            Ok(p) => panic!("a {name} frame got a pose: {:?}", p.pose),
            Err(why) => {
                eprintln!("{name}: {why}");
                assert!(!why.is_empty(), "a {name} frame's reason is empty");
            }
        }
    }
    // the component back in view: posed on its first frame, and on the next
    for (t, img) in &frames[10..12] {
        let r = track(&mut tracker, img, *t);
        assert!(r.pose.is_ok(), "at {t} s, back in view: {:?}", r.pose.err());
    }
}
