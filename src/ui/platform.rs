//! The test platform: the sweep plan from the profile's grid, the setting to dial
//! next, the entry form for the scale readings, the capture progress of the setting,
//! the live error summary (the paper's Table 2 plus RMS) per axis, and the rig as
//! registered so far (its seat off the nominal one, its scales' zero offsets).

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget};

use crate::analysis::{GroundTruth, Quantity};
use crate::pose::seat::Rig;

use super::format::{count, fixed, signed};
use super::{App, Mode};

/// The summary's rows in the order shown: the platform's axes first (they are what a
/// sweep measures), then the fixed ones, then forces when settings carry loads.
const ROWS: [Quantity; 9] = [
    Quantity::Pitch,
    Quantity::Yaw,
    Quantity::Tx,
    Quantity::Roll,
    Quantity::Ty,
    Quantity::Tz,
    Quantity::Medial,
    Quantity::Lateral,
    Quantity::Imbalance,
];

fn summary_lines(app: &App, width: u16, rows: usize) -> Vec<Line<'static>> {
    let s = &app.snap.summary;
    let wide = width >= 60;
    let head = if wide {
        format!(
            "{:<9} {:>6} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} unit",
            "error", "n", "max|e|", "mean|e|", "mean", "std", "rms", "worst"
        )
    } else {
        format!(
            "{:<7}{:>5} {:>6} {:>6} {:>6}",
            "error", "n", "max|e|", "mean", "rms"
        )
    };
    let mut out = vec![Line::from(head).bold()];
    // the no-pose count only when the axes still fit with it
    let reserve = usize::from(rows >= 6);
    for q in ROWS {
        if out.len() >= rows.saturating_sub(reserve).max(1) {
            break;
        }
        if q.is_force() && !s.settings_with_loads {
            continue;
        }
        let st = s.get(q).summary();
        let line = if wide {
            format!(
                "{:<9} {} {} {} {} {} {} {} {}",
                q.name(),
                count(st.map_or(0, |x| x.n), 6),
                fixed(st.map(|x| x.max_abs), 7, 3),
                fixed(st.map(|x| x.mean_abs), 7, 3),
                signed(st.map(|x| x.mean), 7, 3),
                fixed(st.and_then(|x| x.std), 7, 3),
                fixed(st.map(|x| x.rms), 7, 3),
                signed(st.map(|x| x.worst), 7, 3),
                q.unit()
            )
        } else {
            let name = if q == Quantity::Imbalance {
                "imbal."
            } else {
                q.name()
            };
            format!(
                "{name:<7}{} {} {} {} {}",
                count(st.map_or(0, |x| x.n), 5),
                fixed(st.map(|x| x.max_abs), 6, 2),
                signed(st.map(|x| x.mean), 6, 2),
                fixed(st.map(|x| x.rms), 6, 2),
                q.unit()
            )
        };
        out.push(Line::from(line));
    }
    if reserve == 0 {
        return out;
    }
    out.push(Line::from(format!(
        "no pose {} of {} frames under settings",
        count(s.no_pose, 6),
        s.frames_under_settings
    )));
    // the rig as registered so far, below the summary while it fits
    let room = rows.saturating_sub(out.len());
    out.extend(rig_lines(&app.snap.rig, wide).into_iter().take(room));
    out
}

/// The running registration of the rig: its seat off the nominal one, and its
/// scales' zero offsets (`-` until enough frames are in).
fn rig_lines(rig: &Rig, wide: bool) -> Vec<Line<'static>> {
    let v = |name: &str| rig.get(name).and_then(|q| q.estimate);
    let f = |name: &str| {
        if wide {
            signed(v(name), 7, 3)
        } else {
            signed(v(name), 6, 2)
        }
    };
    let (seat, zero) = if wide {
        (
            format!(
                "rig seat  roll {} deg ty {} tz {} mm",
                f("roll"),
                f("ty"),
                f("tz")
            ),
            format!(
                "rig zero  pitch {} yaw {} deg tx {} mm",
                f("pitch0"),
                f("yaw0"),
                f("tx0")
            ),
        )
    } else {
        (
            format!(
                "rig seat (°, mm)    φ {} ty {} tz {}",
                f("roll"),
                f("ty"),
                f("tz")
            ),
            format!(
                "rig zero (°, °, mm) p {} y {} tx {}",
                f("pitch0"),
                f("yaw0"),
                f("tx0")
            ),
        )
    };
    vec![Line::from(seat), Line::from(zero)]
}

