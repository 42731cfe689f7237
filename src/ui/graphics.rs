//! Which graphics protocol the terminal speaks, for the pictures (camera, contact).
//!
//! Terminals that show images inline say so in their environment: kitty (and the
//! terminals speaking its protocol: WezTerm, Ghostty), iTerm2, and the sixel ones
//! (foot, mlterm, a `TERM` naming sixel). The detection reads the environment
//! through [`Environment`], so it is tested without touching the process's own.
//! Where the environment names a protocol, the console asks the terminal to confirm
//! it (and its font size, through `ratatui-image`'s picker), and both pictures go
//! through it; elsewhere they are half-blocks.

use image::{DynamicImage, Rgb, RgbImage};
use ratatui::buffer::Buffer;
use ratatui::layout::{Rect, Size};
use ratatui::widgets::Widget;
use ratatui_image::picker::Picker;
use ratatui_image::{Image, Resize};

/// A terminal graphics protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Protocol {
    /// kitty's graphics protocol
    Kitty,
    /// DEC sixel
    Sixel,
    /// iTerm2's inline images
    Iterm2,
    /// none: Unicode half-blocks, two pixels a cell, in 24-bit colour
    #[default]
    HalfBlocks,
}

impl Protocol {
    /// Its name, for the log.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Kitty => "kitty",
            Self::Sixel => "sixel",
            Self::Iterm2 => "iTerm2",
            Self::HalfBlocks => "half-blocks",
        }
    }
}

/// Where the detection reads the terminal's variables.
pub trait Environment {
    /// The variable's value, when set.
    fn var(&self, name: &str) -> Option<String>;
}

/// The process's own environment.
#[derive(Debug, Clone, Copy, Default)]
pub struct ProcessEnvironment;

impl Environment for ProcessEnvironment {
    fn var(&self, name: &str) -> Option<String> {
        std::env::var(name).ok()
    }
}

/// The protocol the terminal of `env` speaks. Inside tmux or screen, half-blocks:
/// images would need the multiplexer's passthrough, which is often off.
#[must_use]
pub fn detect(env: &dyn Environment) -> Protocol {
    let term = env.var("TERM").unwrap_or_default().to_lowercase();
    let program = env.var("TERM_PROGRAM").unwrap_or_default().to_lowercase();
    if env.var("TMUX").is_some() || term.starts_with("screen") || term.starts_with("tmux") {
        return Protocol::HalfBlocks;
    }
    if env.var("KITTY_WINDOW_ID").is_some()
        || term.contains("kitty")
        || term.contains("ghostty")
        || program == "wezterm"
        || program == "ghostty"
    {
        return Protocol::Kitty;
    }
    if program == "iterm.app" || env.var("LC_TERMINAL").is_some_and(|t| t == "iTerm2") {
        return Protocol::Iterm2;
    }
    if term.contains("sixel") || term.starts_with("foot") || term.starts_with("mlterm") {
        return Protocol::Sixel;
    }
    Protocol::HalfBlocks
}

/// Draws `img` into `area` through `picker`'s protocol, fitted; `false` (and a
/// debug line naming `what`) when the protocol could not encode it.
pub(crate) fn draw_image(
    picker: &Picker,
    img: RgbImage,
    area: Rect,
    buf: &mut Buffer,
    what: &str,
) -> bool {
    match picker.new_protocol(
        DynamicImage::ImageRgb8(img),
        Size::new(area.width, area.height),
        Resize::Fit(None),
    ) {
        Ok(protocol) => {
            Image::new(&protocol).render(area, buf);
            true
        }
        Err(e) => {
            tracing::debug!("{what} through the graphics protocol: {e}");
            false
        }
    }
}

/// Burns a cross of arms `arm` px at `(x, y)` into `img` (the marks a protocol
/// picture carries in its pixels: no text shows over it).
pub(crate) fn burn_cross(img: &mut RgbImage, (x, y): (i64, i64), arm: i64, colour: Rgb<u8>) {
    let (w, h) = img.dimensions();
    for d in -arm..=arm {
        for (px, py) in [(x + d, y), (x, y + d)] {
            if px >= 0 && py >= 0 && (px as u32) < w && (py as u32) < h {
                img.put_pixel(px as u32, py as u32, colour);
            }
        }
    }
}

/// A picker for each protocol, with how its escapes open, and a buffer's text:
/// for the pictures' tests.
#[cfg(test)]
pub(crate) mod testing {
    use ratatui::buffer::Buffer;
    use ratatui_image::picker::{Picker, ProtocolType};

    pub(crate) fn pickers() -> Vec<(Picker, &'static str)> {
        [
            (ProtocolType::Kitty, "\x1b_G"),
            (ProtocolType::Sixel, "\x1bP"),
            (ProtocolType::Iterm2, "\x1b]1337;File="),
        ]
        .into_iter()
        .map(|(kind, opening)| {
            let mut picker = Picker::halfblocks();
            picker.set_protocol_type(kind);
            (picker, opening)
        })
        .collect()
    }

    pub(crate) fn text(buf: &Buffer) -> String {
        buf.content()
            .iter()
            .map(ratatui::buffer::Cell::symbol)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Vars(&'static [(&'static str, &'static str)]);

    impl Environment for Vars {
        fn var(&self, name: &str) -> Option<String> {
            self.0
                .iter()
                .find(|(k, _)| *k == name)
                .map(|(_, v)| (*v).to_owned())
        }
    }

    #[test]
    fn each_terminal_gets_its_protocol() {
        for (vars, want) in [
            (&[("TERM", "xterm-kitty")][..], Protocol::Kitty),
            (
                &[("TERM", "xterm-256color"), ("KITTY_WINDOW_ID", "1")],
                Protocol::Kitty,
            ),
            (&[("TERM_PROGRAM", "WezTerm")], Protocol::Kitty),
            (&[("TERM_PROGRAM", "iTerm.app")], Protocol::Iterm2),
            (&[("LC_TERMINAL", "iTerm2")], Protocol::Iterm2),
            (&[("TERM", "foot")], Protocol::Sixel),
            (&[("TERM", "mlterm")], Protocol::Sixel),
            (&[("TERM", "xterm-256color")], Protocol::HalfBlocks),
            (
                &[("TERM", "xterm-kitty"), ("TMUX", "/tmp/tmux-0/default")],
                Protocol::HalfBlocks,
            ),
            (&[("TERM", "screen-256color")], Protocol::HalfBlocks),
            (&[], Protocol::HalfBlocks),
        ] {
            assert_eq!(detect(&Vars(vars)), want, "{vars:?}");
        }
    }
}
