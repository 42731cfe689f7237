//! Who is talking (receiver and device identity, the source), the link's condition,
//! the recording, and the last message.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget};

use crate::link::LinkState;

use super::App;
use super::format::{bytes, count};

/// The link state as one coloured word (with the attempt while reconnecting); why it
/// is not streaming goes on the second line, where it has room.
fn link_span(state: &LinkState) -> Span<'static> {
    let word = match state {
        LinkState::Reconnecting { attempt, .. } => format!("reconnecting (attempt {attempt})"),
        LinkState::Lost(_) => "lost".to_owned(),
        other => other.to_string(),
    };
    let text = format!("● {word}");
    match state {
        LinkState::Streaming => Span::styled(text, Style::new().green().bold()),
        LinkState::Connecting | LinkState::Reconnecting { .. } => {
            Span::styled(text, Style::new().yellow().bold())
        }
        LinkState::Lost(_) => Span::styled(text, Style::new().red().bold()),
        LinkState::Stopped => Span::styled(text, Style::new().dark_gray()),
    }
}

/// Why the link is not connected, if it is not: after the source, so the port it
/// names already is left out of the reason (`serial port "/dev/x": …`).
fn link_reason(state: &LinkState, source: &str) -> Option<Span<'static>> {
    let port = source.split_once(' ').map_or(source, |(_, p)| p);
    let short = |r: &str| match r.rfind(port).filter(|_| !port.is_empty()) {
        Some(i) => r[i + port.len()..]
            .trim_start_matches(['"', ':', ' '])
            .to_owned(),
        None => r.to_owned(),
    };
    match state {
        LinkState::Reconnecting { reason, .. } => Some(Span::styled(
            format!(" ✗ {}", short(reason)),
            Style::new().yellow(),
        )),
        LinkState::Lost(why) => Some(Span::styled(
            format!(" ✗ {}", short(why)),
            Style::new().red(),
        )),
        _ => None,
    }
}

/// The two header lines.
#[must_use]
pub fn lines(app: &App) -> [Line<'static>; 2] {
    let s = &app.snap;
    let identity = match &s.info {
        Some(i) => format!(
            "rx {} fw {}.{}.{} · device {}",
            i.serial, i.firmware[0], i.firmware[1], i.firmware[2], i.device_id
        ),
        None => "rx — · device —".to_owned(),
    };
    let rec = match (&s.recording, &s.record_error) {
        (Some(p), _) => Span::styled(
            format!(
                "● REC {} {}",
                p.file_name().map_or_else(
                    || p.display().to_string(),
                    |f| f.to_string_lossy().into_owned()
                ),
                bytes(s.recorded_bytes)
            ),
            Style::new().red().bold(),
        ),
        (None, Some(e)) => Span::styled(format!("recording failed: {e}"), Style::new().red()),
        (None, None) => Span::styled("○ not recording", Style::new().dark_gray()),
    };
    // the link state last: its reason varies in length, and nothing follows it
    let first = Line::from(vec![
        Span::raw(identity).bold(),
        Span::raw("  "),
        rec,
        Span::raw("  "),
        link_span(&s.link_state),
    ]);
    let mut second = vec![Span::raw(s.source.clone()).cyan()];
    second.extend(link_reason(&s.link_state, &s.source));
    if let Some(r) = &app.replay {
        let (at, total) = r.progress();
        let state = if r.finished() {
            "ended"
        } else if r.paused() {
            "paused"
        } else {
            "playing"
        };
        second.push(Span::raw(format!(
            // the speed is 1/8 … 64: five columns at most ("0.125")
            " [{state:<7} {}/{total} ×{:<5}]",
            // as wide as the total, so the position never shifts what follows
            count(at, total.to_string().len()),
            r.speed()
        )));
    }
    if let Some(n) = &app.source_note {
        second.push(Span::raw(format!("  {n}")).yellow());
    }
    if let Some(m) = &app.message {
        second.push(Span::raw(format!("  » {m}")));
    }
    [first, Line::from(second)]
}

/// Draws the header: bordered in the wide layout, two bare lines in the compact one.
pub fn render(app: &App, area: Rect, buf: &mut Buffer, bordered: bool) {
    let p = Paragraph::new(lines(app).to_vec());
    if bordered {
        p.block(super::panel("kneebench")).render(area, buf);
    } else {
        p.render(area, buf);
    }
}
