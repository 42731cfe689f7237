//! The console: a ratatui dashboard over the live path (a receiver, a replayed capture,
//! or the simulator), one file per panel, drawn as a pure function of [`App`].
//!
//! Wide layout (from 120×40):
//!
//! ```text
//! ┌ kneebench ─────────────────────────────────────────────────────────────────────┐
//! │ receiver · device · link state · recording · frame                             │
//! │ source · replay position / speed · last message                                │
//! └────────────────────────────────────────────────────────────────────────────────┘
//! ┌ link ──────────────────┐┌ forces 0–45 N ──────────────┐┌ pose ──────────────────┐
//! │ device / host fps      ││ six bars by position        ││ status, pairs, rms     │
//! │ RSSI + sparkline       ││ medial / lateral sums       ││ θ ψ φ tx ty tz ±1σ     │
//! │ loss, CRC, dropped,    ││ imbalance gauge, bands      ││ with a history each    │
//! │ missing, lost rows     ││ centre of pressure          ││                        │
//! └────────────────────────┘└─────────────────────────────┘└────────────────────────┘
//! ┌ camera ────────────────┐┌ trajectory of P ────────────┐┌ test platform ─────────┐
//! │ MSR / undistorted / G  ││ YOZ        │ XOY            ││ plan, next, progress   │
//! │ half-blocks, points on ││            │                ││ scale readings form    │
//! └────────────────────────┘│                             ││ error summary per axis │
//! ┌ contact ≤0.5 mm ───────┐│                             ││                        │
//! │ gap maps, + centroid,  ││                             ││                        │
//! │ × centre of pressure   ││                             ││                        │
//! │ M/L area, gap, check   ││ verdict, value/limit        ││                        │
//! └────────────────────────┘└─────────────────────────────┘└────────────────────────┘
//!  keys
//! ```
//!
//! Compact layout (80×24 and anything smaller than wide): a two-line header, link and
//! forces on the left, pose and one switchable panel (test platform, camera,
//! trajectory or contact: `Tab`) on the right, one line of keys.

pub mod app;
pub mod camera;
pub mod contact;
pub mod forces;
pub mod form;
pub mod format;
pub mod graphics;
pub mod header;
pub mod link;
pub mod overlay;
pub mod platform;
pub mod pose;
pub mod replay;
pub mod run;
pub mod trajectory;

pub use app::{App, CompactView, Effect, Mode};
pub use replay::{ReplayConnector, ReplayControl};
pub use run::{ConsoleOptions, run};

use ratatui::Frame;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Style, Stylize};
use ratatui::symbols;
use ratatui::widgets::{Block, Borders, Widget};

/// Whether `area` gets the wide layout.
#[must_use]
pub fn is_wide(area: Rect) -> bool {
    area.width >= 120 && area.height >= 40
}

/// Draws the whole screen.
pub fn draw(frame: &mut Frame<'_>, app: &App) {
    frame.render_widget(app, frame.area());
}

/// A panel's frame with its title.
pub(crate) fn panel(title: &str) -> Block<'static> {
    Block::new()
        .borders(Borders::ALL)
        .border_set(symbols::border::ROUNDED)
        .border_style(Style::new().dark_gray())
        .title(format!(" {title} ").bold())
}

impl Widget for &App {
    fn render(self, area: Rect, buf: &mut Buffer) {
        if is_wide(area) {
            let [head, top, bottom, keys] = Layout::vertical([
                Constraint::Length(4),
                Constraint::Length(14),
                Constraint::Min(10),
                Constraint::Length(1),
            ])
            .areas(area);
            header::render(self, head, buf, true);
            let [l, f, p] = Layout::horizontal([
                Constraint::Ratio(1, 3),
                Constraint::Ratio(1, 3),
                Constraint::Ratio(1, 3),
            ])
            .areas(top);
            link::render(self, l, buf);
            forces::render(self, f, buf);
            pose::render(self, p, buf);
            let [c, t, s] = Layout::horizontal([
                Constraint::Ratio(1, 3),
                Constraint::Ratio(1, 3),
                Constraint::Ratio(1, 3),
            ])
            .areas(bottom);
            // the two pictures share the left column: the camera above, contact below
            let [c, m] =
                Layout::vertical([Constraint::Ratio(1, 2), Constraint::Ratio(1, 2)]).areas(c);
            camera::render(self, c, buf);
            contact::render(self, m, buf);
            trajectory::render(self, t, buf);
            platform::render(self, s, buf);
            overlay::keys(self, keys, buf);
        } else {
            let [head, middle, keys] = Layout::vertical([
                Constraint::Length(2),
                Constraint::Min(8),
                Constraint::Length(1),
            ])
            .areas(area);
            header::render(self, head, buf, false);
            let [left, right] =
                Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)])
                    .areas(middle);
            let [l, f] = Layout::vertical([Constraint::Length(8), Constraint::Min(4)]).areas(left);
            link::render(self, l, buf);
            forces::render(self, f, buf);
            let [p, rest] =
                // taller than 24 rows: the pose panel gets its reason and frame lines
                Layout::vertical([
                    Constraint::Length(9 + middle.height.saturating_sub(21).min(2)),
                    Constraint::Min(4),
                ])
                .areas(right);
            pose::render(self, p, buf);
            match self.compact_view {
                CompactView::Platform => platform::render(self, rest, buf),
                CompactView::Camera => camera::render(self, rest, buf),
                CompactView::Trajectory => trajectory::render(self, rest, buf),
                CompactView::Contact => contact::render(self, rest, buf),
            }
            overlay::keys(self, keys, buf);
        }
        match self.mode {
            Mode::Help => overlay::help(self, area, buf),
            Mode::ConfirmQuit => overlay::confirm_quit(self, area, buf),
            Mode::Normal | Mode::Form => {}
        }
    }
}
