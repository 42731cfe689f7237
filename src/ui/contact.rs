//! The contact map on the spacer (`contact.md`): both compartments' gap maps as a
//! heat picture in half-blocks, seen from above (`x` to the right, anterior `+y` up),
//! contact cells marked, the contact centroid (`+`) and the force centre of pressure
//! (`×`) drawn on it (a whole cell of contact is a full block, the rest half-blocks
//! of two pixels); below, per compartment, the area and the smallest gap as
//! numbers and the cross-check as a word in its colour.
//!
//! ```text
//! ╭ contact ≤0.5 mm ───────────────────────╮
//! │▀▀▀▀▀▀▀▀▀▀▀▀▀▀▀▀▀   ▀▀▀▀▀▀▀▀▀▀▀▀▀▀▀▀▀  │
//! │▀▀▀▀▀▀▀███×▀▀▀▀▀▀   ▀▀▀▀▀▀██×▀▀▀▀▀▀▀▀  │
//! │▀▀▀▀▀▀▀█+██▀▀▀▀▀▀   ▀▀▀▀▀▀█+█▀▀▀▀▀▀▀▀  │
//! │▀▀▀▀▀▀▀███▀▀▀▀▀▀▀   ▀▀▀▀▀▀███▀▀▀▀▀▀▀▀  │
//! │ M 151.8 mm² gap +0.00 ok               │
//! │ L 151.8 mm² gap +0.00 disagree         │
//! ╰────────────────────────────────────────╯
//! ```
//!
//! The map is made on the processing thread for the frame the screen shows
//! ([`crate::live::FrameImage::contact_map`]); this file only draws.

use image::{Rgb, RgbImage};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::Widget;
use ratatui_image::picker::Picker;

use crate::contact::{CELL_MM, CONTACT_MM, CompartmentMap, ContactMap, CrossCheck, FrameContact};
use crate::profile::InsertSection;

use super::App;
use super::format::signed;

/// Gaps beyond this are drawn as the far colour, mm (the paper shows proximity
/// within 2.0 mm, its Section 2.3).
pub const FAR_MM: f64 = 2.0;

/// The colour of a gap: contact red (overlap brighter), then orange → yellow → blue
/// up to [`FAR_MM`], dark beyond; black where no condyle is above.
#[must_use]
pub fn gap_colour(gap: f64) -> Color {
    if !gap.is_finite() {
        return Color::Rgb(20, 20, 20);
    }
    if gap <= 0.0 {
        return Color::Rgb(255, 40, 40);
    }
    if gap <= CONTACT_MM {
        return Color::Rgb(200, 0, 0);
    }
    if gap >= FAR_MM {
        return Color::Rgb(40, 40, 70);
    }
    // 0.5 → 2 mm: orange through yellow to blue
    let t = (gap - CONTACT_MM) / (FAR_MM - CONTACT_MM);
    let lerp = |a: f64, b: f64, u: f64| (a + (b - a) * u).round() as u8;
    if t < 0.5 {
        let u = t / 0.5;
        Color::Rgb(
            lerp(255.0, 240.0, u),
            lerp(140.0, 220.0, u),
            lerp(0.0, 60.0, u),
        )
    } else {
        let u = (t - 0.5) / 0.5;
        Color::Rgb(
            lerp(240.0, 60.0, u),
            lerp(220.0, 90.0, u),
            lerp(60.0, 200.0, u),
        )
    }
}

/// The cross-check's colour.
#[must_use]
pub fn check_colour(c: CrossCheck) -> Color {
    match c {
        CrossCheck::Ok => Color::Green,
        CrossCheck::Disagree => Color::Red,
        CrossCheck::Unchecked => Color::DarkGray,
    }
}

/// The picture's geometry: mm per pixel and where pixel (0, 0)'s corner lies.
#[derive(Debug, Clone, Copy)]
struct View {
    rect: Rect,
    mm_per_px: f64,
    x0: f64,
    y0: f64,
}

