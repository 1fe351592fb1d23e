//! One evaluation cell's config: variant + planner config + offset d + seed + episodes, as
//! presets, TOML files and `--set` overrides build it. Running it is `eval::run`; its records
//! are `eval::records`.
use crate::backend::Precision;
use crate::plan::config::{default_stage_duration, HighConfig, LowConfig, LowSolver, SolverConfig};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Seed statistics live with the records; the report modules name them from here.
pub use super::records::mean_std;

/// Which planner a cell runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Variant {
    /// Flat LeWM.
    #[serde(rename = "flat")]
    Flat,
    /// Hi-LeWM with Gaussian high-level CEM.
    #[serde(rename = "hilewm")]
    Hilewm,
    /// Hi-LeWM-C: empirical-macro high-level CEM.
    #[serde(rename = "hilewm-c")]
    HilewmC,
    /// Oracle-subgoal acting: staged targets from the dataset's future frames (h_h of them,
    /// from `[high].horizon`, one every stage duration, the last capped at the goal).
    #[serde(rename = "oracle")]
    Oracle,
}

impl Variant {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "flat" => Ok(Variant::Flat),
            "hilewm" => Ok(Variant::Hilewm),
            "hilewm-c" => Ok(Variant::HilewmC),
            "oracle" => Ok(Variant::Oracle),
            o => Err(Error::config(format!("unknown variant '{o}' (known: flat, hilewm, hilewm-c, oracle)"))),
        }
    }
    pub fn name(&self) -> &'static str {
        match self {
            Variant::Flat => "flat",
            Variant::Hilewm => "hilewm",
            Variant::HilewmC => "hilewm-c",
            Variant::Oracle => "oracle",
        }
    }
    pub fn hierarchical(&self) -> bool {
        !matches!(self, Variant::Flat)
    }
    /// Whether the variant plans with a high level (p_hi and g): the oracle's subgoals come
    /// from the dataset, so it needs the low level only.
    pub fn needs_high_level(&self) -> bool {
        matches!(self, Variant::Hilewm | Variant::HilewmC)
    }
}

fn fifty() -> usize {
    50
}
fn seed42() -> u64 {
    42
}

/// Everything that defines a cell. Presets build one; TOML and flags override any field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellConfig {
    pub variant: Variant,
    /// Goal offset d in env steps.
    pub offset: usize,
    #[serde(default = "fifty")]
    pub episodes: usize,
    #[serde(default = "seed42")]
    pub seed: u64,
    /// Env steps per episode; 2 d when absent.
    #[serde(default)]
    pub budget: Option<usize>,
    /// Goal d - 1 rows after the start (stable-worldmodel 0.0.x's off-by-one).
    #[serde(default)]
    pub legacy_offset: bool,
    /// Flat: h and r. Hierarchical: h_l and r_l.
    pub low: LowConfig,
    #[serde(default)]
    pub high: Option<HighConfig>,
    /// Plan the high level once and follow its targets by stage.
    #[serde(default)]
    pub staged: bool,
    /// Env steps per stage; ceil(d / h_h) when absent.
    #[serde(default)]
    pub stage_duration: Option<usize>,
    /// Planned with PushT's own simulator as the world model (the planner's ceiling) instead
    /// of a learned model. Not serialized when false, so model cells keep their hashes.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub simulator: bool,
    /// With `simulator`: its end states are scored by a learned model's latent distance to the
    /// goal (both rendered at the model's image size and encoded) instead of the success
    /// test's quantities: the planning ceiling of that model's encoder, with perfect dynamics.
    /// Not serialized when off.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub latent_cost: bool,
    /// Stop planning an episode once it has passed the success test (its outcome is decided):
    /// the same successes and first-success steps for less model work; the final errors of a
    /// success are then those at its first success. Off by default (the reference plans every
    /// episode for its whole budget); not serialized when off, so cells keep their hashes.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub retire_solved: bool,
    /// The precision of the model's GEMMs and attention (`--precision`), so a result says what
    /// it ran in and an f16 cell never resumes an f32 one (its key differs). Not serialized
    /// when f32, so f32 cells keep their hashes.
    #[serde(default, skip_serializing_if = "Precision::is_f32")]
    pub precision: Precision,
}

impl CellConfig {
    /// Whether this is a "-staged" row (as cell keys and reports name it): staged execution of a
    /// generating high level. The oracle always acts by stage, so its rows carry no such mark.
    pub fn staged_row(&self) -> bool {
        self.staged && matches!(self.variant, Variant::Hilewm | Variant::HilewmC)
    }

    /// A cell with the paper's flat config skeleton; presets fill in the rest.
    pub fn base(variant: Variant, offset: usize) -> Self {
        CellConfig {
            variant,
            offset,
            episodes: 50,
            seed: 42,
            budget: None,
            legacy_offset: false,
            low: LowConfig::new(5, 5, crate::plan::CemConfig::new(300, 30, 30)),
            high: None,
            staged: false,
            stage_duration: None,
            simulator: false,
            latent_cost: false,
            retire_solved: false,
            precision: Precision::F32,
        }
    }

