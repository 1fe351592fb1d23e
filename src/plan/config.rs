//! Planner configs: plain serde structs (TOML / JSON) with validation that names the bad field.
//! Model-independent checks live here; checks against a model (widths, the macro encoder's
//! maximum chunk length, a bank's span) happen when a policy is built.
pub use super::discrete::{CodeSource, DiscreteConfig};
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

/// One Gaussian CEM solve (docs/planning.md section 2).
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
        check_budget(what, self.samples, self.iterations)?;
        if self.topk > self.samples {
            return Err(Error::config(format!("{what}: top-k {} exceeds samples {}", self.topk, self.samples)));
        }
        if self.topk < 2 {
            return Err(Error::config(format!(
                "{what}: top-k {} leaves the unbiased elite std undefined (ddof 1 needs >= 2 elites)",
                self.topk
            )));
        }
        check_var_scale(what, self.var_scale)?;
        if let Some(m) = self.min_std {
            if !(m.is_finite() && m >= 0.0) {
                return Err(Error::config(format!("{what}: min_std must be finite and >= 0, got {m}")));
            }
        }
        Ok(())
    }
}

/// Every solver's budget: at least one sample and one iteration.
fn check_budget(what: &str, samples: usize, iterations: usize) -> Result<()> {
    if samples == 0 || iterations == 0 {
        return Err(Error::config(format!("{what}: samples ({samples}) and iterations ({iterations}) must be >= 1")));
    }
    Ok(())
}

/// Every Gaussian sampler's initial std scale: finite and positive.
fn check_var_scale(what: &str, var_scale: f32) -> Result<()> {
    if !(var_scale.is_finite() && var_scale > 0.0) {
        return Err(Error::config(format!("{what}: var_scale must be finite and > 0, got {var_scale}")));
    }
    Ok(())
}

/// Which solver the low level runs. It is stored and printed as the high level's is,
/// `[low.solver] kind = "icem"` with the fields beside `kind` (see `SolverConfig`); the older
/// layout, `low.solver = "icem"` with the fields under `[low.icem]` and a `[low.cem]` table
/// always present, still reads, and is the form cell keys are hashed from
/// ([`LowConfig::legacy_form`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LowSolver {
    #[default]
    Cem,
    Icem,
    Mppi,
}

impl LowSolver {
    fn is_cem(&self) -> bool {
        *self == LowSolver::Cem
    }

    /// Its name, which is also the table its fields are stored under (`low.icem`).
    pub fn name(self) -> &'static str {
        match self {
            LowSolver::Cem => "cem",
            LowSolver::Icem => "icem",
            LowSolver::Mppi => "mppi",
        }
    }
}

/// PushT's nominal action box, in env units per coordinate.
pub const DEFAULT_ACTION_BOUNDS: [f32; 2] = [-1.0, 1.0];

fn default_bounds() -> [f32; 2] {
    DEFAULT_ACTION_BOUNDS
}
fn is_default_bounds(b: &[f32; 2]) -> bool {
    *b == DEFAULT_ACTION_BOUNDS
}

/// The CEM table of every low level in the older layout whose solver is not CEM: the table
/// was required there, unused, and every committed such cell carries the flat presets' one
/// (300 x 30, top 30). The hash form writes it for them, so their keys stay as they were.
pub const LEGACY_CEM: CemConfig = CemConfig { samples: 300, iterations: 30, topk: 30, var_scale: 1.0, min_std: None, return_best: false };

/// The low-level planner: a solve over `horizon` action blocks, executing `receding` of them.
/// Stored as [`LowWire`] in the one solver spelling; `solver` with its own table (`cem`,
/// `icem` or `mppi`) is how the policies read it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(try_from = "LowWire", into = "LowWire")]
pub struct LowConfig {
    /// h (flat) or h_l (hierarchical), in action blocks.
    pub horizon: usize,
    /// r or r_l: blocks executed before the next replan.
    pub receding: usize,
    /// Start each solve from the previous plan shifted by `receding` blocks, zero-padded.
    pub warm_start: bool,
    pub solver: LowSolver,
    pub cem: CemConfig,
    /// iCEM's parameters when the solver is iCEM (None: `IcemConfig::default()`).
    pub icem: Option<IcemConfig>,
    /// MPPI's parameters when the solver is MPPI (None: `MppiConfig::default()`).
    pub mppi: Option<MppiConfig>,
    /// The env-unit box `[lo, hi]` of every action coordinate. iCEM and MPPI clip candidates to
    /// it (when their `clip` is on); CEM never clips (the reference does not).
    pub action_bounds: [f32; 2],
}

