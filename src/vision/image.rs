//! The grayscale image the vision chain works on: the G channel of a FRAME's image
//! rows (4 and down), as `f32` in `[0, 1]`, with the rows the radio lost flagged.

use super::{Error, Result};
use crate::protocol::frame::{FORCE_ROWS, FrameView};
use crate::protocol::rgb565::green8;

/// A sample in `[0, 1]` as 8 bits.
#[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // in 0..=255 by the clamp
fn quantised(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// A row-major `f32` grayscale image with a per-row validity mask.
///
/// Row `y` of the image is row `origin_row + y` of the full frame, the coordinate
/// system of [`crate::camera::Camera`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GrayImage {
    /// width, px
    pub width: usize,
    /// height, px
    pub height: usize,
    /// full-frame row of image row 0 (4 for a FRAME: rows 0–3 are the force block)
    pub origin_row: usize,
    /// `width·height` samples, row-major, nominally in `[0, 1]`
    pub data: Vec<f32>,
    /// `row_valid[y]` is false where the radio lost the row (its samples were zero)
    pub row_valid: Vec<bool>,
}

impl GrayImage {
    /// A black image, every row valid.
    #[must_use]
    pub fn new(width: usize, height: usize) -> Self {
        Self::from_data(width, height, vec![0.0; width * height])
            .expect("length matches by construction")
    }

    /// Wraps samples; every row valid.
    pub fn from_data(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        if width == 0 || height == 0 || data.len() != width * height {
            return Err(Error::ImageSize {
                width,
                height,
                len: data.len(),
            });
        }
        Ok(Self {
            width,
            height,
            origin_row: 0,
            data,
            row_valid: vec![true; height],
        })
    }

    /// An 8-bit grey image (a PNG's luma, say), scaled to `[0, 1]`; every row
    /// valid.
    pub fn from_gray8(width: usize, height: usize, pixels: &[u8]) -> Result<Self> {
        Self::from_data(
            width,
            height,
            pixels.iter().map(|&p| f32::from(p) / 255.0).collect(),
        )
    }

    /// The G channel of a FRAME's image rows (`FORCE_ROWS..height`).
    ///
    /// Lost rows arrive as zeros; they are flagged in [`Self::row_valid`] and filled
    /// by linear interpolation between the nearest valid rows, so that the filters
    /// (Gaussian surrounds, block matching) are not dragged towards black by them.
    /// Detection must still reject blobs that touch an invalid row.
    pub fn from_frame(frame: &FrameView<'_>) -> Result<Self> {
        let (w, h) = (frame.width(), frame.height());
        if h <= FORCE_ROWS || w == 0 || frame.pixels.len() != w * h * 2 {
            return Err(Error::FrameSize {
                width: w,
                height: h,
            });
        }
        let ih = h - FORCE_ROWS;
        let mut data = Vec::with_capacity(w * ih);
        let mut row_valid = Vec::with_capacity(ih);
        for r in FORCE_ROWS..h {
            let valid = frame.row_valid(r);
            row_valid.push(valid);
            if valid {
                data.extend(
                    frame
                        .row(r)
                        .chunks_exact(2)
                        .map(|p| f32::from(green8(p[0], p[1])) / 255.0),
                );
            } else {
                data.extend(std::iter::repeat_n(0.0, w));
            }
        }
        let mut img = Self {
            width: w,
            height: ih,
            origin_row: FORCE_ROWS,
            data,
            row_valid,
        };
        img.fill_lost_rows();
        Ok(img)
    }

    /// The G channel of a full frame's RGB565 pixels (the OV7670 byte order, rows
    /// 0–3 the force block, as [`Self::from_frame`] takes them from a FRAME),
    /// with the image rows `lost` (full-frame numbers) lost: for images that do
    /// not come in a FRAME, such as the simulator's renders.
    pub fn from_rgb565(width: usize, height: usize, pixels: &[u8], lost: &[usize]) -> Result<Self> {
        if height <= FORCE_ROWS || width == 0 || pixels.len() != width * height * 2 {
            return Err(Error::FrameSize { width, height });
        }
        let data = pixels[FORCE_ROWS * width * 2..]
            .chunks_exact(2)
            .map(|p| f32::from(green8(p[0], p[1])) / 255.0)
            .collect();
        let mut img = Self::from_data(width, height - FORCE_ROWS, data)?;
        img.origin_row = FORCE_ROWS;
        img.mark_lost(lost.iter().filter_map(|r| r.checked_sub(FORCE_ROWS)));
        Ok(img)
    }

    /// Sample at `(x, y)`.
    #[must_use]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Row `y`.
    #[must_use]
    pub fn row(&self, y: usize) -> &[f32] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// How many rows are flagged lost.
    #[must_use]
    pub fn lost_rows(&self) -> usize {
        self.row_valid.iter().filter(|v| !**v).count()
    }

