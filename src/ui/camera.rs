//! The camera frame in the terminal, in half-blocks (two pixels a cell), with the
//! control points the frame's pose used and their ids drawn over it.
//!
//! Three views (`v` cycles): the frame after pre-processing — denoised and the
//! Multi-Scale Retinex of equations (1)–(4), what the paper's chain looks at — the
//! same remapped to an undistorted perspective view, and the raw G channel. The live
//! path renders them for the frame shown ([`FrameImage`]); this file only draws.

use image::{Rgb, RgbImage};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style, Stylize};
use ratatui::text::Line;
use ratatui::widgets::Widget;
use ratatui_image::picker::Picker;

use crate::live::FrameImage;
use crate::profile::ControlPointId;
use crate::vision::GrayImage;

use super::App;

/// Which picture of the frame the panel shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CameraView {
    /// after denoising and the Multi-Scale Retinex
    #[default]
    Retinex,
    /// the same, undistorted
    Undistorted,
    /// the G channel as received
    Raw,
}

impl CameraView {
    /// The next view (`v`).
    #[must_use]
    pub fn next(self) -> Self {
        match self {
            Self::Retinex => Self::Undistorted,
            Self::Undistorted => Self::Raw,
            Self::Raw => Self::Retinex,
        }
    }

    /// Its name in the panel's title, always 5 columns.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Retinex => "MSR  ",
            Self::Undistorted => "undst",
            Self::Raw => "raw G",
        }
    }
}

/// Control points `(id, u, v)` in full-frame pixels.
pub type Points = [(ControlPointId, f64, f64)];

/// The picture and points of `view`; the raw G channel (and a note why) when the
/// view asked for is not available.
#[must_use]
pub fn picture(img: &FrameImage, view: CameraView) -> (&GrayImage, &Points, Option<&'static str>) {
    let raw = (&img.green, img.points.as_slice());
    match view {
        CameraView::Raw => (raw.0, raw.1, None),
        CameraView::Retinex => match &img.enhanced {
            Some(e) => (e, &img.points, None),
            None => (raw.0, raw.1, Some("pre-processing failed: raw G")),
        },
        CameraView::Undistorted => match &img.undistorted {
            Some(u) => (u, &img.undistorted_points, None),
            None => (raw.0, raw.1, Some("no camera model: raw G")),
        },
    }
}

/// Where the picture lands in `area`: its cell rectangle and pixels per cell column.
fn fit(pic: &GrayImage, area: Rect) -> (Rect, f64) {
    // a half-block cell is one pixel wide and two tall: square pixels
    let scale = (pic.width as f64 / f64::from(area.width.max(1)))
        .max(pic.height as f64 / (f64::from(area.height.max(1)) * 2.0));
    let w = ((pic.width as f64 / scale).floor() as u16).min(area.width);
    let h = ((pic.height as f64 / scale / 2.0).floor() as u16).min(area.height);
    let x = area.x + (area.width - w) / 2;
    (Rect::new(x, area.y, w, h), scale)
}

/// The mean of the pixels under one output pixel, quantised to 8 bits each.
fn sample(pic: &GrayImage, x0: f64, y0: f64, scale: f64) -> u8 {
    let (x1, y1) = (
        ((x0 + scale) as usize).min(pic.width),
        ((y0 + scale) as usize).min(pic.height),
    );
    let (xa, ya) = (x0 as usize, y0 as usize);
    let (mut sum, mut n) = (0u32, 0u32);
    for y in ya..y1.max(ya + 1).min(pic.height) {
        for x in xa..x1.max(xa + 1).min(pic.width) {
            sum += u32::from(pic.get_u8(x, y));
            n += 1;
        }
    }
    (sum / n.max(1)) as u8
}

/// The colour of the control points burnt into a protocol picture.
const POINT_RGB: Rgb<u8> = Rgb([255, 215, 0]);

/// Draws `pic` into `area` through `picker`'s graphics protocol, `points`
/// `(id, u, v)` (full-frame pixels) burnt into its pixels as small crosses (no
/// text shows over a protocol image); `false` when the protocol could not encode
/// it.
fn draw_protocol_picture(
    pic: &GrayImage,
    points: &[(ControlPointId, f64, f64)],
    area: Rect,
    buf: &mut Buffer,
    picker: &Picker,
) -> bool {
    let (w, h) = (pic.width as u32, pic.height as u32);
    let mut rgb = RgbImage::new(w, h);
    for (p, g) in rgb.pixels_mut().zip(pic.to_u8()) {
        *p = Rgb([g, g, g]);
    }
    for (_, u, v) in points {
        let at = (u.round() as i64, (v - pic.origin_row as f64).round() as i64);
        super::graphics::burn_cross(&mut rgb, at, 3, POINT_RGB);
    }
    super::graphics::draw_image(picker, rgb, area, buf, "camera picture")
}

