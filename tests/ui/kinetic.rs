//! The trajectory verdict on screen for the example kinetic captures
//! (`captures/kinetic-{good,bad}-240.kcap.zst`, `captures/README.md`).
//!
//! Two ways in:
//! - with the poses the simulator knows (its ground truth for each frame of the very
//!   run the capture was made from, checked frame by frame against the capture): the
//!   well-fitted spacer must pass, the ill-fitted one must fail on symmetry. This is
//!   the verdict's chain — window, checks, panel — independent of how many frames
//!   detection solves;
//! - through the real live path (replay → detection and pose → the processor's
//!   verdict → screen): the screen shows the processor's verdict for the segment, and
//!   when detection solves enough frames for the checks to run, the same answer.

use crate::support::logs;

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use kneebench::analysis::{
    Analyzer, Event, FrameRecord, KineticOutcome, KineticWindow, PoseOutcome, PoseRecord,
};
use kneebench::capture::CaptureReader;
use kneebench::geometry::euler_from_rotation;
use kneebench::live::{KINETIC_SPAN_S, Live, LiveOptions, Snapshot};
use kneebench::profile::Profile;
use kneebench::sim::platform::{Fit, Plan};
use kneebench::sim::{FrameTruth, SimConfig, Simulator};
use kneebench::ui::{self, App, CompactView, ReplayConnector};
use ratatui::Terminal;
use ratatui::backend::TestBackend;

fn capture(fit: Fit) -> PathBuf {
    let name = match fit {
        Fit::Good => "kinetic-good-240.kcap.zst",
        Fit::Bad => "kinetic-bad-240.kcap.zst",
    };
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("captures")
        .join(name)
}

/// The simulator's truth for every frame of the capture's run (its README command:
/// `--plan kinetic-… --fps 4 --frames-per-setting 2 --seed 1`).
fn truths(fit: Fit) -> HashMap<u32, FrameTruth> {
    let config = SimConfig {
        fps: 4.0,
        frames_per_setting: 2,
        seed: 1,
        plan: Plan::Kinetic(fit),
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&Profile::reference(), &config).unwrap();
    let mut out = HashMap::new();
    let mut events = Vec::new();
    while !sim.finished() {
        sim.step(&mut events);
        events.clear();
        if let Some(t) = sim.last_frame() {
            out.insert(t.frame_seq, t.clone());
        }
    }
    out
}

/// The capture's frame records, each with the true pose as its pose.
fn records_with_true_poses(fit: Fit) -> Vec<FrameRecord> {
    let profile = Profile::reference();
    let p_f = profile.trajectory_point();
    let truth = truths(fit);
    let mut analyzer = Analyzer::new(profile);
    let mut out = Vec::new();
    CaptureReader::open(&capture(fit))
        .unwrap()
        .for_each(|raw| {
            if let Event::Frame(mut r) = analyzer.packet(&raw, None) {
                let t = &truth[&r.header.frame_seq];
                assert_eq!(
                    t.device_time_us, r.header.device_time_us,
                    "the simulator's run is the capture's"
                );
                let e = euler_from_rotation(&t.pose.rotation);
                let tr = t.pose.translation;
                let p = t.pose.femoral_to_spacer(&p_f);
                r.outcome = PoseOutcome::Pose(PoseRecord {
                    pairs: vec![2, 3],
                    pitch_deg: e.pitch,
                    yaw_deg: e.yaw,
                    roll_deg: e.roll,
                    t_mm: [tr.x, tr.y, tr.z],
                    p_mm: [p.x, p.y, p.z],
                    sigma: None,
                    rms_px: None,
                    points: Vec::new(),
                    seat: None,
                });
                out.push(*r);
            }
        })
        .unwrap();
    out
}

