//! Grids of cells: the built-in paper grids or a TOML file, each cell keyed by a hash of its
//! resolved config, split into shards (`--shard i/n` takes every n-th cell).
use crate::{Error, Result};
use crate::data::checksum;
use crate::eval::cell::{CellConfig, Variant};
use crate::eval::presets::{self, best_flat, FLAT_ROWS, HIER_ROWS, Preset};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::Path;

/// The paper's evaluation seeds.
pub const PAPER_SEEDS: [u64; 3] = [42, 123, 321];

/// Built-in grids, with what they hold.
pub const BUILTIN_GRIDS: &[(&str, &str)] = &[
    ("pusht-paper", "every PushT row of the paper: flat LeWM rows, every Hi-LeWM and Hi-LeWM-C sweep row (online and staged), oracle subgoals at d = 50; seeds 42, 123, 321"),
    ("pusht-paper-best", "the cells of the paper's PushT figure: the best flat row, the best online and staged row of each solver per offset, oracle subgoals at d = 50; seeds 42, 123, 321"),
];

/// One cell of a grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridCell {
    pub key: String,
    /// The preset the cell was built from ("" when unknown); the report looks the paper's
    /// number up by it.
    pub preset: String,
    pub config: CellConfig,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    pub name: String,
    pub cells: Vec<GridCell>,
}

/// Changes applied to every cell of a grid (command-line flags; they beat the grid file).
#[derive(Clone, Debug, Default)]
pub struct GridOptions {
    pub episodes: Option<usize>,
    pub seeds: Option<Vec<u64>>,
    pub overrides: toml::Table,
}

/// A JSON value with object keys sorted, so the hash does not depend on field order.
fn canonical(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            let parts: Vec<String> = keys.iter().map(|k| format!("{}:{}", serde_json::Value::String((*k).clone()), canonical(&m[*k]))).collect();
            format!("{{{}}}", parts.join(","))
        }
        serde_json::Value::Array(a) => format!("[{}]", a.iter().map(canonical).collect::<Vec<_>>().join(",")),
        other => other.to_string(),
    }
}

/// A stable hash of a cell config (FNV-1a of the canonical JSON of its `hash_form`).
pub fn config_hash(cfg: &CellConfig) -> u64 {
    checksum(canonical(&cfg.hash_form()).as_bytes())
}

/// The hash of a config with its seed cleared: the same for every seed of one table row.
pub fn row_hash(cfg: &CellConfig) -> u64 {
    config_hash(&CellConfig { seed: 0, ..cfg.clone() })
}

/// A cell's key: variant (and "staged"), offset, seed and episodes readable, then the
/// resolved config's hash, which alone tells cells apart.
pub fn cell_key(cfg: &CellConfig) -> String {
    let staged = if cfg.staged_row() { "-staged" } else { "" };
    format!("{}{staged}-d{}-s{}-e{}-{:016x}", cfg.variant.name(), cfg.offset, cfg.seed, cfg.episodes, config_hash(cfg))
}

impl Grid {
    /// Builds the cells from (preset, base config) pairs, applying the options and one cell
    /// per seed; a repeated cell (same key) is kept once.
    fn from_bases(name: &str, bases: Vec<(String, CellConfig)>, default_seeds: &[u64], opts: &GridOptions) -> Result<Self> {
        let seeds = opts.seeds.clone().unwrap_or_else(|| default_seeds.to_vec());
        if seeds.is_empty() {
            return Err(Error::config(format!("grid '{name}' has no seeds")));
        }
        check_seeds(&seeds)?;
        let mut cells = Vec::new();
        let mut seen = HashSet::new();
        for (preset, base) in bases {
            let mut c = base.with_overrides(&opts.overrides).map_err(|e| Error::config(format!("grid '{name}', preset '{preset}' ({}): {e}", base.variant.name())))?;
            if let Some(n) = opts.episodes {
                c.episodes = n;
            }
            c.validate().map_err(|e| Error::config(format!("grid '{name}', preset '{preset}' ({}): {e}", c.variant.name())))?;
            for &s in &seeds {
                let config = CellConfig { seed: s, ..c.clone() };
                let key = cell_key(&config);
                if seen.insert(key.clone()) {
                    cells.push(GridCell { key, preset: preset.clone(), config });
                }
            }
        }
        if cells.is_empty() {
            return Err(Error::config(format!("grid '{name}' has no cells")));
        }
        Ok(Grid { name: name.to_string(), cells })
    }

