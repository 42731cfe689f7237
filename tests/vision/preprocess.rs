//! Pre-processing stages: the O(1) Gaussian against a direct convolution, the
//! Multi-Scale Retinex (equations (1)–(4)) against its textbook form, the remap
//! table against exact per-pixel undistortion, lost-row tolerance, and the chain.

use kneebench::camera::{Camera, Distortion};
use kneebench::protocol::frame::{
    FrameHeader, FrameView, HEADER_LEN, PIXEL_FORMAT_RGB565, bitmap_with_lost,
};
use kneebench::protocol::rgb565::pack_rgb8;
use kneebench::vision::blur::{BlurScratch, gaussian_blur, gaussian_blur_direct};
use kneebench::vision::retinex::inv_cbrt;
use kneebench::vision::undistort::undistort_points_to_view;
use kneebench::vision::{
    Denoiser, GrayImage, MsrParams, Perspective, PreprocessConfig, Preprocessed, Preprocessor,
    Retinex, UndistortMap, undistort_points,
};
use nalgebra::Vector3;

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn range(a: &[f32]) -> f32 {
    let (lo, hi) = a
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| {
            (l.min(*v), h.max(*v))
        });
    hi - lo
}

#[test]
fn gaussian_matches_direct_convolution() {
    let img = GrayImage::test_scene(96, 80);
    let span = range(&img.data);
    let mut out = Vec::new();
    let mut s = BlurScratch::default();
    // (σ, tolerance as a fraction of the image's range): the direct kernel below
    // σ = 2, three stacked boxes up to 24, the decimated grid above
    for (sigma, tol) in [
        (0.8, 1e-4),
        (1.5, 1e-4),
        (3.0, 0.01),
        (7.5, 0.01),
        (10.6, 0.01),
        (30.0, 0.01),
        (56.6, 0.01),
    ] {
        gaussian_blur(&img.data, img.width, img.height, sigma, &mut out, &mut s);
        let reference = gaussian_blur_direct(&img.data, img.width, img.height, sigma);
        let err = max_abs_diff(&out, &reference) / span;
        eprintln!("σ = {sigma}: max error {err:.5} of the range");
        assert!(
            err < tol,
            "σ = {sigma}: max error {err} of the range exceeds {tol}"
        );
    }
}

#[test]
fn gaussian_wider_than_the_image_reflects_at_the_edges() {
    // σ = 176.8 px (c = 250) on a 240-px frame, scaled down to 120×100 (σ = 88):
    // the window is wider than the image, so the reflection repeats
    let img = GrayImage::test_scene(120, 100);
    let mut out = Vec::new();
    let mut s = BlurScratch::default();
    let sigma = 88.4;
    gaussian_blur(&img.data, 120, 100, sigma, &mut out, &mut s);
    let reference = gaussian_blur_direct(&img.data, 120, 100, sigma);
    let err = max_abs_diff(&out, &reference) / range(&img.data);
    assert!(err < 0.01, "max error {err} of the range");
    // a constant stays constant (no darkening at the edges from zero padding)
    let flat = vec![0.25f32; 120 * 100];
    gaussian_blur(&flat, 120, 100, sigma, &mut out, &mut s);
    assert!(max_abs_diff(&out, &flat) < 1e-5);
}

#[test]
fn inverse_cube_root_is_accurate() {
    for e in -20..20 {
        let x = 1.7f32.powi(e);
        let y = inv_cbrt(x);
        let exact = f64::from(x).powf(-1.0 / 3.0);
        assert!(
            ((f64::from(y) - exact) / exact).abs() < 1e-6,
            "x = {x}: {y} vs {exact}"
        );
    }
}

/// Equations (1)–(4) written out: `r_k = ln S − ln(F_k ∗ S)`, `R = exp(Σ W_k r_k)`, then
/// min-max normalisation.
fn msr_textbook(img: &GrayImage, p: &MsrParams) -> Vec<f32> {
    let s: Vec<f32> = img.data.iter().map(|v| v + p.offset).collect();
    let mut acc = vec![0.0f64; s.len()];
    let mut blur = Vec::new();
    let mut scratch = BlurScratch::default();
    for (c, w) in p.scales.iter().zip(&p.weights) {
        let sigma = c * img.width as f32 / 240.0 / std::f32::consts::SQRT_2;
        gaussian_blur(&s, img.width, img.height, sigma, &mut blur, &mut scratch);
        for ((a, sv), g) in acc.iter_mut().zip(&s).zip(&blur) {
            *a += f64::from(*w) * (f64::from(*sv).ln() - f64::from(*g).ln());
        }
    }
    let r: Vec<f64> = acc.iter().map(|v| v.exp()).collect();
    let (lo, hi) = r
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(*v), h.max(*v))
        });
    r.iter().map(|v| ((v - lo) / (hi - lo)) as f32).collect()
}

