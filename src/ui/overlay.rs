//! The key line, the help overlay and the quit confirmation.

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Flex, Layout, Rect};
use ratatui::style::Stylize;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Clear, Paragraph, Widget, Wrap};

use super::{App, Mode};

/// Every key, with what it does.
pub const KEYS: [(&str, &str); 15] = [
    ("?", "this help (any key closes it)"),
    ("q", "quit (asks first while recording or sweeping)"),
    ("Ctrl-C", "quit now (the recording is finished cleanly)"),
    ("r", "start / stop recording a capture"),
    ("space", "pause / resume a replay"),
    (".", "step a replay by one frame"),
    ("+ / -", "replay faster / slower"),
    ("s", "start the next setting: enter the scale readings"),
    ("k", "skip the setting"),
    ("u", "redo the last setting taken or skipped"),
    ("a", "annotate a setting off the plan"),
    ("m", "annotate: the platform is moving"),
    ("v", "camera: pre-processed (MSR) / undistorted / raw G"),
    ("Tab", "compact: platform / camera / trajectory / contact"),
    ("Esc", "close the form or this help"),
];

/// The line of keys at the bottom.
pub fn keys(app: &App, area: Rect, buf: &mut Buffer) {
    let text = match app.mode {
        Mode::Form => " Tab field · Enter annotate · Esc cancel",
        Mode::ConfirmQuit => " y quit · any other key stays",
        Mode::Help => " any key closes the help",
        // the compact camera panel: its own key instead of redo
        Mode::Normal if area.width < 120 && app.compact_view == super::CompactView::Camera => {
            " ? help · q quit · r rec · space pause · s start · k skip · v picture · Tab view"
        }
        Mode::Normal if area.width < 120 => {
            " ? help · q quit · r rec · space pause · s start · k skip · u redo · Tab view"
        }
        Mode::Normal => {
            " ? help · q quit · r rec · space pause · . step · +/- speed · s start · k skip · u redo · a annotate · m moving · v camera · Tab view"
        }
    };
    Line::from(text).dark_gray().render(area, buf);
}

fn centred(area: Rect, width: u16, height: u16) -> Rect {
    let [v] = Layout::vertical([Constraint::Length(height.min(area.height))])
        .flex(Flex::Center)
        .areas(area);
    let [h] = Layout::horizontal([Constraint::Length(width.min(area.width))])
        .flex(Flex::Center)
        .areas(v);
    h
}

/// The help overlay.
pub fn help(_app: &App, area: Rect, buf: &mut Buffer) {
    let r = centred(area, 66, KEYS.len() as u16 + 2);
    Clear.render(r, buf);
    let lines: Vec<Line> = KEYS
        .iter()
        .map(|(k, what)| {
            Line::from(vec![
                Span::raw(format!(" {k:>7}  ")).bold(),
                Span::raw(*what),
            ])
        })
        .collect();
    Paragraph::new(lines)
        .block(super::panel("keys"))
        .render(r, buf);
}

/// "Really quit?" while a recording or a sweep runs.
pub fn confirm_quit(app: &App, area: Rect, buf: &mut Buffer) {
    let mut why = Vec::new();
    if let Some(p) = &app.snap.recording {
        why.push(format!("recording to {}", p.display()));
    }
    if app.sweep.running() {
        let (done, skipped) = app.sweep.counts();
        why.push(format!(
            "sweep running: {done} done, {skipped} skipped of {}",
            app.sweep.plan.len()
        ));
    }
    let r = centred(area, 60, 6);
    Clear.render(r, buf);
    let mut lines: Vec<Line> = why.into_iter().map(Line::from).collect();
    lines.push(Line::from(""));
    lines.push(Line::from("quit? y = yes, any other key = no").bold());
    Paragraph::new(lines)
        .wrap(Wrap { trim: true })
        .block(super::panel("quit"))
        .render(r, buf);
}
