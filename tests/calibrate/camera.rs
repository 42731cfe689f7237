//! Camera calibration (issue 9) against chessboard views rendered through known cameras
//! (`sim::chessboard`): the corner detector against the true corners, the recovered
//! intrinsics against the camera that rendered them (acceptance: fx, fy within 0.5 %,
//! cx, cy within 0.5 px, RMS reprojection ≤ 0.1 px on clean renders, both lens models),
//! and the command end to end (PNG directory and capture, warnings, errors, the profile
//! written and read back, provenance, the chart).
#![allow(clippy::float_cmp)] // counts stored as floats in the provenance compare exactly

use std::path::Path;
use std::process::Command;

use kneebench::calibrate::bundle::Solution;
use kneebench::calibrate::corners::detect;
use kneebench::calibrate::{Board, BoardPose, calibrate_camera};
use kneebench::camera::Camera;
use kneebench::profile::{CameraModel, Profile};
use kneebench::sim::chessboard::{
    ChessboardLook, ChessboardRenderer, survey_views, test_camera, true_corners,
};
use kneebench::vision::GrayImage;

struct Run {
    truth: Camera,
    solution: Solution,
    /// RMS and largest distance of detected to true corners, px
    corner_rms: f64,
    corner_max: f64,
    /// largest angle of a corner from the optical axis, degrees
    widest_deg: f64,
    /// RMS distance of detected to true corners more than 50° off axis, and their count
    edge_rms: f64,
    edge_count: usize,
}

fn grey(pixels: &[u8], res: u32) -> GrayImage {
    GrayImage::from_gray8(res as usize, res as usize, pixels).expect("a whole image")
}

