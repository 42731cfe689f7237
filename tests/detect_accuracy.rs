//! Acceptance of marker detection and identification (issue 4) on the simulator.
//!
//! Every frame is rendered for a sweep setting with the preset's appearance, loses
//! rows as the preset's radio would, and goes through the detector. Against the
//! simulator's ground truth:
//! - a *false identity* is a reported point whose nearest projected control point is
//!   another one, or which lies more than 3 px (at 240²) from its own;
//! - a frame is *identified correctly* when every marker of every pair shown whole
//!   (and not touched by a lost row) is reported, and no false identity;
//! - the centre error is measured on the reported points of pairs shown whole.
//!
//! The full sweep (490 settings × bench/harsh × 240²/480², plus clean) is
//! `#[ignore]`d: run it in release with
//! `cargo test --release --test detect_accuracy -- --ignored --nocapture`.
//! The normal suite runs a spread subset.

use kneebench::camera::Camera;
use kneebench::detect::{DetectConfig, Detection, Detector, GrayImage, IdentifiedPoint, Rejection};
use kneebench::geometry::Pose;
use kneebench::profile::Profile;
use kneebench::sim::Preset;
use kneebench::sim::render::Renderer;
use kneebench::sim::truth::ground_truth;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Default, Clone)]
struct Tally {
    frames: usize,
    frames_two_pairs: usize,
    frames_correct: usize,
    /// frames with two pairs whole where some points were identified
    frames_with_points: usize,
    required_markers: usize,
    missed_markers: usize,
    false_identities: usize,
    reported: usize,
    sq_err: f64,
    n_err: usize,
    max_err: f64,
    detect_ms: f64,
    failures: Vec<String>,
    /// margins of frames whose best assignment was right / wrong
    margins_right: Vec<f64>,
    margins_wrong: Vec<f64>,
}

impl Tally {
    fn rms(&self) -> f64 {
        (self.sq_err / self.n_err.max(1) as f64).sqrt()
    }
}

/// The harness's seed for the `k`-th setting at `res`.
fn seed_of(k: usize, res: u32) -> u64 {
    0x5eed ^ (k as u64) << 8 ^ u64::from(res)
}

/// A frame of `pose` as the preset's camera and radio give it, from `seed`, and
/// the rows the radio lost.
fn frame(
    renderer: &mut Renderer,
    pose: &Pose,
    seed: u64,
    res: u32,
    p_loss: f64,
) -> (GrayImage, Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut img = renderer.render(pose, &mut rng);
    let w = res as usize;
    let lost: Vec<usize> = (4..w).filter(|_| rng.random::<f64>() < p_loss).collect();
    for &r in &lost {
        img.pixels[r * w * 2..(r + 1) * w * 2].fill(0);
    }
    (
        GrayImage::from_rgb565(w, w, &img.pixels, &lost).unwrap(),
        lost,
    )
}

/// One preset's camera, renderer, detector and radio at one resolution, to take
/// the harness's frames of single sweep settings.
struct Rig {
    profile: Profile,
    camera: Camera,
    res: u32,
    renderer: Renderer,
    detector: Detector,
    p_loss: f64,
}

impl Rig {
    fn new(preset: Preset, res: u32) -> Self {
        let profile = Profile::reference();
        let camera = profile.camera(res, res).unwrap();
        let renderer = Renderer::new(&profile, &camera, preset.appearance());
        let detector = Detector::new(&profile, &camera, DetectConfig::default()).unwrap();
        let radio = preset.radio();
        Self {
            p_loss: radio.loss_probability(radio.rssi_dbm),
            profile,
            camera,
            res,
            renderer,
            detector,
        }
    }

    /// The pose of a sweep `setting` and the seed of the harness's frame of it,
    /// changed by `seed_xor` (`draw << 40` for noise draw `draw`).
    fn setting(&self, setting: (f64, f64, f64), seed_xor: u64) -> (Pose, u64) {
        let k = self
            .profile
            .sweep_grid()
            .iter()
            .position(|&s| s == setting)
            .unwrap();
        let pose = Pose::from_setting(
            setting.0,
            setting.1,
            setting.2,
            self.profile.platform.seated_height_mm,
        );
        (pose, seed_of(k, self.res) ^ seed_xor)
    }

    /// The pose of a sweep `setting` and the harness's frame of it (seed as
    /// [`Rig::setting`]), with its lost rows.
    fn frame(&mut self, setting: (f64, f64, f64), seed_xor: u64) -> (Pose, GrayImage, Vec<usize>) {
        let (pose, seed) = self.setting(setting, seed_xor);
        let (image, lost) = frame(&mut self.renderer, &pose, seed, self.res, self.p_loss);
        (pose, image, lost)
    }

    /// The harness's frame of a sweep `setting` (noise draw 0) detected alone,
    /// the previous frames forgotten, with the setting's pose.
    fn detect_alone(&mut self, setting: (f64, f64, f64)) -> (Pose, Detection) {
        let (pose, image, _) = self.frame(setting, 0);
        self.detector.forget_previous();
        (pose, self.detector.detect(&image).unwrap())
    }

    /// The frame of `setting` (noise draw `seed_xor`, as [`Rig::frame`]) with
    /// exactly the rows `lost` lost on the radio instead of random ones.
    fn frame_losing(
        &mut self,
        setting: (f64, f64, f64),
        seed_xor: u64,
        lost: &[usize],
    ) -> GrayImage {
        let (pose, seed) = self.setting(setting, seed_xor);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut img = self.renderer.render(&pose, &mut rng);
        let w = self.res as usize;
        for &r in lost {
            img.pixels[r * w * 2..(r + 1) * w * 2].fill(0);
        }
        GrayImage::from_rgb565(w, w, &img.pixels, lost).unwrap()
    }

    /// The refined pose of a detection's points as `kneebench replay` solves a
    /// setting's frame: under the bench platform's constraint, started from the
    /// detector's own pose.
    fn solve_on_the_bench(&self, det: &Detection) -> kneebench::pose::PoseSolution {
        let points = kneebench::pipeline::image_points(det);
        let constraint = kneebench::pipeline::bench_prior(&self.profile);
        kneebench::pose::solve(&kneebench::pose::PoseInput {
            points: &points,
            camera: &self.camera,
            profile: &self.profile,
            method: kneebench::pose::Method::Refined,
            prior: det.pose.as_ref(),
            constraint: Some(&constraint),
        })
        .unwrap()
    }