impl LowConfig {
    /// Gaussian CEM over `horizon` blocks with the warm start on.
    pub fn new(horizon: usize, receding: usize, cem: CemConfig) -> Self {
        LowConfig { horizon, receding, warm_start: true, solver: LowSolver::Cem, cem, icem: None, mppi: None, action_bounds: DEFAULT_ACTION_BOUNDS }
    }

    /// The solver config this level runs.
    pub fn solver_config(&self) -> SolverConfig {
        match self.solver {
            LowSolver::Cem => SolverConfig::Gaussian(self.cem.clone()),
            LowSolver::Icem => SolverConfig::Icem(self.icem.clone().unwrap_or_default()),
            LowSolver::Mppi => SolverConfig::Mppi(self.mppi.clone().unwrap_or_default()),
        }
    }

    /// The older layout this level's cell key is hashed from, in one form per config: CEM's
    /// table alone for CEM; otherwise `solver = "NAME"`, [`LEGACY_CEM`] and the solver's own
    /// table. Tables of a solver it does not run are left out (the one spelling has no place
    /// for them).
    pub fn legacy_form(&self) -> LowWire {
        let (cem, icem, mppi) = match self.solver {
            LowSolver::Cem => (self.cem.clone(), None, None),
            LowSolver::Icem => (LEGACY_CEM, Some(self.icem.clone().unwrap_or_default()), None),
            LowSolver::Mppi => (LEGACY_CEM, None, Some(self.mppi.clone().unwrap_or_default())),
        };
        LowConfig { cem, icem, mppi, ..self.clone() }.older_layout()
    }

    /// This level in the older layout as it is held, every table included: what `--set`
    /// overrides in either spelling merge into (`eval::cell`).
    pub fn older_layout(&self) -> LowWire {
        let solver = (!self.solver.is_cem()).then_some(SolverField::Name(self.solver));
        let (cem, icem, mppi) = (Some(self.cem.clone()), self.icem.clone(), self.mppi.clone());
        LowWire { horizon: self.horizon, receding: self.receding, warm_start: self.warm_start, solver, cem, icem, mppi, action_bounds: self.action_bounds }
    }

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
        let [lo, hi] = self.action_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(Error::config(format!("{what}: action_bounds must be finite with lo < hi, got [{lo}, {hi}]")));
        }
        // The table of every solver given is checked, so a typo in an unused one still shows.
        self.cem.validate(&format!("{what} (cem)"))?;
        if let Some(c) = &self.icem {
            c.validate(&format!("{what} (icem)"))?;
        }
        if let Some(c) = &self.mppi {
            c.validate(&format!("{what} (mppi)"))?;
        }
        self.solver_config().validate(what)
    }
}

/// Two low levels are the same when they plan the same: a table of a solver the level does
/// not run (and the CEM table beside another solver) makes no difference.
impl PartialEq for LowConfig {
    fn eq(&self, other: &Self) -> bool {
        self.legacy_form() == other.legacy_form()
    }
}

/// A low level as it is written: `solver` a table (`kind` and the solver's fields: the one
/// spelling, which is written) or, in the older layout, a name with the fields under `cem`,
/// `icem` or `mppi` (read, and hashed: [`LowConfig::legacy_form`]). Fields at their defaults
/// are not written, so a CEM cell's hash form reads as it did before the other solvers existed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LowWire {
    horizon: usize,
    receding: usize,
    #[serde(default = "yes")]
    warm_start: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    solver: Option<SolverField>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cem: Option<CemConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    icem: Option<IcemConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    mppi: Option<MppiConfig>,
    #[serde(default = "default_bounds", skip_serializing_if = "is_default_bounds")]
    action_bounds: [f32; 2],
}