    /// A hash of the whole grid (names, keys and configs of every cell in order).
    pub fn hash(&self) -> String {
        // Each config in its hash form, as the cell keys are (`CellConfig::hash_form`).
        let v = self.cells.iter().map(|c| serde_json::json!({"key": c.key, "preset": c.preset, "config": c.config.hash_form()})).collect();
        format!("{:016x}", checksum(format!("{}\n{}", self.name, canonical(&v)).as_bytes()))
    }

    /// Cells of shard `index` of `count`: every `count`-th cell starting at `index` (0-based).
    /// Round robin spreads the expensive long-offset cells over all shards.
    pub fn shard(&self, index: usize, count: usize) -> Result<Vec<GridCell>> {
        if count == 0 || index >= count {
            return Err(Error::config(format!("shard {index}/{count}: need 0 <= i < n (shards are numbered from 0)")));
        }
        Ok(self.cells.iter().enumerate().filter(|(i, _)| i % count == index).map(|(_, c)| c.clone()).collect())
    }
}

/// Seeds must differ: a repeated seed would run (and count) the same cell twice.
pub fn check_seeds(seeds: &[u64]) -> Result<()> {
    let mut seen = HashSet::new();
    match seeds.iter().find(|s| !seen.insert(**s)) {
        Some(s) => Err(Error::config(format!("seed {s} is listed twice (seeds {seeds:?}); each seed is one run of a cell"))),
        None => Ok(()),
    }
}

/// Parses `i/n`.
pub fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let bad = || Error::config(format!("--shard '{s}' is not i/n (e.g. 0/4; shards are numbered from 0)"));
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if n == 0 || i >= n {
        return Err(Error::config(format!("shard {i}/{n}: need 0 <= i < n (shards are numbered from 0)")));
    }
    Ok((i, n))
}

/// The hierarchical and oracle rows, then flat rows, of the paper's PushT tables.
fn paper_bases(best_only: bool) -> Result<Vec<(String, CellConfig)>> {
    let mut out = Vec::new();
    let mut push = |name: String, v: Variant| -> Result<()> {
        let cfg = presets::find(&name)?.cell(v)?;
        out.push((name, cfg));
        Ok(())
    };
    for d in [25, 50, 75] {
        if best_only {
            let f = best_flat(d).ok_or_else(|| Error::config(format!("no flat row for d = {d}")))?;
            push(f.name(), Variant::Flat)?;
            for v in [Variant::Hilewm, Variant::HilewmC] {
                for staged in [false, true] {
                    let best = HIER_ROWS
                        .iter()
                        .filter(|r| r.d == d && r.staged == staged)
                        .max_by(|a, b| if v == Variant::Hilewm { a.paper.0.total_cmp(&b.paper.0) } else { a.paper.1.total_cmp(&b.paper.1) });
                    if let Some(r) = best {
                        push(r.name(), v)?;
                    }
                }
            }
        } else {
            for r in FLAT_ROWS.iter().filter(|r| r.d == d) {
                push(r.name(), Variant::Flat)?;
            }
            for v in [Variant::Hilewm, Variant::HilewmC] {
                for r in HIER_ROWS.iter().filter(|r| r.d == d) {
                    push(r.name(), v)?;
                }
            }
        }
        if d == 50 {
            // Oracle acting uses the staged d = 50 row's schedule (h_h 2, ceil(50 / 2) steps).
            push("pusht-d50-staged".into(), Variant::Oracle)?;
        }
    }
    Ok(out)
}

/// A built-in grid by name.
pub fn builtin(name: &str, opts: &GridOptions) -> Result<Grid> {
    let bases = match name {
        "pusht-paper" => paper_bases(false)?,
        "pusht-paper-best" => paper_bases(true)?,
        o => {
            let known: Vec<&str> = BUILTIN_GRIDS.iter().map(|g| g.0).collect();
            return Err(Error::config(format!("unknown grid '{o}': neither a built-in grid ({}) nor a .toml file", known.join(", "))));
        }
    };
    Grid::from_bases(name, bases, &PAPER_SEEDS, opts)
}

#[derive(Deserialize)]
#[serde(untagged)]
enum OneOrMany {
    One(String),
    Many(Vec<String>),
}

