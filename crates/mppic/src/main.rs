//! The mppic command line.
fn main() {}