    /// Marks rows lost (zeroes them) and fills them again from their neighbours, as
    /// [`Self::from_frame`] does; for tests and for sources other than FRAMEs.
    pub fn mark_lost(&mut self, rows: impl IntoIterator<Item = usize>) {
        for y in rows {
            if y < self.height {
                self.row_valid[y] = false;
                self.data[y * self.width..(y + 1) * self.width].fill(0.0);
            }
        }
        self.fill_lost_rows();
    }

    /// Replaces each lost row by linear interpolation between the nearest valid rows
    /// above and below (or a copy of the one that exists); all-lost leaves zeros.
    pub fn fill_lost_rows(&mut self) {
        let w = self.width;
        let mut y = 0;
        while y < self.height {
            if self.row_valid[y] {
                y += 1;
                continue;
            }
            let start = y;
            while y < self.height && !self.row_valid[y] {
                y += 1;
            }
            let above = start.checked_sub(1);
            let below = (y < self.height).then_some(y);
            for r in start..y {
                for x in 0..w {
                    let v = match (above, below) {
                        (Some(a), Some(b)) => {
                            let t = (r - a) as f32 / (b - a) as f32;
                            self.data[a * w + x] * (1.0 - t) + self.data[b * w + x] * t
                        }
                        (Some(a), None) => self.data[a * w + x],
                        (None, Some(b)) => self.data[b * w + x],
                        (None, None) => 0.0,
                    };
                    self.data[r * w + x] = v;
                }
            }
        }
    }

    /// Quantised to 8 bits (for display, export and cross-check files).
    #[must_use]
    pub fn to_u8(&self) -> Vec<u8> {
        self.data.iter().map(|&v| quantised(v)).collect()
    }

    /// The sample at `(x, y)` quantised to 8 bits, as [`Self::to_u8`] has it.
    #[must_use]
    pub fn get_u8(&self, x: usize, y: usize) -> u8 {
        quantised(self.data[y * self.width + x])
    }

    /// A synthetic stand-in for a spacer image, for tests and benchmarks until the
    /// simulator renders real ones: a dim surface lit from the centre (vignetting
    /// `cos⁴`-like fall-off and a gentle gradient), dark discs, squares and
    /// triangles for the markers, a darker notch, a small specular highlight, and
    /// black outside the lens's image circle. Deterministic, noise-free.
    #[must_use]
    pub fn test_scene(width: usize, height: usize) -> Self {
        let s = width.min(height) as f32 / 240.0;
        let (cx, cy) = (width as f32 / 2.0, height as f32 / 2.0);
        let circle = 0.5 * (width as f32).hypot(height as f32) * 0.97;
        // markers: (centre x, centre y, half-size, shape 0 disc 1 square 2 triangle)
        let markers = [
            (60.0, 70.0, 9.0, 0),
            (180.0, 70.0, 9.0, 0),
            (70.0, 125.0, 8.0, 1),
            (170.0, 125.0, 8.0, 1),
            (80.0, 180.0, 7.0, 2),
            (160.0, 180.0, 7.0, 2),
            (120.0, 40.0, 4.0, 0),
        ];
        let mut data = vec![0.0f32; width * height];
        for y in 0..height {
            for x in 0..width {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let r = (px - cx).hypot(py - cy);
                if r > circle {
                    continue;
                }
                let rn = r / circle;
                let fall = (1.0 - 0.55 * rn * rn).powi(2);
                let mut v = 0.32 * fall + 0.04 * (px / width as f32);
                let (ux, uy) = (px / s, py / s);
                for &(mx, my, hs, shape) in &markers {
                    let (dx, dy) = (ux - mx, uy - my);
                    let inside = match shape {
                        0 => dx.hypot(dy) <= hs,
                        1 => dx.abs() <= hs && dy.abs() <= hs,
                        _ => dy <= hs * 0.6 && dy >= -hs && dx.abs() <= (dy + hs) * 0.6,
                    };
                    if inside {
                        v *= 0.35;
                    }
                }
                // the notch: a dark band at the bottom centre
                if (ux - 120.0).abs() < 14.0 && uy > 215.0 {
                    v *= 0.2;
                }
                // a specular highlight
                let hl = ((ux - 140.0).powi(2) + (uy - 100.0).powi(2)) / 18.0;
                v += 0.45 * (-hl).exp();
                data[y * width + x] = v.min(1.0);
            }
        }
        Self::from_data(width, height, data).expect("length matches by construction")
    }
}

/// Peak signal-to-noise ratio in dB of `test` against `reference`, peak 1.
#[must_use]
pub fn psnr(reference: &[f32], test: &[f32]) -> f64 {
    let n = reference.len().min(test.len()).max(1);
    let mse = reference
        .iter()
        .zip(test)
        .map(|(a, b)| f64::from(a - b).powi(2))
        .sum::<f64>()
        / n as f64;
    10.0 * (1.0 / mse.max(1e-20)).log10()
}