impl View {
    /// Fits the insert's span (`±outer` by `±half-depth`) into `area`, square pixels
    /// (a half-block cell is one pixel wide and two tall), centred.
    fn fit(insert: &InsertSection, area: Rect) -> Self {
        let span_x = 2.0 * insert.footprint_x_mm[1];
        let span_y = 2.0 * insert.footprint_half_depth_mm;
        let mm_per_px = (span_x / f64::from(area.width.max(1)))
            .max(span_y / (2.0 * f64::from(area.height.max(1))));
        let w = ((span_x / mm_per_px).round() as u16).clamp(1, area.width.max(1));
        let h = ((span_y / mm_per_px / 2.0).round() as u16).clamp(1, area.height.max(1));
        let rect = Rect::new(
            area.x + (area.width - w.min(area.width)) / 2,
            area.y,
            w.min(area.width),
            h.min(area.height),
        );
        Self {
            rect,
            mm_per_px,
            x0: -f64::from(rect.width) * mm_per_px / 2.0,
            y0: f64::from(rect.height) * mm_per_px,
        }
    }

    /// The cell and its half (`false` = upper) of a point in mm, if it is on the picture.
    fn cell_of(&self, x: f64, y: f64) -> Option<(u16, u16, bool)> {
        let px = ((x - self.x0) / self.mm_per_px).floor();
        let py = ((self.y0 - y) / self.mm_per_px).floor();
        if px < 0.0 || py < 0.0 {
            return None;
        }
        let (px, py) = (px as u16, py as u16);
        (px < self.rect.width && py / 2 < self.rect.height).then_some((
            self.rect.x + px,
            self.rect.y + py / 2,
            py % 2 == 1,
        ))
    }
}

/// The grid of a compartment (`contact.md` §2), from the insert's footprint.
#[derive(Debug, Clone, Copy)]
struct Cells {
    inner: f64,
    half: f64,
    nx: usize,
    ny: usize,
}

impl Cells {
    fn of(insert: &InsertSection) -> Self {
        let [inner, outer] = insert.footprint_x_mm;
        let half = insert.footprint_half_depth_mm;
        Self {
            inner,
            half,
            nx: ((outer - inner) / CELL_MM).round().max(1.0) as usize,
            ny: (2.0 * half / CELL_MM).round().max(1.0) as usize,
        }
    }
}

/// The smallest gap of the map's cells under the pixel `[xa, xb] × [ya, yb]` (mm):
/// a pixel with any contact cell shows contact.
fn pixel_gap(grid: &Cells, maps: &ContactMap, xa: f64, xb: f64, ya: f64, yb: f64) -> f64 {
    let centre = 0.5 * (xa + xb);
    let Some(m) = maps
        .compartments
        .iter()
        .find(|m| m.sign * centre > 0.0 && m.gaps.len() == grid.nx * grid.ny)
    else {
        return f64::NAN;
    };
    let (ax, bx) = {
        let (a, b) = ((xa * m.sign), (xb * m.sign));
        (a.min(b), a.max(b))
    };
    let (inner, half) = (grid.inner, grid.half);
    let cell = |v: f64| (v / CELL_MM).floor();
    let (i0, i1) = (cell(ax - inner), cell(bx - inner));
    let (j0, j1) = (cell(ya + half), cell(yb + half));
    if i1 < 0.0 || j1 < 0.0 || i0 >= grid.nx as f64 || j0 >= grid.ny as f64 {
        return f64::NAN;
    }
    let clamp = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 1);
    let (i0, i1) = (clamp(i0, grid.nx), clamp(i1, grid.nx));
    let (j0, j1) = (clamp(j0, grid.ny), clamp(j1, grid.ny));
    min_gap(m, grid.nx, i0..=i1, j0..=j1)
}

fn min_gap(
    m: &CompartmentMap,
    nx: usize,
    is: std::ops::RangeInclusive<usize>,
    js: std::ops::RangeInclusive<usize>,
) -> f64 {
    let mut g = f64::INFINITY;
    for j in js {
        for i in is.clone() {
            g = g.min(m.gaps[j * nx + i]);
        }
    }
    g
}

