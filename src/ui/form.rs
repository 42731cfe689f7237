//! The entry form for the scale readings of a platform setting, with validation.
//!
//! Each field is a `tui-input` line. A reading must be a number inside the platform's
//! range: the profile's sweep grid widened by one step each side (a value further off
//! the grid is a typo, not a setting). Loads are optional, from 0 to three sensors'
//! full range (a compartment has three).

use ratatui::buffer::Buffer;
use ratatui::crossterm::event::{Event, KeyCode, KeyEvent, KeyModifiers};
use ratatui::layout::Rect;
use ratatui::style::{Modifier, Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget};
use tui_input::Input;
use tui_input::backend::crossterm::EventHandler;

use crate::profile::{GridRange, Profile};
use crate::protocol::Setting;

use super::app::setting_label;

/// The fields, in order: name, unit, required.
pub const FIELDS: [(&str, &str, bool); 6] = [
    ("pitch", "deg", true),
    ("yaw", "deg", true),
    ("tx", "mm", true),
    ("medial load", "N", false),
    ("lateral load", "N", false),
    ("label", "", false),
];

/// The form's state.
#[derive(Debug, Clone, Default)]
pub struct Form {
    /// one input per field of [`FIELDS`]
    pub inputs: [Input; 6],
    /// the field with the keys
    pub focus: usize,
    /// why the last Enter was refused
    pub error: Option<String>,
    /// the plan's setting it was opened for
    pub plan_index: Option<usize>,
}

fn fmt_reading(v: f64) -> String {
    format!("{v}")
}

impl Form {
    /// Prefilled with a setting of the plan (the readings are then corrected by hand).
    #[must_use]
    pub fn for_setting(index: Option<usize>, pitch: f64, yaw: f64, tx: f64) -> Self {
        let mut f = Self {
            plan_index: index,
            ..Self::default()
        };
        f.inputs[0] = Input::new(fmt_reading(pitch));
        f.inputs[1] = Input::new(fmt_reading(yaw));
        f.inputs[2] = Input::new(fmt_reading(tx));
        f
    }

    /// Empty, for a setting off the plan.
    #[must_use]
    pub fn free() -> Self {
        Self::default()
    }

    /// Moves between fields or edits the focused one.
    pub fn on_event(&mut self, key: KeyEvent, event: &Event) {
        match key.code {
            KeyCode::Tab | KeyCode::Down => self.focus = (self.focus + 1) % FIELDS.len(),
            KeyCode::BackTab | KeyCode::Up => {
                self.focus = (self.focus + FIELDS.len() - 1) % FIELDS.len();
            }
            _ if key.modifiers.contains(KeyModifiers::ALT) => {}
            _ => {
                self.inputs[self.focus].handle_event(event);
                self.error = None;
            }
        }
    }

    /// The setting the fields describe, or why not (lowercase, quoting the bad value).
    pub fn validate(&self, profile: &Profile) -> Result<Setting, String> {
        let s = &profile.sweep;
        let widened = |r: &GridRange| (r.from - r.step, r.to + r.step);
        let load_max = 3.0 * profile.force.range_n;
        let limits = [
            widened(&s.pitch_deg),
            widened(&s.yaw_deg),
            widened(&s.tx_mm),
            (0.0, load_max),
            (0.0, load_max),
        ];
        let mut values = [None; 5];
        for (i, v) in values.iter_mut().enumerate() {
            let (name, unit, required) = FIELDS[i];
            let text = self.inputs[i].value().trim();
            if text.is_empty() {
                if required {
                    return Err(format!("{name} is required ({unit})"));
                }
                continue;
            }
            let x: f64 = text
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite())
                .ok_or_else(|| format!("{name} {text:?} is not a number"))?;
            let (lo, hi) = limits[i];
            if !(lo <= x && x <= hi) {
                return Err(format!(
                    "{name} {text:?} {unit} is outside the platform's range {lo} to {hi} {unit}"
                ));
            }
            *v = Some(x);
        }
        let (pitch, yaw, tx) = (
            values[0].unwrap_or_default(),
            values[1].unwrap_or_default(),
            values[2].unwrap_or_default(),
        );
        let label = self.inputs[5].value().trim();
        Ok(Setting {
            pitch_deg: Some(pitch),
            yaw_deg: Some(yaw),
            tx_mm: Some(tx),
            label: Some(if label.is_empty() {
                setting_label(pitch, yaw, tx)
            } else {
                label.to_owned()
            }),
            medial_n: values[3],
            lateral_n: values[4],
            channel_n: None,
        })
    }

    /// Draws the fields two to a line (`area` needs 4 rows: 3 of fields, 1 of error).
    pub fn render(&self, area: Rect, buf: &mut Buffer, active: bool) {
        let mut lines = Vec::new();
        for pair in (0..FIELDS.len()).collect::<Vec<_>>().chunks(2) {
            let mut spans = Vec::new();
            for &i in pair {
                let (name, unit, required) = FIELDS[i];
                let width = if i == 5 { 10 } else { 6 };
                let name = name.split(' ').next().unwrap_or(name);
                let focused = active && i == self.focus;
                let input = &self.inputs[i];
                let scroll = input.visual_scroll(width);
                let shown: String = input.value().chars().skip(scroll).take(width).collect();
                let mut field = format!("{shown:<width$}");
                let mut style = Style::new().underlined();
                if focused {
                    style = style.add_modifier(Modifier::BOLD).yellow();
                    // the cursor as a reversed cell: the screen stays a pure function
                    let at = input.visual_cursor().saturating_sub(scroll).min(width - 1);
                    let mut chars: Vec<char> = field.chars().collect();
                    let c = chars[at];
                    chars[at] = if c == ' ' { '_' } else { c };
                    field = chars.into_iter().collect();
                }
                let mark = if required { ' ' } else { '?' };
                spans.push(Span::raw(format!("{name:>7}{mark}")));
                spans.push(Span::styled(field, style));
                spans.push(Span::raw(format!(" {unit:<3} ")));
            }
            lines.push(Line::from(spans));
        }
        let msg = match &self.error {
            Some(e) => Line::from(Span::raw(e.clone()).red()),
            None if active => Line::from("Tab next field · Enter annotate · Esc cancel".dim()),
            None => Line::from("s next setting · a off-plan setting".dim()),
        };
        lines.push(msg);
        Paragraph::new(lines).render(area, buf);
    }
}
