//! The console's state machine: quitting, the sweep (start, capture, skip, redo), the
//! entry form's validation, and what the screen counts.

use crate::support::ui as ui_support;

use std::sync::Arc;

use kneebench::analysis::GroundTruth;
use kneebench::profile::Profile;
use kneebench::protocol::{Annotation, Setting};
use kneebench::ui::app::SettingState;
use kneebench::ui::{App, Effect, Mode};
use ratatui::crossterm::event::{Event, KeyCode, KeyEvent, KeyModifiers};

use ui_support::{fixed_frame, fixed_snapshot};

fn key(c: KeyCode) -> Event {
    Event::Key(KeyEvent::new(c, KeyModifiers::NONE))
}

fn ch(c: char) -> Event {
    key(KeyCode::Char(c))
}

fn type_text(app: &mut App, s: &str) {
    for c in s.chars() {
        app.on_event(&ch(c));
    }
}

fn idle_app(frames_per_setting: u64) -> App {
    let mut snap = fixed_snapshot(fixed_frame(1, 0.0), 1);
    snap.recording = None;
    App::new(Profile::reference(), Arc::new(snap), frames_per_setting)
}

/// A new snapshot with one more frame, taken under `truth`.
fn next_frame(app: &mut App, truth: GroundTruth) -> Vec<Effect> {
    let n = app.snap.frames + 1;
    let mut f = fixed_frame(n as u32, 10.0);
    f.truth = truth;
    let mut s = fixed_snapshot(f, n);
    s.recording.clone_from(&app.snap.recording);
    app.on_snapshot(Arc::new(s))
}

#[test]
fn quit_asks_only_while_recording_or_sweeping() {
    let mut app = idle_app(3);
    assert_eq!(app.on_event(&ch('q')), vec![Effect::Quit]);

    let mut app = App::new(
        Profile::reference(),
        Arc::new(fixed_snapshot(fixed_frame(1, 0.0), 1)),
        3,
    );
    assert!(app.recording());
    assert!(app.on_event(&ch('q')).is_empty());
    assert_eq!(app.mode, Mode::ConfirmQuit);
    assert!(app.on_event(&ch('n')).is_empty(), "any other key stays");
    assert_eq!(app.mode, Mode::Normal);
    app.on_event(&ch('q'));
    assert_eq!(app.on_event(&ch('y')), vec![Effect::Quit]);
    let ctrl_c = Event::Key(KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL));
    assert_eq!(
        app.on_event(&ctrl_c),
        vec![Effect::Quit],
        "Ctrl-C never asks"
    );
}

#[test]
fn recording_key_toggles() {
    let mut app = idle_app(3);
    assert_eq!(app.on_event(&ch('r')), vec![Effect::StartRecording]);
    let mut s = (*app.snap).clone();
    s.recording = Some("captures/x.kcap".into());
    app.on_snapshot(Arc::new(s));
    assert_eq!(app.on_event(&ch('r')), vec![Effect::StopRecording]);
}

#[test]
fn a_setting_is_started_captured_and_moved_off() {
    let mut app = idle_app(3);
    let (p, y, t) = app.sweep.plan[0];
    assert!(app.on_event(&ch('s')).is_empty());
    assert_eq!(app.mode, Mode::Form);
    // the form is prefilled with the plan's values: Enter takes them
    let effects = app.on_event(&key(KeyCode::Enter));
    let expected = Setting {
        pitch_deg: Some(p),
        yaw_deg: Some(y),
        tx_mm: Some(t),
        label: Some(format!("p{p} y{y} t{t}")),
        ..Setting::default()
    };
    assert_eq!(
        effects,
        vec![Effect::Annotate(Annotation::Setting(expected.clone()))]
    );
    assert_eq!(app.mode, Mode::Normal);
    assert!(app.sweep.running());
    // frames under another truth do not count
    assert!(next_frame(&mut app, GroundTruth::None).is_empty());
    assert_eq!(app.sweep.active.as_ref().unwrap().frames, 0);
    assert!(next_frame(&mut app, GroundTruth::Setting(expected.clone())).is_empty());
    assert!(next_frame(&mut app, GroundTruth::Setting(expected.clone())).is_empty());
    let done = next_frame(&mut app, GroundTruth::Setting(expected));
    assert_eq!(
        done,
        vec![Effect::Annotate(Annotation::Moving {
            label: Some("platform moving".into())
        })]
    );
    assert_eq!(app.sweep.state[0], SettingState::Done);
    assert_eq!(app.sweep.next, Some(1));
    assert!(app.sweep.active.is_none());
    assert_eq!(app.sweep.counts(), (1, 0));
}

