//! Subcommands, one file per area; `main.rs` flattens them into `hilewm`.
pub mod env;
