//! The detector's API: bad input gives clear errors, a lost row hides the rows of a
//! marker it runs through (never a biased or wrong point), and the centres are
//! bias-corrected towards the projected control points.

use kneebench::detect::{DetectConfig, Detector, Error, GrayImage};
use kneebench::geometry::Pose;
use kneebench::profile::Profile;
use kneebench::sim::Preset;
use kneebench::sim::render::Renderer;
use kneebench::sim::truth::ground_truth;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn frame(pose: &Pose, preset: Preset) -> kneebench::sim::render::Image {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let mut r = Renderer::new(&profile, &camera, preset.appearance());
    r.render(pose, &mut ChaCha8Rng::seed_from_u64(3))
}

#[test]
fn bad_input_is_refused_with_the_value_quoted() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let cfg = DetectConfig {
        blobs: kneebench::detect::BlobConfig {
            threshold: 1.5,
            ..Default::default()
        },
        ..Default::default()
    };
    let e = Detector::new(&profile, &camera, cfg).unwrap_err();
    assert!(matches!(
        e,
        Error::Config {
            what: "threshold",
            ..
        }
    ));
    assert!(e.to_string().contains("'1.5'"), "{e}");

    assert!(matches!(
        GrayImage::new(10, 10, vec![0.0; 99], vec![true; 10]),
        Err(Error::Buffer {
            len: 99,
            need: 100,
            ..
        })
    ));
    assert!(matches!(
        GrayImage::from_rgb565(10, 10, &[0; 10], &[]),
        Err(Error::Buffer { .. })
    ));
    let mut det = Detector::new(&profile, &camera, DetectConfig::default()).unwrap();
    let small = GrayImage::new(10, 10, vec![0.5; 100], vec![true; 10]).unwrap();
    let e = det.detect(&small).unwrap_err();
    assert!(e.to_string().contains("10x10"), "{e}");
    let e = det.blobs(&small).unwrap_err();
    assert!(e.to_string().contains("10x10"), "{e}");
    // the force rows are never image
    assert!(!small.row_valid[..4].iter().any(|&v| v));
}

#[test]
fn a_blank_frame_gives_no_points() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let mut det = Detector::new(&profile, &camera, DetectConfig::default()).unwrap();
    let img = GrayImage::new(240, 240, vec![0.3; 240 * 240], vec![true; 240]).unwrap();
    let d = det.detect(&img).unwrap();
    assert!(d.points.is_empty() && d.pose.is_none());
}

#[test]
fn clean_frame_is_identified_and_bias_corrected() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let pose = Pose::from_setting(0.0, 0.0, 0.0, 37.0);
    let img = frame(&pose, Preset::Clean);
    let gray = GrayImage::from_rgb565(240, 240, &img.pixels, &[]).unwrap();
    let mut det = Detector::new(&profile, &camera, DetectConfig::default()).unwrap();
    let d = det.detect(&gray).unwrap();
    let truth = ground_truth(&profile, &camera, &pose);
    assert!(d.points.len() >= 4, "{:?}", d.points);
    for p in &d.points {
        let t = truth.point(p.id).unwrap().pixel.unwrap();
        // the raw blob centroid of the same marker
        let raw = d
            .blobs
            .iter()
            .filter(|b| b.rejected.is_none())
            .map(|b| b.centroid)
            .min_by(|a, b| (a - p.uv).norm().total_cmp(&(b - p.uv).norm()))
            .unwrap();
        let (err, raw_err) = ((p.uv - t).norm(), (raw - t).norm());
        assert!(err < 1.0, "{}: {err}", p.id);
        // the correction moves the centre towards the projected control point
        assert!(
            err <= raw_err + 0.05,
            "{}: corrected {err} raw {raw_err}",
            p.id
        );
        assert!(p.confidence > 0.9 && p.sigma_px > 0.0);
    }
}

/// The detection stage alone gives the blobs the whole detection reports, the
/// markers' among them.
#[test]
fn the_detection_stage_alone_gives_the_detections_blobs() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let pose = Pose::from_setting(30.0, 5.0, -5.0, 37.0);
    let img = frame(&pose, Preset::Bench);
    let gray = GrayImage::from_rgb565(240, 240, &img.pixels, &[]).unwrap();
    let mut det = Detector::new(&profile, &camera, DetectConfig::default()).unwrap();
    let alone = det.blobs(&gray).unwrap();
    let d = det.detect(&gray).unwrap();
    // (a rejected blob's σ is NaN, so compare what the stage measured)
    let key = |b: &kneebench::detect::Blob| (b.pixels, b.bbox, b.rejected, b.centroid, b.area);
    assert_eq!(alone.len(), d.blobs.len());
    assert!(alone.iter().zip(&d.blobs).all(|(a, b)| key(a) == key(b)));
    // the identification starts from these blobs (the footprint fits find
    // oblique markers the threshold missed besides)
    let with_blob = d
        .points
        .iter()
        .filter(|p| {
            alone
                .iter()
                .any(|b| b.rejected.is_none() && (b.centroid - p.uv).norm() < 2.0)
        })
        .count();
    assert!(with_blob >= 4, "{with_blob} of {} points", d.points.len());
}

/// A lost row through a marker hides one of its rows, not the marker: the blob
/// stage joins the rows either side into one blob and keeps it (it once refused
/// it as cut, and a lost row's zeros, smoothed into its neighbours, swallowed
/// markers next to it: in the harsh preset at 240² that left 156 of 245 sweep
/// frames with one blob or none, against 5 with no row lost), and the template
/// fit leaves the lost row out and measures the marker on the rows that arrived.
#[test]
fn a_lost_row_through_a_marker_hides_a_row_not_the_marker() {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let pose = Pose::from_setting(0.0, 0.0, 0.0, 37.0);
    let truth = ground_truth(&profile, &camera, &pose);
    let mut img = frame(&pose, Preset::Clean);
    // the row through the middle of 2L
    let id = truth
        .points
        .iter()
        .find(|p| p.id.pair == 2 && !p.id.right)
        .unwrap();
    let at = id.pixel.unwrap();
    let row = at.y.round() as usize;
    img.pixels[row * 480..(row + 1) * 480].fill(0);
    let gray = GrayImage::from_rgb565(240, 240, &img.pixels, &[row]).unwrap();
    let mut det = Detector::new(&profile, &camera, DetectConfig::default()).unwrap();
    let d = det.detect(&gray).unwrap();
    let blob = d
        .blobs
        .iter()
        .min_by(|a, b| {
            (a.centroid - at)
                .norm()
                .total_cmp(&(b.centroid - at).norm())
        })
        .unwrap();
    assert_eq!(blob.rejected, None, "{blob:?}");
    assert!(
        blob.bbox[1] < row && blob.bbox[3] > row,
        "one blob across row {row}: {:?}",
        blob.bbox
    );
    assert!((blob.centroid - at).norm() < 1.0, "{:?}", blob.centroid);
    let cut = d.points.iter().find(|p| p.id == id.id);
    let cut = cut.unwrap_or_else(|| panic!("{} not measured: {:?}", id.id, d.points));
    let off = (cut.uv - id.pixel.unwrap()).norm();
    assert!(off < 0.2, "{} off by {off:.3} px", id.id);
    for p in &d.points {
        let t = truth.point(p.id).unwrap().pixel.unwrap();
        assert!((p.uv - t).norm() < 1.5, "{}", p.id);
    }
}
