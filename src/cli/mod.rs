//! Subcommands, one file per area; `main.rs` flattens them into `hilewm`. Each is a few lines
//! over the library.
pub mod bench;
pub mod data;
pub mod engine;
pub mod env;
pub mod eval;
pub mod progress;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod slurm;
pub mod sweep;
