//! Commissioning: camera and force calibration.

#[path = "../support/mod.rs"]
mod support;

mod camera;
mod force;
