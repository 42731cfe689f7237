//! Per-frame vision, pre-processing half (paper Section 4.1): the G channel of a
//! FRAME's image rows is denoised ([`denoise`]: BM3D or a fast Gaussian), its
//! contrast enhanced by the modified Multi-Scale Retinex ([`retinex`], equations
//! (1)–(4)), and, for display, remapped to an undistorted perspective view
//! ([`undistort`]); detected points are undistorted exactly.
//!
//! The stages take a [`GrayImage`] whose lost rows are flagged and filled from their
//! neighbours, so no stage sees the radio's zero rows as black image.

pub mod blur;
pub mod denoise;
pub mod image;
pub mod retinex;
pub mod undistort;

use std::time::{Duration, Instant};

pub use denoise::{Bm3dParams, Denoiser};
pub use image::GrayImage;
pub use retinex::{MsrParams, Retinex};
pub use undistort::{Perspective, UndistortMap, undistort_points};

use crate::camera::Camera;
use crate::protocol::frame::FrameView;

/// Errors of the vision chain.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum Error {
    /// an image buffer that does not match its dimensions
    #[error("image of {width}×{height} cannot hold {len} samples (or is too small)")]
    ImageSize {
        /// width, px
        width: usize,
        /// height, px
        height: usize,
        /// samples given
        len: usize,
    },
    /// a frame without image rows
    #[error("frame of {width}×{height} has no image rows below the force block")]
    FrameSize {
        /// width, px
        width: usize,
        /// height, px
        height: usize,
    },
    /// a parameter out of range (the message names it and quotes the value)
    #[error("{0}")]
    Parameter(String),
}

/// Result alias of the vision chain.
pub type Result<T> = std::result::Result<T, Error>;

/// What the pre-processing does.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PreprocessConfig {
    /// the denoiser (profile or command line)
    pub denoiser: Denoiser,
    /// the Multi-Scale Retinex parameters
    pub msr: MsrParams,
    /// render the undistorted view (display and export only; detection does not need it)
    pub undistorted_view: bool,
    /// focal-length factor of the undistorted view ([`Perspective::for_camera`])
    pub view_zoom: f64,
}

/// Wall-clock time of each stage of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageTimings {
    /// RGB565 → G channel, lost rows filled
    pub decode: Duration,
    /// denoising
    pub denoise: Duration,
    /// Multi-Scale Retinex
    pub retinex: Duration,
    /// undistorted view (zero when not rendered)
    pub undistort: Duration,
}

impl StageTimings {
    /// All stages.
    #[must_use]
    pub fn total(&self) -> Duration {
        self.decode + self.denoise + self.retinex + self.undistort
    }
}

/// One pre-processed frame.
#[derive(Debug, Clone, Default)]
pub struct Preprocessed {
    /// the G channel as received (lost rows filled)
    pub gray: GrayImage,
    /// after denoising
    pub denoised: GrayImage,
    /// after the Multi-Scale Retinex, in `[0, 1]`: what detection works on
    pub enhanced: GrayImage,
    /// the enhanced image as an undistorted perspective view, when asked for
    pub undistorted: Option<GrayImage>,
    /// per-stage durations
    pub timings: StageTimings,
}

/// The pre-processing chain with its reusable buffers and cached remap table.
#[derive(Debug, Default)]
pub struct Preprocessor {
    config: PreprocessConfig,
    retinex: Retinex,
    blur: blur::BlurScratch,
    map: Option<(Camera, UndistortMap)>,
}

impl Preprocessor {
    /// A chain with this configuration (checked here, not per frame).
    pub fn new(config: PreprocessConfig) -> Result<Self> {
        config.msr.validate()?;
        if let Denoiser::Bm3d(p) = &config.denoiser {
            p.validate()?;
        }
        if config.undistorted_view && (config.view_zoom.is_nan() || config.view_zoom <= 0.0) {
            return Err(Error::Parameter(format!(
                "undistorted view zoom {} must be positive",
                config.view_zoom
            )));
        }
        Ok(Self {
            config,
            ..Self::default()
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &PreprocessConfig {
        &self.config
    }

    /// Pre-processes one FRAME; `camera` is needed only for the undistorted view.
    pub fn run_frame(
        &mut self,
        frame: &FrameView<'_>,
        camera: Option<&Camera>,
        out: &mut Preprocessed,
    ) -> Result<()> {
        let t = Instant::now();
        out.gray = GrayImage::from_frame(frame)?;
        let decode = t.elapsed();
        self.run_stages(camera, out)?;
        out.timings.decode = decode;
        Ok(())
    }

    /// Pre-processes an image already in [`GrayImage`] form.
    pub fn run(
        &mut self,
        img: &GrayImage,
        camera: Option<&Camera>,
        out: &mut Preprocessed,
    ) -> Result<()> {
        out.gray.clone_from(img);
        self.run_stages(camera, out)?;
        out.timings.decode = Duration::ZERO;
        Ok(())
    }

    fn run_stages(&mut self, camera: Option<&Camera>, out: &mut Preprocessed) -> Result<()> {
        let t = Instant::now();
        self.config
            .denoiser
            .apply(&out.gray, &mut out.denoised, &mut self.blur)?;
        let t1 = Instant::now();
        self.retinex
            .apply(&out.denoised, &self.config.msr, &mut out.enhanced)?;
        let t2 = Instant::now();
        out.timings.denoise = t1 - t;
        out.timings.retinex = t2 - t1;
        out.timings.undistort = Duration::ZERO;
        match (self.config.undistorted_view, camera) {
            (true, Some(cam)) => {
                let img = &out.enhanced;
                let stale = self
                    .map
                    .as_ref()
                    .is_none_or(|(c, m)| c != cam || !m.fits(img));
                if stale {
                    let view = Perspective::for_camera(cam, self.config.view_zoom);
                    let map = UndistortMap::new(cam, img.width, img.height, img.origin_row, view)?;
                    self.map = Some((*cam, map));
                }
                let (_, map) = self.map.as_ref().expect("set above");
                let mut view = out.undistorted.take().unwrap_or_default();
                map.remap(&out.enhanced, &mut view)?;
                out.undistorted = Some(view);
                out.timings.undistort = t2.elapsed();
            }
            _ => out.undistorted = None,
        }
        Ok(())
    }
}