#[test]
fn skip_and_redo() {
    let mut app = idle_app(3);
    app.on_event(&ch('k'));
    app.on_event(&ch('k'));
    assert_eq!(
        app.sweep.state[..3],
        [
            SettingState::Skipped,
            SettingState::Skipped,
            SettingState::Pending
        ]
    );
    assert_eq!(app.sweep.next, Some(2));
    app.on_event(&ch('u'));
    assert_eq!(app.sweep.state[1], SettingState::Pending);
    assert_eq!(
        app.sweep.next,
        Some(1),
        "redo goes back to the last one taken"
    );
    // skipping the setting being captured moves the platform off it
    app.on_event(&ch('s'));
    app.on_event(&key(KeyCode::Enter));
    let e = app.on_event(&ch('k'));
    assert!(
        matches!(e.as_slice(), [Effect::Annotate(Annotation::Moving { .. })]),
        "{e:?}"
    );
    assert_eq!(app.sweep.state[1], SettingState::Skipped);
}

#[test]
fn the_form_refuses_bad_readings() {
    let mut app = idle_app(3);
    app.on_event(&ch('a'));
    assert_eq!(app.mode, Mode::Form);
    let enter = |app: &mut App| app.on_event(&key(KeyCode::Enter));
    assert!(enter(&mut app).is_empty());
    assert_eq!(app.form.error.as_deref(), Some("pitch is required (deg)"));
    type_text(&mut app, "3o");
    assert!(enter(&mut app).is_empty());
    assert_eq!(
        app.form.error.as_deref(),
        Some("pitch \"3o\" is not a number")
    );
    app.on_event(&key(KeyCode::Backspace));
    app.on_event(&key(KeyCode::Backspace));
    type_text(&mut app, "500");
    app.on_event(&key(KeyCode::Tab));
    type_text(&mut app, "-5");
    app.on_event(&key(KeyCode::Tab));
    type_text(&mut app, "10");
    assert!(enter(&mut app).is_empty());
    let e = app.form.error.clone().unwrap();
    assert!(
        e.starts_with("pitch \"500\" deg is outside the platform's range"),
        "{e}"
    );
    // fix pitch, then a negative load
    app.on_event(&key(KeyCode::BackTab));
    app.on_event(&key(KeyCode::BackTab));
    for _ in 0..3 {
        app.on_event(&key(KeyCode::Backspace));
    }
    type_text(&mut app, "30");
    for _ in 0..3 {
        app.on_event(&key(KeyCode::Tab));
    }
    type_text(&mut app, "-1");
    assert!(enter(&mut app).is_empty());
    let e = app.form.error.clone().unwrap();
    assert!(e.starts_with("medial load \"-1\" N is outside"), "{e}");
    app.on_event(&key(KeyCode::Backspace));
    app.on_event(&key(KeyCode::Backspace));
    type_text(&mut app, "40");
    app.on_event(&key(KeyCode::Tab));
    type_text(&mut app, "35.5");
    let effects = enter(&mut app);
    let [Effect::Annotate(Annotation::Setting(s))] = effects.as_slice() else {
        panic!("{effects:?}")
    };
    assert_eq!(
        (s.pitch_deg, s.yaw_deg, s.tx_mm),
        (Some(30.0), Some(-5.0), Some(10.0))
    );
    assert_eq!((s.medial_n, s.lateral_n), (Some(40.0), Some(35.5)));
    assert_eq!(s.label.as_deref(), Some("p30 y-5 t10"));
    assert!(
        app.sweep.active.as_ref().unwrap().index.is_none(),
        "off the plan"
    );
}

#[test]
fn frames_the_screen_never_showed_are_counted() {
    let mut app = idle_app(3);
    next_frame(&mut app, GroundTruth::None);
    assert_eq!(app.frames_skipped, 0);
    let n = app.snap.frames + 5;
    app.on_snapshot(Arc::new(fixed_snapshot(fixed_frame(n as u32, 1.0), n)));
    assert_eq!(app.frames_skipped, 4);
    assert_eq!(app.pose_history[0].len(), 2);
    assert_eq!(app.trajectory.len(), 2);
}

#[test]
fn replay_keys_need_a_replay() {
    let mut app = idle_app(3);
    app.on_event(&ch(' '));
    assert_eq!(
        app.message.as_deref(),
        Some("pause, step and speed work on a replay only")
    );
}
