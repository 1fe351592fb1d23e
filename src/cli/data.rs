//! The data flags of the commands that run episodes: which trajectories the episodes and the
//! macro bank come from (the shipped files of `weights/pusht/` when not given); and the flags
//! `eval` and `sweep` share.
use super::engine::EngineArgs;
use clap::{Args, ValueEnum};
use hilewm::eval::jobs::inputs::DataSource;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Split {
    /// Episodes never trained on (weights/pusht/trajectories-heldout.safetensors).
    Heldout,
    /// Training episodes (weights/pusht/trajectories-train.safetensors), as the reference does.
    Train,
}

#[derive(Args, Clone, Debug)]
pub struct DataArgs {
    /// Trajectories the episodes come from (starts, goals; action statistics when the model
    /// has none). Default: the shipped split chosen by --split.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Which shipped trajectories the episodes come from, when --dataset is not given
    /// [default: heldout].
    #[arg(long, value_enum)]
    pub split: Option<Split>,
    /// Trajectories the empirical macro bank (hilewm-c) is built from. Default: the shipped
    /// training split when the episodes are shipped ones, else the --dataset itself.
    #[arg(long)]
    pub bank: Option<PathBuf>,
}

impl DataArgs {
    /// The library's description of these flags.
    pub fn source(&self) -> DataSource {
        let split = self.split.map(|s| match s {
            Split::Heldout => hilewm::eval::jobs::inputs::Split::Heldout,
            Split::Train => hilewm::eval::jobs::inputs::Split::Train,
        });
        DataSource { dataset: self.dataset.clone(), split, bank: self.bank.clone() }
    }
}

/// The flags of the commands that run cells into a results file (`eval`, `sweep`).
#[derive(Args, Clone, Debug)]
pub struct CellRunArgs {
    /// Override a field of every cell, e.g. --set low.cem.samples=64 (repeatable).
    #[arg(long = "set")]
    pub sets: Vec<String>,
    /// Results file (JSON lines: a header, then one record per finished cell; `eval` runs a
    /// cell per seed), created or resumed: cells already in it are not run again.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub engine: EngineArgs,
}
