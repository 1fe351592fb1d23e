//! The committed results files stay addressable: a cell's key is the hash of its resolved
//! config, and a grid's hash covers its cells, so a change to a config struct, a default, the
//! serialization or the hash would orphan every committed record (a resumed sweep would rerun
//! it, a report would not merge it). These tests recompute both from the files and from the
//! grids the results' README commands name, and the keys of committed parts files.
use hilewm::eval::sweep::{builtin, cell_key, load, Grid, GridCell, GridOptions, SweepRecord};
use hilewm::eval::CellConfig;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// Every results file under results/ (the `hilewm-sweep-results` format).
fn results_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "jsonl") && first_line(&p).contains("\"hilewm-sweep-results\"") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(&root().join("results"), &mut files);
    files.sort();
    files
}

fn first_line(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap().lines().next().unwrap_or("").to_string()
}

fn records(p: &Path) -> (serde_json::Value, Vec<SweepRecord>) {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let header = serde_json::from_str(lines.next().unwrap()).unwrap();
    let recs = lines.map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).collect();
    (header, recs)
}

/// Simulator cells recorded before the simulator flag was part of a cell's config: their keys
/// and grid hashes are those of the same config without it (as a learned model's cell), and
/// their records carry the flag. Pinned as they are, so that they too cannot drift.
const KEYED_WITHOUT_SIMULATOR: [&str; 9] = [
    "ceiling/cells/d25-cem-100x10.jsonl",
    "ceiling/cells/d25-cem-40x5.jsonl",
    "ceiling/cells/d25-icem-100x5.jsonl",
    "ceiling/cells/d25-icem-40x3.jsonl",
    "ceiling/cells/d25-mppi-100x5.jsonl",
    "ceiling/cells/d25-mppi-40x3.jsonl",
    "ceiling/cells/d50-icem-300x10.jsonl",
    "ceiling/cells/d50-mppi-100x5.jsonl",
    "ceiling/cells/d75-mppi-100x5.jsonl",
];

/// The config a record's key was computed from.
fn keyed_config(file: &Path, r: &SweepRecord) -> CellConfig {
    let rel = file.strip_prefix(root().join("results")).unwrap().to_str().unwrap();
    let legacy = KEYED_WITHOUT_SIMULATOR.contains(&rel);
    assert!(!legacy || r.result.config.simulator, "{rel}: a legacy simulator cell without the flag");
    CellConfig { simulator: r.result.config.simulator && !legacy, ..r.result.config.clone() }
}

#[test]
fn every_committed_record_keeps_its_cell_key() {
    let files = results_files();
    assert!(files.len() >= 50, "only {} results files found", files.len());
    let mut n = 0;
    for f in &files {
        for r in records(f).1 {
            assert_eq!(cell_key(&keyed_config(f, &r)), r.key, "{}: the key of a recorded config changed", f.display());
            n += 1;
        }
    }
    assert!(n >= 60, "only {n} records");
}

/// Finished parts of a cell run in parts are found again by their cell's key and grid hash.
#[test]
fn committed_parts_keep_their_keys_and_grid() {
    let path = root().join("results/pusht/best-s0.jsonl.parts");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    let header: serde_json::Value = serde_json::from_str(lines.next().unwrap()).unwrap();
    let grid = builtin("pusht-paper-best", &opts(&[0], &["retire_solved=true"])).unwrap();
    assert_eq!(grid.hash(), header["grid_hash"].as_str().unwrap());
    let parts: Vec<hilewm::eval::sweep::Part> = lines.map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(!parts.is_empty());
    for p in parts {
        assert_eq!(cell_key(&p.result.config), p.key);
        assert!(grid.cells.iter().any(|c| c.key == p.key), "part of {} is not a cell of its grid", p.key);
    }
}

/// An eval's results file is the one-cell grid of each seed it ran: where the file holds every
/// seed of its run, the header's hash is the hash of those cells.
#[test]
fn eval_results_keep_their_grid_hash() {
    let mut checked = 0;
    for f in results_files() {
        let (header, recs) = records(&f);
        let name = header["grid"].as_str().unwrap().to_string();
        // A file whose cell is still in flight holds its header only: no key to pin yet.
        if !name.starts_with("eval-") || recs.is_empty() {
            continue;
        }
        let cells: Vec<GridCell> = recs.iter().map(|r| GridCell { key: r.key.clone(), preset: r.preset.clone(), config: keyed_config(&f, r) }).collect();
        let grid = Grid { name, cells };
        assert_eq!(grid.hash(), header["grid_hash"].as_str().unwrap(), "{}", f.display());
        checked += 1;
    }
    assert!(checked >= 40, "only {checked} eval files");
}

fn opts(seeds: &[u64], sets: &[&str]) -> GridOptions {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    GridOptions { episodes: None, seeds: (!seeds.is_empty()).then(|| seeds.to_vec()), overrides: CellConfig::parse_sets(&sets).unwrap() }
}

/// The sweeps of results/pusht/README.md, rebuilt with the options its commands give, have the
/// hashes their results files were written under.
#[test]
fn sweep_grids_keep_their_hashes() {
    let retire = ["retire_solved=true"];
    let bf16 = ["retire_solved=true", "precision=\"bf16\""];
    let pusht = |f: &str| root().join("results/pusht").join(f);
    let cases: [(&str, Grid); 6] = [
        ("best-s42.jsonl", builtin("pusht-paper-best", &opts(&[42], &retire)).unwrap()),
        ("best-s0.jsonl", builtin("pusht-paper-best", &opts(&[0], &retire)).unwrap()),
        ("d50-s42.jsonl", load(pusht("d50-s42.toml").to_str().unwrap(), &opts(&[], &retire)).unwrap()),
        ("d50-s42-bf16.jsonl", load(pusht("d50-s42.toml").to_str().unwrap(), &opts(&[], &bf16)).unwrap()),
        ("agreement-bf16.jsonl", load(pusht("agreement-bf16.toml").to_str().unwrap(), &opts(&[], &bf16)).unwrap()),
        ("agreement-bf16-hier.jsonl", load(pusht("agreement-bf16-hier.toml").to_str().unwrap(), &opts(&[], &bf16)).unwrap()),
    ];
    for (file, grid) in cases {
        let (header, recs) = records(&pusht(file));
        assert_eq!(grid.hash(), header["grid_hash"].as_str().unwrap(), "{file}: grid '{}'", grid.name);
        for r in recs {
            assert!(grid.cells.iter().any(|c| c.key == r.key), "{file}: record {} is not a cell of its grid", r.key);
        }
    }
}
