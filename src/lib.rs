//! # kneebench
//!
//! The console that commissions and bench-tests the wireless sensing knee spacer.
//!
//! The pure core — [`protocol`], [`camera`], [`geometry`], [`profile`] and
//! [`capture`] reading — imports no terminal, serial, USB or async crate. I/O sits at
//! the edges: link sources behind one trait, capture and CSV writers, the UI.
#![warn(missing_docs)]

pub mod analysis;
pub mod calibrate;
pub mod camera;
pub mod capture;
pub mod cli;
pub mod contact;
pub mod femoral;
pub mod geometry;
pub mod link;
pub mod live;
pub mod lsq;
pub mod pipeline;
pub mod pose;
pub mod profile;
pub mod protocol;
pub mod report;
pub mod session;
pub mod sim;
pub mod stats;
pub mod sweep;
pub mod track;
pub mod ui;
pub mod vision;
