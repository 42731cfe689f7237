//! The receiver protocol and captures: golden vectors, properties, the independent checker, memory, cuts.

#[path = "../support/mod.rs"]
mod support;

mod capture;
mod cut;
mod golden;
mod kcap_check;
mod memory;
mod props;
