//! Pre-processing: BM3D, the Gaussian, Multi-Scale Retinex.

#[path = "../support/mod.rs"]
mod support;

mod bm3d;
mod preprocess;
