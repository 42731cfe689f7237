//! Pre-processing speed (issue 4): one thread, release, `cargo bench --bench vision`.
//!
//! Targets: fast chain (Gaussian denoiser + MSR) ≤ 1 ms per 240² frame and ≤ 4 ms
//! per 480², leaving room for detection inside 2 / 8 ms; BM3D ≤ 125 ms per 240².

use divan::{Bencher, black_box};
use kneebench::vision::blur::{BlurScratch, gaussian_blur};
use kneebench::vision::denoise::{Bm3dParams, bm3d};
use kneebench::vision::{
    Denoiser, GrayImage, MsrParams, Perspective, PreprocessConfig, Preprocessed, Preprocessor,
    Retinex, UndistortMap,
};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn main() {
    divan::main();
}

/// A FRAME-sized image (rows 4..n) with sensor noise σ = 8/255.
fn noisy_scene(n: usize) -> GrayImage {
    let mut img = GrayImage::test_scene(n, n - 4);
    img.origin_row = 4;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let noise = Normal::new(0.0f32, 8.0 / 255.0).expect("valid σ");
    for v in &mut img.data {
        *v += noise.sample(&mut rng);
    }
    img
}

#[divan::bench(args = [240, 480])]
fn fast_chain(bencher: Bencher, n: usize) {
    let img = noisy_scene(n);
    let mut pre = Preprocessor::new(PreprocessConfig::default()).expect("valid config");
    let mut out = Preprocessed::default();
    bencher.bench_local(|| {
        pre.run(black_box(&img), None, &mut out).expect("runs");
        black_box(&out.enhanced);
    });
}

#[divan::bench(args = [240, 480])]
fn retinex_only(bencher: Bencher, n: usize) {
    let img = noisy_scene(n);
    let p = MsrParams::default();
    let mut r = Retinex::default();
    let mut out = GrayImage::default();
    bencher.bench_local(|| r.apply(black_box(&img), &p, &mut out).expect("runs"));
}

#[divan::bench(args = [1.0, 10.6, 56.6, 176.8])]
fn gaussian_240(bencher: Bencher, sigma: f32) {
    let img = noisy_scene(240);
    let mut out = Vec::new();
    let mut s = BlurScratch::default();
    bencher.bench_local(|| {
        gaussian_blur(
            black_box(&img.data),
            img.width,
            img.height,
            sigma,
            &mut out,
            &mut s,
        );
    });
}

#[divan::bench(args = [240, 480])]
fn gaussian_denoiser(bencher: Bencher, n: usize) {
    let img = noisy_scene(n);
    let d = Denoiser::default();
    let mut out = GrayImage::default();
    let mut s = BlurScratch::default();
    bencher.bench_local(|| d.apply(black_box(&img), &mut out, &mut s).expect("runs"));
}

#[divan::bench(args = [240, 480])]
fn undistort_remap(bencher: Bencher, n: usize) {
    let img = noisy_scene(n);
    let profile = kneebench::profile::Profile::reference();
    let cam = profile
        .camera(n as u32, n as u32)
        .expect("reference calibration");
    let map = UndistortMap::new(
        &cam,
        img.width,
        img.height,
        4,
        Perspective::for_camera(&cam, 0.6),
    )
    .expect("valid map");
    let mut out = GrayImage::default();
    bencher.bench_local(|| map.remap(black_box(&img), &mut out).expect("runs"));
}

#[divan::bench(sample_count = 10, sample_size = 1)]
fn bm3d_240(bencher: Bencher) {
    let img = noisy_scene(240);
    let p = Bm3dParams {
        sigma: 10.0 / 255.0,
        ..Bm3dParams::default()
    };
    bencher.bench_local(|| bm3d(black_box(&img.data), img.width, img.height, &p).expect("runs"));
}

#[divan::bench(sample_count = 10, sample_size = 1)]
fn bm3d_240_stage1_only(bencher: Bencher) {
    let img = noisy_scene(240);
    let p = Bm3dParams {
        sigma: 10.0 / 255.0,
        wiener: false,
        ..Bm3dParams::default()
    };
    bencher.bench_local(|| bm3d(black_box(&img.data), img.width, img.height, &p).expect("runs"));
}
