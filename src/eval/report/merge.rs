//! Results files (the shards of a sweep, or one-cell eval files of one model) merged into one
//! set of records.
use crate::eval::cell::Variant;
use crate::eval::sweep::{cell_key, Header, ResultsFile, SweepRecord};
use std::collections::HashMap;

/// Records of several results files with duplicates dropped, and what was noticed.
#[derive(Clone, Debug, Default)]
pub struct Merged {
    pub records: Vec<SweepRecord>,
    pub grids: Vec<Header>,
    /// For each record, its file's header in `grids` (None for a file without one).
    pub origins: Vec<Option<usize>>,
    pub notes: Vec<String>,
}

impl Merged {
    /// Whether record `i` ran on random weights: its file's header records the fingerprint of
    /// an `init-random` model for its kind of cell (flat or hierarchical).
    pub fn on_random_weights(&self, i: usize) -> bool {
        let Some(id) = self.origins[i].and_then(|g| self.grids[g].identity.as_ref()) else { return false };
        let c = &self.records[i].result.config;
        let model = if c.variant == crate::eval::cell::Variant::Flat || c.simulator { id.flat_model() } else { id.weights.as_ref() };
        model.is_some_and(|f| crate::eval::identity::is_random(f))
    }
}

/// Refuses files whose records one report could not tell apart. Rows are keyed by their whole
/// configuration (the simulator model and the precision included), but not by the model file
/// or the episodes, so every file must share the dataset and macro bank, and the files' learned
/// cells the same model file per kind (flat, hierarchical): shards of one sweep, or one-cell
/// `hilewm eval --out` files of one model beside simulator cells; an f32 and a bf16 row of one
/// configuration are two rows. Files without an identity (version 1) may only be shards of one
/// grid.
pub fn check_mergeable(files: &[ResultsFile]) -> crate::Result<()> {
    let headed: Vec<(&Header, &ResultsFile)> = files.iter().filter_map(|f| f.header.as_ref().map(|h| (h, f))).collect();
    if headed.iter().any(|(h, _)| h.identity.is_none()) {
        return check_one_grid(&headed);
    }
    // What each file's cells ran with: the dataset, the bank, the flat cells' model and the
    // hierarchical cells' model; None where it has no such cell.
    let used: Vec<[(&str, Option<String>); 4]> = headed
        .iter()
        .map(|(h, f)| {
            let id = h.identity.as_ref().expect("checked above");
            let (flat, hier) = (has_learned(&f.records, true), has_learned(&f.records, false));
            [
                ("dataset", Some(id.dataset.clone())),
                ("macro bank", Some(id.bank.clone().unwrap_or_default())),
                ("flat cells' model file", flat.then(|| id.flat_model().cloned().unwrap_or_default())),
                ("hierarchical cells' model file", hier.then(|| id.weights.clone().unwrap_or_default())),
            ]
        })
        .collect();
    // Each field against the first file that has it: all agree when all agree with that one.
    for k in 0..used.first().map_or(0, |u| u.len()) {
        let mut have = used.iter().zip(&headed).filter_map(|(u, (_, f))| u[k].1.as_ref().map(|v| (v, f)));
        let Some((v0, f0)) = have.next() else { continue };
        if let Some((v, f)) = have.find(|(v, _)| *v != v0) {
            let show = |v: &String| if v.is_empty() { "none".to_string() } else { v.clone() };
            return Err(crate::Error::input(format!(
                "{} and {} were run with different {}: {} vs {}: one report holds the results of one model on one set of episodes",
                f0.path.display(),
                f.path.display(),
                used[0][k].0,
                show(v0),
                show(v)
            )));
        }
    }
    Ok(())
}

/// Whether `records` hold a cell planned with a learned model of the kind: flat, or (`false`)
/// hierarchical (hilewm, hilewm-c, oracle).
pub fn has_learned(records: &[SweepRecord], flat: bool) -> bool {
    records.iter().any(|r| !r.result.config.simulator && (r.result.config.variant == Variant::Flat) == flat)
}