#[test]
fn retinex_matches_equations_1_to_4_and_is_normalised() {
    let img = GrayImage::test_scene(120, 118);
    let p = MsrParams::default();
    let mut out = GrayImage::default();
    Retinex::default().apply(&img, &p, &mut out).expect("valid");
    let (lo, hi) = out
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| {
            (l.min(*v), h.max(*v))
        });
    assert!(
        lo.abs() < 1e-6 && (hi - 1.0).abs() < 1e-6,
        "range {lo}..{hi}"
    );
    let reference = msr_textbook(&img, &p);
    let err = max_abs_diff(&out.data, &reference);
    assert!(
        err < 1e-4,
        "cube-root form differs from the logarithmic form by {err}"
    );
    // unequal weights take the logarithmic path; it must agree with the textbook too
    let p2 = MsrParams {
        weights: vec![0.5, 0.3, 0.2],
        ..MsrParams::default()
    };
    Retinex::default()
        .apply(&img, &p2, &mut out)
        .expect("valid");
    assert!(max_abs_diff(&out.data, &msr_textbook(&img, &p2)) < 1e-4);
}

#[test]
fn retinex_evens_out_illumination() {
    // R = S / surround: the same scene under a 4× dimmer light gives nearly the
    // same output (only the offset ε breaks the invariance), and the vignetting's
    // fall-off is flattened: markers keep their contrast towards the edge
    let bright = GrayImage::test_scene(120, 118);
    let mut dim = bright.clone();
    for v in &mut dim.data {
        *v *= 0.25;
    }
    let p = MsrParams {
        offset: 1e-4,
        ..MsrParams::default()
    };
    let (mut a, mut b) = (GrayImage::default(), GrayImage::default());
    let mut r = Retinex::default();
    r.apply(&bright, &p, &mut a).expect("valid");
    r.apply(&dim, &p, &mut b).expect("valid");
    assert!(max_abs_diff(&a.data, &b.data) < 0.01);
    // a marker disc (scene coordinates 60, 70 at 240 → 30, 35 here) is darker than
    // the surface beside it
    let at = |img: &GrayImage, x: usize, y: usize| img.get(x, y);
    assert!(at(&a, 30, 35) < at(&a, 30, 45) - 0.05);
}

#[test]
fn retinex_rejects_bad_parameters() {
    let img = GrayImage::test_scene(32, 32);
    let mut out = GrayImage::default();
    let bad = MsrParams {
        weights: vec![0.5, 0.5],
        ..MsrParams::default()
    };
    let err = Retinex::default()
        .apply(&img, &bad, &mut out)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("3 scales") && err.contains("2 weights"),
        "{err}"
    );
    let bad = MsrParams {
        scales: vec![15.0, -1.0, 250.0],
        ..MsrParams::default()
    };
    let err = Retinex::default()
        .apply(&img, &bad, &mut out)
        .unwrap_err()
        .to_string();
    assert!(err.contains("-1"), "{err}");
}

fn cameras() -> Vec<Camera> {
    let kb = kneebench::profile::Profile::reference()
        .camera(240, 240)
        .expect("reference 240");
    let bc = Camera {
        distortion: Distortion::BrownConrady {
            k1: -0.28,
            k2: 0.07,
            p1: 0.001,
            p2: -0.0015,
            k3: 0.0,
        },
        ..kb
    };
    vec![kb, bc]
}

/// A smooth pattern on the undistorted normalised plane.
fn pattern(a: f64, b: f64) -> f64 {
    0.5 + 0.25 * (3.0 * a).sin() * (2.0 * b).cos() + 0.1 * a * b
}

