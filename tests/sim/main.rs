//! The simulator: its captures, its renderer, its byte stream.

#[path = "../support/mod.rs"]
mod support;

mod capture;
mod render;
mod stream;
