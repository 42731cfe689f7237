//! Snapshot tests of each panel and of the whole screen, at the compact (80×24) and
//! the wide (160×48) sizes, from fixed states built by hand.

mod ui_support;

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
    for (name, w, h) in SIZES {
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
fn camera_draws_the_control_points_of_the_frame_shown() {
    use kneebench::analysis::PoseOutcome;
    use kneebench::profile::ControlPointId;
    let with_points = |seq: u32| {
        let mut frame = fixed_frame(seq, 30.0);
        if let PoseOutcome::Pose(p) = &mut frame.outcome {
            p.points = vec![(
                ControlPointId {
                    pair: 3,
                    right: false,
                },
                100.0,
                90.0,
            )];
        }
        App::new(
            Profile::reference(),
            Arc::new(fixed_snapshot(frame, 120)),
            120,
        )
    };
    let text = |app: &App| {
        let b = panel(80, 30, |a, b| ui::camera::render(app, a, b));
        format!("{b}")
    };
    // the image in the fixed snapshot is of frame 120
    assert!(
        text(&with_points(120)).contains("3L"),
        "{}",
        text(&with_points(120))
    );
    assert!(
        !text(&with_points(119)).contains("3L"),
        "points of another frame are not drawn"
    );
}
