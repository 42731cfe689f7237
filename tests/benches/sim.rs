//! Simulator speed: render + force block + FRAME encode per frame, on one core.
//!
//! The target (issue 3) is ≥ 100 frames/s at 240², so the 490-setting reference
//! sweep capture is made in seconds. Run: `cargo bench --bench sim`.

use divan::Bencher;
use kneebench::geometry::Pose;
use kneebench::profile::Profile;
use kneebench::protocol::force::{ForceBlock, ForceSample};
use kneebench::protocol::frame::{self, FORCE_ROWS, FrameHeader};
use kneebench::sim::platform::Plan;
use kneebench::sim::render::Renderer;
use kneebench::sim::{Preset, SimConfig, Simulator};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    divan::main();
}

/// Render one frame of the preset at a pose from the grid, put a force block in,
/// and encode the FRAME packet.
fn render_and_encode(bencher: Bencher, preset: Preset, res: u32) {
    let profile = Profile::reference();
    let camera = profile.camera(res, res).unwrap();
    let mut renderer = Renderer::new(&profile, &camera, preset.appearance());
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let grid = profile.sweep_grid();
    let w = res as usize;
    let mut pixels = vec![0u8; w * w * 2];
    let mut out = Vec::with_capacity(frame::payload_len(w, w) + 12);
    let bitmap = frame::bitmap_with_lost(w, []);
    let samples = [ForceSample {
        sample_seq: 1,
        codes: [1, 2, 3, 4, 5, 6],
    }; 4];
    let mut k = 0usize;
    bencher.bench_local(|| {
        let (p, y, t) = grid[k % grid.len()];
        k += 37;
        let pose = Pose::from_setting(p, y, t, 37.0);
        renderer.render_into(&pose, &mut rng, &mut pixels);
        ForceBlock::encode_into(&samples, &mut pixels[..FORCE_ROWS * w * 2]);
        out.clear();
        let header = FrameHeader {
            width: res as u16,
            height: res as u16,
            pixel_format: 1,
            ..FrameHeader::default()
        };
        frame::encode(&header, &bitmap, &pixels, &mut out).unwrap();
        divan::black_box(out.len())
    });
}

#[divan::bench(args = [Preset::Clean, Preset::Bench, Preset::Harsh])]
fn frame_240(bencher: Bencher, preset: Preset) {
    render_and_encode(bencher, preset, 240);
}

#[divan::bench(args = [Preset::Bench])]
fn frame_480(bencher: Bencher, preset: Preset) {
    render_and_encode(bencher, preset, 480);
}

/// The whole simulator per device frame (platform, forces, radio, receiver) at 240².
#[divan::bench]
fn simulator_step_240(bencher: Bencher) {
    let profile = Profile::reference();
    let config = SimConfig {
        plan: Plan::grid(&profile),
        repeat: true,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&profile, &config).unwrap();
    let mut out = Vec::new();
    bencher.bench_local(|| {
        out.clear();
        let frames = sim.stats().device_frames;
        while sim.stats().device_frames == frames {
            sim.step(&mut out);
        }
        divan::black_box(out.len())
    });
}
