//! What the test groups share: the logs' reader, the binary's runs, the console's
//! fixed states, the pose tests' synthetic frames. Each group uses a part of it.
#![allow(dead_code)]

pub mod logs;
pub mod pose;
pub mod sweeps;
pub mod ui;