/// A grid file: `name`, default `seeds` / `episodes`, and `[[cell]]` entries, each expanding to
/// every (preset, variant, seed) combination it lists.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    name: Option<String>,
    #[serde(default)]
    seeds: Option<Vec<u64>>,
    #[serde(default)]
    episodes: Option<usize>,
    #[serde(default, rename = "cell")]
    cells: Vec<GridEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GridEntry {
    #[serde(alias = "presets")]
    preset: OneOrMany,
    #[serde(alias = "variants")]
    variant: OneOrMany,
    #[serde(default)]
    seeds: Option<Vec<u64>>,
    #[serde(default)]
    episodes: Option<usize>,
    /// Any cell-config fields, as in `hilewm eval --config`.
    #[serde(default)]
    overrides: toml::Table,
    /// `key.path=value` strings, as in `hilewm eval --set`.
    #[serde(default)]
    set: Vec<String>,
}

/// A grid from TOML text; `default_name` when the file names none.
pub fn from_toml(text: &str, default_name: &str, opts: &GridOptions) -> Result<Grid> {
    let f: GridFile = toml::from_str(text).map_err(|e| Error::config(format!("grid file{}: {}", at_line(text, e.span()), e.message().trim_end())))?;
    let name = f.name.unwrap_or_else(|| default_name.to_string());
    check_name(&name)?;
    if f.cells.is_empty() {
        return Err(Error::config(format!("grid '{name}' lists no [[cell]] entries")));
    }
    let mut cells = Vec::new();
    let mut seen = HashSet::new();
    for (i, e) in f.cells.into_iter().enumerate() {
        let sets = CellConfig::parse_sets(&e.set)?;
        let mut bases = Vec::new();
        for p in e.preset.clone_list() {
            let preset = presets::find(&p)?;
            for v in e.variant.clone_list() {
                let v = Variant::parse(&v)?;
                let mut c = preset.cell(v)?.with_overrides(&e.overrides)?.with_overrides(&sets)?;
                if let Some(n) = e.episodes.or(f.episodes) {
                    c.episodes = n;
                }
                bases.push((p.clone(), c));
            }
        }
        let seeds = e.seeds.or_else(|| f.seeds.clone()).unwrap_or_else(|| PAPER_SEEDS.to_vec());
        let g = Grid::from_bases(&name, bases, &seeds, opts).map_err(|err| Error::config(format!("grid '{name}', [[cell]] {}: {err}", i + 1)))?;
        for c in g.cells {
            if seen.insert(c.key.clone()) {
                cells.push(c);
            }
        }
    }
    Ok(Grid { name, cells })
}

/// " line L, column C" of the byte span's start in `text` (1-based; "" without a span).
fn at_line(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    let Some(mut start) = span.map(|s| s.start.min(text.len())) else { return String::new() };
    while !text.is_char_boundary(start) {
        start -= 1;
    }
    let before = &text[..start];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!(" line {line}, column {column}")
}

/// A grid's name goes into results headers, job names and script comments: printable text on
/// one line only, so it can never end a line early (a name with a newline could put a command
/// into a generated script).
fn check_name(name: &str) -> Result<()> {
    if name.is_empty() || name.chars().any(char::is_control) || name.len() > 200 {
        return Err(Error::config(format!("grid name {name:?}: give 1 to 200 bytes of text without control characters (newlines, tabs, escapes)")));
    }
    Ok(())
}

impl OneOrMany {
    fn clone_list(&self) -> Vec<String> {
        match self {
            OneOrMany::One(s) => vec![s.clone()],
            OneOrMany::Many(v) => v.clone(),
        }
    }
}

/// A built-in grid name, or a path to a TOML grid file.
pub fn load(spec: &str, opts: &GridOptions) -> Result<Grid> {
    let path = Path::new(spec);
    if spec.ends_with(".toml") || path.is_file() {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| spec.to_string());
        return from_toml(&text, &stem, opts).map_err(|e| match e {
            Error::Config(m) => Error::Config(format!("{}: {m}", path.display())),
            o => o,
        });
    }
    builtin(spec, opts)
}

/// The preset of a name, if it is one.
pub fn preset_of(name: &str) -> Option<Preset> {
    if name.is_empty() {
        None
    } else {
        presets::find(name).ok()
    }
}

#[cfg(test)]
mod solver_spelling {
    //! Both spellings of a solver give the same cell, hence the same key (here, beside the
    //! keys, since `eval::cell` stands below the presets and the sweeps).
    use crate::eval::cell::{CellConfig, Variant};
    use crate::Result;

    /// The cell `--set` flags make of preset pusht-d25 for `variant`.
    fn cell(variant: Variant, sets: &[&str]) -> Result<CellConfig> {
        let base = crate::eval::presets::find("pusht-d25")?.cell(variant)?;
        base.with_overrides(&CellConfig::parse_sets(&sets.iter().map(|s| s.to_string()).collect::<Vec<_>>())?)
    }

