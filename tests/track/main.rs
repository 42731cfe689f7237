//! The 6-DOF tracker: bad input, the harsh fixtures, frames rendered elsewhere, free
//! motion, the bench.

#[path = "../support/mod.rs"]
mod support;

mod bad_input;
mod fixtures;
mod foreign;
mod kinetic;
mod sweep;