#[test]
fn remap_table_matches_exact_undistortion() {
    for cam in cameras() {
        let (w, h, origin) = (240usize, 236usize, 4usize);
        // render the camera image exactly: each pixel shows the pattern at its ray
        let mut img = GrayImage::new(w, h);
        img.origin_row = origin;
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (x as f64, (y + origin) as f64);
                let ab = cam.undistort((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy);
                img.data[y * w + x] = ab.map_or(0.0, |(a, b)| pattern(a, b) as f32);
            }
        }
        let view = Perspective::for_camera(&cam, 0.7);
        let map = UndistortMap::new(&cam, w, h, origin, view).expect("valid");
        let mut out = GrayImage::default();
        map.remap(&img, &mut out).expect("fits");
        let (mut worst, mut inside) = (0.0f64, 0usize);
        for y in 0..h {
            for x in 0..w {
                let (a, b) = (
                    (x as f64 - view.cx) / view.fx,
                    ((y + origin) as f64 - view.cy) / view.fy,
                );
                let (mx, my) = cam.distort(a, b);
                let (su, sv) = (cam.fx * mx + cam.cx, cam.fy * my + cam.cy - origin as f64);
                // well inside the camera image, where the bilinear taps are all valid
                if su > 1.0 && sv > 1.0 && su < (w - 2) as f64 && sv < (h - 2) as f64 {
                    inside += 1;
                    worst = worst.max((f64::from(out.data[y * w + x]) - pattern(a, b)).abs());
                }
            }
        }
        assert!(
            inside > w * h / 3,
            "only {inside} view pixels see the image"
        );
        // bilinear interpolation of a pattern with curvature ≲ 1 per px² at this scale
        assert!(
            worst < 5e-3,
            "{:?}: worst remap error {worst}",
            cam.distortion
        );
    }
}

#[test]
fn points_undistort_exactly() {
    for cam in cameras() {
        let view = Perspective::for_camera(&cam, 1.0);
        let truth: Vec<Vector3<f64>> = (0..25)
            .map(|i| Vector3::new(-12.0 + i as f64, 8.0 - 0.7 * i as f64, 30.0 + i as f64))
            .collect();
        let pixels: Vec<(f64, f64)> = truth
            .iter()
            .map(|p| cam.project(p).expect("in front"))
            .map(|uv| (uv.x, uv.y))
            .collect();
        for ((p, ab), px) in truth
            .iter()
            .zip(undistort_points(&cam, &pixels))
            .zip(undistort_points_to_view(&cam, &view, &pixels))
        {
            let (a, b) = ab.expect("invertible");
            assert!((a - p.x / p.z).abs() < 1e-9 && (b - p.y / p.z).abs() < 1e-9);
            let (u, v) = px.expect("invertible");
            assert!((u - (view.fx * p.x / p.z + view.cx)).abs() < 1e-7);
            assert!((v - (view.fy * p.y / p.z + view.cy)).abs() < 1e-7);
        }
        assert_eq!(undistort_points(&cam, &[(f64::NAN, 3.0)]), vec![None]);
    }
}

/// A FRAME payload of the scene's G channel (grey pixels), rows 0–3 the force block.
fn frame_payload(scene: &GrayImage, lost: &[usize]) -> Vec<u8> {
    let (w, h) = (scene.width, scene.height + 4);
    let header = FrameHeader {
        width: w as u16,
        height: h as u16,
        pixel_format: PIXEL_FORMAT_RGB565,
        ..FrameHeader::default()
    };
    let mut payload = header.to_bytes().to_vec();
    payload.extend(bitmap_with_lost(h, lost.iter().copied()));
    for r in 0..h {
        for x in 0..w {
            let g = if r < 4 || lost.contains(&r) {
                0
            } else {
                (scene.get(x, r - 4) * 255.0).round() as u8
            };
            payload.extend(pack_rgb8(g, g, g));
        }
    }
    assert_eq!(payload.len(), HEADER_LEN + h.div_ceil(8) + 2 * w * h);
    payload
}