/// `low.solver`: a table of the one spelling, or the older layout's solver name.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
enum SolverField {
    Name(LowSolver),
    Table(SolverConfig),
}

/// Read by hand rather than `untagged`, so that a bad table says what is wrong with it.
impl<'de> Deserialize<'de> for SolverField {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = SolverField;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a solver table (kind = \"gaussian\", \"icem\" or \"mppi\" and its fields) or a solver name")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> std::result::Result<SolverField, E> {
                LowSolver::deserialize(serde::de::value::StrDeserializer::new(v)).map(SolverField::Name)
            }
            fn visit_map<M: serde::de::MapAccess<'de>>(self, m: M) -> std::result::Result<SolverField, M::Error> {
                SolverConfig::deserialize(serde::de::value::MapAccessDeserializer::new(m)).map(SolverField::Table)
            }
        }
        d.deserialize_any(Visit)
    }
}

impl From<LowConfig> for LowWire {
    /// The one spelling: the solver's table under `solver`, and no other solver table.
    fn from(c: LowConfig) -> Self {
        let solver = Some(SolverField::Table(c.solver_config()));
        LowWire { horizon: c.horizon, receding: c.receding, warm_start: c.warm_start, solver, cem: None, icem: None, mppi: None, action_bounds: c.action_bounds }
    }
}

impl TryFrom<LowWire> for LowConfig {
    type Error = String;
    fn try_from(w: LowWire) -> std::result::Result<Self, String> {
        let older_tables = w.cem.is_some() || w.icem.is_some() || w.mppi.is_some();
        let (solver, cem, icem, mppi) = match w.solver {
            Some(SolverField::Table(_)) if older_tables => {
                return Err("low: give the solver as a [low.solver] table with its kind, or in the older layout (low.solver = \"icem\" with [low.icem], and [low.cem]), not both".into())
            }
            Some(SolverField::Table(table)) => match table {
                SolverConfig::Gaussian(c) => (LowSolver::Cem, c, None, None),
                SolverConfig::Icem(c) => (LowSolver::Icem, LEGACY_CEM, Some(c), None),
                SolverConfig::Mppi(c) => (LowSolver::Mppi, LEGACY_CEM, None, Some(c)),
                other => return Err(format!("low.solver kind = {:?}: the low level runs cem (gaussian), icem or mppi", other.kind_name())),
            },
            Some(SolverField::Name(name)) => (name, w.cem.ok_or("missing field `cem`")?, w.icem, w.mppi),
            None => (LowSolver::Cem, w.cem.ok_or("missing field `cem`")?, w.icem, w.mppi),
        };
        Ok(LowConfig { horizon: w.horizon, receding: w.receding, warm_start: w.warm_start, solver, cem, icem, mppi, action_bounds: w.action_bounds })
    }
}

fn decay_default() -> f32 {
    1.25
}
fn beta_default() -> f32 {
    2.0
}
fn keep_default() -> f32 {
    0.3
}
fn momentum_default() -> f32 {
    0.1
}
fn samples_default() -> usize {
    300
}
fn iterations_default() -> usize {
    10
}
fn elites_default() -> usize {
    30
}

/// iCEM (Pinneri et al. 2020): CEM with temporally correlated (colored) noise, a population
/// that shrinks every iteration, elites carried into the next iteration and (shifted) into the
/// next solve, the mean tried in the last iteration, and clipping to the action bounds.
/// Every field has a default, so `--set low.icem.beta=3` alone is a complete table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IcemConfig {
    /// Samples of the first iteration, N.
    pub samples: usize,
    pub iterations: usize,
    /// Elites K refitted every iteration.
    pub topk: usize,
    /// Initial std of every coordinate, reset at every solve.
    pub var_scale: f32,
    /// Floor on the refitted std.
    pub min_std: Option<f32>,
    /// Return the lowest-cost candidate seen (iCEM's choice) instead of the final mean.
    pub return_best: bool,
    /// Colored-noise exponent: power spectrum ~ 1 / f^beta along the horizon (0 = white).
    pub beta: f32,
    /// Population decay gamma: iteration i draws max(N / gamma^i, 2 K) samples.
    pub decay: f32,
    /// Fraction of the K elites kept into the next iteration and, shifted, into the next solve.
    pub keep_frac: f32,
    /// Momentum alpha of the refit: new = alpha * old + (1 - alpha) * elite statistic.
    pub momentum: f32,
    /// Carry the last solve's kept elites, shifted by the executed steps, into the next solve.
    pub shift_elites: bool,
    /// Add the current mean as a candidate in the last iteration.
    pub add_mean_last: bool,
    /// Clip candidates to the action bounds (low level only: macro latents are unbounded).
    pub clip: bool,
}

