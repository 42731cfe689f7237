//! The kinetic trajectory of P (the femoral point the profile names) in the spacer
//! frame C: side view YOZ and top view XOY, scaled to the points, with the verdict.
//! The views plot the poses the verdict judged (the current or last kinetic segment);
//! before any kinetic motion, the recent poses.
//!
//! Under the views, the paper's verdict (Section 4.4) over the current kinetic segment
//! as the live path judged it ([`crate::analysis::KineticVerdict`]): `PASS` / `FAIL`,
//! which checks failed, and their numbers as `value/limit` — P's largest distance
//! from the `YOZ` plane, its RMS about the smoothing fit (and the RMS jerk, with its
//! limit when the profile sets one) — then the poses, the time and the smoothing
//! window they were judged over.

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Points};
use ratatui::widgets::{Block, Borders, Widget};

use crate::analysis::{KineticOutcome, KineticVerdict};
use crate::profile::TrajectorySection;

use super::App;
use super::format::{count, fixed};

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

fn view(points: &[[f64; 3]], a: usize, b: usize, name: &str, area: Rect, buf: &mut Buffer) {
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
    // three columns a bound (P stays within a few cm of C's origin), so the line
    // fits the compact panel's half and never changes width
    let lo = |v: f64| fixed(Some(v), 3, 0);
    let hi = |v: f64| format!("{:<3}", fixed(Some(v), 3, 0).trim_start());
    Line::from(format!(
        "{}{}…{}{}{}…{}mm",
        axes[a],
        lo(xs[0]),
        hi(xs[1]),
        axes[b],
        lo(ys[0]),
        hi(ys[1])
    ))
    .dark_gray()
    .render(scale, buf);
}

/// The verdict's lines, at most `rows`, each fitting 38 columns (the compact panel)
/// but a reason's or the segment's label (the last line).
#[must_use]
pub fn verdict_lines(
    verdict: Option<&KineticVerdict>,
    limits: &TrajectorySection,
    rows: usize,
) -> Vec<Line<'static>> {
    let Some(v) = verdict else {
        return vec![Line::from("verdict  —   no frame yet").dark_gray()];
    };
    let ended = if v.ended { " (ended)" } else { "" };
    let mut out = match &v.outcome {
        KineticOutcome::Waiting => {
            vec![Line::from("verdict  —   no kinetic motion yet").dark_gray()]
        }
        KineticOutcome::Undecided(why) => vec![
            Line::from(format!("verdict  —  undecided{ended}")).dark_gray(),
            Line::from(why.clone()).dark_gray(),
        ],
        KineticOutcome::Report(r) => {
            let word = if r.ok() {
                Span::raw("PASS").green().bold()
            } else {
                Span::raw("FAIL").red().bold()
            };
            let sym = if r.symmetric { " sym " } else { " asym" };
            let smooth = if r.smooth { " smooth" } else { " rough " };
            let jerk = match limits.jerk_max_mm_s3 {
                Some(j) => format!(
                    "jerk {}/{} mm/s³",
                    fixed(Some(r.jerk_rms_mm_s3), 7, 0),
                    fixed(Some(j), 7, 0)
                ),
                None => format!(
                    "jerk {} mm/s³ (no limit)",
                    fixed(Some(r.jerk_rms_mm_s3), 7, 0)
                ),
            };
            vec![
                Line::from(vec![
                    Span::raw("verdict "),
                    word,
                    Span::raw(sym),
                    Span::raw(smooth),
                    Span::raw(ended),
                ]),
                Line::from(format!(
                    "|x| {}/{} rms {}/{} mm",
                    fixed(Some(r.symmetry_max_abs_x_mm), 5, 2),
                    fixed(Some(limits.symmetry_max_mm), 4, 2),
                    fixed(Some(r.smoothness_rms_mm), 5, 3),
                    fixed(Some(limits.smoothness_max_rms_mm), 5, 3),
                )),
                Line::from(jerk),
            ]
        }
    };
    if !matches!(v.outcome, KineticOutcome::Waiting) {
        out.push(
            Line::from(format!(
                "{} poses {} s · window {} s",
                count(v.poses as u64, 4),
                fixed(Some(v.span_s), 5, 1),
                fixed(Some(v.window_s), 4, 2)
            ))
            .dark_gray(),
        );
    }
    out.push(
        Line::from(
            v.label
                .clone()
                .unwrap_or_else(|| "unannotated motion".into()),
        )
        .dark_gray(),
    );
    out.truncate(rows.max(1));
    out
}

/// Draws the panel: the verdict's window when there is one, else the recent poses.
pub fn render(app: &App, area: Rect, buf: &mut Buffer) {
    let verdict = app.snap.kinetic.as_deref();
    let (points, what): (Vec<[f64; 3]>, &str) = match verdict {
        Some(v) if !v.points.is_empty() => (v.points.clone(), "segment"),
        _ => (app.trajectory.iter().copied().collect(), "recent "),
    };
    let block = super::panel(&format!(
        "trajectory of P · {} {} poses",
        what,
        count(points.len() as u64, 3)
    ));
    let inner = block.inner(area);
    block.render(area, buf);
    // the verdict gets two lines in the compact panel, five where there is room
    let rows = if inner.height >= 16 { 5 } else { 2 };
    let [views, verdict_area] =
        Layout::vertical([Constraint::Min(3), Constraint::Length(rows)]).areas(inner);
    let [yoz, xoy] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(views);
    view(&points, 1, 2, "YOZ", yoz, buf);
    view(&points, 0, 1, "XOY", xoy, buf);
    let lines = verdict_lines(verdict, &app.profile.trajectory, usize::from(rows));
    ratatui::widgets::Paragraph::new(lines).render(verdict_area, buf);
}