#[test]
fn lost_rows_are_flagged_filled_and_do_not_drag_the_retinex() {
    let scene = GrayImage::test_scene(240, 236);
    let whole = frame_payload(&scene, &[]);
    let lost_rows = [60, 61, 62, 150];
    let cut = frame_payload(&scene, &lost_rows);
    let a = GrayImage::from_frame(&FrameView::parse(&whole).expect("valid")).expect("image");
    let b = GrayImage::from_frame(&FrameView::parse(&cut).expect("valid")).expect("image");
    assert_eq!((b.width, b.height, b.origin_row), (240, 236, 4));
    assert_eq!(b.lost_rows(), 4);
    assert!(!b.row_valid[56] && !b.row_valid[58] && !b.row_valid[146] && b.row_valid[55]);
    // filled between the neighbours, not left black
    for x in 0..240 {
        let (above, below) = (b.get(x, 55), b.get(x, 59));
        let v = b.get(x, 57);
        assert!(v >= above.min(below) - 1e-6 && v <= above.max(below) + 1e-6);
    }
    let mut pre = Preprocessor::new(PreprocessConfig::default()).expect("valid");
    let (mut pa, mut pb) = (Preprocessed::default(), Preprocessed::default());
    pre.run(&a, None, &mut pa).expect("runs");
    pre.run(&b, None, &mut pb).expect("runs");
    assert_eq!(pb.enhanced.row_valid, b.row_valid);
    // away from the lost rows the enhanced images agree closely
    let far: Vec<usize> = (0..236)
        .filter(|y| (40..80).contains(y) || (135..165).contains(y))
        .collect();
    let worst = (0..236)
        .filter(|y| !far.contains(y))
        .flat_map(|y| (0..240).map(move |x| (x, y)))
        .map(|(x, y)| (pa.enhanced.get(x, y) - pb.enhanced.get(x, y)).abs())
        .fold(0.0, f32::max);
    assert!(
        worst < 0.02,
        "lost rows changed the enhanced image far away by {worst}"
    );
    // had the zero rows been kept, the surrounds would have darkened: check the fill matters
    let mut zeroed = a.clone();
    for &r in &lost_rows {
        zeroed.data[(r - 4) * 240..(r - 3) * 240].fill(0.0);
    }
    let mut pz = Preprocessed::default();
    pre.run(&zeroed, None, &mut pz).expect("runs");
    let zero_worst = (0..236)
        .filter(|y| !far.contains(y))
        .flat_map(|y| (0..240).map(move |x| (x, y)))
        .map(|(x, y)| (pa.enhanced.get(x, y) - pz.enhanced.get(x, y)).abs())
        .fold(0.0, f32::max);
    assert!(
        zero_worst > worst,
        "filling made no difference ({zero_worst} vs {worst})"
    );
}

#[test]
fn every_row_lost_is_not_a_panic() {
    let scene = GrayImage::test_scene(240, 236);
    let all: Vec<usize> = (0..240).collect();
    let payload = frame_payload(&scene, &all);
    let frame = FrameView::parse(&payload).expect("valid");
    let mut pre = Preprocessor::new(PreprocessConfig::default()).expect("valid");
    let mut out = Preprocessed::default();
    pre.run_frame(&frame, None, &mut out).expect("runs");
    assert!(out.enhanced.data.iter().all(|v| v.is_finite()));
    assert_eq!(out.enhanced.lost_rows(), 236);
}

#[test]
fn chain_reports_stages_and_renders_the_view() {
    let scene = GrayImage::test_scene(240, 236);
    let payload = frame_payload(&scene, &[100]);
    let frame = FrameView::parse(&payload).expect("valid");
    let cam = cameras()[0];
    let config = PreprocessConfig {
        undistorted_view: true,
        view_zoom: 0.6,
        ..PreprocessConfig::default()
    };
    let mut pre = Preprocessor::new(config).expect("valid");
    let mut out = Preprocessed::default();
    pre.run_frame(&frame, Some(&cam), &mut out).expect("runs");
    let view = out.undistorted.as_ref().expect("view rendered");
    assert_eq!((view.width, view.height), (240, 236));
    assert!(out.timings.denoise > std::time::Duration::ZERO);
    assert!(out.timings.retinex > std::time::Duration::ZERO);
    assert!(out.timings.undistort > std::time::Duration::ZERO);
    assert!(out.timings.total() >= out.timings.retinex);
    // the view's centre shows the image centre (principal point maps to itself)
    let (cx, cy) = (cam.cx.round() as usize, cam.cy.round() as usize - 4);
    assert!((view.get(cx, cy) - out.enhanced.get(cx, cy)).abs() < 0.02);
    // without a camera there is no view, not an error
    pre.run_frame(&frame, None, &mut out).expect("runs");
    assert!(out.undistorted.is_none());
}

#[test]
fn denoiser_by_name_and_bad_configuration() {
    assert_eq!(
        Denoiser::from_name("BM3D", 0.03).expect("known").name(),
        "bm3d"
    );
    assert_eq!(
        Denoiser::from_name("gaussian", 0.03).expect("known"),
        Denoiser::default()
    );
    let err = Denoiser::from_name("median", 0.03).unwrap_err().to_string();
    assert!(err.contains("\"median\""), "{err}");
    let bad = PreprocessConfig {
        undistorted_view: true,
        view_zoom: 0.0,
        ..PreprocessConfig::default()
    };
    assert!(
        Preprocessor::new(bad)
            .unwrap_err()
            .to_string()
            .contains("zoom 0")
    );
    assert!(GrayImage::from_data(3, 3, vec![0.0; 8]).is_err());
}
