//! The `hilewm` command line: argument parsing and printing only.
fn main() {}
