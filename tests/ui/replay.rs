//! The console driven by a replay through the real live path: step by step, the
//! numbers on screen are those of the `frames.csv` row of the frame shown.

use crate::support::ui as ui_support;

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use kneebench::live::{Live, LiveOptions, Snapshot};
use kneebench::profile::Profile;
use kneebench::ui::{self, App, ReplayConnector};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::crossterm::event::{Event, KeyCode, KeyEvent, KeyModifiers};

const FRAMES: u32 = 24;

fn rows(csv_path: &Path) -> Vec<HashMap<String, String>> {
    let mut r = csv::Reader::from_path(csv_path).unwrap();
    let head: Vec<String> = r.headers().unwrap().iter().map(str::to_owned).collect();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            head.iter()
                .cloned()
                .zip(rec.iter().map(str::to_owned))
                .collect()
        })
        .collect()
}

fn wait_for(live: &Live, frames: u64) -> Arc<Snapshot> {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let s = live.snapshot();
        if s.frames >= frames {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "frame {frames} never came ({} so far)",
            s.frames
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn screen_lines(app: &App) -> Vec<String> {
    let mut t = Terminal::new(TestBackend::new(160, 48)).unwrap();
    t.draw(|f| ui::draw(f, app)).unwrap();
    let buf = t.backend().buffer().clone();
    (0..buf.area.height)
        .map(|y| {
            (0..buf.area.width)
                .map(|x| buf[(x, y)].symbol().to_owned())
                .collect()
        })
        .collect()
}

/// The column's value as the screen rounds it to one decimal: a value that rounds to
/// zero is shown as 0, never −0.
fn num(row: &HashMap<String, String>, col: &str) -> f64 {
    let v: f64 = row[col]
        .parse()
        .unwrap_or_else(|_| panic!("{col} = {:?}", row[col]));
    if (v * 10.0).round() == 0.0 { 0.0 } else { v }
}

/// Every number of the force and pose panels against the row.
fn check_screen(app: &App, row: &HashMap<String, String>) {
    let lines = screen_lines(app);
    let text = lines.join("\n");
    let find = |needle: &str| {
        assert!(text.contains(needle), "{needle:?} not on screen:\n{text}");
    };
    let profile = &app.profile;
    for ch in 0..6 {
        let label = ui::forces::channel_label(profile, ch);
        let line = lines
            .iter()
            .find(|l| l.contains(&label))
            .unwrap_or_else(|| panic!("no bar {label}"));
        let v = num(row, &format!("f{ch}_n"));
        assert!(
            line.contains(&format!("{v:>5.1} N")),
            "{label}: {v} not in {line:?}"
        );
    }
    find(&format!(
        "medial {:>6.1} N  lateral {:>6.1} N",
        num(row, "medial_n"),
        num(row, "lateral_n")
    ));
    find(&format!("imbalance {:>+6.1} N", num(row, "imbalance_n")));
    find(&format!("frame {:>7}", row["frame_seq"]));
    let t = row["device_time_us"].parse::<f64>().unwrap() * 1e-6;
    find(&format!("t {t:>9.3} s"));
    find(&row["status"]);
}

fn key(c: char) -> Event {
    Event::Key(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE))
}

#[test]
fn the_screen_shows_the_rows_of_frames_csv() {
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("bench.kcap");
    ui_support::write_capture(&cap, FRAMES);
    let log = dir.path().join("log");
    let replay = ReplayConnector::new(&cap, false);
    let control = replay.control();
    control.set_paused(true);
    let mut options = LiveOptions::new(Profile::reference());
    options.log_dir = Some(log.clone());
    options.silence_timeout = Duration::from_secs(3600);
    let live = Live::start(Box::new(replay), options).unwrap();
    let mut app = App::new(Profile::reference(), live.snapshot(), 100);
    app.replay = Some(control.clone());

    // step through the first frames one at a time
    for k in 0..6u64 {
        app.on_event(&key('.'));
        let snap = wait_for(&live, k + 1);
        std::thread::sleep(Duration::from_millis(150));
        assert_eq!(
            live.snapshot().frames,
            k + 1,
            "a step lets one frame through"
        );
        app.on_snapshot(snap);
        let all = rows(&log.join("frames.csv"));
        assert_eq!(all.len() as u64, k + 1);
        check_screen(&app, &all[k as usize]);
        // the camera shows the frame stepped to, pre-processed, once the screen asked
        // (the picture is made on request on the processing thread: on a loaded
        // machine it may come a little after the numbers)
        let want = all[k as usize]["frame_seq"].clone();
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        let img = loop {
            let img = live.snapshot().image.clone().expect("an image");
            if img.frame_seq.to_string() == want || std::time::Instant::now() > deadline {
                break img;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        assert_eq!(img.frame_seq.to_string(), want);
        assert!(img.enhanced.is_some() && img.undistorted.is_some());
    }
    assert_eq!(
        app.pose_history[0].len(),
        0,
        "no pose stage: no pose history"
    );
    assert_eq!(app.rssi_history.len(), 6);

    // then the rest at speed
    app.on_event(&key(' '));
    assert!(!control.paused());
    for _ in 0..6 {
        app.on_event(&key('+'));
    }
    assert!((control.speed() - 64.0).abs() < 1e-9);
    let snap = wait_for(&live, u64::from(FRAMES));
    app.on_snapshot(snap);
    let all = rows(&log.join("frames.csv"));
    assert_eq!(all.len(), FRAMES as usize);
    check_screen(&app, all.last().unwrap());
    let text = screen_lines(&app).join("\n");
    // the annotation before frame 2 holds for the rest: all under the setting, no pose
    let under = all.iter().filter(|r| !r["gt_label"].is_empty()).count();
    assert_eq!(under, FRAMES as usize - 2);
    assert!(
        text.contains(&format!(
            "no pose {under:>6} of {under} frames under settings"
        )),
        "{text}"
    );
    assert!(text.contains("rx KBRX-TEST fw 1.2.3 · device 42"), "{text}");
    let deadline = Instant::now() + Duration::from_secs(5);
    while !control.finished() {
        assert!(Instant::now() < deadline, "the replay ends");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(control.progress(), (u64::from(FRAMES), u64::from(FRAMES)));
    let last = live.stop().unwrap();
    assert_eq!(last.frames, u64::from(FRAMES));
}

#[test]
fn replay_paces_by_device_time() {
    // 24 frames 125 ms apart at 4× take about 24 × 31 ms: well over 0.4 s, well under 3 s
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("paced.kcap");
    ui_support::write_capture(&cap, FRAMES);
    let replay = ReplayConnector::new(&cap, false);
    let control = replay.control();
    control.set_speed(4.0);
    let mut options = LiveOptions::new(Profile::reference());
    options.silence_timeout = Duration::from_secs(3600);
    let start = Instant::now();
    let live = Live::start(Box::new(replay), options).unwrap();
    wait_for(&live, u64::from(FRAMES));
    let took = start.elapsed().as_secs_f64();
    let expected = f64::from(FRAMES - 1) * 0.125 / 4.0;
    assert!(
        took >= expected * 0.9,
        "{took} s for {expected} s of device time at 4×"
    );
    assert!(
        took < expected + 3.0,
        "{took} s for {expected} s of device time at 4×"
    );
    live.stop().unwrap();
}

#[test]
#[should_panic(expected = "on the way out")]
fn a_panic_with_the_link_running_does_not_hang() {
    // dropping a running Live (as a panic in the console does) stops its reader: the
    // unwinding finishes instead of waiting forever
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("c.kcap");
    ui_support::write_capture(&cap, 4);
    let mut options = LiveOptions::new(Profile::reference());
    options.silence_timeout = Duration::from_secs(3600);
    let live = Live::start(Box::new(ReplayConnector::new(&cap, true)), options).unwrap();
    wait_for(&live, 1);
    panic!("on the way out");
}

/// Replays `annotated` or not, pausing after 4 frames to annotate a setting from the
/// console, then to the end; returns the final snapshot and frames.csv.
fn annotate_during_replay(annotated: bool) -> (Snapshot, Vec<HashMap<String, String>>) {
    use kneebench::protocol::{Annotation, Setting};
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("a.kcap");
    ui_support::write_capture_with(&cap, 12, annotated);
    let log = dir.path().join("log");
    let replay = ReplayConnector::new(&cap, false);
    let control = replay.control();
    control.set_paused(true);
    let mut options = LiveOptions::new(Profile::reference());
    options.log_dir = Some(log.clone());
    options.silence_timeout = Duration::from_secs(3600);
    let live = Live::start(Box::new(replay), options).unwrap();
    for k in 0..4 {
        control.step();
        wait_for(&live, k + 1);
    }
    live.annotate(Annotation::Setting(Setting {
        pitch_deg: Some(10.0),
        yaw_deg: Some(0.0),
        tx_mm: Some(0.0),
        label: Some("operator p10".into()),
        ..Setting::default()
    }));
    control.set_speed(64.0);
    control.set_paused(false);
    wait_for(&live, 12);
    let last = live.stop().unwrap();
    (last, rows(&log.join("frames.csv")))
}

#[test]
fn the_ground_truth_has_one_owner() {
    // a plain receiver dump: the operator's setting holds from the next frame on
    let (last, rows) = annotate_during_replay(false);
    assert!(!last.source_annotates);
    assert_eq!(last.annotations_refused, 0);
    let labels: Vec<&str> = rows.iter().map(|r| r["gt_label"].as_str()).collect();
    assert_eq!(&labels[..4], &["", "", "", ""]);
    assert!(
        labels[4..].iter().all(|l| *l == "operator p10"),
        "{labels:?}"
    );

    // a capture with its own setting (before frame 2): it keeps the ground truth, the
    // operator's is refused, counted, and in no row
    let (last, rows) = annotate_during_replay(true);
    assert!(last.source_annotates);
    assert_eq!(last.annotations_refused, 1);
    let labels: Vec<&str> = rows.iter().map(|r| r["gt_label"].as_str()).collect();
    assert_eq!(&labels[..2], &["", ""]);
    assert!(
        labels[2..].iter().all(|l| *l == "p30 y-5 t10"),
        "{labels:?}"
    );
}
