//! The tracker's speed, one thread, release: `cargo bench --bench track`.
//!
//! - `track_*`: one frame tracked from the previous frame's pose (what a frame
//!   costs while the track holds: the outline fit, the pitch sharpened, the full
//!   edge fit, the identity check and the photometric refinement), on simulated
//!   kinetic frames of each preset;
//! - `acquire_*`: the global search of a frame alone (what the first frame of a
//!   track, or a frame after the track is lost, costs).
//!
//! The machine may be shared: compare the cases within one run.

use divan::{Bencher, black_box};
use kneebench::profile::Profile;
use kneebench::protocol::{FrameView, PacketType, StreamParser};
use kneebench::sim::platform::{Fit, Plan};
use kneebench::sim::{Emitted, Preset, SimConfig, Simulator};
use kneebench::track::{FrameInput, TrackConfig, Tracker};
use kneebench::vision::GrayImage;

fn main() {
    divan::main();
}

/// Twelve consecutive frames of the ill-fitted kinetic plan, with their times (s).
fn frames(res: u32, preset: Preset) -> (Tracker, Vec<(f64, GrayImage)>) {
    let profile = Profile::reference();
    let camera = profile.camera(res, res).expect("reference camera");
    let config = SimConfig {
        preset,
        resolution: res,
        fps: if res >= 480 { 3.0 } else { 8.0 },
        plan: Plan::Kinetic(Fit::Bad),
        frames_per_setting: 2,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&profile, &config).expect("simulator");
    let mut parser = StreamParser::new();
    let mut out = Vec::new();
    let mut images = Vec::new();
    while !sim.finished() && images.len() < 16 {
        sim.step(&mut out);
        for e in out.drain(..) {
            if let Emitted::Receiver(bytes) = e {
                parser.feed(&bytes, |raw| {
                    if raw.packet_type == PacketType::Frame {
                        if let Ok(view) = FrameView::parse(raw.payload) {
                            if let Ok(img) = GrayImage::from_frame(&view) {
                                images.push((view.header.device_time_us as f64 * 1e-6, img));
                            }
                        }
                    }
                });
            }
        }
    }
    // the flexion under way, past the hold at 0°
    images.drain(..4);
    let tracker = Tracker::new(&profile, &camera, TrackConfig::default()).expect("tracker");
    (tracker, images)
}

fn track(bencher: Bencher, res: u32, preset: Preset) {
    let (mut tracker, images) = frames(res, preset);
    // the tracker as it stands before each frame (the frames before it tracked)
    let mut before = Vec::new();
    for (t, img) in &images {
        before.push(tracker.clone());
        let _ = tracker.track(&FrameInput {
            image: img,
            time_s: *t,
            prior: None,
        });
    }
    let mut k = 0usize;
    bencher
        .with_inputs(|| {
            // frame 0 has no track to follow
            k = k % (images.len() - 1) + 1;
            (before[k].clone(), k)
        })
        .bench_local_values(|(mut tracker, k)| {
            let (t, img) = &images[k];
            black_box(
                tracker
                    .track(&FrameInput {
                        image: img,
                        time_s: *t,
                        prior: None,
                    })
                    .expect("runs"),
            )
        });
}

fn acquire(bencher: Bencher, res: u32, preset: Preset) {
    let (mut tracker, images) = frames(res, preset);
    let mut k = 0usize;
    bencher.bench_local(|| {
        let (t, img) = &images[k % images.len()];
        k += 1;
        tracker.reset();
        black_box(
            tracker
                .track(&FrameInput {
                    image: img,
                    time_s: *t,
                    prior: None,
                })
                .expect("runs"),
        );
    });
}

#[divan::bench(args = [240, 480])]
fn track_clean(bencher: Bencher, res: u32) {
    track(bencher, res, Preset::Clean);
}

#[divan::bench(args = [240, 480])]
fn track_bench(bencher: Bencher, res: u32) {
    track(bencher, res, Preset::Bench);
}

#[divan::bench(args = [240, 480])]
fn track_harsh(bencher: Bencher, res: u32) {
    track(bencher, res, Preset::Harsh);
}

#[divan::bench(args = [240, 480], sample_count = 20)]
fn acquire_bench(bencher: Bencher, res: u32) {
    acquire(bencher, res, Preset::Bench);
}

#[divan::bench(args = [240, 480], sample_count = 20)]
fn acquire_harsh(bencher: Bencher, res: u32) {
    acquire(bencher, res, Preset::Harsh);
}