    /// Asserts that every point of `points` lies within `bound` px of its own
    /// control point's projection at `pose`.
    fn assert_near_their_own(&self, pose: &Pose, points: &[IdentifiedPoint], bound: f64) {
        let truth = ground_truth(&self.profile, &self.camera, pose);
        let ids: Vec<String> = points.iter().map(|p| p.id.to_string()).collect();
        for p in points {
            let own = truth.point(p.id).and_then(|q| q.pixel).unwrap();
            assert!(
                (own - p.uv).norm() < bound,
                "{} is {:.2} px from its own control point ({ids:?})",
                p.id,
                (own - p.uv).norm()
            );
        }
    }
}

fn run(profile: &Profile, settings: &[(f64, f64, f64)], preset: Preset, res: u32) -> Tally {
    let camera = profile.camera(res, res).unwrap();
    let mut renderer = Renderer::new(profile, &camera, preset.appearance());
    let mut detector = Detector::new(profile, &camera, DetectConfig::default()).unwrap();
    let radio = preset.radio();
    let p_loss = radio.loss_probability(radio.rssi_dbm);
    let scale = f64::from(res) / 240.0;
    let mut t = Tally::default();
    for (k, &(pitch, yaw, tx)) in settings.iter().enumerate() {
        let pose = Pose::from_setting(pitch, yaw, tx, profile.platform.seated_height_mm);
        let (gray, lost) = frame(&mut renderer, &pose, seed_of(k, res), res, p_loss);
        // each setting on its own: the frame's blobs alone, no previous frame
        detector.forget_previous();
        let det = detector.detect(&gray).unwrap();
        t.detect_ms +=
            (det.timings.blobs + det.timings.identify + det.timings.refine).as_secs_f64() * 1e3;
        let truth = ground_truth(profile, &camera, &pose);
        t.frames += 1;
        if let Some(best) = det.alternatives.first() {
            let right = best.assignment.iter().all(|&(b, id)| {
                truth
                    .point(id)
                    .and_then(|q| q.pixel)
                    .is_some_and(|px| (px - det.blobs[b].centroid).norm() < 4.0 * scale)
            });
            let second = det
                .alternatives
                .get(1)
                .map_or(f64::INFINITY, |a| a.score - best.score);
            if right {
                t.margins_right.push(second);
            } else {
                t.margins_wrong.push(second);
            }
        }
        let mut ok = true;
        let label = format!("{preset} {res} p{pitch} y{yaw} t{tx}");
        for p in &det.points {
            t.reported += 1;
            let own = truth.point(p.id).and_then(|q| q.pixel);
            let nearest = truth
                .points
                .iter()
                .filter_map(|q| q.pixel.map(|px| ((px - p.uv).norm(), q.id)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let err = own.map_or(f64::INFINITY, |o| (o - p.uv).norm());
            if nearest.is_none_or(|n| n.1 != p.id) || err > 3.0 * scale {
                t.false_identities += 1;
                ok = false;
                t.failures
                    .push(format!("{label}: false {} err {err:.2}", p.id));
                continue;
            }
            if truth.shown_whole(p.id.pair) {
                let e = err / scale;
                t.sq_err += e * e;
                t.n_err += 1;
                t.max_err = t.max_err.max(e);
            }
        }
        if truth.pairs_shown_whole.len() >= 2 {
            t.frames_two_pairs += 1;
            if det.points.len() >= 2 {
                t.frames_with_points += 1;
            } else {
                t.failures.push(format!(
                    "{label}: no identification ({} blobs, {} points, pairs whole {:?})",
                    det.blobs.len(),
                    det.points.len(),
                    truth.pairs_shown_whole
                ));
            }
            let cov = renderer.marker_coverage(&pose);
            for c in &cov {
                if !truth.shown_whole(c.id.pair) {
                    continue;
                }
                // a marker a lost row runs through (or right next to) cannot be whole
                let cut = c.pixels.iter().any(|&(_, v, _)| {
                    lost.iter()
                        .any(|&r| (r as i64 - i64::from(v)).abs() <= (2.0 * scale) as i64)
                });
                if cut {
                    continue;
                }
                t.required_markers += 1;
                if !det.points.iter().any(|p| p.id == c.id) {
                    t.missed_markers += 1;
                    ok = false;
                    t.failures.push(format!(
                        "{label}: missed {} (margin {:.1})",
                        c.id, det.margin
                    ));
                }
            }
            if ok {
                t.frames_correct += 1;
            }
        }
    }
    t
}

fn table_row(preset: Preset, res: u32, t: &Tally) -> String {
    format!(
        "| {preset} | {res} | {} | {} | {} | {} | {}/{} | {} | {:.3} | {:.3} | {:.2} |",
        t.frames,
        t.frames_two_pairs,
        t.frames_with_points,
        t.frames_correct,
        t.missed_markers,
        t.required_markers,
        t.false_identities,
        t.rms(),
        t.max_err,
        t.detect_ms / t.frames as f64,
    )
}

const HEADER: &str = "| preset | res | frames | ≥2 pairs whole | with points | all whole-pair markers | missed markers | false identities | centre RMS (px@240) | centre max (px@240) | ms/frame |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |";

/// 20 settings spread over the grid (every 24th, offset so all pitches appear).
fn subset(profile: &Profile) -> Vec<(f64, f64, f64)> {
    profile.sweep_grid().into_iter().step_by(24).collect()
}

#[test]
fn subset_identifies_without_false_identities() {
    let profile = Profile::reference();
    let settings = subset(&profile);
    assert!(settings.len() >= 20);
    println!("{HEADER}");
    let mut results = Vec::new();
    for (preset, res) in [
        (Preset::Clean, 240),
        (Preset::Bench, 240),
        (Preset::Harsh, 240),
    ] {
        let t = run(&profile, &settings, preset, res);
        println!("{}", table_row(preset, res, &t));
        let mut mr = t.margins_right.clone();
        mr.sort_by(f64::total_cmp);
        let mut mw = t.margins_wrong.clone();
        mw.sort_by(f64::total_cmp);
        println!("  best right, margin to next: {mr:.1?}");
        println!("  best wrong, margin to next: {mw:.1?}");
        for f in t.failures.iter().take(10) {
            println!("  {f}");
        }
        results.push((preset, t));
    }
    for (preset, t) in &results {
        // the hard rule: never a wrong identity
        assert_eq!(t.false_identities, 0, "{preset}: {:?}", t.failures);
    }
    // every frame of the subset gets an identification on clean and bench frames
    // (harsh frames lose too many rows for that)
    for (preset, t) in &results[..2] {
        assert_eq!(
            t.frames_with_points, t.frames_two_pairs,
            "{preset}: frames identified"
        );
    }
    // a floor (40 %) under the identification rate on clean frames, so a regression
    // shows (the acceptance target, every whole-pair marker on every preset, is
    // not met yet: see tests/detect_accuracy.md)
    let clean = &results[0].1;
    // the centres against the projected control points, at the acceptance's
    // bounds (0.05 px RMS on clean, 0.15 on bench, at 240²)
    let bench = &results[1].1;
    assert!(
        clean.rms() <= 0.05,
        "clean: centre RMS {:.3} px",
        clean.rms()
    );
    assert!(
        bench.rms() <= 0.15,
        "bench: centre RMS {:.3} px",
        bench.rms()
    );
    // (measured: 65/132 identified on this subset)
    assert!(
        clean.missed_markers * 5 <= clean.required_markers * 3,
        "clean: missed {}/{}",
        clean.missed_markers,
        clean.required_markers
    );
}

/// Half way between two pairs alike (both round at 15°, both square at 75°) the
/// four broad markers form a rectangle that a skewed labelling (L of one pair, R of
/// the next, at a large yaw) also fits: such frames, never on the sweep grid but in
/// every kinetic run, were all refused once.
#[test]
fn frames_half_way_between_pairs_are_identified() {
    let profile = Profile::reference();
    let settings = [
        (15.0, 0.0, 0.0),
        (45.0, 0.0, 0.0),
        (75.0, 0.0, 0.0),
        (15.0, 2.0, 1.0),
    ];
    let t = run(&profile, &settings, Preset::Bench, 240);
    assert_eq!(t.false_identities, 0, "{:?}", t.failures);
    assert_eq!(t.frames_with_points, settings.len(), "{:?}", t.failures);
}

/// A live stream's continuity: a frame whose own blobs leave its identities open
/// is identified from the previous frame's pose, and rightly.
#[test]
fn a_frame_its_blobs_leave_open_is_identified_from_the_previous_one() {
    let mut rig = Rig::new(Preset::Harsh, 240);
    // harsh p70 y−5 t0, the second noise draw of the sweep's frame: alone, its
    // blobs leave the identities open. The frames this test had before are
    // identified alone now: bench p30 y15 t−15 since the blob stage joins a
    // marker across a lost row, harsh p30 y5 t−5 since a blob of irregular
    // spread seeds the coarse poses of a frame of one blob, harsh p20 y0 t−10
    // since two points may stand on their own evidence, harsh p10 y−5 t10 since
    // a faint find of another kind is little evidence.
    let setting = (70.0, -5.0, 0.0);
    let (pose, hard, _) = rig.frame(setting, 1 << 40);
    let detector = &mut rig.detector;
    let alone = detector.detect(&hard).unwrap();
    assert!(
        alone.points.is_empty(),
        "the premise: this frame alone is not identified ({} points)",
        alone.points.len()
    );
    // the frame before it in a stream: the same setting, other noise and losses
    let (_, before, _) = rig.frame(setting, 0xbeef);
    let detector = &mut rig.detector;
    assert!(!detector.detect(&before).unwrap().points.is_empty());
    let det = detector.detect(&hard).unwrap();
    assert!(det.points.len() >= 2, "{} points", det.points.len());
    rig.assert_near_their_own(&pose, &det.points, 1.5);
    // and forgotten, the frame is on its own again
    rig.detector.forget_previous();
    assert!(rig.detector.detect(&hard).unwrap().points.is_empty());
}

/// A footprint cut by lost rows is measured like the smaller footprints of the
/// other kinds at its place. In the harsh stream at 240² (`kneebench accuracy
/// --preset harsh`, frame 2606, p70 y−5 t10) five lost rows crossed the square
/// 4L and four the square 4R; the squares' fits were refused as cut while the
/// rounds at the same places fitted, and the verification from the previous
/// frame's (right) pose read "rounds where the squares must be": pairs 3-4 for
/// 4-5, a pitch 30° off.
#[test]
fn a_square_cut_by_lost_rows_is_still_a_square() {
    let mut rig = Rig::new(Preset::Harsh, 240);
    let setting = (70.0, -5.0, 10.0);
    let (pose, _) = rig.setting(setting, 0);
    let before = rig.frame_losing(setting, 0, &[]);
    let first = rig.detector.detect(&before).unwrap();
    rig.assert_near_their_own(&pose, &first.points, 1.5);
    assert!(
        first.points.iter().any(|p| p.id.to_string() == "4L"),
        "the premise: the frame before identifies the square 4L ({:?})",
        first
            .points
            .iter()
            .map(|p| p.id.to_string())
            .collect::<Vec<_>>()
    );
    // the capture's lost rows round the markers
    let cut = rig.frame_losing(setting, 0, &[82, 85, 87, 90, 104, 105, 116, 117]);
    let det = rig.detector.detect(&cut).unwrap();
    rig.assert_near_their_own(&pose, &det.points, 1.5);
    assert!(
        det.points.iter().any(|p| p.id.to_string() == "4L"),
        "the cut square 4L is identified ({:?})",
        det.points
            .iter()
            .map(|p| p.id.to_string())
            .collect::<Vec<_>>()
    );
}

/// Frames of the harsh stream at 240² whose markers lost rows cut
/// (`captures/harsh-cut-markers-240.kcap.zst`: frames of the stream `kneebench
/// accuracy --preset harsh --resolution 240` records), each run after the frame
/// before it as a live stream runs them. Before the template fit counted a
/// footprint's lost rows as held and took the lost-row rule over the place's
/// window, each was given the pairs one off (a pitch 30° off): 1794 (p50 y10 t5,
/// the round 3R refused for lost rows the square beside it, one row shorter,
/// was allowed), 2606 (p70 y−5 t10, the squares 4L and 4R refused for their
/// area on lost rows, the rounds fitted), 3025 (p80 y10 t−10).
#[test]
fn markers_cut_by_lost_rows_in_a_captured_stream_keep_their_identity() {
    let frames = captured_frames("harsh-cut-markers-240.kcap.zst");
    let seqs: Vec<u32> = frames.iter().map(|f| f.0).collect();
    assert_eq!(seqs, [1794, 2605, 2606, 3024, 3025]);
    let setting_of = |seq: u32| match seq {
        1794 => (50.0, 10.0, 5.0),
        2605 | 2606 => (70.0, -5.0, 10.0),
        _ => (80.0, 10.0, -10.0),
    };
    check_captured_identities(&frames, setting_of, true, &[1794, 2606, 3025], 4.0);
}

/// Frames of the harsh streams at 240², seeds 2 and 3
/// (`captures/harsh-one-pair-off-240.kcap.zst`), each identified alone. Each
/// was given the pairs one off (margins 21–66) while the right kind fitted a
/// broad place better than the chosen one, 2.3–2.5 px away, just out of the
/// fits' reach: the coarse labelling's pose, refined on its own kinds, sat that
/// far off. Now such a fit has the wide costs decide (`Identifier::outfitted`).
#[test]
fn a_kind_fitting_better_just_out_of_reach_is_heard() {
    let frames = captured_frames("harsh-one-pair-off-240.kcap.zst");
    let seqs: Vec<u32> = frames.iter().map(|f| f.0).collect();
    assert_eq!(seqs, [763, 1095, 1974, 380, 654, 759]);
    let setting_of = |seq: u32| match seq {
        763 => (20.0, -10.0, -5.0),
        759 => (20.0, -10.0, 0.0),
        1095 => (30.0, 10.0, -5.0),
        1974 => (50.0, -10.0, -5.0),
        380 => (10.0, 15.0, -10.0),
        _ => (10.0, -15.0, 5.0),
    };
    check_captured_identities(&frames, setting_of, false, &seqs, 4.0);
}

/// Two points of one condyle whose labelling found a third marker it then left
/// out need twice the margin: frame 337 of the harsh stream at 240², seed 2
/// (`captures/harsh-two-rounds-a-pair-off-240.kcap.zst`, p0 y15 t15, 50 rows
/// lost). The triangle 1L was taken for a round at one verification's pose, and
/// with it the rounds 2L and 3L for 3L and 4L, margin 18.7; the triangle's
/// centre was left out, and the two rounds were reported a pair off.
#[test]
fn two_points_beside_a_marker_left_out_need_twice_the_margin() {
    let frames = captured_frames("harsh-two-rounds-a-pair-off-240.kcap.zst");
    let seqs: Vec<u32> = frames.iter().map(|f| f.0).collect();
    assert_eq!(seqs, [337]);
    check_captured_identities(&frames, |_| (0.0, 15.0, 15.0), false, &[], 4.0);
}

/// A pose no knee takes is refused however well its few points verify: frame
/// 52 of the harsh stream at 240², seed 1
/// (`captures/harsh-one-blob-pitch-beyond-a-knee-240.kcap.zst`, p0 y−10 t15, 46
/// rows lost). Its one clean blob, the round 3L, seeded a seated pose with 2L
/// on it at pitch −37°; there the round 2L, cut by six lost rows, fitted as the
/// triangle 1L, and the two rounds were reported as 1L and 2L (margin 27).
/// `PITCH_RANGE_DEG` in `src/detect/verify.rs` bounds the flexion of an
/// identified pose.
#[test]
fn a_pose_beyond_a_knee_is_not_identified() {
    let frames = captured_frames("harsh-one-blob-pitch-beyond-a-knee-240.kcap.zst");
    let seqs: Vec<u32> = frames.iter().map(|f| f.0).collect();
    assert_eq!(seqs, [52]);
    check_captured_identities(&frames, |_| (0.0, -10.0, 15.0), false, &[], 3.0);
}

/// Centres that the pose of the frame's other centres puts elsewhere are not
/// reported: five frames of the harsh stream at 240², seed 1
/// (`captures/harsh-centres-off-their-pose-240.kcap.zst`), each with a centre
/// 3.0–4.7 px off its own control point (the right identity) that the detector
/// reported with σ 0.3–0.6 px. In 119 (p0 y−5 t0, 3R), 750 (p20 y−10 t5, 2R)
/// and 2703 (p70 y−15 t10, 5R) the refit from the footprint at the centres'
/// pose moved it there, 3–4 px from its first fit (`Identifier::recentre`); in
/// 259 (p0 y10 t5, 2R) and 969 (p20 y10 t−10, 2R, between lost rows 78 and 83)
/// the first fit was off, in a frame of four centres that the rigid pose bent
/// to fit (`Identifier::off_the_seated`).
#[test]
fn centres_the_others_put_elsewhere_are_not_reported() {
    let frames = captured_frames("harsh-centres-off-their-pose-240.kcap.zst");
    let seqs: Vec<u32> = frames.iter().map(|f| f.0).collect();
    assert_eq!(seqs, [119, 259, 750, 969, 2703]);
    let setting_of = |seq: u32| match seq {
        119 => (0.0, -5.0, 0.0),
        259 => (0.0, 10.0, 5.0),
        750 => (20.0, -10.0, 5.0),
        969 => (20.0, 10.0, -10.0),
        _ => (70.0, -15.0, 10.0),
    };
    // each keeps three points or more; none lies 3 px or more from its own
    // control point (the sweep's rule for a false identity)
    check_captured_identities(&frames, setting_of, false, &seqs, 3.0);
}

/// The frames of a capture under `captures/`, with their sequence numbers.
fn captured_frames(name: &str) -> Vec<(u32, GrayImage)> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("captures")
        .join(name);
    let mut frames = Vec::new();
    kneebench::capture::CaptureReader::open(&path)
        .unwrap()
        .for_each(|raw| {
            if raw.packet_type != kneebench::protocol::PacketType::Frame {
                return;
            }
            let view = kneebench::protocol::FrameView::parse(raw.payload).unwrap();
            frames.push((view.header.frame_seq, GrayImage::from_frame(&view).unwrap()));
        })
        .unwrap();
    frames
}

/// Detects `frames` (240², reference profile) in order, as a live stream when
/// `stream` (the previous frame's pose kept across consecutive sequence
/// numbers), each alone otherwise; asserts that no point lies `max_off_px` or
/// more from its own control point at the frame's setting, then that each
/// frame of `identified` has three points or more.
fn check_captured_identities(
    frames: &[(u32, GrayImage)],
    setting_of: impl Fn(u32) -> (f64, f64, f64),
    stream: bool,
    identified: &[u32],
    max_off_px: f64,
) {
    let profile = Profile::reference();
    let camera = profile.camera(240, 240).unwrap();
    let mut detector = Detector::new(&profile, &camera, DetectConfig::default()).unwrap();
    let (mut wrong, mut unidentified) = (Vec::new(), Vec::new());
    let mut previous = None;
    for (seq, image) in frames {
        if !stream || previous.is_none_or(|p: u32| p + 1 != *seq) {
            detector.forget_previous();
        }
        previous = Some(*seq);
        let (p, y, t) = setting_of(*seq);
        let pose = Pose::from_setting(p, y, t, profile.platform.seated_height_mm);
        let det = detector.detect(image).unwrap();
        let truth = ground_truth(&profile, &camera, &pose);
        for q in &det.points {
            let own = truth.point(q.id).and_then(|c| c.pixel).unwrap();
            // an identity one pair off lies 14 px or more away (the nearest in
            // these captures with the identification of session 8); the harsh
            // preset's centres are up to 3 px off (the sweep's worst), so 4 px
            // asks the identity
            let off = (own - q.uv).norm();
            if off >= max_off_px {
                wrong.push(format!("frame {seq}: {} {off:.1} px off", q.id));
            }
        }
        if identified.contains(seq) && det.points.len() < 3 {
            unidentified.push(format!("frame {seq}: {} points", det.points.len()));
        }
    }
    assert!(wrong.is_empty(), "false identities: {wrong:?}");
    assert!(unidentified.is_empty(), "{unidentified:?}");
}

/// A dim condyle's centres, noisier than a frame needs when it has sharper ones,
/// are reported when it has not: in the harsh sweep frame of p60 y0 t0 (240²,
/// six lost rows) every centre's own σ was over 0.25 px, and the frame had no
/// points (see `MAX_SIGMA_PX_NEEDED` in `src/detect/verify.rs`).
#[test]
fn a_frame_of_noisy_centres_only_is_identified_from_them() {
    let mut rig = Rig::new(Preset::Harsh, 240);
    let (pose, image, _) = rig.frame((60.0, 0.0, 0.0), 0);
    let det = rig.detector.detect(&image).unwrap();
    assert!(det.points.len() >= 4, "{} points", det.points.len());
    assert!(
        det.points.iter().any(|p| p.sigma_px > 0.26),
        "the premise: centres looser than the sharp limit ({:?})",
        det.points.iter().map(|p| p.sigma_px).collect::<Vec<_>>()
    );
    rig.assert_near_their_own(&pose, &det.points, 1.5);
}

/// One condyle lit, the other too dim for its markers (harsh, 240², p10 y−15
/// t−10): the lit condyle's markers are told from the other's by the notch
/// beside them, which the labelling with the sides swapped puts on the lit
/// condyle's far part. The notch against the condyle's outer part could not tell
/// them apart there, and the frame had no points.
#[test]
fn a_lone_lit_condyle_is_told_from_the_other_by_the_notch() {
    let mut rig = Rig::new(Preset::Harsh, 240);
    let (pose, image, _) = rig.frame((10.0, -15.0, -10.0), 0);
    let det = rig.detector.detect(&image).unwrap();
    assert!(det.points.len() >= 3, "{} points", det.points.len());
    assert!(
        det.points.iter().all(|p| p.id.right),
        "the premise: the right condyle's markers alone"
    );
    rig.assert_near_their_own(&pose, &det.points, 1.0);
}

/// Two markers of one condyle, of neighbouring pairs, are identified: the
/// component shifted 15 mm to one side leaves the other condyle at the noise
/// floor in the harsh preset, and the lit one shows two broad markers (the two
/// rounds at p10, the two squares at p90). Their kinds in sequence say which
/// pairs they are, the notch which condyle. Before, two points were never
/// reported: 75 of the 490 frames of the harsh sweep at 240² had no points, 62
/// of which the two-point rule alone identifies.
#[test]
fn two_markers_of_one_condyle_are_identified() {
    let mut rig = Rig::new(Preset::Harsh, 240);
    for setting in [(10.0, 0.0, 15.0), (80.0, 0.0, 15.0), (90.0, 0.0, 15.0)] {
        let (pose, det) = rig.detect_alone(setting);
        assert_eq!(
            det.points.len(),
            2,
            "{setting:?}: {} points",
            det.points.len()
        );
        let (a, b) = (det.points[0].id, det.points[1].id);
        assert!(
            a.right == b.right && a.pair.abs_diff(b.pair) == 1,
            "{setting:?}: {a} and {b}"
        );
        rig.assert_near_their_own(&pose, &det.points, 1.0);
    }
}

/// Two points whose labelling read a third marker and then left its centre out
/// stand on their own evidence: the labelling must still be clear by the margin
/// with that place out of the costs. Harsh, 240²: at p70 y0 t15 the round 3L,
/// a 6 px sliver at 71° incidence, fitted as a round and its centre was then
/// left out; the squares 4L and 5L had margin 30, under the 32 that twice the
/// margin asked, and the frame had no points (as 15 of the harsh sweep's frames
/// at 240², p20 y0 t−10 and p40 y5 t−15 among them). Frame 337 of the harsh
/// stream, seed 2, whose two rounds the left-out marker put a pair off, stays
/// refused (`two_points_beside_a_marker_left_out_need_twice_the_margin`).
#[test]
fn two_points_stand_on_their_own_evidence() {
    let mut rig = Rig::new(Preset::Harsh, 240);
    for setting in [(70.0, 0.0, 15.0), (20.0, 0.0, -10.0), (40.0, 5.0, -15.0)] {
        let (pose, det) = rig.detect_alone(setting);
        assert!(
            det.points.len() >= 2,
            "{setting:?}: {} points",
            det.points.len()
        );
        rig.assert_near_their_own(&pose, &det.points, 1.5);
    }
}

/// A marker next to the silhouette whose blob's spread could not be measured
/// (refused as irregular) still seeds a coarse pose when the frame has one blob
/// besides: harsh, 240², p90 y−5 t15, the square 4L at 60° incidence beside the
/// face-on 5L. Refused, it left the frame one blob and no identification.
#[test]
fn a_blob_of_irregular_spread_seeds_a_frame_of_one_blob() {
    let mut rig = Rig::new(Preset::Harsh, 240);
    let (pose, image, _) = rig.frame((90.0, -5.0, 15.0), 0);
    let det = rig.detector.detect(&image).unwrap();
    let kept = det.blobs.iter().filter(|b| b.rejected.is_none()).count();
    assert_eq!(kept, 1, "the premise: one blob kept");
    assert!(
        det.blobs
            .iter()
            .any(|b| b.rejected == Some(Rejection::Irregular) && b.pixels > 50),
        "the premise: a blob of irregular spread"
    );
    assert_eq!(det.points.len(), 2, "{} points", det.points.len());
    rig.assert_near_their_own(&pose, &det.points, 1.0);
}

/// A frame of one clean blob seeds coarse poses from that blob alone: harsh,
/// 240², p90 with the component 15 mm to one side and yawed, the face-on square
/// of one condyle is the only blob kept. The other condyle lies in the dim
/// crescent by the shell, the neighbouring square is cut by a lost row or
/// merges with the shell, and the blobs refused for an irregular spread are no
/// markers, so no two blobs fit one pose. The verification from a pose that
/// puts a square on the blob finds the neighbour itself. Before, these frames
/// (and at 480² p90 y−15 t15, y−10 t15, y15 t−15) had no points.
#[test]
fn one_clean_blob_seeds_the_verification() {
    let mut rig = Rig::new(Preset::Harsh, 240);
    for setting in [
        (90.0, -15.0, 15.0),
        (90.0, 10.0, -15.0),
        (90.0, 15.0, -15.0),
    ] {
        let (pose, det) = rig.detect_alone(setting);
        let kept = det.blobs.iter().filter(|b| b.rejected.is_none()).count();
        assert_eq!(kept, 1, "{setting:?}: the premise, one blob kept");
        assert!(
            det.points.len() >= 2,
            "{setting:?}: {} points",
            det.points.len()
        );
        rig.assert_near_their_own(&pose, &det.points, 1.0);
    }
}

/// A kind that must be at a place and did not fit there, where another kind
/// fitted barely above the noise, is weak evidence against the labelling: it
/// costs what a marker expected and not seen costs, and the full shape cap only
/// as the other find is clear (the clearness that weighs a marker where the
/// layout has none). Harsh, 240², p10 y−5 t10: the lit condyle's two rounds 2L
/// and 3L, and the other condyle in the dim crescent, where at 2R a triangle and
/// a square fitted at SNR 9–10 and the round did not. Charged the full cap for
/// it, the right labelling cost 45.8 and the one a pair off (the round 2L, SNR
/// 114, read as a triangle: the cap) 46.4, and the frame had no points.
#[test]
fn a_faint_find_of_another_kind_is_little_evidence() {
    let mut rig = Rig::new(Preset::Harsh, 240);
    let setting = (10.0, -5.0, 10.0);
    let (pose, det) = rig.detect_alone(setting);
    assert!(det.points.len() >= 2, "{} points", det.points.len());
    rig.assert_near_their_own(&pose, &det.points, 1.0);
}

/// Centres measured from footprints drawn at the pose the centres give, and a
/// centre the others' pose disowns left out (bench, 480²). Before either: in the
/// sweep frame of p10 y0 t−15 the square 3R at 41° came 0.15–0.27 px (at 240²)
/// off on three of four noise draws, its footprint drawn at a pose 0.9 px off
/// there; in that of p10 y−15 t15 a sliver at 75° (4L) fitted 2.3 px off, and the
/// pose it pulled put 3L (30°) 0.21–0.26 px off.
#[test]
fn centres_are_fitted_at_the_pose_the_centres_give() {
    let mut rig = Rig::new(Preset::Bench, 480);
    let scale = f64::from(rig.res) / 240.0;
    let mut errors = |setting: (f64, f64, f64), draws: u64| {
        let mut out = Vec::new();
        for draw in 0..draws {
            let (pose, image, _) = rig.frame(setting, draw << 40);
            let truth = ground_truth(&rig.profile, &rig.camera, &pose);
            rig.detector.forget_previous();
            for p in rig.detector.detect(&image).unwrap().points {
                let q = truth.point(p.id).unwrap();
                let err = (q.pixel.unwrap() - p.uv).norm() / scale;
                out.push((draw, p.id, q.obliquity_deg, err));
            }
        }
        out
    };
    // (draw 2 loses row 228 across the right condyle and is not identified)
    let square = errors((10.0, 0.0, -15.0), 6);
    let found: Vec<_> = square.iter().filter(|e| e.1.to_string() == "3R").collect();
    assert!(found.len() >= 5, "3R on five draws of six: {square:?}");
    for e in found {
        assert!(e.3 < 0.1, "3R off by {:.3} px on draw {}", e.3, e.0);
    }
    for (draw, id, obliquity, err) in errors((10.0, -15.0, 15.0), 4) {
        assert!(err < 1.0, "{id} off by {err:.2} px on draw {draw}");
        if obliquity < 45.0 {
            assert!(
                err < 0.12,
                "{id} at {obliquity:.0}° off by {err:.3} px on draw {draw}"
            );
        }
    }
}

/// A clear verification with evidence against it does not settle the frame
/// before the other coarse poses are verified (bench, 480²). The sweep frame of
/// p80 y5 t5 on noise draw 2 loses rows 298 and 342, one through 5L, and its
/// blobs leave only the seated fallback's poses; the first, at 22° of yaw,
/// verified to the pairs one off (4L, 4R, 5R read as 3L, 3R, 4R), margin 30,
/// cost 27, and was reported.
#[test]
fn a_clear_verification_with_evidence_against_it_is_weighed_against_the_others() {
    let mut rig = Rig::new(Preset::Bench, 480);
    let (pose, image, lost) = rig.frame((80.0, 5.0, 5.0), 2 << 40);
    assert_eq!(lost, vec![298, 342], "the premise: the draw's lost rows");
    let det = rig.detector.detect(&image).unwrap();
    rig.assert_near_their_own(&pose, &det.points, 2.0);
    let ids: Vec<String> = det.points.iter().map(|p| p.id.to_string()).collect();
    assert_eq!(ids, ["4L", "4R", "5L", "5R"]);
}

/// A sliver fitted far off across its width does not bend the pose (bench,
/// 480², the pose as `kneebench replay` solves a setting's frame). Before the
/// pose left out a centre by the `χ²` its frame drops without it: in the sweep
/// frame of p20 y15 t15 on noise draw 0, 4L at 78° came 1.6 px (at 240²) off
/// with σ 0.2 px and the pitch 0.50° off; in that of p50 y−10 t−15 on draw 1,
/// 5R at 76° 2.2 px off and the pitch 0.99° off.
#[test]
fn a_sliver_fitted_far_off_does_not_bend_the_pose() {
    let mut rig = Rig::new(Preset::Bench, 480);
    for (setting, draw) in [((20.0, 15.0, 15.0), 0u64), ((50.0, -10.0, -15.0), 1)] {
        let (_, image, _) = rig.frame(setting, draw << 40);
        rig.detector.forget_previous();
        let det = rig.detector.detect(&image).unwrap();
        let solution = rig.solve_on_the_bench(&det);
        let err = solution.euler.pitch - setting.0;
        assert!(
            err.abs() < 0.25,
            "{setting:?} draw {draw}: pitch {err:+.3}° off over {} points",
            det.points.len()
        );
    }
}

/// A sliver fitted far off is left out, not the sharpest centre it pulls the
/// identification's pose from (bench, 480²). The sweep frame of p20 y10 t15 on
/// noise draw 1: 4L at 76° fitted 2.6 px (at 240²) off with σ 0.22 px, weighed
/// by its σ alone, bent the pose until the face-on 3L (σ 0.034 px) was the
/// worst in units of its σ; 3L went, 2L stayed 0.49 px off, yaw 0.30° off.
#[test]
fn a_sliver_far_off_is_left_out_not_the_sharpest_centre() {
    let mut rig = Rig::new(Preset::Bench, 480);
    let setting = (20.0, 10.0, 15.0);
    let (pose, image, _) = rig.frame(setting, 1 << 40);
    let det = rig.detector.detect(&image).unwrap();
    let ids: Vec<String> = det.points.iter().map(|p| p.id.to_string()).collect();
    assert!(ids.iter().any(|id| id == "3L"), "3L left out: {ids:?}");
    // 0.3 px at 240²
    rig.assert_near_their_own(&pose, &det.points, 0.6);
    let solution = rig.solve_on_the_bench(&det);
    let (pitch, yaw) = (
        solution.euler.pitch - setting.0,
        solution.euler.yaw - setting.1,
    );
    assert!(
        pitch.abs() < 0.1 && yaw.abs() < 0.1,
        "pitch {pitch:+.3}°, yaw {yaw:+.3}° off over {ids:?}"
    );
}

/// A place where every kind fits badly does not decide the labelling by its
/// misfit (bench, 480²). The sweep frame of p10 y10 t−15 (a lost row at 209):
/// the round 3L at 61° fitted the three kinds with residuals 5× the noise
/// variance and within 1.4 % of each other, which counted 29.9 against the right
/// pairs; the margin fell to 14 and the frame had no points.
#[test]
fn a_place_every_kind_misfits_does_not_decide_the_labelling() {
    let mut rig = Rig::new(Preset::Bench, 480);
    let (pose, image, lost) = rig.frame((10.0, 10.0, -15.0), 0);
    assert_eq!(lost, vec![209], "the premise: the frame's lost row");
    let det = rig.detector.detect(&image).unwrap();
    assert!(det.margin >= 16.0, "margin {:.1}", det.margin);
    assert!(det.points.len() >= 3, "{} points", det.points.len());
    rig.assert_near_their_own(&pose, &det.points, 2.0);
}

#[test]
#[ignore = "full sweep: run in release with --ignored"]
fn full_sweep_table() {
    let profile = Profile::reference();
    let settings = profile.sweep_grid();
    println!("{HEADER}");
    let only: Option<Preset> = std::env::var("DETECT_PRESET")
        .ok()
        .map(|p| p.parse().unwrap());
    let only_res: Option<u32> = std::env::var("DETECT_RES").ok().map(|r| r.parse().unwrap());
    for res in [240, 480] {
        if only_res.is_some_and(|r| r != res) {
            continue;
        }
        for preset in Preset::ALL {
            if only.is_some_and(|p| p != preset) {
                continue;
            }
            let t = run(&profile, &settings, preset, res);
            println!("{}", table_row(preset, res, &t));
            let worst_wrong = t.margins_wrong.iter().copied().fold(0.0f64, f64::max);
            let right_over = |m: f64| t.margins_right.iter().filter(|&&x| x >= m).count();
            println!(
                "  best assignment wrong in {} frames (largest margin {worst_wrong:.1}); right in {} (margin ≥ 6: {}, ≥ 9: {}, ≥ 12: {})",
                t.margins_wrong.len(),
                t.margins_right.len(),
                right_over(6.0),
                right_over(9.0),
                right_over(12.0)
            );
            for f in t.failures.iter().filter(|f| f.contains("false")).take(30) {
                println!("  {f}");
            }
            for f in t
                .failures
                .iter()
                .filter(|f| f.contains("no identification"))
            {
                println!("  {f}");
            }
        }
    }
}

/// Diagnosis of one setting: `DETECT_SETTING="pitch,yaw,tx" DETECT_PRESET=bench`.
#[test]
#[ignore = "diagnosis"]
fn diagnose_one() {
    let profile = Profile::reference();
    let s: Vec<f64> = std::env::var("DETECT_SETTING")
        .unwrap_or("30,0,0".into())
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let preset: Preset = std::env::var("DETECT_PRESET")
        .unwrap_or("clean".into())
        .parse()
        .unwrap();
    let res: u32 = std::env::var("DETECT_RES")
        .unwrap_or("240".into())
        .parse()
        .unwrap();
    let camera = profile.camera(res, res).unwrap();
    let mut renderer = Renderer::new(&profile, &camera, preset.appearance());
    let pose = Pose::from_setting(s[0], s[1], s[2], 37.0);
    // DETECT_K: the frame's index in the full sweep, to replay its noise and losses
    let k: usize = std::env::var("DETECT_K").map_or(0, |k| k.parse().unwrap());
    let radio = preset.radio();
    let p_loss = radio.loss_probability(radio.rssi_dbm);
    let (gray, lost) = frame(&mut renderer, &pose, seed_of(k, res), res, p_loss);
    println!("lost rows {lost:?}");
    let w = res as usize;
    let mut detector = Detector::new(&profile, &camera, DetectConfig::default()).unwrap();
    let det = detector.detect(&gray).unwrap();
    if let Ok(path) = std::env::var("DETECT_PNG") {
        let bytes: Vec<u8> = gray.data.iter().map(|&x| (x * 255.0) as u8).collect();
        image::GrayImage::from_raw(res, res, bytes)
            .unwrap()
            .save(path)
            .unwrap();
    }
    if let Ok(c) = std::env::var("DETECT_CROP") {
        let c: Vec<usize> = c.split(',').map(|x| x.parse().unwrap()).collect();
        for v in c[2]..c[3] {
            let row: Vec<String> = (c[0]..c[1])
                .map(|u| format!("{:3}", (gray.data[v * w + u] * 255.0) as u8))
                .collect();
            println!("{v:3} {}", row.join(""));
        }
    }
    let truth = ground_truth(&profile, &camera, &pose);
    println!("whole pairs {:?}", truth.pairs_shown_whole);
    for c in renderer.marker_coverage(&pose) {
        let t = truth.point(c.id).unwrap();
        println!(
            "truth {} cov centroid {:?} area {:.1} point {:?} obl {:.0}",
            c.id,
            c.centroid().map(|v| (v.x, v.y)),
            c.area(),
            t.pixel.map(|v| (v.x, v.y)),
            t.obliquity_deg
        );
    }
    for (i, b) in det.blobs.iter().enumerate() {
        if b.pixels > 2 {
            println!(
                "blob {i} px {} c ({:.2},{:.2}) area {:.1} contrast {:.2} cov [{:.1} {:.1} {:.1}] m3 {:.1?} {:?}",
                b.pixels,
                b.centroid.x,
                b.centroid.y,
                b.area,
                b.contrast,
                b.cov[(0, 0)],
                b.cov[(0, 1)],
                b.cov[(1, 1)],
                b.m3,
                b.rejected
            );
        }
    }
    for a in &det.alternatives {
        let ids: Vec<String> = a
            .assignment
            .iter()
            .map(|(b, id)| format!("{b}:{id}"))
            .collect();
        println!("alt {:.1} {}", a.score, ids.join(" "));
    }
    for p in &det.points {
        let t = truth.point(p.id).unwrap().pixel.unwrap();
        println!(
            "point {} uv ({:.3},{:.3}) err {:.3} conf {:.3}",
            p.id,
            p.uv.x,
            p.uv.y,
            (p.uv - t).norm(),
            p.confidence
        );
    }
    println!("{:?}", det.timings);
}

/// A captured stream's identities against the ground truth of its settings, as
/// the console detects it (the previous frame's pose kept): no point of a frame
/// under a `setting` annotation may lie nearer another projected control point
/// than its own; points more than 3 px (at 240²) from their own (the sweep's
/// other rule for a false identity) are listed and counted. What the harsh
/// streams' pose errors cannot show: frames whose two points give no pose.
/// `CAPTURE=DIR/240-refined/capture.kcap cargo test --release --test
/// detect_accuracy stream_identities -- --ignored --nocapture`, on a capture of
/// `kneebench accuracy --keep-capture`.
#[test]
#[ignore = "diagnosis: needs a capture"]
fn stream_identities() {
    use kneebench::protocol::{Annotation, FrameView, PacketType};
    let path = std::env::var("CAPTURE").expect("CAPTURE=path of a capture");
    let profile = Profile::reference();
    let mut detector: Option<(Detector, Camera)> = None;
    let mut setting: Option<Pose> = None;
    let (mut frames, mut with_points, mut two, mut false_ids, mut off) = (0, 0, 0, 0, 0);
    kneebench::capture::CaptureReader::open(std::path::Path::new(&path))
        .unwrap()
        .for_each(|raw| match raw.packet_type {
            PacketType::Annotation => {
                setting = match Annotation::decode(raw.payload) {
                    Ok(Annotation::Setting(s)) => Some(Pose::from_setting(
                        s.pitch_deg.unwrap_or(0.0),
                        s.yaw_deg.unwrap_or(0.0),
                        s.tx_mm.unwrap_or(0.0),
                        profile.platform.seated_height_mm,
                    )),
                    _ => None,
                };
            }
            PacketType::Frame => {
                let Ok(view) = FrameView::parse(raw.payload) else {
                    return;
                };
                let (w, h) = (u32::from(view.header.width), u32::from(view.header.height));
                let (det, camera) = detector.get_or_insert_with(|| {
                    let camera = profile.camera(w, h).unwrap();
                    (
                        Detector::new(&profile, &camera, DetectConfig::default()).unwrap(),
                        camera,
                    )
                });
                let image = GrayImage::from_frame(&view).unwrap();
                let d = det.detect(&image).unwrap();
                let Some(pose) = setting else { return };
                frames += 1;
                with_points += usize::from(!d.points.is_empty());
                two += usize::from(d.points.len() == 2);
                let truth = ground_truth(&profile, camera, &pose);
                let scale = f64::from(w) / 240.0;
                for p in &d.points {
                    let err = truth
                        .point(p.id)
                        .and_then(|q| q.pixel)
                        .map_or(f64::INFINITY, |o| (o - p.uv).norm());
                    let nearest = truth
                        .points
                        .iter()
                        .filter_map(|q| q.pixel.map(|px| ((px - p.uv).norm(), q.id)))
                        .min_by(|a, b| a.0.total_cmp(&b.0));
                    let wrong = nearest.is_none_or(|n| n.1 != p.id);
                    if wrong || err > 3.0 * scale {
                        if wrong {
                            false_ids += 1;
                        } else {
                            off += 1;
                        }
                        let e = pose.euler();
                        println!(
                            "frame {} (p{:.0} y{:.0} t{:.0}): false {} err {err:.2}, nearest {:?}, σ {:.2}, width {:.1} ({} points)",
                            view.header.frame_seq,
                            e.pitch,
                            e.yaw,
                            pose.translation.x,
                            p.id,
                            nearest.map(|n| (n.1.to_string(), n.0)),
                            p.sigma_px,
                            p.footprint_width_px,
                            d.points.len()
                        );
                    }
                }
            }
            _ => {}
        })
        .unwrap();
    println!(
        "{frames} frames under settings, {with_points} with points ({two} with two), \
         {false_ids} nearer another control point, {off} more than 3 px from their own"
    );
    assert_eq!(false_ids, 0);
}
