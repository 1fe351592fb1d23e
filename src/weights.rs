//! safetensors read/write, dtype widening, key aliases and validation reports.
