//! The files `weights/pusht/` ships (models and trajectories), found from the working
//! directory or, failing that, from the source tree the binary was built in, so that
//! `hilewm eval` with no file flags runs on them.
use crate::{Error, Result};
use std::path::{Path, PathBuf};

pub const DIR: &str = "weights/pusht";
/// The flat LeWM.
pub const LEWM: &str = "lewm.safetensors";
/// The whole Hi-LeWM (its low level is a LeWM too).
pub const HILEWM: &str = "hilewm.safetensors";
/// Held-out trajectories (never trained on): evaluation starts and goals by default.
pub const HELDOUT: &str = "trajectories-heldout.safetensors";
/// Training-split trajectories: the empirical macro bank, and evaluation with `--split train`.
pub const TRAIN: &str = "trajectories-train.safetensors";

/// `weights/pusht/NAME` under the working directory when it is there, else under the source
/// tree (the working-directory path when neither exists, for the error message).
pub fn path(name: &str) -> PathBuf {
    let local = Path::new(DIR).join(name);
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join(DIR).join(name);
    if !local.exists() && built.exists() {
        built
    } else {
        local
    }
}

/// The shipped file when it exists.
pub fn existing(name: &str) -> Option<PathBuf> {
    Some(path(name)).filter(|p| p.exists())
}

/// A shipped file that must exist, or an error naming it and what to do instead.
pub fn require(name: &str, flag: &str) -> Result<PathBuf> {
    let p = path(name);
    if !p.exists() {
        return Err(Error::input(format!("no {flag} given and the shipped {} does not exist: pass {flag}, or make the file with the recipe in {DIR}/README.md", p.display())));
    }
    Ok(p)
}
