//! What a job reads: the trajectory files (given, or the shipped split), the model files
//! (given, or the shipped ones), and every input file together, so that no output replaces an
//! input and a results file records the identity of what produced it.
use crate::backend::Precision;
use crate::data::read_dataset;
use crate::eval::cell::Variant;
use crate::eval::identity::{binary, fingerprint, high_level_of, Identity};
use crate::eval::run::EvalData;
use crate::eval::shipped;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Which shipped trajectories the episodes come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Split {
    /// Episodes never trained on (weights/pusht/trajectories-heldout.safetensors).
    #[default]
    Heldout,
    /// Training episodes (weights/pusht/trajectories-train.safetensors), as the reference does.
    Train,
}

/// Where a job's episodes and its empirical macro bank come from.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DataSource {
    /// Trajectories the episodes come from; None: the shipped `split`.
    pub dataset: Option<PathBuf>,
    /// The shipped split, when `dataset` is None (heldout when neither is given).
    pub split: Option<Split>,
    /// Trajectories of the bank; None: the shipped training split when the episodes are
    /// shipped ones, else the episodes' own file.
    pub bank: Option<PathBuf>,
}

impl DataSource {
    /// The trajectory files of the episodes and (when not the same) of the macro bank.
    pub fn paths(&self) -> Result<(PathBuf, Option<PathBuf>)> {
        if self.dataset.is_some() && self.split.is_some() {
            return Err(Error::input("--split picks one of the shipped trajectory files; with --dataset it has no meaning (give one or the other)"));
        }
        let (episodes, shipped_eps) = match (&self.dataset, self.split.unwrap_or_default()) {
            (Some(p), _) => (p.clone(), false),
            (None, Split::Heldout) => (shipped::require(shipped::HELDOUT, "--dataset")?, true),
            (None, Split::Train) => (shipped::require(shipped::TRAIN, "--dataset")?, true),
        };
        let bank = match &self.bank {
            Some(p) => Some(p.clone()),
            None if shipped_eps => Some(shipped::require(shipped::TRAIN, "--bank")?),
            None => None,
        };
        let bank = bank.filter(|b| *b != episodes);
        Ok((episodes, bank))
    }

    /// The episodes' and the bank's trajectories, read.
    pub fn load(&self) -> Result<EvalData> {
        let (episodes, bank) = self.paths()?;
        let data = EvalData::new(read_dataset(&episodes)?);
        Ok(match bank {
            Some(b) => data.with_bank(read_dataset(&b)?),
            None => data,
        })
    }
}

/// The input files of a run, for checking outputs against and for its identity.
#[derive(Clone, Debug, Default)]
pub struct RunInputs {
    pub weights: Option<PathBuf>,
    pub flat_weights: Option<PathBuf>,
    pub dataset: PathBuf,
    pub bank: Option<PathBuf>,
    /// Other files read (a grid or config file), each with what it is.
    pub others: Vec<(&'static str, PathBuf)>,
}

impl RunInputs {
    /// `(what, path)` of every input.
    pub fn list(&self) -> Vec<(&str, &Path)> {
        let mut v: Vec<(&str, &Path)> = Vec::new();
        v.extend(self.weights.as_deref().map(|p| ("weights file", p)));
        v.extend(self.flat_weights.as_deref().map(|p| ("flat weights file", p)));
        v.push(("dataset", &self.dataset));
        v.extend(self.bank.as_deref().map(|p| ("bank dataset", p)));
        v.extend(self.others.iter().map(|(w, p)| (*w, p.as_path())));
        v
    }

    /// Checks `out` is a usable output and none of these inputs.
    pub fn check_output(&self, out: &Path) -> Result<()> {
        crate::outfile::check_output(out, &self.list())
    }

    /// The identity of a run on these inputs with a backend of kind `backend` at `precision`.
    pub fn identity(&self, backend: &str, precision: Precision) -> Result<Identity> {
        let fp = |p: &Option<PathBuf>| p.as_deref().map(fingerprint).transpose();
        Ok(Identity {
            weights: fp(&self.weights)?,
            flat_weights: fp(&self.flat_weights)?,
            dataset: fingerprint(&self.dataset)?,
            bank: fp(&self.bank)?,
            binary: binary(),
            precision: precision.name().into(),
            backend: backend.into(),
            high_level: self.weights.as_deref().map(high_level_of).transpose()?.flatten(),
        })
    }
}

/// The model files of a sweep (main, flat): the given ones, else the shipped ones that exist.
/// A main file given without a flat one serves the flat cells too, so the shipped LeWM fills
/// in only when neither is given.
pub fn shipped_models(main: Option<PathBuf>, flat: Option<PathBuf>) -> (Option<PathBuf>, Option<PathBuf>) {
    match main {
        Some(m) => (Some(m), flat),
        None => (shipped::existing(shipped::HILEWM), flat.or_else(|| shipped::existing(shipped::LEWM))),
    }
}

/// The model file of a variant: the given one, else the shipped one (LeWM for flat, Hi-LeWM
/// otherwise; flat falls back to the Hi-LeWM file's low level when no LeWM is shipped).
pub fn weights_for(given: Option<PathBuf>, variant: Variant) -> Result<PathBuf> {
    if let Some(p) = given {
        return Ok(p);
    }
    if variant == Variant::Flat && !shipped::path(shipped::LEWM).exists() && shipped::path(shipped::HILEWM).exists() {
        return Ok(shipped::path(shipped::HILEWM));
    }
    let name = if variant == Variant::Flat { shipped::LEWM } else { shipped::HILEWM };
    shipped::require(name, "--weights")
}

/// Whether two paths name one file (so a relative and an absolute spelling agree).
pub fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}
