//! Subcommands, one file per area; each is a few lines over the library.
pub mod engine;