fn run(kb: bool, res: u32, board: &Board, n_views: usize, look: &ChessboardLook) -> Run {
    let cam = test_camera(kb, res);
    let poses = survey_views(&cam, board, n_views, 7);
    assert_eq!(poses.len(), n_views);
    let r = ChessboardRenderer::new(&cam, 5);
    let mut views = Vec::new();
    let mut errs = Vec::new();
    let mut edge = Vec::new();
    let mut widest: f64 = 0.0;
    for (k, pose) in poses.iter().enumerate() {
        let img = r.render(
            board,
            pose,
            &ChessboardLook {
                seed: k as u64,
                ..*look
            },
        );
        let found = detect(&grey(&img, res), board, &format!("view {k}")).unwrap();
        let truth = true_corners(&cam, board, pose);
        // the labelling may be the board turned by 180° (same intrinsics): match each
        // detected corner to its nearest true one, which must be a different one each
        let mut used = vec![false; truth.len()];
        for f in &found {
            let (d, j) = truth
                .iter()
                .enumerate()
                .map(|(j, t)| ((t.unwrap() - f).norm(), j))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap();
            assert!(!used[j], "view {k}: two corners matched one");
            used[j] = true;
            errs.push(d);
            let pc = pose.apply(&board.corners()[j]);
            if (pc.xy().norm() / pc.z).atan().to_degrees() > 50.0 {
                edge.push(d);
            }
        }
        for p in board.corners() {
            let pc = pose.apply(&p);
            widest = widest.max((pc.xy().norm() / pc.z).atan().to_degrees());
        }
        views.push(found);
    }
    let model = if kb {
        CameraModel::KannalaBrandt
    } else {
        CameraModel::BrownConrady
    };
    let solution = calibrate_camera(model, res, res, board, &views).unwrap();
    Run {
        truth: cam,
        solution,
        corner_rms: (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt(),
        corner_max: errs.iter().copied().fold(0.0, f64::max),
        widest_deg: widest,
        edge_rms: (edge.iter().map(|e| e * e).sum::<f64>() / edge.len().max(1) as f64).sqrt(),
        edge_count: edge.len(),
    }
}

fn check_acceptance(name: &str, r: &Run) {
    let (t, c) = (&r.truth, &r.solution.camera);
    let fx = 100.0 * (c.fx / t.fx - 1.0);
    let fy = 100.0 * (c.fy / t.fy - 1.0);
    let (dcx, dcy) = (c.cx - t.cx, c.cy - t.cy);
    eprintln!(
        "{name}: fx {fx:+.3} %, fy {fy:+.3} %, cx {dcx:+.3} px, cy {dcy:+.3} px, RMS {:.4} px, corners vs truth RMS {:.4} max {:.4} px, widest corner {:.1}°, sd {:?}",
        r.solution.rms_px, r.corner_rms, r.corner_max, r.widest_deg, r.solution.std_dev
    );
    assert!(
        fx.abs() < 0.5 && fy.abs() < 0.5,
        "{name}: fx {fx} %, fy {fy} %"
    );
    assert!(
        dcx.abs() < 0.5 && dcy.abs() < 0.5,
        "{name}: cx {dcx}, cy {dcy}"
    );
    assert!(
        r.solution.rms_px <= 0.1,
        "{name}: rms {}",
        r.solution.rms_px
    );
    assert!(r.corner_rms < 0.1, "{name}: corners {}", r.corner_rms);
    assert_eq!(r.solution.view_rms_px.len(), r.solution.poses.len());
    // the reported uncertainty is of the size of the errors actually made
    for (name, sd) in r.solution.std_dev.iter().take(4) {
        assert!(*sd > 0.0 && *sd < 0.5, "{name}: sd {sd}");
    }
}

#[test]
fn kannala_brandt_recovered_from_clean_renders_out_to_the_fisheye_edge() {
    let board = Board::parse("7x5", 5.0).unwrap();
    let r = run(true, 240, &board, 10, &ChessboardLook::clean());
    check_acceptance("kannala-brandt 240² clean", &r);
    eprintln!(
        "  {} corners beyond 50° off axis: RMS {:.4} px",
        r.edge_count, r.edge_rms
    );
    assert!(
        r.widest_deg > 60.0,
        "views reach only {:.1}° off axis",
        r.widest_deg
    );
    assert!(
        r.edge_count >= 20 && r.edge_rms < 0.1,
        "{} {}",
        r.edge_count,
        r.edge_rms
    );
    // the worst corners are where a tilted board's squares shrink to 6-8 px, not at the
    // edge of the field
    assert!(r.corner_max < 0.3, "worst corner {}", r.corner_max);
}

#[test]
fn brown_conrady_recovered_from_clean_renders() {
    let board = Board::parse("7x5", 5.0).unwrap();
    let r = run(false, 240, &board, 10, &ChessboardLook::clean());
    check_acceptance("brown-conrady 240² clean", &r);
    let c = &r.solution.camera;
    let kneebench::camera::Distortion::BrownConrady { k1, .. } = c.distortion else {
        panic!("{c:?}")
    };
    assert!((k1 + 0.28).abs() < 0.02, "k1 {k1}");
}

#[test]
fn bench_like_views_blurred_noisy_vignetted_still_calibrate() {
    let board = Board::parse("7x5", 5.0).unwrap();
    for kb in [true, false] {
        let r = run(kb, 240, &board, 10, &ChessboardLook::bench());
        let (t, c) = (&r.truth, &r.solution.camera);
        eprintln!(
            "bench look, kannala-brandt {kb}: fx {:+.3} %, fy {:+.3} %, cx {:+.3}, cy {:+.3} px, RMS {:.4} px, corners RMS {:.4} px",
            100.0 * (c.fx / t.fx - 1.0),
            100.0 * (c.fy / t.fy - 1.0),
            c.cx - t.cx,
            c.cy - t.cy,
            r.solution.rms_px,
            r.corner_rms
        );
        assert!((c.fx / t.fx - 1.0).abs() < 0.01 && (c.fy / t.fy - 1.0).abs() < 0.01);
        assert!((c.cx - t.cx).abs() < 1.0 && (c.cy - t.cy).abs() < 1.0);
        assert!(r.solution.rms_px < 0.3, "{}", r.solution.rms_px);
    }
}

#[test]
fn a_cut_board_or_an_empty_view_is_no_board_and_names_the_view() {
    let cam = test_camera(true, 240);
    let board = Board::parse("7x5", 5.0).unwrap();
    let r = ChessboardRenderer::new(&cam, 2);
    let pose = survey_views(&cam, &board, 1, 3)[0];
    // slide the board until about a third of its corners leave the image: part of the
    // grid is found, not all
    let inside = |p: &BoardPose| {
        true_corners(&cam, &board, p)
            .iter()
            .filter(|c| c.is_some_and(|c| c.x > 2.0 && c.y > 2.0 && c.x < 237.0 && c.y < 237.0))
            .count()
    };
    let mut cut = pose;
    for k in 1..200 {
        cut = BoardPose {
            translation: pose.translation + pose.rotation.column(0).into_owned() * f64::from(k),
            ..pose
        };
        if inside(&cut) < 24 {
            break;
        }
    }
    assert!((15..24).contains(&inside(&cut)), "{}", inside(&cut));
    let img = r.render(&board, &cut, &ChessboardLook::clean());
    let e = detect(&grey(&img, 240), &board, "cut.png")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cut.png") && e.contains("no 7x5 chessboard found"),
        "{e}"
    );
    let blank = vec![128u8; 240 * 240];
    let e = detect(&grey(&blank, 240), &board, "blank.png")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("blank.png") && e.contains("(0 corners identified)"),
        "{e}"
    );
    // the wrong board size is not taken for the right one
    let img = r.render(&board, &pose, &ChessboardLook::clean());
    let other = Board::parse("6x5", 5.0).unwrap();
    assert!(detect(&grey(&img, 240), &other, "v").is_err());
    assert!(detect(&grey(&img, 240), &board, "v").is_ok());
    // a transposed board description finds the same corners
    let tr = Board::parse("5x7", 5.0).unwrap();
    assert_eq!(detect(&grey(&img, 240), &tr, "v").unwrap().len(), 35);
}