impl Default for IcemConfig {
    fn default() -> Self {
        IcemConfig {
            samples: samples_default(),
            iterations: iterations_default(),
            topk: elites_default(),
            var_scale: 1.0,
            min_std: None,
            return_best: true,
            beta: beta_default(),
            decay: decay_default(),
            keep_frac: keep_default(),
            momentum: momentum_default(),
            shift_elites: true,
            add_mean_last: true,
            clip: true,
        }
    }
}

impl IcemConfig {
    /// Samples drawn in iteration `i` (before kept elites and the mean are added).
    pub fn population(&self, i: usize) -> usize {
        let n = (self.samples as f64 / (self.decay as f64).powi(i as i32)).floor() as usize;
        n.max(2 * self.topk).min(self.samples)
    }

    /// Elites carried over: round(keep_frac * K).
    pub fn kept(&self) -> usize {
        ((self.keep_frac * self.topk as f32).round() as usize).min(self.topk)
    }

    pub fn validate(&self, what: &str) -> Result<()> {
        check_budget(what, self.samples, self.iterations)?;
        if self.topk < 2 || 2 * self.topk > self.samples {
            return Err(Error::config(format!(
                "{what}: top-k {} must be >= 2 and at most half the samples {} (the population never shrinks below 2 K)",
                self.topk, self.samples
            )));
        }
        check_var_scale(what, self.var_scale)?;
        if let Some(m) = self.min_std {
            if !(m.is_finite() && m >= 0.0) {
                return Err(Error::config(format!("{what}: min_std must be finite and >= 0, got {m}")));
            }
        }
        if !(self.beta.is_finite() && (0.0..=8.0).contains(&self.beta)) {
            return Err(Error::config(format!("{what}: beta must be in [0, 8], got {}", self.beta)));
        }
        if !(self.decay.is_finite() && self.decay >= 1.0) {
            return Err(Error::config(format!("{what}: decay (gamma) must be finite and >= 1, got {}", self.decay)));
        }
        if !(0.0..=1.0).contains(&self.keep_frac) {
            return Err(Error::config(format!("{what}: keep_frac must be in [0, 1], got {}", self.keep_frac)));
        }
        if !(0.0..1.0).contains(&self.momentum) {
            return Err(Error::config(format!("{what}: momentum must be in [0, 1), got {}", self.momentum)));
        }
        Ok(())
    }
}

fn default_temperature() -> f32 {
    0.1
}

/// MPPI: candidates around the mean with a scheduled noise std; the new mean is the
/// exp(-cost / lambda)-weighted average of the `topk` lowest-cost candidates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MppiConfig {
    pub samples: usize,
    pub iterations: usize,
    /// Elite reduction: only the `topk` lowest-cost candidates get weight (= samples: all).
    pub topk: usize,
    /// Temperature lambda of the weights exp(-(c - c_min) / lambda).
    pub lambda: f32,
    /// Rescale the weighted costs to [0, 1] first (min to max), so lambda does not depend on
    /// the cost's units.
    pub normalize: bool,
    /// Noise std of iteration 0.
    pub var_scale: f32,
    /// Noise schedule: iteration i samples with std var_scale * noise_decay^i.
    pub noise_decay: f32,
    /// Return the lowest-cost candidate seen instead of the weighted mean.
    pub return_best: bool,
    /// Clip candidates to the action bounds (low level only).
    pub clip: bool,
}

impl Default for MppiConfig {
    fn default() -> Self {
        MppiConfig {
            samples: samples_default(),
            iterations: iterations_default(),
            topk: elites_default(),
            lambda: default_temperature(),
            normalize: true,
            var_scale: 1.0,
            noise_decay: 0.8,
            return_best: false,
            clip: true,
        }
    }
}