/// The head lines while the source drives its own platform (a simulator's plan, a
/// replayed capture): what is in force, from the stream's own annotations.
fn source_lines(app: &App, width: u16) -> (Line<'static>, Line<'static>, Line<'static>) {
    let truth = app.snap.last_frame.as_ref().map(|f| &f.truth);
    let now = match truth {
        Some(GroundTruth::Setting(s)) => {
            // the words in full where they fit
            let (lead, pitch, pitch_unit, yaw) = if width >= 50 {
                ("in force ", "pitch", " deg", "yaw")
            } else {
                ("set ", "p", "", "y")
            };
            Line::from(vec![
                Span::raw(lead),
                Span::raw(format!(
                    "{pitch} {}{pitch_unit} {yaw} {} deg tx {} mm",
                    signed(s.pitch_deg, 6, 1),
                    signed(s.yaw_deg, 5, 1),
                    signed(s.tx_mm, 5, 1)
                ))
                .bold(),
            ])
        }
        Some(GroundTruth::Moving(label)) => Line::from(format!(
            "moving   {}",
            label.as_deref().unwrap_or("(no label)")
        )),
        Some(GroundTruth::None) | None => Line::from("no ground truth in force".to_owned()),
    };
    let refused = match app.snap.annotations_refused {
        0 => String::new(),
        n => format!(" · {n} refused"),
    };
    (
        Line::from("plan — the source runs its own".to_owned()),
        now,
        Line::from(vec![
            Span::raw("source-driven").yellow(),
            Span::raw(format!(
                " {} frames{refused}",
                count(app.frames_under_truth, 5)
            )),
        ]),
    )
}

/// Draws the panel.
pub fn render(app: &App, area: Rect, buf: &mut Buffer) {
    let block = super::panel("test platform");
    let inner = block.inner(area);
    block.render(area, buf);
    let sw = &app.sweep;
    let (done, skipped) = sw.counts();
    let n = sw.plan.len();
    let next = match sw.next {
        Some(i) => {
            let (p, y, t) = sw.plan[i];
            let dial = if inner.width >= 50 {
                format!(
                    "pitch {} deg yaw {} deg tx {} mm",
                    signed(Some(p), 4, 0),
                    signed(Some(y), 4, 0),
                    signed(Some(t), 4, 0)
                )
            } else {
                format!(
                    "p {} y {} deg tx {} mm",
                    signed(Some(p), 4, 0),
                    signed(Some(y), 3, 0),
                    signed(Some(t), 3, 0)
                )
            };
            Line::from(vec![
                Span::raw(format!("next #{:<4}", i + 1)),
                Span::raw(dial).bold(),
            ])
        }
        None => Line::from("next —  every setting of the plan is taken".to_owned()),
    };
    let plan = Line::from(format!(
        "plan {n} settings · done {} · skipped {}",
        count(done as u64, 4),
        count(skipped as u64, 4)
    ));
    let progress = match &sw.active {
        Some(a) => {
            let frac = (a.frames as f64 / sw.frames_per_setting as f64).clamp(0.0, 1.0);
            let w = 10usize;
            let filled = (frac * w as f64).round() as usize;
            Line::from(vec![
                Span::raw("capture "),
                Span::styled(
                    format!("{}{}", "█".repeat(filled), "░".repeat(w - filled)),
                    Style::new().green(),
                ),
                Span::raw(format!(
                    " {}/{} frames {}",
                    count(a.frames, 4),
                    sw.frames_per_setting,
                    a.setting.label.as_deref().unwrap_or("")
                )),
            ])
        }
        None => Line::from("capture idle (s starts the next)".dark_gray()),
    };
    let (plan, next, progress) = if app.snap.source_annotates {
        source_lines(app, inner.width)
    } else {
        (plan, next, progress)
    };
    let [top, form, rest] = Layout::vertical([
        Constraint::Length(if inner.height >= 16 { 3 } else { 2 }),
        Constraint::Length(4),
        Constraint::Min(0),
    ])
    .areas(inner);
    let head = if top.height >= 3 {
        vec![plan, next, progress]
    } else {
        vec![next, progress]
    };
    Paragraph::new(head).render(top, buf);
    app.form.render(form, buf, app.mode == Mode::Form);
    if app.snap.source_annotates && app.mode != Mode::Form && form.height > 0 {
        let hint = Rect::new(form.x, form.bottom() - 1, form.width, 1);
        ratatui::widgets::Clear.render(hint, buf);
        Line::from("s a k u m: for a platform you drive".dim()).render(hint, buf);
    }
    Paragraph::new(summary_lines(app, rest.width, rest.height as usize)).render(rest, buf);
}
