//! Snapshot tests of each panel and of the whole screen, at the compact (80×24) and
//! the wide (160×48) sizes, from fixed states built by hand.

use crate::support::ui as ui_support;

use std::sync::Arc;

use kneebench::profile::Profile;
use kneebench::ui::{self, App, CompactView, Mode};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::crossterm::event::{Event, KeyCode, KeyEvent, KeyModifiers};
use ratatui::layout::Rect;

use ui_support::{fixed_app, fixed_frame, fixed_snapshot};

fn panel(w: u16, h: u16, f: impl Fn(Rect, &mut Buffer)) -> TestBackend {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|fr| {
        let a = fr.area();
        f(a, fr.buffer_mut());
    })
    .unwrap();
    t.backend().clone()
}

fn screen(app: &App, w: u16, h: u16) -> TestBackend {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| ui::draw(f, app)).unwrap();
    t.backend().clone()
}

fn key(c: KeyCode) -> Event {
    Event::Key(KeyEvent::new(c, KeyModifiers::NONE))
}

/// The sizes each panel gets in the compact and the wide layout.
const SIZES: [(&str, u16, u16); 2] = [("compact", 40, 12), ("wide", 53, 31)];

#[test]
fn link_panel() {
    let app = fixed_app();
    for (name, w, h) in [("compact", 40, 8), ("wide", 53, 14)] {
        insta::assert_snapshot!(
            format!("link_{name}"),
            panel(w, h, |a, b| ui::link::render(&app, a, b))
        );
    }
}

#[test]
fn forces_panel() {
    let app = fixed_app();
    for (name, w, h) in [("compact", 40, 13), ("wide", 53, 14)] {
        insta::assert_snapshot!(
            format!("forces_{name}"),
            panel(w, h, |a, b| ui::forces::render(&app, a, b))
        );
    }
    // with the styles: the band colours and the medial / lateral bar colours are reviewed
    let styled = panel(40, 13, |a, b| ui::forces::render(&app, a, b));
    insta::assert_snapshot!("forces_compact_styles", format!("{:?}", styled.buffer()));
}

#[test]
fn pose_panel() {
    let app = fixed_app();
    for (name, w, h) in [("compact", 40, 9), ("wide", 53, 14)] {
        insta::assert_snapshot!(
            format!("pose_{name}"),
            panel(w, h, |a, b| ui::pose::render(&app, a, b))
        );
    }
}

#[test]
fn camera_panel() {
    let app = fixed_app();
    for (name, w, h) in SIZES {
        insta::assert_snapshot!(
            format!("camera_{name}"),
            panel(w, h, |a, b| ui::camera::render(&app, a, b))
        );
    }
}

#[test]
fn contact_panel() {
    let app = fixed_app();
    for (name, w, h) in SIZES {
        insta::assert_snapshot!(
            format!("contact_{name}"),
            panel(w, h, |a, b| ui::contact::render(&app, a, b))
        );
    }
}

/// The contact picture's colours and markers: contact cells red where the fixed
/// pose presses the medial condyle in, the centroid `+` on them, the cross-check's
/// word in its colour.
#[test]
fn contact_panel_marks_contact_the_centroid_and_the_check() {
    use kneebench::contact::CrossCheck;
    use ratatui::style::Color;
    let app = fixed_app();
    let img = app.snap.image.as_ref().unwrap();
    let c = img.contact.contact.unwrap();
    assert!(c[0].cells > 0 && c[1].cells == 0, "{c:?}");
    let b = panel(53, 31, |a, b| ui::contact::render(&app, a, b));
    let buf = b.buffer();
    let text = format!("{b}");
    let (mut red, mut plus) = (0, None);
    for y in 0..31 {
        for x in 0..53 {
            let cell = &buf[(x, y)];
            if cell.symbol() == "▀"
                && [cell.fg, cell.bg]
                    .iter()
                    .any(|c| matches!(c, Color::Rgb(r, 0 | 40, 0 | 40) if *r >= 200))
            {
                red += 1;
                // contact is on the medial (left) half only
                assert!(x < 27, "contact drawn at column {x}");
            }
            if cell.symbol() == "+" {
                plus = Some((x, y));
            }
        }
    }
    assert!(red >= 4, "{red} red cells\n{text}");
    let (x, _) = plus.expect("the medial centroid is drawn");
    assert!(x < 27, "{text}");
    let word = |check: CrossCheck| {
        let s = check.as_str();
        (0..31).find_map(|y| {
            let row: String = (0..53).map(|x| buf[(x, y)].symbol().to_owned()).collect();
            row.find(&format!(" {s}"))
                .map(|col| (row[..col].chars().count() as u16 + 1, y))
        })
    };
    let checks = img.contact.cross_check;
    let (x, y) = word(checks[0]).unwrap_or_else(|| panic!("{checks:?}\n{text}"));
    assert_eq!(buf[(x, y)].fg, ui::contact::check_colour(checks[0]));
}

