//! The live link over real serial ports (pseudo-terminals): receiver, simulator, stage, recorder.

#[path = "../support/mod.rs"]
mod support;

mod live;
mod record_port;
mod record_sim;
mod sim_pty;
mod stage;
