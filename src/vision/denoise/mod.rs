//! Denoising: BM3D as the paper uses it (Section 4.1, its ref. 23) for offline quality,
//! and a small Gaussian for live use, where BM3D's ≈ 100 ms would not leave room for
//! detection at the link's frame rate.

pub mod bm3d;

pub use bm3d::{Bm3dParams, bm3d};

use super::blur::{BlurScratch, gaussian_blur};
use super::image::GrayImage;
use super::{Error, Result};

/// Which denoiser the pre-processing runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Denoiser {
    /// none: the raw G channel
    None,
    /// a separable Gaussian of this σ (px); cheap, for the live view
    Gaussian {
        /// standard deviation, px
        sigma: f32,
    },
    /// BM3D, both stages
    Bm3d(Bm3dParams),
}

impl Default for Denoiser {
    /// The live default: a Gaussian of σ = 0.8 px, which halves the sensor noise
    /// (σ ≈ 8/255) and moves no edge, so centroids stay unbiased.
    fn default() -> Self {
        Self::Gaussian { sigma: 0.8 }
    }
}

impl Denoiser {
    /// By name, as a profile or the command line spells it: `none`, `gaussian`
    /// (σ 0.8 px) or `bm3d` (for noise σ `noise_sigma`, in full-scale units).
    pub fn from_name(name: &str, noise_sigma: f32) -> Result<Self> {
        match name.trim().to_ascii_lowercase().as_str() {
            "none" | "off" => Ok(Self::None),
            "gaussian" | "fast" => Ok(Self::default()),
            "bm3d" => Ok(Self::Bm3d(Bm3dParams {
                sigma: noise_sigma,
                ..Bm3dParams::default()
            })),
            _ => Err(Error::Parameter(format!(
                "unknown denoiser \"{name}\" (expected none, gaussian or bm3d)"
            ))),
        }
    }

    /// The name [`Self::from_name`] accepts.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Gaussian { .. } => "gaussian",
            Self::Bm3d(_) => "bm3d",
        }
    }

    /// Denoises `img` into `out` (same size; validity mask copied).
    pub fn apply(
        &self,
        img: &GrayImage,
        out: &mut GrayImage,
        scratch: &mut BlurScratch,
    ) -> Result<()> {
        out.width = img.width;
        out.height = img.height;
        out.origin_row = img.origin_row;
        out.row_valid.clone_from(&img.row_valid);
        match self {
            Self::None => out.data.clone_from(&img.data),
            Self::Gaussian { sigma } => {
                if !sigma.is_finite() || *sigma < 0.0 {
                    return Err(Error::Parameter(format!(
                        "gaussian denoiser sigma {sigma} is invalid"
                    )));
                }
                gaussian_blur(
                    &img.data,
                    img.width,
                    img.height,
                    *sigma,
                    &mut out.data,
                    scratch,
                );
            }
            Self::Bm3d(p) => out.data = bm3d(&img.data, img.width, img.height, p)?,
        }
        Ok(())
    }
}
