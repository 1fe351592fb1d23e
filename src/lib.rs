//! hilewm: batched CEM planning with LeWM / Hi-LeWM latent world models.
//! Layers (bottom to top, each imports only those below): tensor/weights -> model -> backend
//! -> plan; env and data stand beside them; eval on top. See docs/architecture.md.
pub mod error;
pub mod tensor;
pub mod weights;
pub mod outfile;
pub mod memory;
pub mod model;
pub mod backend;
pub mod plan;
pub mod env;
pub mod data;
pub mod eval;

pub use error::{Error, Result, Within};
