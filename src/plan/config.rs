//! Planner configs: plain serde structs (TOML / JSON) with validation that names the bad field.
//! Model-independent checks live here; checks against a model (widths, the macro encoder's
//! maximum chunk length, a bank's span) happen when a policy is built.
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

fn one() -> f32 {
    1.0
}
fn yes() -> bool {
    true
}
fn one_usize() -> usize {
    1
}

/// One Gaussian CEM solve (spec/planning.md section 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CemConfig {
    pub samples: usize,
    pub iterations: usize,
    pub topk: usize,
    /// Initial std of every coordinate, reset at every solve.
    #[serde(default = "one")]
    pub var_scale: f32,
    /// Floor on the refitted std (the reference has none).
    #[serde(default)]
    pub min_std: Option<f32>,
    /// Return the lowest-cost candidate seen instead of the final mean (the reference returns the mean).
    #[serde(default)]
    pub return_best: bool,
}

impl CemConfig {
    pub fn new(samples: usize, iterations: usize, topk: usize) -> Self {
        CemConfig { samples, iterations, topk, var_scale: 1.0, min_std: None, return_best: false }
    }

    pub fn validate(&self, what: &str) -> Result<()> {
        if self.samples == 0 || self.iterations == 0 {
            return Err(Error::config(format!("{what}: samples ({}) and iterations ({}) must be >= 1", self.samples, self.iterations)));
        }
        if self.topk > self.samples {
            return Err(Error::config(format!("{what}: top-k {} exceeds samples {}", self.topk, self.samples)));
        }
        if self.topk < 2 {
            return Err(Error::config(format!(
                "{what}: top-k {} leaves the unbiased elite std undefined (ddof 1 needs >= 2 elites)",
                self.topk
            )));
        }
        if !(self.var_scale.is_finite() && self.var_scale > 0.0) {
            return Err(Error::config(format!("{what}: var_scale must be finite and > 0, got {}", self.var_scale)));
        }
        if let Some(m) = self.min_std {
            if !(m.is_finite() && m >= 0.0) {
                return Err(Error::config(format!("{what}: min_std must be finite and >= 0, got {m}")));
            }
        }
        Ok(())
    }
}

/// The low-level planner: CEM over `horizon` action blocks, executing `receding` of them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LowConfig {
    /// h (flat) or h_l (hierarchical), in action blocks.
    pub horizon: usize,
    /// r or r_l: blocks executed before the next replan.
    pub receding: usize,
    /// Start each solve from the previous plan shifted by `receding` blocks, zero-padded.
    #[serde(default = "yes")]
    pub warm_start: bool,
    pub cem: CemConfig,
}

impl LowConfig {
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.horizon == 0 {
            return Err(Error::config(format!("{what}: horizon must be >= 1 block")));
        }
        if self.receding == 0 || self.receding > self.horizon {
            return Err(Error::config(format!(
                "{what}: receding {} must be between 1 and the horizon {}",
                self.receding, self.horizon
            )));
        }
        self.cem.validate(what)
    }
}

/// How empirical-macro CEM draws anchors from the bank (spec/planning.md section 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum BankSampling {
    /// One bank entry per candidate: consecutive chunks of one trajectory.
    #[default]
    Sequence,
    /// Each stage k from its own entry (stage k of that entry).
    Independent,
}

fn default_bank_size() -> usize {
    4096
}
fn default_lambda() -> f32 {
    0.1
}
fn default_chunk_len() -> usize {
    5
}

/// Empirical-macro CEM (Hi-LeWM-C's high-level solver).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmpiricalConfig {
    pub samples: usize,
    pub iterations: usize,
    pub topk: usize,
    /// Initial residual std (lambda_res).
    #[serde(default = "default_lambda")]
    pub lambda_res: f32,
    /// Bank entries N.
    #[serde(default = "default_bank_size")]
    pub bank_size: usize,
    /// Block tokens per macro chunk.
    #[serde(default = "default_chunk_len")]
    pub chunk_len: usize,
    #[serde(default)]
    pub sampling: BankSampling,
}

impl EmpiricalConfig {
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.samples == 0 || self.iterations == 0 {
            return Err(Error::config(format!("{what}: samples ({}) and iterations ({}) must be >= 1", self.samples, self.iterations)));
        }
        if self.topk == 0 || self.topk > self.samples {
            return Err(Error::config(format!("{what}: top-k {} must be between 1 and samples {}", self.topk, self.samples)));
        }
        if !(self.lambda_res.is_finite() && self.lambda_res >= 0.0) {
            return Err(Error::config(format!("{what}: lambda_res must be finite and >= 0, got {}", self.lambda_res)));
        }
        if self.bank_size == 0 || self.chunk_len == 0 {
            return Err(Error::config(format!(
                "{what}: bank_size ({}) and chunk_len ({}) must be >= 1",
                self.bank_size, self.chunk_len
            )));
        }
        Ok(())
    }
}

/// The high-level solver: Gaussian CEM (Hi-LeWM) or empirical-macro CEM (Hi-LeWM-C).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum HighSolver {
    Gaussian(CemConfig),
    Empirical(EmpiricalConfig),
}

/// The high level of Hi-LeWM (spec/planning.md sections 4 to 6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HighConfig {
    /// h_h macros.
    pub horizon: usize,
    /// h_replan, in env steps (online execution only).
    pub replan_every: usize,
    /// Warm-start the Gaussian solver from the previous plan (empirical CEM ignores it).
    #[serde(default = "yes")]
    pub warm_start: bool,
    /// Macros the previous plan is shifted by for the warm start.
    #[serde(default = "one_usize")]
    pub warm_shift: usize,
    /// Cleaner option: a high-level replan clears the low-level buffer so the low level aims at
    /// the new subgoal at once. Off by default: the reference keeps executing the old buffer
    /// and picks the new subgoal up only when it empties.
    #[serde(default)]
    pub follow_new_subgoal: bool,
    pub solver: HighSolver,
}

impl HighConfig {
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.horizon == 0 || self.replan_every == 0 {
            return Err(Error::config(format!(
                "{what}: horizon h_h ({}) and replan_every ({}) must be >= 1",
                self.horizon, self.replan_every
            )));
        }
        if self.warm_shift == 0 {
            return Err(Error::config(format!("{what}: warm_shift must be >= 1 macro")));
        }
        match &self.solver {
            HighSolver::Gaussian(c) => c.validate(what),
            HighSolver::Empirical(c) => c.validate(what),
        }
    }
}

/// Ceil(d / h_h): the default stage duration of staged execution, in env steps.
pub fn default_stage_duration(offset: usize, stages: usize) -> usize {
    offset.div_ceil(stages.max(1)).max(1)
}