/// Draws the heat picture into `view.rect`.
fn draw_map(grid: &Cells, maps: &ContactMap, view: &View, buf: &mut Buffer) {
    let s = view.mm_per_px;
    for row in 0..view.rect.height {
        for col in 0..view.rect.width {
            let xa = view.x0 + f64::from(col) * s;
            let gap = |half: u16| {
                let yb = view.y0 - f64::from(2 * row + half) * s;
                pixel_gap(grid, maps, xa, xa + s, yb - s, yb)
            };
            let (top, bottom) = (gap(0), gap(1));
            let colour = |g: f64| {
                if g.is_nan() {
                    Color::Reset
                } else {
                    gap_colour(g)
                }
            };
            let Some(c) = buf.cell_mut((view.rect.x + col, view.rect.y + row)) else {
                continue;
            };
            if top.is_nan() && bottom.is_nan() {
                // off the footprints (the notch between them): nothing to draw
                continue;
            }
            if top <= CONTACT_MM && bottom <= CONTACT_MM {
                // a whole cell of contact is a full block: contact reads as a shape
                // even without colours
                c.set_char('█')
                    .set_fg(colour(top.min(bottom)))
                    .set_bg(Color::Reset);
            } else {
                c.set_char('▀').set_fg(colour(top)).set_bg(colour(bottom));
            }
        }
    }
}

/// Draws the heat picture into `area` through `picker`'s graphics protocol, a
/// pixel a grid cell (`contact.md` §2), the contact centroids white and the
/// centres of pressure cyan as small crosses; `false` when the protocol could not
/// encode it.
fn draw_protocol_map(
    insert: &InsertSection,
    maps: &ContactMap,
    contact: &FrameContact,
    area: Rect,
    buf: &mut Buffer,
    picker: &Picker,
) -> bool {
    let grid = Cells::of(insert);
    let (outer, half) = (insert.footprint_x_mm[1], insert.footprint_half_depth_mm);
    let w = ((2.0 * outer / CELL_MM).round() as u32).max(1);
    let h = ((2.0 * half / CELL_MM).round() as u32).max(1);
    // pixel (0, 0) at (−outer, +half): medial… lateral left to right, anterior up
    let to_rgb = |c: Color| match c {
        Color::Rgb(r, g, b) => Rgb([r, g, b]),
        _ => Rgb([0, 0, 0]),
    };
    let mut img = RgbImage::new(w, h);
    for (px, py, p) in img.enumerate_pixels_mut() {
        let xa = -outer + f64::from(px) * CELL_MM;
        let yb = half - f64::from(py) * CELL_MM;
        let g = pixel_gap(&grid, maps, xa, xa + CELL_MM, yb - CELL_MM, yb);
        *p = if g.is_nan() {
            Rgb([0, 0, 0])
        } else {
            to_rgb(gap_colour(g))
        };
    }
    let mut cross = |at: (f64, f64), colour: Rgb<u8>| {
        let x = ((at.0 + outer) / CELL_MM).round() as i64;
        let y = ((half - at.1) / CELL_MM).round() as i64;
        super::graphics::burn_cross(&mut img, (x, y), 6, colour);
    };
    for k in 0..2 {
        if let Some(c) = contact.contact.and_then(|m| m[k].centroid_mm) {
            cross(c, Rgb([255, 255, 255]));
        }
        if let Some(p) = contact.cop_mm[k] {
            cross(p, Rgb([0, 230, 230]));
        }
    }
    super::graphics::draw_image(picker, img, area, buf, "contact picture")
}

/// Puts a marker over the half-block at a point (mm), keeping the cell's colours.
fn mark(view: &View, at: (f64, f64), symbol: char, colour: Color, buf: &mut Buffer) {
    if let Some((x, y, _)) = view.cell_of(at.0, at.1) {
        if let Some(c) = buf.cell_mut((x, y)) {
            let bg = c.bg;
            c.set_char(symbol)
                .set_style(Style::new().fg(colour).bg(bg).bold());
        }
    }
}