fn screen_text(app: &App, w: u16, h: u16) -> String {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| ui::draw(f, app)).unwrap();
    let buf = t.backend().buffer().clone();
    (0..buf.area.height)
        .map(|y| {
            (0..buf.area.width)
                .map(|x| buf[(x, y)].symbol().to_owned())
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The App after every record, the verdict judged as the live processor judges it.
fn app_after(records: &[FrameRecord]) -> App {
    let profile = Profile::reference();
    let mut window = KineticWindow::new(profile.trajectory, KINETIC_SPAN_S);
    let mut app = App::new(
        profile,
        Arc::new(Snapshot::new(
            "test".into(),
            kneebench::link::LinkState::Stopped,
        )),
        100,
    );
    for (i, r) in records.iter().enumerate() {
        window.push(r);
        let mut s = Snapshot::new("test".into(), kneebench::link::LinkState::Streaming);
        s.frames = i as u64 + 1;
        s.last_frame = Some(Arc::new(r.clone()));
        s.kinetic = Some(Arc::new(window.verdict()));
        app.on_snapshot(Arc::new(s));
    }
    app
}

#[test]
fn with_true_poses_the_good_spacer_passes_and_the_ill_fitting_one_fails() {
    for (fit, word, label) in [
        (Fit::Good, "verdict PASS sym  smooth", "well fitted"),
        (Fit::Bad, "verdict FAIL asym", "ill fitted"),
    ] {
        let records = records_with_true_poses(fit);
        assert_eq!(records.len(), 33, "{fit:?}");
        let mut app = app_after(&records);
        let v = app.snap.kinetic.clone().unwrap();
        // the kinetic segment: every frame after the hold at 0°
        assert_eq!((v.frames, v.poses), (31, 31), "{fit:?}: {v:?}");
        assert!(v.label.as_deref().unwrap().ends_with(label), "{v:?}");
        let KineticOutcome::Report(r) = &v.outcome else {
            panic!("{fit:?}: {v:?}")
        };
        match fit {
            // P stays near YOZ (the component sways a little) on a smooth path
            Fit::Good => assert!(r.ok() && r.symmetry_max_abs_x_mm < 1.2, "{r:?}"),
            // the component rocks and lifts off: P jumps off the plane by millimetres
            Fit::Bad => assert!(!r.symmetric && r.symmetry_max_abs_x_mm > 2.0, "{r:?}"),
        }
        let wide = screen_text(&app, 160, 48);
        assert!(wide.contains(word), "{fit:?}:\n{wide}");
        assert!(wide.contains(label), "{fit:?}:\n{wide}");
        assert!(
            wide.contains(&format!("|x| {:>5.2}/2.00", r.symmetry_max_abs_x_mm)),
            "{fit:?}:\n{wide}"
        );
        app.compact_view = CompactView::Trajectory;
        let compact = screen_text(&app, 80, 24);
        assert!(compact.contains(word), "{fit:?}:\n{compact}");
    }
}

#[test]
fn through_the_live_path_the_screen_shows_the_processors_verdict() {
    for fit in [Fit::Good, Fit::Bad] {
        let replay = ReplayConnector::new(&capture(fit), false);
        let control = replay.control();
        control.set_speed(64.0);
        let mut options = LiveOptions::new(Profile::reference());
        options.silence_timeout = Duration::from_secs(3600);
        let live = Live::start(Box::new(replay), options).unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        while !control.finished() || live.snapshot().frames < 33 {
            assert!(Instant::now() < deadline, "the replay ends");
            std::thread::sleep(Duration::from_millis(10));
        }
        let last = live.stop().unwrap();
        let v = last.kinetic.clone().expect("a verdict");
        assert_eq!(v.frames, 31, "{fit:?}: {v:?}");
        // through the real chain every frame of the motion has a pose
        assert_eq!(v.poses, 31, "{fit:?}: {v:?}");
        // the hold at 0° before the motion: under its setting, not in the segment
        assert_eq!(last.summary.frames_under_settings, 2);
        let mut app = App::new(Profile::reference(), Arc::new(last), 100);
        app.compact_view = CompactView::Trajectory;
        let text = screen_text(&app, 160, 48);
        match (&v.outcome, fit) {
            (KineticOutcome::Report(r), Fit::Good) => {
                assert!(r.ok(), "{r:?}");
                assert!(text.contains("verdict PASS"), "{text}");
            }
            (KineticOutcome::Report(r), Fit::Bad) => {
                assert!(!r.ok(), "{r:?}");
                assert!(text.contains("verdict FAIL"), "{text}");
            }
            (other, _) => panic!("{fit:?}: the checks ran on every pose: {other:?}"),
        }
        assert!(text.contains(&format!("{:>4} poses", v.poses)), "{text}");
    }
}

#[test]
fn stepping_the_good_capture_the_pose_and_camera_are_those_of_frames_csv() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("log");
    let replay = ReplayConnector::new(&capture(Fit::Good), false);
    let control = replay.control();
    control.set_paused(true);
    let mut options = LiveOptions::new(Profile::reference());
    options.log_dir = Some(log.clone());
    options.silence_timeout = Duration::from_secs(3600);
    let live = Live::start(Box::new(replay), options).unwrap();
    let mut app = App::new(Profile::reference(), live.snapshot(), 100);
    let mut solved = 0;
    for k in 0..21u64 {
        control.step();
        let deadline = Instant::now() + Duration::from_secs(20);
        // the screen reads until the frame, and its picture, are there
        let snap = loop {
            let s = live.snapshot();
            if s.frames > k
                && s.image
                    .as_ref()
                    .is_some_and(|i| u64::from(i.frame_seq) == k)
            {
                break s;
            }
            assert!(Instant::now() < deadline, "frame {k} never came");
            std::thread::sleep(Duration::from_millis(5));
        };
        app.on_snapshot(snap);
        let rows = logs::rows(&log.join("frames.csv"));
        let row = &rows[k as usize];
        assert_eq!(row["frame_seq"], k.to_string());
        let text = screen_text(&app, 160, 48);
        assert!(text.contains(&row["status"]), "{k}:\n{text}");
        if row["status"] != "ok" {
            // the camera panel says why no points are drawn
            let why: String = row["reason"].chars().take(30).collect();
            let mut t = Terminal::new(TestBackend::new(53, 31)).unwrap();
            t.draw(|f| ui::camera::render(&app, f.area(), f.buffer_mut()))
                .unwrap();
            let camera = format!("{}", t.backend());
            assert!(camera.contains(&why), "{k}: {why:?}:\n{camera}");
            continue;
        }
        solved += 1;
        for (col, sd, name) in [
            ("pitch_deg", "pitch_sd_deg", "pitch"),
            ("yaw_deg", "yaw_sd_deg", "yaw  "),
            ("roll_deg", "roll_sd_deg", "roll "),
            ("tx_mm", "tx_sd_mm", "tx   "),
            ("ty_mm", "ty_sd_mm", "ty   "),
            ("tz_mm", "tz_sd_mm", "tz   "),
        ] {
            // frames.csv holds three decimals, the screen two of the unrounded
            // value: a csv "0.135" may show as 0.13 or 0.14
            let sd: f64 = row[sd].parse().unwrap();
            let sds: Vec<String> = [sd - 5e-4, sd, sd + 5e-4]
                .iter()
                .map(|s| format!("±{s:>4.2}"))
                .collect();
            let v: f64 = row[col].parse().unwrap();
            let values: Vec<String> = [v - 5e-4, v, v + 5e-4]
                .iter()
                .map(|x| {
                    let x = if (x * 100.0).round() == 0.0 { 0.0 } else { *x };
                    format!("{x:>+7.2}")
                })
                .collect();
            assert!(
                values.iter().any(|value| sds
                    .iter()
                    .any(|s| text.contains(&format!("{name} {value} {s}")))),
                "{k}: {name} {values:?} {sds:?} not on screen:\n{text}"
            );
        }
        let pairs = row["pairs"].clone();
        assert!(
            text.contains(&format!("pairs {pairs:<9} rms")),
            "{k}:\n{text}"
        );
        let rms: f64 = row["rms_px"].parse().unwrap();
        assert!(text.contains(&format!("rms {rms:>5.2} px")), "{k}:\n{text}");
        // the control points the pose used, drawn over the pre-processed picture
        let img = app.snap.image.clone().unwrap();
        assert!(img.enhanced.is_some());
        assert!(!img.points.is_empty());
        for (id, _, _) in &img.points {
            assert!(
                pairs.split('-').any(|p| p == id.pair.to_string()),
                "{id} of pairs {pairs}"
            );
            assert!(
                text.contains(&format!("+{id}")),
                "{k}: +{id} not drawn:\n{text}"
            );
        }
    }
    assert!(solved >= 1, "the capture has solved frames (frames.csv)");
    let _ = live.stop();
}
