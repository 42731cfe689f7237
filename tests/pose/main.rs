//! The pose solvers on synthetic points, and the accuracy harness.

#[path = "../support/mod.rs"]
mod support;

mod accuracy;
mod accuracy_table;
mod degenerate;
mod noise;
mod p4p;
mod trajectory;
