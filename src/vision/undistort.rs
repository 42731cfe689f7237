//! Lens distortion (paper Section 4.1, last step), per the profile's model
//! ([`Camera`]: Kannala-Brandt or Brown-Conrady).
//!
//! - [`UndistortMap`]: a precomputed table giving, for every pixel of an undistorted
//!   perspective view, its source position in the camera image; the remap is then
//!   one bilinear interpolation per pixel. For display and export only: the pose
//!   works on exactly undistorted points, not on a resampled image.
//! - [`undistort_points`]: exact (Newton, [`Camera::undistort`]) undistortion of
//!   detected points to normalised coordinates `(x/z, y/z)`.
//!
//! Coordinates are full-frame pixels as in [`Camera`]; image row `y` is full-frame row
//! `origin_row + y` ([`GrayImage::origin_row`]).

use super::image::GrayImage;
use super::{Error, Result};
use crate::camera::Camera;

/// The pinhole camera of the undistorted view, same pixel conventions as [`Camera`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perspective {
    /// focal length along u, px
    pub fx: f64,
    /// focal length along v, px
    pub fy: f64,
    /// principal point u, px (full frame)
    pub cx: f64,
    /// principal point v, px (full frame)
    pub cy: f64,
}

impl Perspective {
    /// The view with the camera's own principal point and its focal lengths times
    /// `zoom` (below 1 shows more of a wide-angle image, compressed).
    #[must_use]
    pub fn for_camera(cam: &Camera, zoom: f64) -> Self {
        Self {
            fx: cam.fx * zoom,
            fy: cam.fy * zoom,
            cx: cam.cx,
            cy: cam.cy,
        }
    }

    /// Normalised coordinates `(x/z, y/z)` to view pixels.
    #[must_use]
    pub fn to_pixel(&self, a: f64, b: f64) -> (f64, f64) {
        (self.fx * a + self.cx, self.fy * b + self.cy)
    }
}

/// Where one view pixel samples the camera image.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Tap {
    /// index of the top-left source sample; `u32::MAX` outside the camera image
    index: u32,
    /// bilinear weights along x and y
    wx: f32,
    wy: f32,
}

/// A precomputed remap from a camera image to an undistorted perspective view.
#[derive(Debug, Clone)]
pub struct UndistortMap {
    width: usize,
    height: usize,
    origin_row: usize,
    view: Perspective,
    taps: Vec<Tap>,
}

impl UndistortMap {
    /// The table for images of `width × height` whose row 0 is full-frame row
    /// `origin_row`, viewed through `view`; the view has the same size and origin.
    pub fn new(
        cam: &Camera,
        width: usize,
        height: usize,
        origin_row: usize,
        view: Perspective,
    ) -> Result<Self> {
        if width < 2 || height < 2 {
            return Err(Error::ImageSize {
                width,
                height,
                len: width * height,
            });
        }
        if !(view.fx > 0.0 && view.fy > 0.0) {
            return Err(Error::Parameter(format!(
                "undistorted view focal lengths ({}, {}) must be positive",
                view.fx, view.fy
            )));
        }
        let mut taps = Vec::with_capacity(width * height);
        let outside = Tap {
            index: u32::MAX,
            wx: 0.0,
            wy: 0.0,
        };
        for y in 0..height {
            let v_view = (y + origin_row) as f64;
            for x in 0..width {
                let a = (x as f64 - view.cx) / view.fx;
                let b = (v_view - view.cy) / view.fy;
                let (mx, my) = cam.distort(a, b);
                let su = cam.fx * mx + cam.cx;
                let sv = cam.fy * my + cam.cy - origin_row as f64;
                // Kannala-Brandt folds rays beyond 90°; a perspective view has none
                let in_image = su >= 0.0
                    && sv >= 0.0
                    && su <= (width - 1) as f64
                    && sv <= (height - 1) as f64
                    && su.is_finite()
                    && sv.is_finite();
                if !in_image {
                    taps.push(outside);
                    continue;
                }
                let x0 = (su.floor() as usize).min(width - 2);
                let y0 = (sv.floor() as usize).min(height - 2);
                taps.push(Tap {
                    index: (y0 * width + x0) as u32,
                    wx: (su - x0 as f64) as f32,
                    wy: (sv - y0 as f64) as f32,
                });
            }
        }
        Ok(Self {
            width,
            height,
            origin_row,
            view,
            taps,
        })
    }

    /// The view this table renders.
    #[must_use]
    pub fn view(&self) -> Perspective {
        self.view
    }

    /// Whether this table fits images of this geometry.
    #[must_use]
    pub fn fits(&self, img: &GrayImage) -> bool {
        img.width == self.width && img.height == self.height && img.origin_row == self.origin_row
    }

    /// Renders the undistorted view of `img` into `out`; pixels outside the camera
    /// image are 0. A view row is flagged invalid when any sample it takes lies on
    /// a lost row.
    pub fn remap(&self, img: &GrayImage, out: &mut GrayImage) -> Result<()> {
        if !self.fits(img) {
            return Err(Error::ImageSize {
                width: img.width,
                height: img.height,
                len: img.data.len(),
            });
        }
        let w = self.width;
        out.width = w;
        out.height = self.height;
        out.origin_row = self.origin_row;
        out.data.resize(w * self.height, 0.0);
        out.row_valid.clear();
        out.row_valid.resize(self.height, true);
        let src = &img.data;
        let all_valid = img.row_valid.iter().all(|v| *v);
        for (y, (orow, trow)) in out
            .data
            .chunks_exact_mut(w)
            .zip(self.taps.chunks_exact(w))
            .enumerate()
        {
            for (o, t) in orow.iter_mut().zip(trow) {
                if t.index == u32::MAX {
                    *o = 0.0;
                    continue;
                }
                let i = t.index as usize;
                let top = src[i] + t.wx * (src[i + 1] - src[i]);
                let bot = src[i + w] + t.wx * (src[i + w + 1] - src[i + w]);
                *o = top + t.wy * (bot - top);
                if !all_valid {
                    let sy = i / w;
                    if !img.row_valid[sy] || !img.row_valid[sy + 1] {
                        out.row_valid[y] = false;
                    }
                }
            }
        }
        Ok(())
    }
}

/// Exact undistortion of detected points (full-frame pixels) to normalised
/// coordinates `(x/z, y/z)`; `None` for a point the model cannot invert.
#[must_use]
pub fn undistort_points(cam: &Camera, points: &[(f64, f64)]) -> Vec<Option<(f64, f64)>> {
    points
        .iter()
        .map(|&(u, v)| cam.undistort((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy))
        .collect()
}

/// Exact undistortion of detected points into the pixels of the perspective `view`.
#[must_use]
pub fn undistort_points_to_view(
    cam: &Camera,
    view: &Perspective,
    points: &[(f64, f64)],
) -> Vec<Option<(f64, f64)>> {
    undistort_points(cam, points)
        .into_iter()
        .map(|p| p.map(|(a, b)| view.to_pixel(a, b)))
        .collect()
}