    pub fn budget(&self) -> usize {
        self.budget.unwrap_or(2 * self.offset)
    }

    /// Number of stage targets (h_h) of a staged cell.
    pub fn stages(&self) -> usize {
        self.high.as_ref().map_or(1, |h| h.horizon)
    }

    pub fn stage_duration(&self) -> usize {
        self.stage_duration.unwrap_or_else(|| default_stage_duration(self.offset, self.stages()))
    }

    /// Checks the config on its own (model and data checks come when the cell is built).
    pub fn validate(&self) -> Result<()> {
        if self.latent_cost && !self.simulator {
            return Err(Error::config("latent_cost scores the simulator's end states: it needs simulator = true"));
        }
        if self.offset == 0 || self.episodes == 0 || self.budget() == 0 {
            return Err(Error::config(format!(
                "offset ({}), episodes ({}) and budget ({}) must be >= 1",
                self.offset,
                self.episodes,
                self.budget()
            )));
        }
        if self.legacy_offset && self.offset < 2 {
            return Err(Error::config("legacy_offset needs an offset of at least 2"));
        }
        if self.stage_duration == Some(0) {
            return Err(Error::config("stage_duration must be >= 1 env step"));
        }
        self.low.validate("low-level planner")?;
        match (self.variant, &self.high) {
            (Variant::Flat, Some(_)) => return Err(Error::config("the flat variant takes no [high] config")),
            (Variant::Flat, None) => {
                if self.staged {
                    return Err(Error::config("staged execution needs a hierarchical variant"));
                }
            }
            (v, None) => return Err(Error::config(format!("variant {} needs a [high] config", v.name()))),
            (v, Some(h)) => {
                h.validate("high-level planner")?;
                match (&h.solver, v) {
                    (SolverConfig::Empirical(_), Variant::Hilewm) => {
                        return Err(Error::config("variant hilewm searches macro latents with gaussian, icem or mppi; use hilewm-c for empirical"))
                    }
                    (SolverConfig::Gaussian(_) | SolverConfig::Icem(_) | SolverConfig::Mppi(_), Variant::HilewmC) => {
                        return Err(Error::config("variant hilewm-c needs solver kind = \"empirical\""))
                    }
                    _ => {}
                }
                if v == Variant::Oracle && !self.staged {
                    return Err(Error::config("oracle-subgoal acting is staged: set staged = true"));
                }
            }
        }
        Ok(())
    }

    /// The JSON a cell's key is hashed from: its stored form with the low level in the older
    /// layout (`LowConfig::legacy_form`), so that keys do not move with the stored spelling.
    pub fn hash_form(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).expect("cell configs serialize");
        v["low"] = serde_json::to_value(self.low.legacy_form()).expect("low configs serialize");
        v
    }

    /// Applies a TOML table of overrides (any subset of the fields, nested tables merge).
    pub fn with_overrides(&self, overrides: &toml::Table) -> Result<Self> {
        let overrides = &older_low_layout(overrides, self.low.solver)?;
        let unwritable = |e: toml::ser::Error| Error::config(format!("cannot serialize the cell config: {e}"));
        let mut base = toml::Table::try_from(self).map_err(unwritable)?;
        // The overrides merge in the older layout, where every solver has its own table.
        base.insert("low".into(), toml::Value::try_from(self.low.older_layout()).map_err(unwritable)?);
        if let (None, Some(toml::Value::Table(t))) = (base.get("high"), overrides.get("high")) {
            // Merged into nothing, a partial [high] would fail as "missing field `kind`".
            if !t.contains_key("solver") || !t.contains_key("horizon") {
                let mut keys = Vec::new();
                leaf_paths("high", t, &mut keys);
                return Err(Error::config(format!(
                    "the {} variant has no [high] config, so {} cannot be set (high.* overrides apply to hierarchical variants)",
                    self.variant.name(),
                    keys.join(", ")
                )));
            }
        }
        drop_switched_high_solver(&mut base, overrides);
        merge(&mut base, overrides);
        let c: CellConfig = base.try_into().map_err(|e: toml::de::Error| Error::config(format!("overrides: {}", e.message())))?;
        c.refuse_inactive_solver(overrides)?;
        Ok(c)
    }

    /// A low-level solver's settings that this cell does not run (`low.cem.*` under MPPI)
    /// would be accepted and silently ignored: refused, naming the solver that runs.
    fn refuse_inactive_solver(&self, overrides: &toml::Table) -> Result<()> {
        let Some(toml::Value::Table(low)) = overrides.get("low") else { return Ok(()) };
        let running = self.low.solver.name();
        for other in ["cem", "icem", "mppi"].into_iter().filter(|s| *s != running) {
            if let Some(toml::Value::Table(t)) = low.get(other) {
                let mut keys = Vec::new();
                leaf_paths(&format!("low.{other}"), t, &mut keys);
                return Err(Error::config(format!(
                    "{} would have no effect: this cell's low-level solver is {running} (set low.solver.* instead, or low.solver.kind = \"{other}\" to run {other})",
                    keys.join(", ")
                )));
            }
        }
        Ok(())
    }

    /// Parses `key.path=value` flags (the value in TOML syntax; bare words as strings) into
    /// an override table.
    pub fn parse_sets(sets: &[String]) -> Result<toml::Table> {
        let mut out = toml::Table::new();
        for s in sets {
            let (k, v) = s.split_once('=').ok_or_else(|| Error::config(format!("--set '{s}' is not key=value")))?;
            let value: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {v}")) {
                Ok(mut t) => t.remove("v").expect("parsed key"),
                // A number too large for TOML's 64-bit integers is no string to pass on.
                Err(_) if looks_numeric(v) => {
                    return Err(Error::config(format!("--set '{s}': {} is out of range (integers are from {} to {})", v.trim(), i64::MIN, i64::MAX)));
                }
                Err(_) => toml::Value::String(v.to_string()),
            };
            let mut path: Vec<&str> = k.trim().split('.').collect();
            let last = path.pop().filter(|l| !l.is_empty()).ok_or_else(|| Error::config(format!("--set '{s}' has an empty key")))?;
            let mut t = &mut out;
            for p in path {
                t = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new())).as_table_mut().ok_or_else(|| Error::config(format!("--set '{s}': '{p}' is not a table")))?;
            }
            t.insert(last.to_string(), value);
        }
        Ok(out)
    }
}