/// One compartment's numbers: `M 151.8 mm² gap +0.00 ok`.
fn numbers(side: &str, k: usize, c: &FrameContact, width: u16) -> Line<'static> {
    let comp = c.contact.map(|m| m[k]);
    let area = comp.map_or("    –".to_owned(), |m| format!("{:5.1}", m.area_mm2));
    let gap = signed(comp.and_then(|m| m.gap_mm), 5, 2);
    let check = c.cross_check[k];
    let mut spans = vec![
        Span::raw(format!("{side} {area} mm² gap {gap} ")),
        Span::styled(check.as_str(), Style::new().fg(check_colour(check)).bold()),
    ];
    if width >= 44 {
        let centroid = comp
            .and_then(|m| m.centroid_mm)
            .map_or("    –      ".to_owned(), |(x, y)| {
                format!("+{x:6.1},{y:5.1}")
            });
        spans.insert(1, Span::raw(format!("{centroid} ")));
    }
    Line::from(spans)
}

/// Renders the panel.
pub fn render(app: &App, area: Rect, buf: &mut Buffer) {
    let block = super::panel(&format!("contact ≤{CONTACT_MM} mm"));
    let inner = block.inner(area);
    block.render(area, buf);
    if inner.height == 0 || inner.width == 0 {
        return;
    }
    let image = app.snap.image.as_deref();
    let contact = image.map(|i| i.contact).unwrap_or_default();
    let text_rows = inner.height.min(2);
    let pic_area = Rect {
        height: inner.height - text_rows,
        ..inner
    };
    let lines = [
        numbers("M", 0, &contact, inner.width),
        numbers("L", 1, &contact, inner.width),
    ];
    for (k, line) in lines.iter().enumerate().take(text_rows as usize) {
        buf.set_line(
            inner.x,
            inner.y + pic_area.height + k as u16,
            line,
            inner.width,
        );
    }
    if pic_area.height == 0 {
        return;
    }
    let Some(maps) = image.and_then(|i| i.contact_map.as_ref()) else {
        let why = match image {
            None => "no frame yet",
            Some(i) if i.no_pose.is_some() => "no pose: no contact map",
            Some(_) => "no contact map",
        };
        buf.set_line(
            pic_area.x,
            pic_area.y,
            &Line::from(why.dark_gray()),
            pic_area.width,
        );
        return;
    };
    if app
        .picker
        .as_ref()
        .is_some_and(|p| draw_protocol_map(&app.profile.insert, maps, &contact, pic_area, buf, p))
    {
        return;
    }
    let view = View::fit(&app.profile.insert, pic_area);
    draw_map(&Cells::of(&app.profile.insert), maps, &view, buf);
    for k in 0..2 {
        if let Some(c) = contact.contact.and_then(|m| m[k].centroid_mm) {
            mark(&view, c, '+', Color::White, buf);
        }
        if let Some(p) = contact.cop_mm[k] {
            mark(&view, p, '×', Color::Cyan, buf);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::ContactModel;
    use crate::geometry::Pose;
    use crate::profile::Profile;

    #[test]
    fn a_terminal_graphics_protocol_carries_the_gap_maps_in_its_escapes() {
        let model = ContactModel::reference();
        let maps = model.map(&Pose::from_setting(0.0, 0.0, 0.0, 37.0));
        let insert = Profile::reference().insert;
        for (picker, opening) in super::super::graphics::testing::pickers() {
            let area = Rect::new(1, 1, 40, 12);
            let mut buf = Buffer::empty(Rect::new(0, 0, 42, 14));
            let drawn = draw_protocol_map(
                &insert,
                &maps,
                &FrameContact::default(),
                area,
                &mut buf,
                &picker,
            );
            let text = super::super::graphics::testing::text(&buf);
            assert!(drawn && text.contains(opening), "{opening:?}");
            assert!(!text.contains('▀'), "{opening:?}");
        }
    }
}
