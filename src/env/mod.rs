//! Environments. Knows nothing of models or planning.
pub mod pusht;
