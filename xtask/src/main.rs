//! Project tasks: `cargo xtask verify`.
fn main() {}
