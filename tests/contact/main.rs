//! The contact map and the force–vision cross-check.

#[path = "../support/mod.rs"]
mod support;

mod cross_check;
mod map;