#[test]
fn trajectory_panel() {
    let app = fixed_app();
    for (name, w, h) in SIZES {
        insta::assert_snapshot!(
            format!("trajectory_{name}"),
            panel(w, h, |a, b| ui::trajectory::render(&app, a, b))
        );
    }
}

#[test]
fn platform_panel() {
    let mut app = fixed_app();
    // and wide enough for the summary's every column and the rig in words
    for (name, w, h) in SIZES.into_iter().chain([("broad", 72, 31)]) {
        insta::assert_snapshot!(
            format!("platform_{name}"),
            panel(w, h, |a, b| ui::platform::render(&app, a, b))
        );
    }
    // the form open on the next setting, with a typo refused
    app.on_event(&key(KeyCode::Char('s')));
    assert_eq!(app.mode, Mode::Form);
    app.on_event(&key(KeyCode::Char('x')));
    app.on_event(&key(KeyCode::Enter));
    assert_eq!(app.mode, Mode::Form, "a bad reading keeps the form open");
    insta::assert_snapshot!(
        "platform_form_error",
        panel(53, 31, |a, b| ui::platform::render(&app, a, b))
    );
}

#[test]
fn header_panel() {
    let mut app = fixed_app();
    app.source_note = Some("no receiver found: running the built-in simulator".into());
    insta::assert_snapshot!(
        "header_wide",
        panel(160, 4, |a, b| ui::header::render(&app, a, b, true))
    );
    insta::assert_snapshot!(
        "header_compact",
        panel(80, 2, |a, b| ui::header::render(&app, a, b, false))
    );
}

#[test]
fn whole_screen() {
    let mut app = fixed_app();
    insta::assert_snapshot!("screen_80x24", screen(&app, 80, 24));
    insta::assert_snapshot!("screen_160x48", screen(&app, 160, 48));
    app.compact_view = CompactView::Camera;
    insta::assert_snapshot!("screen_80x24_camera", screen(&app, 80, 24));
    app.compact_view = CompactView::Trajectory;
    insta::assert_snapshot!("screen_80x24_trajectory", screen(&app, 80, 24));
    app.on_event(&key(KeyCode::Tab));
    assert_eq!(
        app.compact_view,
        CompactView::Contact,
        "Tab: trajectory → contact"
    );
    insta::assert_snapshot!("screen_80x24_contact", screen(&app, 80, 24));
    app.on_event(&key(KeyCode::Tab));
    assert_eq!(
        app.compact_view,
        CompactView::Platform,
        "Tab: contact → platform"
    );
    app.compact_view = CompactView::Trajectory;
    app.on_event(&key(KeyCode::Char('?')));
    insta::assert_snapshot!("screen_80x24_help", screen(&app, 80, 24));
    app.on_event(&key(KeyCode::Char('x')));
    assert_eq!(app.mode, Mode::Normal, "any key closes the help");
    app.on_event(&key(KeyCode::Char('q')));
    assert_eq!(app.mode, Mode::ConfirmQuit, "recording: quit asks first");
    insta::assert_snapshot!("screen_160x48_confirm_quit", screen(&app, 160, 48));
}

#[test]
fn nothing_to_show() {
    let snap = Arc::new(ui::run::idle_snapshot("no source"));
    let mut app = App::new(Profile::reference(), snap, 100);
    app.source_note =
        Some("no receiver, no simulator in this build, no capture in captures".into());
    insta::assert_snapshot!("screen_80x24_idle", screen(&app, 80, 24));
    insta::assert_snapshot!("screen_160x48_idle", screen(&app, 160, 48));
}

