//! The six force sensors: one bar each (0 to the sensor's range) labelled by its
//! position on the spacer, the medial and lateral sums, the imbalance on a centred
//! gauge with balance bands, and the centre of pressure.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget};

use crate::analysis::Forces;
use crate::profile::Profile;

use super::App;
use super::format::{fixed, signed};

/// The tight balance band surgeons aim for, N.
pub const BALANCED_N: f64 = 5.0;
/// The looser band: ±15 lbf, as surgeons quote it (1 lbf = 4.448 N).
pub const BALANCED_LB_N: f64 = 15.0 * 4.448_221_615;
/// Half the imbalance gauge's span, N: a little beyond the ±15 lb band.
pub const GAUGE_HALF_SPAN_N: f64 = 80.0;

/// A channel's label from where it sits: `M`/`L`, its number, and x,y in mm.
#[must_use]
pub fn channel_label(profile: &Profile, ch: usize) -> String {
    let c = &profile.force.channel[ch];
    let side = if profile.is_medial(ch) { 'M' } else { 'L' };
    format!("{side}{ch} {:+3.0},{:+3.0}", c.x_mm, c.y_mm)
}

/// The centre of pressure, mm in C: the force-weighted mean of the channel positions;
/// none while the load is under 1 N (the position of nothing is noise).
#[must_use]
pub fn centre_of_pressure(profile: &Profile, f: &Forces) -> Option<(f64, f64)> {
    // negative readings (sensor offset drift) would pull the mean outside the spacer
    let w: Vec<f64> = f.channel_n.iter().map(|x| x.max(0.0)).collect();
    let total: f64 = w.iter().sum();
    (total >= 1.0).then(|| {
        let ch = &profile.force.channel;
        let x = ch.iter().zip(&w).map(|(c, w)| c.x_mm * w).sum::<f64>() / total;
        let y = ch.iter().zip(&w).map(|(c, w)| c.y_mm * w).sum::<f64>() / total;
        (x, y)
    })
}

/// The band colour of an imbalance.
fn band_colour(imbalance: f64) -> Color {
    if imbalance.abs() <= BALANCED_N {
        Color::Green
    } else if imbalance.abs() <= BALANCED_LB_N {
        Color::Yellow
    } else {
        Color::Red
    }
}

/// The centred gauge: `lateral ◂ … ┼ … ▸ medial`, band edges at ±5 N (`╎`) and
/// ±15 lb (`┆`), the reading as `●` (`◀`/`▶` when off the scale).
#[must_use]
pub fn gauge(imbalance: Option<f64>, width: usize) -> Line<'static> {
    let w = width.max(9);
    let mut cells = vec!['─'; w];
    let half = (w - 1) as f64 / 2.0;
    let at = |n: f64| {
        ((half + n / GAUGE_HALF_SPAN_N * half).round() as isize).clamp(0, w as isize - 1) as usize
    };
    for b in [BALANCED_LB_N, -BALANCED_LB_N] {
        cells[at(b)] = '┆';
    }
    for b in [BALANCED_N, -BALANCED_N] {
        cells[at(b)] = '╎';
    }
    cells[at(0.0)] = '┼';
    let mut colour = Color::DarkGray;
    if let Some(i) = imbalance.filter(|i| i.is_finite()) {
        colour = band_colour(i);
        let c = if i > GAUGE_HALF_SPAN_N {
            '▶'
        } else if i < -GAUGE_HALF_SPAN_N {
            '◀'
        } else {
            '●'
        };
        cells[at(i.clamp(-GAUGE_HALF_SPAN_N, GAUGE_HALF_SPAN_N))] = c;
    }
    let s: String = cells.into_iter().collect();
    Line::from(Span::styled(s, Style::new().fg(colour)))
}

/// One bar of `width` cells for `v` out of `max`, with eighths.
fn bar(v: f64, max: f64, width: usize) -> String {
    const EIGHTHS: [char; 9] = [' ', '▏', '▎', '▍', '▌', '▋', '▊', '▉', '█'];
    let frac = (v / max).clamp(0.0, 1.0);
    let eighths = (frac * width as f64 * 8.0).round() as usize;
    (0..width)
        .map(|i| EIGHTHS[eighths.saturating_sub(i * 8).min(8)])
        .collect()
}

/// Draws the panel.
pub fn render(app: &App, area: Rect, buf: &mut Buffer) {
    let range = app.profile.force.range_n;
    let block = super::panel(&format!("forces 0–{range} N"));
    let inner = block.inner(area);
    block.render(area, buf);
    let forces = app.snap.last_frame.as_ref().and_then(|f| f.forces);
    let width = inner.width as usize;
    let bar_w = width.saturating_sub(11 + 9).max(1);
    let mut lines = Vec::new();
    for ch in 0..6 {
        let v = forces.map(|f| f.channel_n[ch]);
        let colour = if app.profile.is_medial(ch) {
            Color::Cyan
        } else {
            Color::Magenta
        };
        lines.push(Line::from(vec![
            Span::raw(format!("{} ", channel_label(&app.profile, ch))),
            Span::styled(
                bar(v.unwrap_or(0.0), range, bar_w),
                Style::new().fg(colour).on_black(),
            ),
            Span::raw(format!(" {} N", fixed(v, 5, 1))),
        ]));
    }
    let imb = forces.map(|f| f.imbalance_n());
    lines.push(Line::from(format!(
        "medial {} N  lateral {} N",
        fixed(forces.map(|f| f.medial_n), 6, 1),
        fixed(forces.map(|f| f.lateral_n), 6, 1)
    )));
    let side = match imb {
        Some(i) if i > BALANCED_N => "medial tight ",
        Some(i) if i < -BALANCED_N => "lateral tight",
        Some(_) => "balanced     ",
        None => "             ",
    };
    lines.push(Line::from(vec![
        Span::raw(format!("imbalance {} N ", signed(imb, 6, 1))),
        Span::styled(
            side,
            Style::new().fg(imb.map_or(Color::DarkGray, band_colour)),
        ),
    ]));
    lines.push(Line::from(vec![
        Span::raw("L "),
        gauge(imb, width.saturating_sub(4)).spans[0].clone(),
        Span::raw(" M"),
    ]));
    let cop = forces.and_then(|f| centre_of_pressure(&app.profile, &f));
    lines.push(Line::from(format!(
        "CoP x {} mm  y {} mm",
        signed(cop.map(|c| c.0), 6, 1),
        signed(cop.map(|c| c.1), 6, 1)
    )));
    Paragraph::new(lines).render(inner, buf);
}
