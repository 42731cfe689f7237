//! The kinetic trajectory of P (the femoral point the profile names) in the spacer
//! frame C: side view YOZ and top view XOY, scaled to the points, with the verdict.
//!
//! The symmetry / smoothness verdict needs the trajectory analysis stage, which this
//! build does not have: the panel says so rather than guessing.

use std::collections::VecDeque;

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::Line;
use ratatui::widgets::canvas::{Canvas, Points};
use ratatui::widgets::{Block, Borders, Widget};

use super::App;

/// Bounds of one coordinate with a margin, at least `min_span` mm wide.
fn bounds(v: impl Iterator<Item = f64>, min_span: f64) -> [f64; 2] {
    let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    if !lo.is_finite() {
        return [-min_span / 2.0, min_span / 2.0];
    }
    let mid = f64::midpoint(lo, hi);
    let half = ((hi - lo) * 1.1).max(min_span) / 2.0;
    [mid - half, mid + half]
}

fn view(points: &VecDeque<[f64; 3]>, a: usize, b: usize, name: &str, area: Rect, buf: &mut Buffer) {
    let [area, scale] = Layout::vertical([Constraint::Min(2), Constraint::Length(1)]).areas(area);
    let xs = bounds(points.iter().map(|p| p[a]), 10.0);
    let ys = bounds(points.iter().map(|p| p[b]), 10.0);
    let coords: Vec<(f64, f64)> = points.iter().map(|p| (p[a], p[b])).collect();
    let last = coords.last().copied();
    let axes = ["x", "y", "z"];
    Canvas::default()
        .block(
            Block::new()
                .borders(Borders::TOP)
                .title(format!("{name} {}→ {}↑", axes[a], axes[b]))
                .dark_gray(),
        )
        .marker(Marker::Braille)
        .x_bounds(xs)
        .y_bounds(ys)
        .paint(move |ctx| {
            ctx.draw(&Points {
                coords: &coords,
                color: Color::Cyan,
            });
            if let Some(p) = last {
                ctx.draw(&Points {
                    coords: &[p],
                    color: Color::Yellow,
                });
            }
        })
        .render(area, buf);
    let r = |v: f64| format!("{v:.0}");
    Line::from(format!(
        "{} {}…{} {} {}…{} mm",
        axes[a],
        r(xs[0]),
        r(xs[1]),
        axes[b],
        r(ys[0]),
        r(ys[1])
    ))
    .dark_gray()
    .render(scale, buf);
}

/// Draws the panel.
pub fn render(app: &App, area: Rect, buf: &mut Buffer) {
    let block = super::panel(&format!(
        "trajectory of P · {} points",
        app.trajectory.len()
    ));
    let inner = block.inner(area);
    block.render(area, buf);
    let [views, verdict] =
        Layout::vertical([Constraint::Min(3), Constraint::Length(1)]).areas(inner);
    let [yoz, xoy] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(views);
    view(&app.trajectory, 1, 2, "YOZ", yoz, buf);
    view(&app.trajectory, 0, 1, "XOY", xoy, buf);
    Line::from("verdict —  (no trajectory stage yet)")
        .dark_gray()
        .render(verdict, buf);
}