    #[test]
    fn both_levels_take_the_solver_table_spelling_and_the_old_one_reads_the_same() {
        let old = cell(Variant::Flat, &["low.solver=icem", "low.icem.samples=64"]).unwrap();
        let new = cell(Variant::Flat, &["low.solver.kind=icem", "low.solver.samples=64"]).unwrap();
        assert_eq!(old, new);
        assert_eq!(super::cell_key(&old), super::cell_key(&new));
        assert_eq!(new.low.icem.as_ref().map(|c| c.samples), Some(64));
        // Without a kind, the fields go to the solver the cell runs.
        let cem = cell(Variant::Flat, &["low.solver.samples=40"]).unwrap();
        assert_eq!(cem, cell(Variant::Flat, &["low.cem.samples=40"]).unwrap());
        assert_eq!(cem.low.cem.samples, 40);
        assert_eq!(cell(Variant::Flat, &["low.solver.kind=gaussian"]).unwrap(), cell(Variant::Flat, &[]).unwrap());
        // `cem` names Gaussian CEM on the high level too, and hashes as `gaussian`.
        let high = cell(Variant::Hilewm, &["high.solver.kind=cem"]).unwrap();
        assert_eq!(super::cell_key(&high), super::cell_key(&cell(Variant::Hilewm, &[]).unwrap()));
    }

    #[test]
    fn the_low_level_is_stored_in_the_one_spelling_and_keyed_as_before() {
        for sets in [&[][..], &["low.solver.kind=icem", "low.solver.samples=64"], &["low.solver=mppi", "low.mppi.topk=20"]] {
            let c = cell(Variant::Flat, sets).unwrap();
            let stored = serde_json::to_value(&c).unwrap();
            let low = &stored["low"];
            assert!(low["solver"]["kind"].is_string() && low.get("cem").is_none() && low.get("icem").is_none(), "{sets:?}: {low}");
            // Read back, it is the same cell with the same key, and the older layout it was
            // hashed from reads as the same cell too.
            let back: CellConfig = serde_json::from_value(stored).unwrap();
            assert_eq!((&back, super::cell_key(&back)), (&c, super::cell_key(&c)), "{sets:?}");
            let older: CellConfig = serde_json::from_value(c.hash_form()).unwrap();
            assert_eq!((&older, super::cell_key(&older)), (&c, super::cell_key(&c)), "{sets:?}");
        }
        // The older layout's iCEM cell carries a CEM table; the stored one holds iCEM's alone.
        let icem = cell(Variant::Flat, &["low.solver.kind=icem"]).unwrap();
        assert_eq!(icem.hash_form()["low"]["cem"], serde_json::to_value(crate::plan::config::LEGACY_CEM).unwrap());
        assert_eq!(toml::to_string(&icem).unwrap().matches("[low.").collect::<Vec<_>>(), ["[low."], "one [low.solver] table");
    }

    #[test]
    fn a_low_level_in_both_spellings_at_once_is_refused() {
        let mut v = serde_json::to_value(cell(Variant::Flat, &[]).unwrap()).unwrap();
        v["low"]["cem"] = serde_json::to_value(crate::plan::config::LEGACY_CEM).unwrap();
        let e = serde_json::from_value::<CellConfig>(v).unwrap_err().to_string();
        assert!(e.contains("give the solver as a [low.solver] table with its kind, or in the older layout"), "{e}");
        let mut v = serde_json::to_value(cell(Variant::Flat, &[]).unwrap()).unwrap();
        v["low"]["solver"] = serde_json::json!({"kind": "empirical", "samples": 10, "iterations": 2, "topk": 2});
        let e = serde_json::from_value::<CellConfig>(v).unwrap_err().to_string();
        assert!(e.contains("low.solver kind = \"empirical\": the low level runs cem (gaussian), icem or mppi"), "{e}");
    }

    #[test]
    fn a_solver_the_low_level_cannot_run_is_named() {
        let e = cell(Variant::Flat, &["low.solver.kind=empirical"]).unwrap_err().to_string();
        assert!(e.contains("low.solver kind = \"empirical\": the low level runs cem (gaussian), icem or mppi"), "{e}");
        let e = cell(Variant::Flat, &["low.solver.kind=icem", "low.cem.samples=40"]).unwrap_err().to_string();
        assert!(e.contains("low.cem.samples would have no effect"), "{e}");
    }
}