#[test]
fn board_text_errors_quote_the_value() {
    for bad in ["9y6", "9x", "1x6", "9x600", ""] {
        let e = Board::parse(bad, 5.0).unwrap_err().to_string();
        assert!(e.contains(&format!("{bad:?}")) && !e.contains('\n'), "{e}");
        assert_eq!(e, e.to_lowercase(), "{e}");
    }
    let e = Board::parse("9x6", -1.0).unwrap_err().to_string();
    assert!(e.contains("'-1'"), "{e}");
}

fn kneebench(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kneebench"))
        .args(args)
        .env_remove("KNEEBENCH_PROFILE")
        .output()
        .unwrap()
}

/// `kneebench calibrate camera` on `source` (`--images DIR` or `--capture FILE`): a
/// chessboard of `board` inner corners and 5 mm squares, the lens `model`, then
/// `rest`.
fn calibrate_command(
    source: (&str, &Path),
    board: &str,
    model: &str,
    rest: &[&str],
) -> std::process::Output {
    let file = source.1.to_str().unwrap();
    let mut args = vec![
        "calibrate",
        "camera",
        source.0,
        file,
        "--board",
        board,
        "--square-mm",
        "5",
        "--model",
        model,
    ];
    args.extend_from_slice(rest);
    kneebench(&args)
}

fn write_png(path: &Path, pixels: Vec<u8>, res: u32) {
    image::GrayImage::from_raw(res, res, pixels)
        .unwrap()
        .save(path)
        .unwrap();
}

