//! BM3D: denoising quality on synthetic noisy frames (deterministic seeds), and the
//! file interface the Python cross-check (`tests/scripts/bm3d_crosscheck.py`) drives.

use kneebench::vision::GrayImage;
use kneebench::vision::denoise::{Bm3dParams, bm3d};
use kneebench::vision::image::psnr;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn noisy(clean: &GrayImage, sigma: f32, seed: u64) -> Vec<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = Normal::new(0.0f32, sigma).expect("valid sigma");
    clean.data.iter().map(|v| v + n.sample(&mut rng)).collect()
}

#[test]
fn both_stages_improve_psnr_and_wiener_beats_basic() {
    let clean = GrayImage::test_scene(96, 96);
    let sigma = 10.0 / 255.0;
    let z = noisy(&clean, sigma, 11);
    let p = Bm3dParams {
        sigma,
        ..Bm3dParams::default()
    };
    let basic = bm3d(
        &z,
        96,
        96,
        &Bm3dParams {
            wiener: false,
            ..p.clone()
        },
    )
    .expect("runs");
    let full = bm3d(&z, 96, 96, &p).expect("runs");
    let (pn, pb, pf) = (
        psnr(&clean.data, &z),
        psnr(&clean.data, &basic),
        psnr(&clean.data, &full),
    );
    eprintln!("noisy {pn:.2} dB, basic {pb:.2} dB, final {pf:.2} dB");
    assert!(pb > pn + 6.0, "stage 1 gains only {:.2} dB", pb - pn);
    assert!(pf > pb + 0.1, "stage 2 adds only {:.2} dB", pf - pb);
}

#[test]
fn non_square_and_edge_sizes_are_covered() {
    // every pixel lies in some reference block's group: no pixel keeps its noise
    let clean = GrayImage::test_scene(37, 29);
    let z = noisy(&clean, 0.05, 3);
    let out = bm3d(
        &z,
        37,
        29,
        &Bm3dParams {
            sigma: 0.05,
            ..Bm3dParams::default()
        },
    )
    .expect("runs");
    assert_eq!(out.len(), z.len());
    assert!(out.iter().all(|v| v.is_finite()));
    assert!(psnr(&clean.data, &out) > psnr(&clean.data, &z) + 3.0);
}

#[test]
fn bad_input_is_an_error() {
    let p = Bm3dParams::default();
    assert!(bm3d(&[0.0; 10], 5, 2, &p).is_err());
    assert!(bm3d(&[0.0; 100], 10, 11, &p).is_err());
    let err = bm3d(&[0.0; 100], 10, 10, &Bm3dParams { stack_ht: 12, ..p }).unwrap_err();
    assert!(err.to_string().contains("12"), "{err}");
}

/// Driven by `tests/scripts/bm3d_crosscheck.py`: denoises the `*.noisy.f32` files
/// named in `$KNEEBENCH_BM3D_DIR/manifest.json` into `*.rust.f32`.
#[test]
#[ignore = "run by tests/scripts/bm3d_crosscheck.py"]
fn crosscheck_files() {
    let dir =
        std::path::PathBuf::from(std::env::var("KNEEBENCH_BM3D_DIR").expect("KNEEBENCH_BM3D_DIR"));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).expect("manifest"))
            .expect("json");
    for case in manifest.as_array().expect("list") {
        let name = case["name"].as_str().expect("name");
        let w = case["width"].as_u64().expect("width") as usize;
        let h = case["height"].as_u64().expect("height") as usize;
        let sigma = case["sigma"].as_f64().expect("sigma") as f32;
        let bytes = std::fs::read(dir.join(format!("{name}.noisy.f32"))).expect("noisy file");
        let z: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let mut p = Bm3dParams {
            sigma,
            ..Bm3dParams::default()
        };
        // exploration: KNEEBENCH_BM3D_PARAMS="radius,step,stack_ht,stack_wiener"
        if let Ok(s) = std::env::var("KNEEBENCH_BM3D_PARAMS") {
            let v: Vec<f32> = s
                .split(',')
                .map(|x| x.trim().parse().expect("number"))
                .collect();
            let u = |i: usize| v[i] as usize;
            (p.search_radius, p.step, p.stack_ht, p.stack_wiener) = (u(0), u(1), u(2), u(3));
            (p.lambda_3d, p.wiener_mu2) = (v[4], v[5]);
        }
        let t = std::time::Instant::now();
        let c = thread_cpu_ns();
        let out = bm3d(&z, w, h, &p).expect("runs");
        let cpu = (thread_cpu_ns() - c) as f64 / 1e6;
        eprintln!(
            "{name}: {:.1} ms wall, {cpu:.1} ms on-CPU",
            t.elapsed().as_secs_f64() * 1e3
        );
        let bytes: Vec<u8> = out.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(dir.join(format!("{name}.rust.f32")), bytes).expect("write");
    }
}

/// This thread's time on a CPU, ns (Linux schedstat): a fair measure on a shared,
/// overloaded machine, where wall time is not.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}