#[test]
fn numbers_keep_their_columns() {
    // the same screen with other values: every value's column stays where it was
    let app_a = App::new(
        Profile::reference(),
        Arc::new(fixed_snapshot(fixed_frame(7, 5.0), 7)),
        100,
    );
    let mut f = fixed_frame(1_234_567, -85.25);
    if let Some(forces) = f.forces.as_mut() {
        forces.channel_n = [0.0; 6];
        forces.medial_n = 0.0;
        forces.lateral_n = 0.0;
    }
    let app_b = App::new(
        Profile::reference(),
        Arc::new(fixed_snapshot(f, 1_234_567)),
        100,
    );
    // and with nothing: no pose (a reason line), no forces, NaN where a number was
    let mut none = fixed_frame(12, f64::NAN);
    none.outcome = kneebench::analysis::PoseOutcome::NoPose("too few control points".into());
    none.forces = None;
    let mut snap_c = fixed_snapshot(none, 12);
    snap_c.link.window.device_fps = Some(f64::NAN);
    snap_c.link.window.host_fps = None;
    snap_c.link.last_rssi_dbm = None;
    snap_c.link.window.rssi_dbm = None;
    let app_c = App::new(Profile::reference(), Arc::new(snap_c), 100);
    let a = screen(&app_a, 160, 48);
    let b = screen(&app_b, 160, 48);
    let unit_columns = |t: &TestBackend| -> Vec<(u16, u16)> {
        let buf = t.buffer();
        let mut out = Vec::new();
        for y in 0..buf.area.height {
            let row: String = (0..buf.area.width)
                .map(|x| buf[(x, y)].symbol().to_owned())
                .collect();
            for unit in [" deg", " mm", " N ", " px", " fps"] {
                for (i, _) in row.match_indices(unit) {
                    out.push((y, row[..i].chars().count() as u16));
                }
            }
        }
        out.sort_unstable();
        out
    };
    assert_eq!(unit_columns(&a), unit_columns(&b));
    for (w, h) in [(160, 48), (80, 24)] {
        let a = screen(&app_a, w, h);
        let c = screen(&app_c, w, h);
        assert_eq!(unit_columns(&a), unit_columns(&c), "{w}×{h}:\n{a}\n{c}");
    }
}

#[test]
fn any_size_draws_without_panicking() {
    // resizing goes through every size on the way: none may panic
    let mut app = fixed_app();
    for mode in ['x', '?', 's'] {
        app.mode = Mode::Normal;
        app.on_event(&key(KeyCode::Char(mode)));
        for w in [1, 2, 5, 13, 20, 39, 40, 41, 79, 80, 119, 120, 121, 160, 250] {
            for h in [1, 2, 3, 8, 12, 23, 24, 25, 39, 40, 48, 70] {
                let _ = screen(&app, w, h);
            }
        }
    }
}

#[test]
fn camera_views_draw_their_layer_and_the_points_of_that_frame() {
    use ratatui::style::Color;
    let mut app = fixed_app();
    let grey_at = |app: &App, x: u16, y: u16| {
        let b = panel(80, 30, |a, b| ui::camera::render(app, a, b));
        let c = &b.buffer()[(x, y)];
        (c.fg, format!("{b}"))
    };
    // image pixel (0, 0) is full-frame row 4: raw G 2, the "pre-processed" layer 253
    let (fg, text) = grey_at(&app, 1 + 12, 1);
    assert_eq!(app.camera_view, ui::camera::CameraView::Retinex);
    assert!(text.contains("camera MSR"), "{text}");
    assert!(text.contains("+2L") && text.contains("+3R"), "{text}");
    assert!(matches!(fg, Color::Rgb(g, _, _) if g > 200), "{fg:?}");
    app.on_event(&key(KeyCode::Char('v')));
    let (_, text) = grey_at(&app, 13, 1);
    assert!(text.contains("camera undst"), "{text}");
    assert!(
        text.contains("no camera model: raw G"),
        "no undistorted layer: {text}"
    );
    app.on_event(&key(KeyCode::Char('v')));
    let (fg, text) = grey_at(&app, 13, 1);
    assert!(text.contains("camera raw G"), "{text}");
    assert!(matches!(fg, Color::Rgb(g, _, _) if g < 50), "{fg:?}");
    assert!(
        text.contains("+2L"),
        "the points stay over every view: {text}"
    );
}