/// Draws `pic` into `area` — through the terminal's graphics protocol when
/// `picker` gives one, else in half-blocks — and `points` `(id, u, v)`
/// (full-frame pixels) on it.
pub fn draw_picture(
    pic: &GrayImage,
    points: &[(ControlPointId, f64, f64)],
    area: Rect,
    buf: &mut Buffer,
    picker: Option<&Picker>,
) {
    if pic.height == 0 || pic.width == 0 || pic.data.len() < pic.width * pic.height {
        return;
    }
    if picker.is_some_and(|p| draw_protocol_picture(pic, points, area, buf, p)) {
        return;
    }
    let (r, scale) = fit(pic, area);
    for cy in 0..r.height {
        for cx in 0..r.width {
            let x0 = f64::from(cx) * scale;
            let top = f64::from(cy) * 2.0 * scale;
            let t = sample(pic, x0, top, scale);
            let b = sample(pic, x0, top + scale, scale);
            if let Some(cell) = buf.cell_mut((r.x + cx, r.y + cy)) {
                cell.set_char('▀')
                    .set_fg(Color::Rgb(t, t, t))
                    .set_bg(Color::Rgb(b, b, b));
            }
        }
    }
    for (id, u, v) in points {
        let row = v - pic.origin_row as f64;
        if *u < 0.0 || row < 0.0 {
            continue;
        }
        let cx = (u / scale) as u16;
        let cy = (row / scale / 2.0) as u16;
        if cx < r.width && cy < r.height {
            buf.set_string(
                r.x + cx,
                r.y + cy,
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
            "camera {} {}×{} frame {:>7}",
            app.camera_view.name(),
            i.green.width,
            i.green.height + i.green.origin_row,
            i.frame_seq
        ),
        None => "camera".to_owned(),
    };
    let block = super::panel(&title);
    let inner = block.inner(area);
    block.render(area, buf);
    match &app.snap.image {
        Some(img) => {
            let (pic, points, note) = picture(img, app.camera_view);
            draw_picture(pic, points, inner, buf, app.picker.as_ref());
            // under the picture: why the view is not the one asked for, or why no
            // points are drawn (the frame has no pose)
            let last = Rect::new(inner.x, inner.bottom().saturating_sub(1), inner.width, 1);
            if let Some(n) = note {
                Line::from(n).yellow().render(last, buf);
            } else if let Some(why) = &img.no_pose {
                // the reason names its stage ("pose: …", a detection error)
                Line::from(why.clone()).dark_gray().render(last, buf);
            }
        }
        None => Line::from("no frame yet").dark_gray().render(inner, buf),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 8-bit pixels as the image rows from full-frame row 4.
    fn grey(w: usize, h: usize, pixels: &[u8]) -> GrayImage {
        GrayImage {
            origin_row: 4,
            ..GrayImage::from_gray8(w, h, pixels).unwrap()
        }
    }

    #[test]
    fn half_blocks_keep_the_image_and_points_land_on_their_pixels() {
        // 240 × 236 image rows (full-frame rows 4…239), black with the right half white
        let (w, h) = (240usize, 236usize);
        let pixels: Vec<u8> = (0..w * h)
            .map(|i| if i % w >= 120 { 255 } else { 0 })
            .collect();
        let pic = grey(w, h, &pixels);
        let area = Rect::new(0, 0, 60, 30);
        let mut buf = Buffer::empty(area);
        // 4 px a cell column, 8 image rows a cell row: (200, 4 + 8·10) is cell (50, 10)
        let id = ControlPointId {
            pair: 3,
            right: false,
        };
        draw_picture(&pic, &[(id, 200.0, 84.0)], area, &mut buf, None);
        assert_eq!(buf[(0, 0)].fg, Color::Rgb(0, 0, 0));
        assert_eq!(buf[(59, 0)].bg, Color::Rgb(255, 255, 255));
        assert_eq!(buf[(0, 0)].symbol(), "▀");
        assert_eq!(buf[(50, 10)].symbol(), "+");
        assert_eq!(buf[(51, 10)].symbol(), "3");
        assert_eq!(buf[(52, 10)].symbol(), "L");
        // 236 image rows at 4 px a half cell: 29 rows, the last row of the area unused
        assert_eq!(buf[(10, 29)].symbol(), " ");
    }

    #[test]
    fn a_terminal_graphics_protocol_carries_the_picture_in_its_escapes() {
        let (w, h) = (240usize, 236usize);
        let pixels: Vec<u8> = (0..w * h).map(|i| (i % 251) as u8).collect();
        let pic = grey(w, h, &pixels);
        let id = ControlPointId {
            pair: 1,
            right: true,
        };
        let area = Rect::new(2, 1, 40, 20);
        for (picker, opening) in super::super::graphics::testing::pickers() {
            let mut buf = Buffer::empty(Rect::new(0, 0, 44, 22));
            draw_picture(&pic, &[(id, 120.0, 100.0)], area, &mut buf, Some(&picker));
            let text = super::super::graphics::testing::text(&buf);
            assert!(text.contains(opening), "no {opening:?} in the buffer");
            // no half-block drawn: the picture is the protocol's
            assert!(!text.contains('▀'), "{opening:?}");
        }
    }

    #[test]
    fn each_view_picks_its_layer_and_falls_back_to_raw_with_a_note() {
        let id = ControlPointId {
            pair: 2,
            right: true,
        };
        let img = FrameImage {
            frame_seq: 9,
            green: grey(2, 1, &[1, 2]),
            enhanced: Some(grey(2, 1, &[3, 4])),
            undistorted: None,
            points: vec![(id, 1.0, 4.0)],
            undistorted_points: Vec::new(),
            preprocess_error: None,
            no_pose: None,
            ..FrameImage::default()
        };
        let (p, pts, note) = picture(&img, CameraView::Retinex);
        assert_eq!((&p.to_u8()[..], pts.len(), note), (&[3u8, 4][..], 1, None));
        let (p, _, note) = picture(&img, CameraView::Raw);
        assert_eq!((&p.to_u8()[..], note), (&[1u8, 2][..], None));
        let (p, _, note) = picture(&img, CameraView::Undistorted);
        assert_eq!(&p.to_u8()[..], &[1u8, 2][..]);
        assert!(note.is_some());
        let mut v = CameraView::default();
        for _ in 0..3 {
            assert_eq!(v.name().chars().count(), 5);
            v = v.next();
        }
        assert_eq!(v, CameraView::default());
    }
}
