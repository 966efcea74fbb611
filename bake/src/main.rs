//! The `seam` command line (skeleton).
fn main() {}