#[test]
fn the_command_calibrates_a_png_directory_skips_bad_views_and_writes_a_profile_that_loads() {
    let dir = tempfile::tempdir().unwrap();
    let views = dir.path().join("views");
    std::fs::create_dir(&views).unwrap();
    let cam = test_camera(false, 240);
    let board = Board::parse("7x5", 5.0).unwrap();
    let poses = survey_views(&cam, &board, 8, 11);
    let r = ChessboardRenderer::new(&cam, 5);
    for (k, p) in poses.iter().enumerate() {
        write_png(
            &views.join(format!("v{k}.png")),
            r.render(&board, p, &ChessboardLook::clean()),
            240,
        );
    }
    write_png(&views.join("zz-blank.png"), vec![90; 240 * 240], 240);
    // a view taken badly (defocused, noisy): usable, but to be flagged for a retake
    let bad_pose = survey_views(&cam, &board, 9, 11)[8];
    let shaky = ChessboardLook {
        blur_px: 1.3,
        noise: 14.0,
        ..ChessboardLook::clean()
    };
    write_png(
        &views.join("v8-shaky.png"),
        r.render(&board, &bad_pose, &shaky),
        240,
    );
    let out = dir.path().join("spacer.toml");
    let o = calibrate_command(
        ("--images", &views),
        "7x5",
        "brown-conrady",
        &["--out", out.to_str().unwrap()],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let flagged: Vec<&str> = stdout
        .lines()
        .filter(|l| l.contains("more than 3x the median"))
        .collect();
    assert!(
        flagged.len() == 1 && flagged[0].contains("v8-shaky.png"),
        "{stdout}"
    );
    assert!(
        stderr.contains("zz-blank.png: no 7x5 chessboard found") && stderr.contains("skipped"),
        "{stderr}"
    );
    let p = Profile::load(&out).unwrap();
    let c = p.camera(240, 240).unwrap();
    assert!(
        (c.fx / cam.fx - 1.0).abs() < 0.005 && (c.cx - cam.cx).abs() < 0.5,
        "{c:?}"
    );
    // the other sections are the reference's, the 480² calibration kept
    let reference = Profile::reference();
    assert_eq!(p.force, reference.force);
    assert_eq!(p.camera(480, 480), reference.camera(480, 480));
    let prov = p
        .provenance
        .iter()
        .find(|e| e.section == "camera 240x240")
        .unwrap();
    assert_eq!(prov.input.len(), 9);
    assert!(prov.input.iter().all(|i| i.bytes > 0 && i.crc32.len() == 8));
    assert!(prov.residuals["rms-px"] <= 0.1 && prov.residuals["views-skipped"] == 1.0);
    assert!(prov.command.contains("--model brown-conrady"));
    assert!(prov.made_utc.ends_with('Z') && prov.made_utc.len() == 20);
    let chart = image::open(dir.path().join("spacer-views.png")).unwrap();
    assert_eq!((chart.width(), chart.height()), (900, 450));
    // calibrating again replaces the camera's provenance instead of adding one
    let o = calibrate_command(
        ("--images", &views),
        "7x5",
        "brown-conrady",
        &[
            "--profile",
            out.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success());
    assert_eq!(Profile::load(&out).unwrap().provenance.len(), 1);
    // bad input: one lowercase line quoting the value, exit 1
    let o = calibrate_command(
        ("--images", &views),
        "9y6",
        "kannala-brandt",
        &["--out", out.to_str().unwrap()],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("\"9y6\"") && stderr.trim().lines().count() == 1,
        "{stderr}"
    );
    // too few views: an error, after the warnings
    let few = dir.path().join("few");
    std::fs::create_dir(&few).unwrap();
    std::fs::copy(views.join("v0.png"), few.join("a.png")).unwrap();
    std::fs::copy(views.join("zz-blank.png"), few.join("b.png")).unwrap();
    let o = calibrate_command(
        ("--images", &few),
        "7x5",
        "kannala-brandt",
        &["--out", out.to_str().unwrap()],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("1 usable views, at least 3 needed"),
        "{stderr}"
    );
}

#[test]
fn the_command_calibrates_from_a_captures_frames() {
    use kneebench::protocol::force::{ForceBlock, ForceSample};
    use kneebench::protocol::frame::{FORCE_ROWS, FrameHeader, bitmap_with_lost, encode};
    use kneebench::protocol::rgb565::pack_rgb8;
    let dir = tempfile::tempdir().unwrap();
    let cam = test_camera(true, 240);
    let board = Board::parse("7x5", 5.0).unwrap();
    let poses = survey_views(&cam, &board, 7, 5);
    let r = ChessboardRenderer::new(&cam, 5);
    let mut capture = Vec::new();
    for (k, p) in poses.iter().enumerate() {
        let grey = r.render(&board, p, &ChessboardLook::clean());
        let mut pixels: Vec<u8> = grey.iter().flat_map(|&g| pack_rgb8(g, g, g)).collect();
        let sample = ForceSample {
            sample_seq: k as u16,
            codes: [0; 6],
        };
        ForceBlock::encode_into(&[sample], &mut pixels[..FORCE_ROWS * 480]);
        let header = FrameHeader {
            frame_seq: k as u32,
            device_time_us: 1000 * k as u64,
            width: 240,
            height: 240,
            pixel_format: 1,
            rssi_dbm: -50,
            radio_expected: 10,
            radio_received: 10,
        };
        encode(&header, &bitmap_with_lost(240, []), &pixels, &mut capture).unwrap();
    }
    let cap = dir.path().join("board.kcap");
    std::fs::write(&cap, &capture).unwrap();
    let out = dir.path().join("p.toml");
    let o = calibrate_command(
        ("--capture", &cap),
        "7x5",
        "kannala-brandt",
        &["--out", out.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p = Profile::load(&out).unwrap();
    let c = p.camera(240, 240).unwrap();
    assert!(
        (c.fx / cam.fx - 1.0).abs() < 0.005 && (c.cy - cam.cy).abs() < 0.5,
        "{c:?}"
    );
    let prov = &p.provenance[0];
    assert_eq!(prov.input[0].bytes, capture.len() as u64);
    assert_eq!(prov.residuals["views"], 7.0);
}

/// At 480² with a bigger board and more views, both models.
#[test]
fn larger_run_at_480() {
    let board = Board::parse("9x6", 4.0).unwrap();
    for kb in [true, false] {
        let r = run(kb, 480, &board, 16, &ChessboardLook::clean());
        check_acceptance(
            if kb {
                "kannala-brandt 480² clean"
            } else {
                "brown-conrady 480² clean"
            },
            &r,
        );
    }
}

#[test]
fn noise_images_and_degenerate_view_sets_give_errors_not_panics() {
    use rand::{Rng, SeedableRng};
    let board = Board::parse("7x5", 5.0).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    for res in [16u32, 40, 240] {
        let noise: Vec<u8> = (0..res * res).map(|_| rng.random()).collect();
        assert!(detect(&grey(&noise, res), &board, "noise.png").is_err());
    }
    // force rows beyond the image, a wrong pixel count
    let img = vec![0u8; 240 * 240];
    let tall = GrayImage {
        origin_row: 500,
        ..grey(&img, 240)
    };
    assert!(detect(&tall, &board, "x").is_err());
    assert!(
        detect(
            &GrayImage {
                width: 241,
                ..grey(&img, 240)
            },
            &board,
            "x"
        )
        .is_err()
    );
    // the same view three times: no perspective to calibrate from
    let cam = test_camera(true, 240);
    let pose = survey_views(&cam, &board, 1, 3)[0];
    let corners: Vec<_> = true_corners(&cam, &board, &pose)
        .into_iter()
        .map(Option::unwrap)
        .collect();
    let same = vec![corners.clone(), corners.clone(), corners];
    let _ = calibrate_camera(CameraModel::KannalaBrandt, 240, 240, &board, &same);
    let _ = calibrate_camera(CameraModel::BrownConrady, 240, 240, &board, &same);
    assert!(calibrate_camera(CameraModel::BrownConrady, 240, 240, &board, &same[..2]).is_err());
}

#[test]
fn the_views_command_renders_what_the_camera_command_calibrates() {
    let dir = tempfile::tempdir().unwrap();
    let views = dir.path().join("views");
    let o = kneebench(&[
        "calibrate",
        "views",
        "--out",
        views.to_str().unwrap(),
        "--views",
        "6",
        "--bench-look",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_dir(&views).unwrap().count(), 7); // six PNGs and camera.txt
    let truth = test_camera(true, 240);
    assert!(
        std::fs::read_to_string(views.join("camera.txt"))
            .unwrap()
            .contains(&format!("fx: {}", truth.fx))
    );
    let out = dir.path().join("p.toml");
    let o = calibrate_command(
        ("--images", &views),
        "7x5",
        "kannala-brandt",
        &["--out", out.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c = Profile::load(&out).unwrap().camera(240, 240).unwrap();
    assert!(
        (c.fx / truth.fx - 1.0).abs() < 0.01 && (c.cx - truth.cx).abs() < 1.0,
        "{c:?}"
    );
    let o = kneebench(&[
        "calibrate",
        "views",
        "--out",
        views.to_str().unwrap(),
        "--resolution",
        "300",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("'300'"), "{stderr}");
}