#[test]
fn trajectory_verdicts() {
    use kneebench::analysis::{KineticOutcome, KineticVerdict};
    use ui_support::fixed_verdict;
    let limits = Profile::reference().trajectory;
    let text = |v: Option<&KineticVerdict>, n: usize| -> Vec<String> {
        ui::trajectory::verdict_lines(v, &limits, n)
            .iter()
            .map(ToString::to_string)
            .collect()
    };
    let pass = fixed_verdict(true);
    let fail = fixed_verdict(false);
    let mut undecided = fixed_verdict(true);
    undecided.outcome =
        KineticOutcome::Undecided("3 poses in the segment, the checks need 5".into());
    undecided.poses = 3;
    let mut waiting = fixed_verdict(true);
    waiting.outcome = KineticOutcome::Waiting;
    let mut ended = fixed_verdict(true);
    ended.ended = true;
    let all = [
        ("none", text(None, 5)),
        ("pass", text(Some(&pass), 5)),
        ("fail", text(Some(&fail), 5)),
        ("undecided", text(Some(&undecided), 5)),
        ("waiting", text(Some(&waiting), 5)),
        ("ended", text(Some(&ended), 5)),
        ("fail, compact", text(Some(&fail), 2)),
    ];
    let shown = all
        .iter()
        .map(|(n, l)| format!("{n}:\n{}", l.join("\n")))
        .collect::<Vec<_>>()
        .join("\n");
    insta::assert_snapshot!("trajectory_verdicts", shown);
    // the compact panel's 38 columns hold every line but a reason's and the label's
    for (name, lines) in &all {
        for l in lines
            .iter()
            .filter(|l| !l.contains("the checks need") && !l.contains("flexion"))
        {
            assert!(l.chars().count() <= 38, "{name}: {l:?}");
        }
    }
    assert!(text(Some(&pass), 1)[0].contains("PASS"));
    assert!(text(Some(&fail), 1)[0].contains("FAIL") && text(Some(&fail), 1)[0].contains("asym"));
}

#[test]
fn a_source_that_annotates_keeps_the_sweep_keys() {
    use kneebench::analysis::GroundTruth;
    use kneebench::protocol::Setting;
    let mut frame = fixed_frame(130, 30.0);
    frame.truth = GroundTruth::Setting(Setting {
        pitch_deg: Some(30.0),
        yaw_deg: Some(-5.0),
        tx_mm: Some(10.0),
        label: Some("p30 y-5 t10".into()),
        ..Setting::default()
    });
    let source_snapshot = |seq: u32| {
        let mut f = fixed_frame(seq, 30.0);
        f.truth = frame.truth.clone();
        let mut snap = fixed_snapshot(f, u64::from(seq));
        snap.source_annotates = true;
        snap.annotations_refused = 1;
        Arc::new(snap)
    };
    let mut app = App::new(Profile::reference(), source_snapshot(130), 100);
    // three more frames under the source's setting, two of them seen by the screen
    app.on_snapshot(source_snapshot(131));
    app.on_snapshot(source_snapshot(133));
    assert_eq!(app.frames_under_truth, 4);
    for c in ['s', 'a', 'k', 'u', 'm'] {
        let effects = app.on_event(&key(KeyCode::Char(c)));
        assert!(effects.is_empty(), "{c}: {effects:?}");
        assert_eq!(app.mode, Mode::Normal, "{c}");
        assert_eq!(
            app.message.as_deref(),
            Some(ui::app::SOURCE_OWNS_TRUTH),
            "{c}"
        );
    }
    assert_eq!(app.sweep.counts(), (0, 0), "nothing skipped");
    insta::assert_snapshot!(
        "platform_source_annotates",
        panel(40, 12, |a, b| ui::platform::render(&app, a, b))
    );
}
