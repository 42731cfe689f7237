//! Detection speed (issue 4): blobs + identification + bias correction for one
//! frame, one thread, release. Targets: ≤ ~1 ms per 240² frame, ≤ 4 ms per 480²
//! (pre-processing takes the rest of the 2 ms / 8 ms budget).
//!
//! `cargo bench --bench detect`

use divan::Bencher;
use kneebench::detect::{DetectConfig, Detector, GrayImage};
use kneebench::geometry::Pose;
use kneebench::profile::Profile;
use kneebench::sim::Preset;
use kneebench::sim::render::Renderer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    divan::main();
}

fn frames(res: u32, preset: Preset) -> (Detector, Vec<GrayImage>) {
    let profile = Profile::reference();
    let camera = profile.camera(res, res).unwrap();
    let mut renderer = Renderer::new(&profile, &camera, preset.appearance());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let images = [
        (0.0, 0.0, 0.0),
        (30.0, 5.0, -5.0),
        (60.0, -10.0, 10.0),
        (90.0, 15.0, 0.0),
    ]
    .iter()
    .map(|&(p, y, t)| {
        let img = renderer.render(&Pose::from_setting(p, y, t, 37.0), &mut rng);
        GrayImage::from_rgb565(res as usize, res as usize, &img.pixels, &[]).unwrap()
    })
    .collect();
    (
        Detector::new(&profile, &camera, DetectConfig::default()).unwrap(),
        images,
    )
}

#[divan::bench(args = [240, 480])]
fn detect_bench_preset(bencher: Bencher, res: u32) {
    let (mut det, images) = frames(res, Preset::Bench);
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % images.len();
        det.detect(divan::black_box(&images[k]))
            .unwrap()
            .points
            .len()
    });
}

#[divan::bench(args = [240, 480])]
fn detect_harsh_preset(bencher: Bencher, res: u32) {
    let (mut det, images) = frames(res, Preset::Harsh);
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % images.len();
        det.detect(divan::black_box(&images[k]))
            .unwrap()
            .points
            .len()
    });
}

/// The stages separately, from the detector's own timings (printed once).
#[divan::bench(args = [240, 480])]
fn stage_split(bencher: Bencher, res: u32) {
    let (mut det, images) = frames(res, Preset::Bench);
    let mut totals = [0.0f64; 3];
    let mut n = 0.0;
    bencher.bench_local(|| {
        for im in &images {
            let d = det.detect(im).unwrap();
            totals[0] += d.timings.blobs.as_secs_f64();
            totals[1] += d.timings.identify.as_secs_f64();
            totals[2] += d.timings.refine.as_secs_f64();
            n += 1.0;
        }
    });
    eprintln!(
        "{res}²: blobs {:.3} ms, identify {:.3} ms, refine {:.3} ms per frame",
        totals[0] / n * 1e3,
        totals[1] / n * 1e3,
        totals[2] / n * 1e3
    );
}
