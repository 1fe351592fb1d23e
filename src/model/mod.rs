//! Model configs, parameters and the CPU reference math (the numerical truth, spec/models.md).
pub mod config;
pub mod names;
