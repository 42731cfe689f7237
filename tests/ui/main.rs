//! The console: state machine, panels (snapshots), the binary under a pseudo-terminal, replays.

#[path = "../support/mod.rs"]
mod support;

mod app;
mod kinetic;
mod panels;
mod pty;
mod replay;
