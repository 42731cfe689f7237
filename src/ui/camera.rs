//! The camera frame in the terminal: the G channel (what the vision chain works on)
//! in half-blocks, two pixels a cell, with the detected control points and their ids
//! drawn over it when the detection stage reports them.
//!
//! The points are those the frame's pose used (`PoseRecord::points`), drawn only
//! when the record is of the frame shown.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style, Stylize};
use ratatui::text::Line;
use ratatui::widgets::Widget;

use crate::live::FrameImage;
use crate::protocol::frame::FORCE_ROWS;

use super::App;

/// Where the image lands in `area`: its cell rectangle and pixels per cell column.
fn fit(img: &FrameImage, area: Rect) -> (Rect, f64) {
    let rows = img.height - FORCE_ROWS;
    // a half-block cell is one pixel wide and two tall: square pixels
    let scale = (img.width as f64 / f64::from(area.width.max(1)))
        .max(rows as f64 / (f64::from(area.height.max(1)) * 2.0));
    let w = ((img.width as f64 / scale).floor() as u16).min(area.width);
    let h = ((rows as f64 / scale / 2.0).floor() as u16).min(area.height);
    let x = area.x + (area.width - w) / 2;
    (Rect::new(x, area.y, w, h), scale)
}

/// The mean of the pixels under one output pixel.
fn sample(img: &FrameImage, x0: f64, y0: f64, scale: f64) -> u8 {
    let (x1, y1) = (
        ((x0 + scale) as usize).min(img.width),
        ((y0 + scale) as usize).min(img.height),
    );
    let (xa, ya) = (x0 as usize, y0 as usize);
    let (mut sum, mut n) = (0u32, 0u32);
    for y in ya..y1.max(ya + 1).min(img.height) {
        for x in xa..x1.max(xa + 1).min(img.width) {
            sum += u32::from(img.green[y * img.width + x]);
            n += 1;
        }
    }
    (sum / n.max(1)) as u8
}

/// Draws `img` into `area` in half-blocks, and `points` `(id, u, v)` over it.
pub fn draw_image(img: &FrameImage, points: &[(String, f64, f64)], area: Rect, buf: &mut Buffer) {
    if img.height <= FORCE_ROWS || img.green.len() < img.width * img.height {
        return;
    }
    let (r, scale) = fit(img, area);
    for cy in 0..r.height {
        for cx in 0..r.width {
            let x0 = f64::from(cx) * scale;
            let top = FORCE_ROWS as f64 + f64::from(cy) * 2.0 * scale;
            let t = sample(img, x0, top, scale);
            let b = sample(img, x0, top + scale, scale);
            if let Some(cell) = buf.cell_mut((r.x + cx, r.y + cy)) {
                cell.set_char('▀')
                    .set_fg(Color::Rgb(t, t, t))
                    .set_bg(Color::Rgb(b, b, b));
            }
        }
    }
    for (id, u, v) in points {
        let cx = (u / scale) as u16;
        let cy = ((v - FORCE_ROWS as f64) / scale / 2.0) as u16;
        if cx < r.width && cy < r.height {
            let at = (r.x + cx, r.y + cy);
            buf.set_string(
                at.0,
                at.1,
                format!("+{id}"),
                Style::new().yellow().bold().on_black(),
            );
        }
    }
}

/// Draws the panel.
pub fn render(app: &App, area: Rect, buf: &mut Buffer) {
    let title = match &app.snap.image {
        Some(i) => format!(
            "camera G {}×{} · frame {:>7}",
            i.width, i.height, i.frame_seq
        ),
        None => "camera".to_owned(),
    };
    let block = super::panel(&title);
    let inner = block.inner(area);
    block.render(area, buf);
    match &app.snap.image {
        Some(img) => {
            let points: Vec<(String, f64, f64)> = app
                .snap
                .last_frame
                .as_ref()
                .filter(|r| r.header.frame_seq == img.frame_seq)
                .and_then(|r| r.pose())
                .map(|p| {
                    p.points
                        .iter()
                        .map(|(id, u, v)| (id.to_string(), *u, *v))
                        .collect()
                })
                .unwrap_or_default();
            draw_image(img, &points, inner, buf);
        }
        None => Line::from("no frame yet").dark_gray().render(inner, buf),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_blocks_keep_the_image_and_points_land_on_their_pixels() {
        // 240², black with the right half white below the force rows
        let (w, h) = (240usize, 240usize);
        let green = (0..w * h)
            .map(|i| if i % w >= 120 { 255 } else { 0 })
            .collect();
        let img = FrameImage {
            frame_seq: 1,
            width: w,
            height: h,
            green,
        };
        let area = Rect::new(0, 0, 60, 30);
        let mut buf = Buffer::empty(area);
        // 4 px a cell column, 8 image rows a cell row: (200, 4 + 8·10) is cell (50, 10)
        draw_image(&img, &[("3L".into(), 200.0, 84.0)], area, &mut buf);
        assert_eq!(buf[(0, 0)].fg, Color::Rgb(0, 0, 0));
        assert_eq!(buf[(59, 0)].bg, Color::Rgb(255, 255, 255));
        assert_eq!(buf[(0, 0)].symbol(), "▀");
        assert_eq!(buf[(50, 10)].symbol(), "+");
        assert_eq!(buf[(51, 10)].symbol(), "3");
        assert_eq!(buf[(52, 10)].symbol(), "L");
        // 236 image rows at 4 px a half cell: 29 rows, the last row of the area unused
        assert_eq!(buf[(10, 29)].symbol(), " ");
    }
}