/// Files without an identity: shards of one grid only (name and hash).
fn check_one_grid(headed: &[(&Header, &ResultsFile)]) -> crate::Result<()> {
    let Some((h0, f0)) = headed.first() else { return Ok(()) };
    match headed.iter().find(|(h, _)| h.grid != h0.grid || h.grid_hash != h0.grid_hash) {
        Some((h, f)) => Err(crate::Error::input(format!(
            "{} holds grid '{}' (hash {}) but {} holds grid '{}' (hash {}), and a file without a run identity (version 1) cannot say which model made it: report the shards of one grid at a time",
            f0.path.display(),
            h0.grid,
            h0.grid_hash,
            f.path.display(),
            h.grid,
            h.grid_hash
        ))),
        None => Ok(()),
    }
}

/// Merges shard files: each cell key once (the first file's record wins).
pub fn merge(files: &[ResultsFile]) -> Merged {
    let mut m = Merged::default();
    let mut seen: HashMap<String, (usize, String)> = HashMap::new();
    let mut per_grid: HashMap<(String, String), usize> = HashMap::new();
    let mut stale = Vec::new();
    for (fi, f) in files.iter().enumerate() {
        if f.partial_tail > 0 {
            m.notes.push(format!("{}: ignored a partial last line ({} bytes; a run killed mid-write, its cell reruns on resume)", f.path.display(), f.partial_tail));
        }
        if let Some(h) = &f.header {
            if !m.grids.contains(h) {
                m.grids.push(h.clone());
            }
        } else {
            m.notes.push(format!("{}: no sweep header (a `hilewm eval --out` file?): its cells have no preset name, so no paper number", f.path.display()));
        }
        // A key is its config's (`cell_key`); records of an older hilewm may carry another
        // (eval --simulator keyed its cells without the simulator flag), so the config decides.
        let mut n = 0;
        for r in &f.records {
            let key = cell_key(&r.result.config);
            n += usize::from(key != r.key);
            let sig = format!("{:?}", r.result.records.iter().map(|e| (e.success, e.first_success_step)).collect::<Vec<_>>());
            match seen.get(&key) {
                Some((first, s)) => {
                    let how = if *s == sig { "the same outcomes" } else { "DIFFERENT outcomes (the first is kept)" };
                    m.notes.push(format!("cell {key} appears in {} and {} with {how}", files[*first].path.display(), f.path.display()));
                }
                None => {
                    seen.insert(key.clone(), (fi, sig));
                    if let Some(h) = &f.header {
                        *per_grid.entry((h.grid.clone(), h.grid_hash.clone())).or_default() += 1;
                    }
                    m.origins.push(f.header.as_ref().and_then(|h| m.grids.iter().position(|g| g == h)));
                    m.records.push(SweepRecord { key, ..r.clone() });
                }
            }
        }
        if n > 0 {
            stale.push(format!("{} ({n})", f.path.display()));
        }
    }
    if !stale.is_empty() {
        m.notes.push(format!("records whose stored key is not their config's (written by an older hilewm) are keyed by their config: {}", stale.join(", ")));
    }
    let mut names: Vec<String> = m.grids.iter().map(|h| format!("{} ({})", h.grid, h.grid_hash)).collect();
    names.sort();
    names.dedup();
    if names.len() > 1 {
        m.notes.push(format!("merged results of {} different grids: {}", names.len(), names.join(", ")));
    }
    for h in &m.grids {
        let have = per_grid.get(&(h.grid.clone(), h.grid_hash.clone())).copied().unwrap_or(0);
        if have < h.cells {
            m.notes.push(format!("grid {} ({}): {have} of its {} cells are present (unfinished, or shards missing)", h.grid, h.grid_hash, h.cells));
        }
    }
    m
}
