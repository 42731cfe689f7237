//! Headless runs and what they write: replays, batches, resumed sweeps, plots, rig registration, the certificate.

#[path = "../support/mod.rs"]
mod support;

mod batch;
mod certificate;
mod console_memory;
mod foreign;
mod plots;
mod rig_registration;
mod sweep_resume;