/// Whether `v` is written as a number (digits with an optional sign, `_`, `.` or exponent),
/// so that failing to parse it means it is out of range, not text.
fn looks_numeric(v: &str) -> bool {
    let v = v.trim().trim_start_matches(['+', '-']);
    v.starts_with(|c: char| c.is_ascii_digit()) && v.chars().all(|c| c.is_ascii_digit() || "_.eE+-".contains(c))
}

/// `prefix.key.subkey` of every non-table value of `t`.
fn leaf_paths(prefix: &str, t: &toml::Table, out: &mut Vec<String>) {
    for (k, v) in t {
        match v {
            toml::Value::Table(sub) => leaf_paths(&format!("{prefix}.{k}"), sub, out),
            _ => out.push(format!("{prefix}.{k}")),
        }
    }
}

/// `--set high.solver.kind=K` naming another kind than the cell's keeps only the budget every
/// kind shares (`samples`, `iterations`, `topk`) of the preset's solver table: the old kind's
/// other fields (`return_best` of a gaussian preset under `kind = "discrete"`) do not exist in
/// the new one.
fn drop_switched_high_solver(base: &mut toml::Table, overrides: &toml::Table) {
    // `cem` is Gaussian CEM's other name: the same kind.
    let kind_of = |t: &toml::Table| t.get("high")?.get("solver")?.get("kind")?.as_str().map(|k| if k == "cem" { "gaussian" } else { k }.to_owned());
    let (Some(new), Some(old)) = (kind_of(overrides), kind_of(base)) else { return };
    if new == old {
        return;
    }
    if let Some(toml::Value::Table(solver)) = base.get_mut("high").and_then(|h| h.get_mut("solver")) {
        solver.retain(|k, _| ["kind", "samples", "iterations", "topk"].contains(&k));
    }
}

fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// The low level's solver in the one spelling of both levels, `[low.solver] kind = "icem"` with
/// its fields beside `kind` (`--set low.solver.kind=icem --set low.solver.samples=64`),
/// rewritten into the older layout that overrides merge in: `low.solver = "icem"` and the
/// fields under `[low.icem]`. Without `kind` the fields go to the solver the cell runs. The
/// older spelling itself passes unchanged.
fn older_low_layout(overrides: &toml::Table, running: LowSolver) -> Result<toml::Table> {
    let Some(toml::Value::Table(low)) = overrides.get("low") else { return Ok(overrides.clone()) };
    let Some(toml::Value::Table(solver)) = low.get("solver") else { return Ok(overrides.clone()) };
    let mut fields = solver.clone();
    let name = match fields.remove("kind") {
        None => running.name(),
        Some(toml::Value::String(k)) => match k.as_str() {
            "cem" | "gaussian" => "cem",
            "icem" => "icem",
            "mppi" => "mppi",
            _ => return Err(Error::config(format!("low.solver kind = {k:?}: the low level runs cem (gaussian), icem or mppi"))),
        },
        Some(v) => return Err(Error::config(format!("low.solver kind = {v}: give the solver's name as a string (cem, icem or mppi)"))),
    };
    let mut low = low.clone();
    low.insert("solver".into(), toml::Value::String(name.into()));
    let mut table = match low.remove(name) {
        Some(toml::Value::Table(t)) => t,
        _ => toml::Table::new(),
    };
    merge(&mut table, &fields);
    if !table.is_empty() {
        low.insert(name.into(), toml::Value::Table(table));
    }
    let mut out = overrides.clone();
    out.insert("low".into(), toml::Value::Table(low));
    Ok(out)
}

