//! Ground console (placeholder until the console issue lands).
fn main() {}
