//! Commissioning: measuring a new spacer's camera intrinsics and force gains (issue 9).
//!
//! - Camera: [`corners::detect`] finds a chessboard's inner corners with sub-pixel
//!   refinement; [`zhang::initialise`] gives first intrinsics and per-view poses (Zhang's
//!   homography method; for Kannala-Brandt on points unwrapped with the equidistant model
//!   `r = f·ϑ`); [`bundle::refine`] runs Levenberg-Marquardt over every intrinsic and every
//!   view's pose, and reports residuals and parameter standard deviations.
//! - Force: [`force::fit`] takes the mean codes of unloaded and loaded stretches and fits
//!   each channel's tare offset and gain, with linearity and hysteresis.
//! - [`provenance`] records when, from what and with what residuals a profile section was
//!   made; [`chart`] draws the per-view error bar chart.
//!
//! Pure: no terminal, serial, USB or async crate.

pub mod bundle;
pub mod chart;
pub mod corners;
pub mod force;
pub mod provenance;
pub mod zhang;

use nalgebra::{Matrix3, Vector3};

/// Why a calibration step failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A `--board` text that is not `COLSxROWS`.
    #[error(
        "calibrate: board {0:?} is not understood (expected inner corners as columns x rows, e.g. 9x6, each 2 to 50)"
    )]
    Board(String),
    /// A value out of its range.
    #[error("calibrate: {what} '{value}' is out of range ({allowed})")]
    OutOfRange {
        /// which value
        what: &'static str,
        /// the bad value
        value: f64,
        /// what is allowed
        allowed: &'static str,
    },
    /// No chessboard of the asked size was found in a view.
    #[error("calibrate: {view}: no {cols}x{rows} chessboard found ({found} corners identified)")]
    NoBoard {
        /// the view (file name or frame)
        view: String,
        /// inner corners per row
        cols: usize,
        /// inner corners per column
        rows: usize,
        /// how many corners of the grid were identified
        found: usize,
    },
    /// Too few usable views for the model.
    #[error("calibrate: {found} usable views, at least {need} needed")]
    TooFewViews {
        /// usable views
        found: usize,
        /// needed
        need: usize,
    },
    /// The initial estimate or the bundle failed numerically.
    #[error("calibrate: {0}")]
    Numerical(String),
    /// Force calibration data that cannot give a fit.
    #[error("calibrate force: {0}")]
    Force(String),
    /// Drawing or saving a chart failed.
    #[error("calibrate: chart {path:?}: {message}")]
    Chart {
        /// the file
        path: std::path::PathBuf,
        /// what went wrong
        message: String,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// A chessboard: `cols × rows` inner corners, squares of `square_mm`.
///
/// Its frame has the inner corner `(i, j)` at `(i·S, j·S, 0)`; the printed squares span
/// `−S ≤ x ≤ cols·S`, `−S ≤ y ≤ rows·S`; the square `0 < x, y < S` is white.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    /// inner corners along x
    pub cols: usize,
    /// inner corners along y
    pub rows: usize,
    /// side of a square, mm
    pub square_mm: f64,
}

impl Board {
    /// Parses `COLSxROWS` (inner corners) with a square size.
    pub fn parse(text: &str, square_mm: f64) -> Result<Self> {
        let bad = || Error::Board(text.to_owned());
        let (c, r) = text.trim().split_once(['x', 'X', '×']).ok_or_else(bad)?;
        let cols: usize = c.trim().parse().map_err(|_| bad())?;
        let rows: usize = r.trim().parse().map_err(|_| bad())?;
        if !(2..=50).contains(&cols) || !(2..=50).contains(&rows) {
            return Err(bad());
        }
        if !(square_mm.is_finite() && square_mm > 0.0 && square_mm <= 1000.0) {
            return Err(Error::OutOfRange {
                what: "square size",
                value: square_mm,
                allowed: "0 to 1000 mm",
            });
        }
        Ok(Self {
            cols,
            rows,
            square_mm,
        })
    }

    /// The inner corners in the board frame, row-major (`j·cols + i`).
    #[must_use]
    pub fn corners(&self) -> Vec<Vector3<f64>> {
        let s = self.square_mm;
        (0..self.rows)
            .flat_map(|j| {
                (0..self.cols).map(move |i| Vector3::new(i as f64 * s, j as f64 * s, 0.0))
            })
            .collect()
    }

    /// Number of inner corners.
    #[must_use]
    pub fn len(&self) -> usize {
        self.cols * self.rows
    }

    /// Never: a board has at least 2×2 corners.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Where a board is seen from: a board point `p` is at `rotation · p + translation` in
/// the camera frame (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardPose {
    /// board to camera
    pub rotation: Matrix3<f64>,
    /// the board origin in the camera frame, mm
    pub translation: Vector3<f64>,
}

impl BoardPose {
    /// A board point in the camera frame.
    #[must_use]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }
}

/// `exp([w]×)`: the rotation of angle `|w|` about `w` (Rodrigues).
#[must_use]
pub fn rotation_exp(w: &Vector3<f64>) -> Matrix3<f64> {
    nalgebra::Rotation3::new(*w).into_inner()
}

/// Zhang's initialisation, then the bundle over all views (corners in board order).
pub fn calibrate_camera(
    model: crate::profile::CameraModel,
    width: u32,
    height: u32,
    board: &Board,
    views: &[Vec<nalgebra::Vector2<f64>>],
) -> Result<bundle::Solution> {
    let (camera, poses) = zhang::initialise(model, width, height, board, views)?;
    bundle::refine(&camera, &poses, board, views)
}

/// Puts a calibrated camera into the profile, replacing the entry for its resolution.
pub fn apply_camera(profile: &mut crate::profile::Profile, camera: &crate::camera::Camera) {
    use crate::camera::Distortion;
    use crate::profile::{Calibration, CameraModel};
    let entry = match camera.distortion {
        Distortion::KannalaBrandt(k) => Calibration {
            width: camera.width,
            height: camera.height,
            model: CameraModel::KannalaBrandt,
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
            k1: k[0],
            k2: k[1],
            k3: k[2],
            k4: Some(k[3]),
            p1: None,
            p2: None,
        },
        Distortion::BrownConrady { k1, k2, p1, p2, k3 } => Calibration {
            width: camera.width,
            height: camera.height,
            model: CameraModel::BrownConrady,
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
            k1,
            k2,
            k3,
            k4: None,
            p1: Some(p1),
            p2: Some(p2),
        },
    };
    let list = &mut profile.camera.calibration;
    match list
        .iter_mut()
        .find(|c| c.width == camera.width && c.height == camera.height)
    {
        Some(c) => *c = entry,
        None => list.push(entry),
    }
}

/// Puts fitted offsets and gains into the profile's force channels (positions and the
/// rest of `[force]` stay).
pub fn apply_force(profile: &mut crate::profile::Profile, fit: &force::ForceFit) {
    for (ch, f) in profile.force.channel.iter_mut().zip(&fit.channels) {
        ch.offset = f.offset;
        ch.gain_n_per_code = f.gain_n_per_code;
    }
}