impl MppiConfig {
    pub fn validate(&self, what: &str) -> Result<()> {
        check_budget(what, self.samples, self.iterations)?;
        if self.topk == 0 || self.topk > self.samples {
            return Err(Error::config(format!("{what}: top-k {} must be between 1 and samples {}", self.topk, self.samples)));
        }
        if !(self.lambda.is_finite() && self.lambda > 0.0) {
            return Err(Error::config(format!("{what}: lambda (temperature) must be finite and > 0, got {}", self.lambda)));
        }
        check_var_scale(what, self.var_scale)?;
        if !(self.noise_decay.is_finite() && self.noise_decay > 0.0 && self.noise_decay <= 1.0) {
            return Err(Error::config(format!("{what}: noise_decay must be in (0, 1], got {}", self.noise_decay)));
        }
        Ok(())
    }
}

/// One solver and its parameters, the one type of both levels: what `select::build` turns
/// into a `Solver`. Spelled `[LEVEL.solver] kind = "..."` with the solver's fields beside
/// `kind` (`kind = "cem"` reads as `"gaussian"`). The low level stores its choice in the
/// older layout (`low.solver = "icem"` and a `[low.icem]` table, see `LowConfig`), so that
/// the hashes of committed cells do not move; `eval::cell` reads either spelling there.
/// Over macro latents (the high level) iCEM's and MPPI's `clip` has no effect: macro latents
/// have no bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum SolverConfig {
    /// Gaussian CEM (LeWM's low level, Hi-LeWM's high level).
    #[serde(alias = "cem")]
    Gaussian(CemConfig),
    /// Empirical-macro CEM (Hi-LeWM-C's high level).
    Empirical(EmpiricalConfig),
    Icem(IcemConfig),
    Mppi(MppiConfig),
    /// CEM over a VQ codebook's codes (`super::discrete`).
    Discrete(DiscreteConfig),
}

/// The high level's solver: the one solver type under its former name.
pub type HighSolver = SolverConfig;

impl SolverConfig {
    pub fn validate(&self, what: &str) -> Result<()> {
        match self {
            SolverConfig::Gaussian(c) => c.validate(what),
            SolverConfig::Empirical(c) => c.validate(what),
            SolverConfig::Icem(c) => c.validate(what),
            SolverConfig::Mppi(c) => c.validate(what),
            SolverConfig::Discrete(c) => c.validate(what),
        }
    }

    /// The macro bank it draws from, as (entries, chunk length): the empirical solver's macro
    /// latents, and the discrete solver's code sequences with `source = "bank"` (a VQ model's
    /// macros are its codebook rows); None for the solvers that sample their own candidates.
    pub fn macro_bank(&self) -> Option<(usize, usize)> {
        match self {
            SolverConfig::Empirical(e) => Some((e.bank_size, e.chunk_len)),
            SolverConfig::Discrete(d) if d.source == CodeSource::Bank => Some((d.bank_size, d.chunk_len)),
            _ => None,
        }
    }

    /// The `kind` it is spelled with.
    pub fn kind_name(&self) -> &'static str {
        match self {
            SolverConfig::Gaussian(_) => "gaussian",
            SolverConfig::Empirical(_) => "empirical",
            SolverConfig::Icem(_) => "icem",
            SolverConfig::Mppi(_) => "mppi",
            SolverConfig::Discrete(_) => "discrete",
        }
    }
}

/// How empirical-macro CEM draws anchors from the bank (docs/planning.md section 5).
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
        check_budget(what, self.samples, self.iterations)?;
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

/// The high level of Hi-LeWM (docs/planning.md sections 4 to 6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HighConfig {
    /// h_h macros.
    pub horizon: usize,
    /// h_replan, in env steps (online execution only).
    pub replan_every: usize,
    /// Warm-start the solver from the previous plan (empirical CEM ignores it).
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
    pub solver: SolverConfig,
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
        self.solver.validate(what)
    }
}

/// Ceil(d / h_h): the default stage duration of staged execution, in env steps.
pub fn default_stage_duration(offset: usize, stages: usize) -> usize {
    offset.div_ceil(stages.max(1)).max(1)
}
