//! Parse throughput benchmark (filled in by the protocol test work).
fn main() {}
