//! Sweeps: a grid of cells (built in, or a TOML file) run one cell at a time into an
//! append-only results file. Shards (`--shard i/n`) take every n-th cell of the grid, each into
//! its own file; `hilewm report` merges the files. `--chunk` runs cells in parts (`parts`).
mod grid;
mod parts;
mod results;
mod runner;

pub use grid::{builtin, cell_key, check_seeds, config_hash, from_toml, load, parse_shard, preset_of, row_hash, BUILTIN_GRIDS, Grid, GridCell, GridOptions, PAPER_SEEDS};
pub use results::{check_identity, cut_tail, inspect, read_results, Appender, Header, RESULTS_FORMAT, RESULTS_VERSION, ResultsFile, Resume, SweepRecord};
pub use parts::{covered, parts_path, read_parts, Part, Parts, PARTS_FORMAT};
pub use runner::{check_all, check_chunk, pending, run_cells, Batching, Models};
