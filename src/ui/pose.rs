//! This frame's pose: θ, ψ, φ, tx, ty, tz with ±1σ, the control-point pairs used, the
//! reprojection error and the status, with a short history per axis.

use std::collections::VecDeque;

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Sparkline, Widget};

use crate::analysis::PoseOutcome;

use super::App;
use super::format::{count, fixed, signed};

/// The axes: name and unit, in the order of the history.
pub const AXES: [(&str, &str); 6] = [
    ("pitch", "deg"),
    ("yaw", "deg"),
    ("roll", "deg"),
    ("tx", "mm"),
    ("ty", "mm"),
    ("tz", "mm"),
];

/// Column where the histories start.
const HISTORY_AT: u16 = 27;

/// The history scaled for a sparkline: 1 (the lowest) to 8 (the highest), so a flat
/// history is a flat line and not nothing.
fn scaled(h: &VecDeque<f64>, width: usize) -> Vec<u64> {
    let tail: Vec<f64> = h.iter().rev().take(width).rev().copied().collect();
    let lo = tail.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = tail.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = (hi - lo).max(1e-9);
    tail.iter()
        .map(|v| 1 + ((v - lo) / span * 7.0).round() as u64)
        .collect()
}

/// Draws the panel.
pub fn render(app: &App, area: Rect, buf: &mut Buffer) {
    let block = super::panel("pose");
    let inner = block.inner(area);
    block.render(area, buf);
    let frame = app.snap.last_frame.as_ref();
    let pose = frame.and_then(|f| f.pose());
    let (status, why) = match frame.map(|f| &f.outcome) {
        // all as wide as "bad_frame", so what follows never moves
        None => (Span::raw("waiting  ").dark_gray(), None),
        Some(PoseOutcome::Pose(_)) => (Span::raw("ok       ").green().bold(), None),
        Some(PoseOutcome::NoPose(why)) => (Span::raw("no_pose  ").yellow(), Some(why.clone())),
        Some(PoseOutcome::BadFrame(why)) => (Span::raw("bad_frame").red(), Some(why.clone())),
    };
    let pairs = pose.map_or_else(
        || "—".to_owned(),
        |p| {
            p.pairs
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("-")
        },
    );
    let mut lines = vec![Line::from(vec![
        status,
        Span::raw(format!(
            " pairs {pairs:<9} rms {} px",
            fixed(pose.and_then(|p| p.rms_px), 5, 2)
        )),
    ])];
    let values: [Option<f64>; 6] = match pose {
        Some(p) => [
            Some(p.pitch_deg),
            Some(p.yaw_deg),
            Some(p.roll_deg),
            Some(p.t_mm[0]),
            Some(p.t_mm[1]),
            Some(p.t_mm[2]),
        ],
        None => [None; 6],
    };
    for (i, (name, unit)) in AXES.iter().enumerate() {
        let sigma = pose.and_then(|p| p.sigma).map(|s| s[i]);
        lines.push(Line::from(vec![
            Span::raw(format!("{name:<5} ")),
            Span::raw(signed(values[i], 7, 2)).bold(),
            Span::raw(format!(" ±{} {unit}", fixed(sigma, 4, 2))),
        ]));
    }
    if let Some(w) = why {
        lines.push(Line::from(w).yellow());
    }
    if let Some(f) = frame {
        lines.push(Line::from(
            format!(
                "frame {}  t {} s",
                count(u64::from(f.header.frame_seq), 7),
                fixed(Some(f.header.device_time_us as f64 * 1e-6), 9, 3)
            )
            .dark_gray(),
        ));
    }
    Paragraph::new(lines).render(inner, buf);
    if inner.width > HISTORY_AT + 4 {
        let w = inner.width - HISTORY_AT - 1;
        for (i, h) in app.pose_history.iter().enumerate() {
            let y = inner.y + 1 + i as u16;
            if y >= inner.bottom() || h.is_empty() {
                continue;
            }
            let data = scaled(h, w as usize);
            Sparkline::default()
                .data(&data)
                .max(8)
                .style(Style::new().cyan())
                .render(Rect::new(inner.x + HISTORY_AT + 1, y, w, 1), buf);
        }
    }
}
