//! Detection speed (issue 4), one thread, release:
//! - `preprocess_and_detect`: pre-processing with the fast denoiser (Gaussian +
//!   Multi-Scale Retinex) and the detection stage ([`Detector::blobs`]: background,
//!   threshold, regions, rejection, sub-pixel centroids) of one frame, the budget
//!   of ≤ 2 ms per 240² frame and ≤ 8 ms per 480²;
//! - `detect_*_preset`: the whole of [`Detector::detect`], the identification and
//!   its footprint fits included (no budget of its own; the 8 fps link leaves
//!   125 ms a frame);
//! - `stage_split`: the detector's own timings of its stages, printed once.
//!
//! `cargo bench --bench detect`

use divan::Bencher;
use kneebench::detect::{DetectConfig, Detector, GrayImage};
use kneebench::geometry::Pose;
use kneebench::profile::Profile;
use kneebench::protocol::frame::FORCE_ROWS;
use kneebench::sim::Preset;
use kneebench::sim::render::Renderer;
use kneebench::vision::{PreprocessConfig, Preprocessed, Preprocessor};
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
fn preprocess_and_detect(bencher: Bencher, res: u32) {
    let (mut det, images) = frames(res, Preset::Bench);
    // the pre-processing's own image type: the same frame's image rows
    let rows: Vec<kneebench::vision::GrayImage> = images
        .iter()
        .map(|im| kneebench::vision::GrayImage {
            width: im.width,
            height: im.height - FORCE_ROWS,
            origin_row: FORCE_ROWS,
            data: im.data[FORCE_ROWS * im.width..].to_vec(),
            row_valid: im.row_valid[FORCE_ROWS..].to_vec(),
        })
        .collect();
    let mut pre = Preprocessor::new(PreprocessConfig::default()).unwrap();
    let mut out = Preprocessed::default();
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % images.len();
        pre.run(divan::black_box(&rows[k]), None, &mut out).unwrap();
        det.blobs(divan::black_box(&images[k])).unwrap().len()
    });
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
