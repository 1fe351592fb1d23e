//! Results files of one grid (its shards) merged into one set of records.
use crate::eval::sweep::{Header, ResultsFile, SweepRecord};
use std::collections::HashMap;

/// Records of several results files with duplicates dropped, and what was noticed.
#[derive(Clone, Debug, Default)]
pub struct Merged {
    pub records: Vec<SweepRecord>,
    pub grids: Vec<Header>,
    pub notes: Vec<String>,
}

/// Refuses files of different grids (name or hash): shards of one run merge, other grids'
/// results would mix configurations the report cannot tell apart. Files without a sweep
/// header (`hilewm eval --out`) are not checked.
pub fn check_one_grid(files: &[ResultsFile]) -> crate::Result<()> {
    let mut first: Option<(&Header, &ResultsFile)> = None;
    for f in files {
        let Some(h) = &f.header else { continue };
        match first {
            None => first = Some((h, f)),
            Some((h0, f0)) if h0.grid != h.grid || h0.grid_hash != h.grid_hash => {
                return Err(crate::Error::input(format!(
                    "{} holds grid '{}' (hash {}) but {} holds grid '{}' (hash {}): report the shards of one grid at a time",
                    f0.path.display(),
                    h0.grid,
                    h0.grid_hash,
                    f.path.display(),
                    h.grid,
                    h.grid_hash
                )))
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// Merges shard files: each cell key once (the first file's record wins).
pub fn merge(files: &[ResultsFile]) -> Merged {
    let mut m = Merged::default();
    let mut seen: HashMap<String, (usize, String)> = HashMap::new();
    let mut per_grid: HashMap<(String, String), usize> = HashMap::new();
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
        for r in &f.records {
            let sig = format!("{:?}", r.result.records.iter().map(|e| (e.success, e.first_success_step)).collect::<Vec<_>>());
            match seen.get(&r.key) {
                Some((first, s)) => {
                    let how = if *s == sig { "the same outcomes" } else { "DIFFERENT outcomes (the first is kept)" };
                    m.notes.push(format!("cell {} appears in {} and {} with {how}", r.key, files[*first].path.display(), f.path.display()));
                }
                None => {
                    seen.insert(r.key.clone(), (fi, sig));
                    if let Some(h) = &f.header {
                        *per_grid.entry((h.grid.clone(), h.grid_hash.clone())).or_default() += 1;
                    }
                    m.records.push(r.clone());
                }
            }
        }
    }
    if m.grids.len() > 1 {
        let names: Vec<String> = m.grids.iter().map(|h| format!("{} ({})", h.grid, h.grid_hash)).collect();
        m.notes.push(format!("merged results of {} different grids: {}", m.grids.len(), names.join(", ")));
    }
    for h in &m.grids {
        let have = per_grid.get(&(h.grid.clone(), h.grid_hash.clone())).copied().unwrap_or(0);
        if have < h.cells {
            m.notes.push(format!("grid {}: {have} of its {} cells are present (unfinished, or shards missing)", h.grid, h.cells));
        }
    }
    m
}
