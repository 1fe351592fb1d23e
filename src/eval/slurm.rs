//! Sweeps on a Slurm cluster: shards balanced by estimated model FLOPs (a shard plan file), the
//! sbatch job-array script that runs one shard per array task, and the state of a run read
//! back from its directory alone.
//!
//! A run directory holds `plan.json` (which cells each shard runs), `sweep.sbatch`, one
//! results file per shard (`shard-{i}.jsonl`, appended to and resumed from like any sweep's),
//! the marker of each shard's cell in flight (`shard-{i}.jsonl.inflight`) and `logs/`.
use super::inflight::{read_marker, writer_alive, InFlight};
use super::sweep::{covered, parts_path, read_parts, read_results, Grid, GridCell};
use crate::outfile::write_atomic;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub const PLAN_FORMAT: &str = "hilewm-shard-plan";
pub const PLAN_VERSION: u32 = 1;
pub const PLAN_FILE: &str = "plan.json";
pub const SCRIPT_FILE: &str = "sweep.sbatch";

/// One cell of a shard and its estimated FLOPs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanCell {
    pub key: String,
    pub flops: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanShard {
    /// The shard's results file, relative to the run directory.
    pub results: String,
    /// Sum of its cells' FLOPs.
    pub flops: f64,
    /// Its cells in grid order.
    pub cells: Vec<PlanCell>,
}

/// Which cells each shard runs: fixed when the job is written, so every array task (and a
/// requeued one) runs the same cells whatever machine it lands on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardPlan {
    pub format: String,
    pub version: u32,
    pub grid: String,
    pub grid_hash: String,
    /// Cells in the grid.
    pub cells: usize,
    pub shards: Vec<PlanShard>,
}

/// The results file name of shard `i`.
pub fn results_name(i: usize) -> String {
    format!("shard-{i}.jsonl")
}

/// Splits `grid` into `count` shards of nearly equal FLOPs (`flops[i]` for cell i): the
/// costliest cell first, each to the shard with the least work so far (longest processing
/// time first; within 4/3 of the best possible longest shard). Ties go to the lower index, so
/// the plan is deterministic.
pub fn balance(grid: &Grid, flops: &[f64], count: usize) -> Result<ShardPlan> {
    let n = grid.cells.len();
    if flops.len() != n {
        return Err(Error::input(format!("{} FLOP estimates for {n} cells", flops.len())));
    }
    if count == 0 || count > n {
        return Err(Error::config(format!("--shards {count}: need 1 to {n} (the grid '{}' has {n} cells; an empty shard would be a task with nothing to do)", grid.name)));
    }
    if let Some(i) = flops.iter().position(|f| !f.is_finite() || *f < 0.0) {
        return Err(Error::input(format!("cell {}: FLOP estimate {} is not a finite non-negative number", grid.cells[i].key, flops[i])));
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| flops[b].total_cmp(&flops[a]).then(a.cmp(&b)));
    let mut load = vec![0.0f64; count];
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); count];
    for i in order {
        let s = (0..count).min_by(|&a, &b| load[a].total_cmp(&load[b]).then(a.cmp(&b))).expect("count >= 1");
        load[s] += flops[i];
        members[s].push(i);
    }
    let shards = members
        .into_iter()
        .enumerate()
        .map(|(s, mut m)| {
            m.sort_unstable();
            PlanShard { results: results_name(s), flops: load[s], cells: m.into_iter().map(|i| PlanCell { key: grid.cells[i].key.clone(), flops: flops[i] }).collect() }
        })
        .collect();
    Ok(ShardPlan { format: PLAN_FORMAT.into(), version: PLAN_VERSION, grid: grid.name.clone(), grid_hash: grid.hash(), cells: n, shards })
}

impl ShardPlan {
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("plans serialize") + "\n";
        write_atomic(path, text.as_bytes())
    }

    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let bad = |detail: String| Error::Format { path: path.display().to_string(), detail };
        let p: ShardPlan = serde_json::from_str(&text).map_err(|e| bad(format!("not a shard plan: {e}")))?;
        if p.format != PLAN_FORMAT || p.version != PLAN_VERSION {
            return Err(bad(format!("format '{}' version {}, expected '{PLAN_FORMAT}' version {PLAN_VERSION}", p.format, p.version)));
        }
        Ok(p)
    }

    /// Checks the shards split the plan's grid: every shard has cells and its own results
    /// file, and no cell is in two shards (it would run twice, in two files). With `grid` (a
    /// run) every cell of the grid must be in a shard and every key be the grid's; without it
    /// (`sweep-status`, which has the run directory alone) the shards must hold as many
    /// cells as the plan's grid has. An edited plan would otherwise run a cell twice or never.
    pub fn check_cover(&self, grid: Option<&Grid>, path: &Path) -> Result<()> {
        let bad = |detail: String| Error::Format { path: path.display().to_string(), detail };
        let mut shards_of: HashMap<&str, Vec<usize>> = HashMap::new();
        let mut files: HashMap<&str, usize> = HashMap::new();
        for (i, sh) in self.shards.iter().enumerate() {
            if let Some(j) = files.insert(sh.results.as_str(), i) {
                return Err(bad(format!("shards {j} and {i} both write '{}': the plan was edited; write it again with `hilewm slurm`", sh.results)));
            }
            for c in &sh.cells {
                shards_of.entry(c.key.as_str()).or_default().push(i);
            }
        }
        let empty: Vec<usize> = self.shards.iter().enumerate().filter(|(_, sh)| sh.cells.is_empty()).map(|(i, _)| i).collect();
        let mut problems = Vec::new();
        if !empty.is_empty() {
            problems.push(format!("shards {empty:?} have no cells (tasks with nothing to do)"));
        }
        let mut twice: Vec<_> = shards_of.iter().filter(|(_, s)| s.len() > 1).collect();
        twice.sort();
        if !twice.is_empty() {
            problems.push(format!("cells in more than one shard (they would run twice): {}", twice.iter().map(|(k, s)| format!("'{k}' (shards {s:?})")).collect::<Vec<_>>().join(", ")));
        }
        match grid {
            Some(g) => {
                let keys: HashSet<&str> = g.cells.iter().map(|c| c.key.as_str()).collect();
                let mut unknown: Vec<&str> = shards_of.keys().copied().filter(|k| !keys.contains(k)).collect();
                unknown.sort_unstable();
                let missing: Vec<&str> = g.cells.iter().map(|c| c.key.as_str()).filter(|k| !shards_of.contains_key(k)).collect();
                if !missing.is_empty() {
                    problems.push(format!("cells in no shard (they would never run): {}", quoted(&missing)));
                }
                if !unknown.is_empty() {
                    problems.push(format!("keys that are not cells of grid '{}': {}", g.name, quoted(&unknown)));
                }
            }
            None if shards_of.len() != self.cells => {
                problems.push(format!("the shards hold {} distinct cells, the plan's grid has {}", shards_of.len(), self.cells));
            }
            None => {}
        }
        if problems.is_empty() {
            return Ok(());
        }
        Err(bad(format!("the plan does not split its grid into shards, each cell once: {}; write it again with `hilewm slurm`", problems.join("; "))))
    }

    /// The cells of shard `index` of `count`, checked against `grid`.
    pub fn cells(&self, grid: &Grid, index: usize, count: usize, path: &Path) -> Result<Vec<GridCell>> {
        let bad = |detail: String| Error::Format { path: path.display().to_string(), detail };
        if self.grid != grid.name || self.grid_hash != grid.hash() {
            return Err(bad(format!(
                "the plan is for grid '{}' (hash {}), this run is grid '{}' (hash {}): give the sweep the grid and options the plan was written with",
                self.grid,
                self.grid_hash,
                grid.name,
                grid.hash()
            )));
        }
        self.check_cover(Some(grid), path)?;
        if count != self.shards.len() || index >= count {
            return Err(bad(format!("--shard {index}/{count}: the plan has {} shards (0/{n} to {}/{n})", self.shards.len(), self.shards.len().saturating_sub(1), n = self.shards.len())));
        }
        let by_key: HashMap<&str, &GridCell> = grid.cells.iter().map(|c| (c.key.as_str(), c)).collect();
        self.shards[index]
            .cells
            .iter()
            .map(|c| by_key.get(c.key.as_str()).map(|g| (*g).clone()).ok_or_else(|| bad(format!("cell '{}' is not in grid '{}'", c.key, grid.name))))
            .collect()
    }
}

/// Keys in single quotes, comma-separated, for messages.
fn quoted(keys: &[&str]) -> String {
    keys.iter().map(|k| format!("'{k}'")).collect::<Vec<_>>().join(", ")
}

/// The resources and behaviour of the array job.
#[derive(Clone, Debug, Default)]
pub struct JobOptions {
    pub job_name: String,
    pub partition: Option<String>,
    /// Slurm's time format (e.g. "4:00:00", "2-00:00:00").
    pub time: Option<String>,
    pub cpus: Option<usize>,
    pub gpus: Option<usize>,
    /// Slurm's memory format (e.g. "16G").
    pub mem: Option<String>,
    /// Requeue on preemption and node failure, and requeue itself before its time limit.
    pub requeue: bool,
    /// Seconds before the time limit at which the task is told to stop (with `time`).
    pub warn_seconds: u64,
    /// More `#SBATCH` options, verbatim (e.g. "--account=abc").
    pub extra: Vec<String>,
}

/// Slurm's upper bound on `--signal`'s lead time (`@sig_time`, seconds).
pub const MAX_WARN_SECONDS: u64 = 65535;

/// `s` quoted for bash, always on one line: plain words as they are, other text in single
/// quotes, and text with control characters (a newline would start a new command line for
/// anyone reading the script line by line) in ANSI-C `$'...'` quoting with escapes.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c)) {
        s.to_string()
    } else if !s.chars().any(char::is_control) {
        format!("'{}'", s.replace('\'', r"'\''"))
    } else {
        let mut q = String::from("$'");
        for c in s.chars() {
            match c {
                '\\' | '\'' => q.extend(['\\', c]),
                '\n' => q.push_str(r"\n"),
                '\t' => q.push_str(r"\t"),
                '\r' => q.push_str(r"\r"),
                c if c.is_control() => q.push_str(&format!(r"\U{:08x}", c as u32)),
                c => q.push(c),
            }
        }
        q.push('\'');
        q
    }
}

/// A value on an `#SBATCH` line, as sbatch reads it: in double quotes unless a plain word
/// (sbatch splits those lines at blanks outside quotes and ends them at an unquoted `#`), with
/// `"` and `\` escaped. Control characters cannot be written on one line, so they are refused
/// (`what` names the value).
fn sbatch_value(what: &str, v: &str) -> Result<String> {
    if v.chars().any(char::is_control) {
        return Err(Error::input(format!("{what} {v:?} holds a control character (a newline, tab or escape): an #SBATCH line cannot hold it")));
    }
    if !v.is_empty() && v.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c)) {
        return Ok(v.to_string());
    }
    Ok(format!("\"{}\"", v.replace('\\', r"\\").replace('"', "\\\"")))
}

/// Text for a `# ...` comment line: control characters escaped, so the comment stays one line.
fn comment_text(v: &str) -> String {
    v.chars().flat_map(|c| if c.is_control() { c.escape_default().collect::<Vec<_>>() } else { vec![c] }).collect()
}

/// Seconds of a Slurm time limit ("minutes", "minutes:seconds", "hours:minutes:seconds",
/// "days-hours", "days-hours:minutes", "days-hours:minutes:seconds"); None for "infinite" /
/// "unlimited"; an error for anything else.
pub fn slurm_seconds(t: &str) -> Result<Option<u64>> {
    let bad = || Error::input(format!("--time {t:?}: not a Slurm time limit (give minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS, e.g. 4:00:00 or 2-00:00:00)"));
    if t.eq_ignore_ascii_case("infinite") || t.eq_ignore_ascii_case("unlimited") {
        return Ok(None);
    }
    let num = |s: &str| -> Result<u64> {
        if s.is_empty() || s.len() > 9 || !s.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        s.parse().map_err(|_| bad())
    };
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(num(d)?), r),
        None => (None, t),
    };
    let parts = rest.split(':').map(num).collect::<Result<Vec<u64>>>()?;
    let secs = match (days, parts.as_slice()) {
        (None, [m]) => m * 60,
        (None, [m, s]) => m * 60 + s,
        (None, [h, m, s]) | (Some(_), [h, m, s]) => h * 3600 + m * 60 + s,
        (Some(_), [h]) => h * 3600,
        (Some(_), [h, m]) => h * 3600 + m * 60,
        _ => return Err(bad()),
    } + days.unwrap_or(0) * 86400;
    if secs == 0 {
        return Err(Error::input(format!("--time {t:?}: a time limit of zero (Slurm reads 0 as no limit; give none for that)")));
    }
    Ok(Some(secs))
}

impl JobOptions {
    /// Checks every option against what sbatch accepts, before anything is written.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::input(m));
        if self.job_name.is_empty() || self.job_name.len() > 200 || !self.job_name.chars().all(|c| c.is_ascii_graphic() && c != '"' && c != '\\' && c != '#') {
            return bad(format!("--job-name {:?}: give 1 to 200 printable ASCII characters without blanks, quotes, '\\' or '#'", self.job_name));
        }
        if let Some(p) = &self.partition {
            if p.is_empty() || !p.split(',').all(|x| !x.is_empty() && x.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))) {
                return bad(format!("--partition {p:?}: give a partition name (or several, comma separated) of letters, digits, '-', '_' and '.'"));
            }
        }
        if let Some(m) = &self.mem {
            let digits = m.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
            if digits.is_empty() || digits.len() > 12 || !digits.bytes().all(|b| b.is_ascii_digit()) || m.len() - digits.len() > 1 {
                return bad(format!("--mem {m:?}: give Slurm's memory format, a whole number with an optional unit K, M, G or T (e.g. 16G)"));
            }
        }
        for (flag, v) in [("--cpus", self.cpus), ("--gpus", self.gpus)] {
            if v == Some(0) {
                return bad(format!("{flag} 0: give at least 1 (or leave it out)"));
            }
        }
        let limit = self.time.as_deref().map(slurm_seconds).transpose()?.flatten();
        if self.time.is_some() {
            if self.warn_seconds > MAX_WARN_SECONDS {
                return bad(format!("--warn-seconds {}: Slurm signals at most {MAX_WARN_SECONDS} s before the time limit", self.warn_seconds));
            }
            if let Some(l) = limit.filter(|l| self.warn_seconds >= *l) {
                return bad(format!("--warn-seconds {} is not before the --time limit of {l} s: the task would be told to stop as it starts", self.warn_seconds));
            }
        }
        for e in &self.extra {
            if !e.starts_with('-') || e.chars().any(char::is_control) {
                return bad(format!("--sbatch {e:?}: give one sbatch option on one line, starting with '-' (e.g. --sbatch=--account=abc)"));
            }
        }
        Ok(())
    }
}

/// The sbatch script: array task i runs `hilewm sweep ... --plan PLAN --shard i/n --out
/// DIR/shard-i.jsonl`. `sweep_args` are the sweep's own arguments after the subcommand
/// (grid, model, data, grid options, engine); `workdir` is where it runs (relative paths in
/// the arguments are relative to it). Every value is validated ([`JobOptions::validate`]) or
/// quoted: each `#SBATCH` line holds one option and they all come before the first command,
/// and each command is one line.
pub fn sbatch_script(plan: &ShardPlan, dir: &Path, hilewm: &Path, sweep_args: &[String], workdir: &Path, o: &JobOptions) -> Result<String> {
    o.validate()?;
    let n = plan.shards.len();
    if n == 0 {
        return Err(Error::input("a shard plan without shards"));
    }
    let q = |p: &Path| shell_quote(&p.display().to_string());
    // sbatch expands `%` patterns in --output: the folder's own `%` are doubled.
    let logs = dir.join("logs").display().to_string();
    let output = sbatch_value("--out directory", &format!("{}/shard-%a.log", logs.replace('%', "%%")))?;
    let chdir = sbatch_value("working directory", &workdir.display().to_string())?;
    for (what, p) in [("--hilewm binary", hilewm), ("--out directory", dir)] {
        // Quoted on command lines, but a control character there is no path anyone meant.
        sbatch_value(what, &p.display().to_string())?;
    }
    let mut s = String::new();
    let _ = writeln!(s, "#!/bin/bash");
    let _ = writeln!(s, "# Written by `hilewm slurm`: grid '{}' (hash {}), {} cells in {n} shards balanced by", comment_text(&plan.grid), comment_text(&plan.grid_hash), plan.cells);
    let _ = writeln!(s, "# estimated model FLOPs ({}). Submit: sbatch {}", comment_text(&dir.join(PLAN_FILE).display().to_string()), comment_text(&q(&dir.join(SCRIPT_FILE))));
    let _ = writeln!(s, "# One array task per shard, each appending to its own results file; a rerun or requeue resumes.");
    let _ = writeln!(s, "#SBATCH --job-name={}", o.job_name);
    let _ = writeln!(s, "#SBATCH --array=0-{}", n - 1);
    let _ = writeln!(s, "#SBATCH --output={output}");
    let _ = writeln!(s, "#SBATCH --open-mode=append");
    let _ = writeln!(s, "#SBATCH --chdir={chdir}");
    let _ = writeln!(s, "#SBATCH --ntasks=1");
    if let Some(c) = o.cpus {
        let _ = writeln!(s, "#SBATCH --cpus-per-task={c}");
    }
    if let Some(g) = o.gpus {
        let _ = writeln!(s, "#SBATCH --gres=gpu:{g}");
    }
    if let Some(m) = &o.mem {
        let _ = writeln!(s, "#SBATCH --mem={m}");
    }
    if let Some(p) = &o.partition {
        let _ = writeln!(s, "#SBATCH --partition={p}");
    }
    if let Some(t) = &o.time {
        let _ = writeln!(s, "#SBATCH --time={t}");
        // The batch shell alone gets USR1 this long before the limit and stops the sweep.
        let _ = writeln!(s, "#SBATCH --signal=B:USR1@{}", o.warn_seconds);
    }
    let _ = writeln!(s, "#SBATCH {}", if o.requeue { "--requeue" } else { "--no-requeue" });
    for e in &o.extra {
        let _ = writeln!(s, "#SBATCH {e}");
    }
    let _ = writeln!(s, "set -u");
    let _ = writeln!(s, "shard=${{SLURM_ARRAY_TASK_ID:?run this script with sbatch (one array task per shard)}}");
    let _ = writeln!(s, "out={}/shard-$shard.jsonl", q(dir));
    let _ = writeln!(s, "echo \"hilewm shard $shard/{n}: job ${{SLURM_JOB_ID:-?}} on $(hostname), restart ${{SLURM_RESTART_COUNT:-0}}, $(date -u +%FT%TZ)\"");
    let _ = writeln!(s, "child=0; time_up=0");
    let _ = writeln!(s, "stop() {{ [ \"$child\" -ne 0 ] && kill -TERM \"$child\" 2>/dev/null; }}");
    let _ = writeln!(s, "trap stop TERM INT HUP");
    let _ = writeln!(s, "trap 'time_up=1; stop' USR1");
    let args: Vec<String> = sweep_args.iter().map(|a| shell_quote(a)).collect();
    let _ = writeln!(s, "{} sweep {} --plan {} --shard \"$shard/{n}\" --out \"$out\" &", q(hilewm), args.join(" "), q(&dir.join(PLAN_FILE)));
    let _ = writeln!(s, "child=$!");
    let _ = writeln!(s, "# A trapped signal ends `wait` early: wait again while the sweep is still stopping.");
    let _ = writeln!(s, "while :; do wait \"$child\"; rc=$?; [ \"$rc\" -gt 128 ] && kill -0 \"$child\" 2>/dev/null && continue; break; done");
    let _ = writeln!(s, "echo \"hilewm shard $shard/{n}: sweep exited with $rc at $(date -u +%FT%TZ)\"");
    if o.requeue && o.time.is_some() {
        let _ = writeln!(s, "if [ \"$rc\" -ne 0 ] && [ \"$time_up\" -eq 1 ]; then");
        let _ = writeln!(s, "  echo \"hilewm shard $shard/{n}: time limit near, requeueing to resume\"");
        let _ = writeln!(s, "  scontrol requeue \"$SLURM_JOB_ID\"");
        let _ = writeln!(s, "fi");
    }
    let _ = writeln!(s, "exit \"$rc\"");
    Ok(s)
}

/// Where one shard stands.
#[derive(Clone, Debug, PartialEq)]
pub struct ShardState {
    pub index: usize,
    pub results: PathBuf,
    pub cells: usize,
    pub done: usize,
    /// The cell in flight by the marker, and whether its writer still runs (None: another host).
    pub in_flight: Option<(InFlight, Option<bool>)>,
    /// Cells neither done nor in flight.
    pub left: usize,
    pub flops_left: f64,
    /// The results file ends in a partial line (a killed write).
    pub partial_tail: u64,
    /// Episodes of unfinished cells kept in the shard's parts file (`--chunk`), by cell key.
    pub in_parts: Vec<(String, usize)>,
}

/// The state of every shard of the run in `dir`, from its plan, results files and markers.
pub fn status(dir: &Path) -> Result<(ShardPlan, Vec<ShardState>)> {
    let plan_path = dir.join(PLAN_FILE);
    let plan = ShardPlan::read(&plan_path)?;
    plan.check_cover(None, &plan_path)?;
    let mut out = Vec::new();
    for (i, sh) in plan.shards.iter().enumerate() {
        let results = dir.join(&sh.results);
        let (done, partial_tail) = if results.exists() {
            let f = read_results(&results)?;
            if let Some(h) = &f.header {
                // The header's cell count is the grid's own (the sweep wrote it from the grid):
                // it catches a plan whose count was edited along with its shards.
                if h.grid != plan.grid || h.grid_hash != plan.grid_hash || h.cells != plan.cells {
                    return Err(Error::Format {
                        path: results.display().to_string(),
                        detail: format!("results of grid '{}' (hash {}, {} cells), the plan is grid '{}' (hash {}, {} cells)", h.grid, h.grid_hash, h.cells, plan.grid, plan.grid_hash, plan.cells),
                    });
                }
            }
            (f.records.into_iter().map(|r| r.key).collect::<HashSet<String>>(), f.partial_tail)
        } else {
            (HashSet::new(), 0)
        };
        let in_flight = read_marker(&results).filter(|m| !done.contains(&m.key) && sh.cells.iter().any(|c| c.key == m.key)).map(|m| {
            let alive = writer_alive(&m);
            (m, alive)
        });
        // A marker whose writer is known dead is stale (a killed run): its cell is left to do.
        let flying = in_flight.as_ref().filter(|(_, alive)| *alive != Some(false)).map(|(m, _)| m.key.clone());
        let pending: Vec<&PlanCell> = sh.cells.iter().filter(|c| !done.contains(&c.key) && Some(&c.key) != flying.as_ref()).collect();
        let parts = read_parts(&results)?;
        let mut in_parts = Vec::new();
        for c in sh.cells.iter().filter(|c| !done.contains(&c.key)) {
            let n = covered(&parts, &c.key, &parts_path(&results))?;
            if n > 0 {
                in_parts.push((c.key.clone(), n));
            }
        }
        out.push(ShardState {
            index: i,
            results,
            cells: sh.cells.len(),
            done: sh.cells.iter().filter(|c| done.contains(&c.key)).count(),
            in_flight,
            left: pending.len(),
            flops_left: pending.iter().map(|c| c.flops).sum(),
            partial_tail,
            in_parts,
        });
    }
    Ok((plan, out))
}

/// FLOPs with a unit that keeps 3 to 4 digits ("12.3 TFLOP").
pub fn flops_text(f: f64) -> String {
    let units = [(1e18, "EFLOP"), (1e15, "PFLOP"), (1e12, "TFLOP"), (1e9, "GFLOP"), (1e6, "MFLOP")];
    match units.iter().find(|(u, _)| f.abs() >= *u) {
        Some((u, name)) => format!("{:.1} {name}", f / u),
        None => format!("{:.0} FLOP", f.abs()),
    }
}

/// The status as a table.
/// `hilewm sweep-status`: the [`status_table`] of the run directory `dir`, as of now.
pub fn status_text(dir: &Path) -> Result<String> {
    let (plan, states) = status(dir)?;
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    Ok(status_table(&plan, &states, now))
}

pub fn status_table(plan: &ShardPlan, states: &[ShardState], now_unix: u64) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "grid {} (hash {}): {} cells in {} shards", plan.grid, plan.grid_hash, plan.cells, plan.shards.len());
    let _ = writeln!(s, "{:>5} {:>5} {:>5} {:>9} {:>5} {:>12}  cell in flight", "shard", "cells", "done", "in flight", "left", "work left");
    let (mut done, mut fly, mut left) = (0, 0, 0);
    for st in states {
        let kept = |key: &str| st.in_parts.iter().find(|(k, _)| k == key).map(|(_, n)| *n);
        let (n, what) = match &st.in_flight {
            Some((m, alive)) => {
                let age = now_unix.saturating_sub(m.updated);
                let rerun = match kept(&m.key) {
                    Some(e) => format!("the cell resumes after its {e} episodes in parts"),
                    None => "the cell reruns".to_string(),
                };
                let who = match alive {
                    Some(false) => format!("pid {} on {} is gone: stale, {rerun}", m.pid, m.host),
                    _ => format!("pid {} on {}", m.pid, m.host),
                };
                let done_eps = match kept(&m.key) {
                    Some(e) if *alive != Some(false) => format!(", {e} episodes done in parts"),
                    _ => String::new(),
                };
                (usize::from(*alive != Some(false)), format!("{} step {}/{}{done_eps}, updated {age} s ago ({who})", m.key, m.step, m.budget))
            }
            None => (0, "-".to_string()),
        };
        let waiting: Vec<String> =
            st.in_parts.iter().filter(|(k, _)| st.in_flight.as_ref().is_none_or(|(m, _)| &m.key != k)).map(|(k, e)| format!("{k} has {e} episodes in parts")).collect();
        let mut tail = if st.partial_tail > 0 { format!("; the file ends in a partial line ({} bytes), cut on resume", st.partial_tail) } else { String::new() };
        if !waiting.is_empty() {
            tail.push_str(&format!("; {}", waiting.join(", ")));
        }
        let _ = writeln!(s, "{:>5} {:>5} {:>5} {:>9} {:>5} {:>12}  {what}{tail}", st.index, st.cells, st.done, n, st.left, flops_text(st.flops_left));
        done += st.done;
        fly += n;
        left += st.left;
    }
    let _ = writeln!(s, "total {:>5} {:>5} {:>9} {:>5} {:>12}", plan.cells, done, fly, left, flops_text(states.iter().map(|s| s.flops_left).sum::<f64>()));
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::sweep::{from_toml, GridOptions};

    fn grid() -> Grid {
        let text = "name = \"t\"\nseeds = [1, 2, 3]\nepisodes = 2\n[[cell]]\npresets = [\"pusht-d25\", \"pusht-d50\"]\nvariant = \"hilewm\"\n[[cell]]\npreset = \"pusht-d25-flat-h5-r5\"\nvariant = \"flat\"\n";
        from_toml(text, "t", &GridOptions::default()).unwrap()
    }

    #[test]
    fn longest_first_balances_better_than_round_robin() {
        let g = grid();
        assert_eq!(g.cells.len(), 9);
        // Costs where round robin over 3 shards puts the three big cells together.
        let f = [9.0, 1.0, 1.0, 9.0, 1.0, 1.0, 9.0, 1.0, 1.0];
        let p = balance(&g, &f, 3).unwrap();
        let loads: Vec<f64> = p.shards.iter().map(|s| s.flops).collect();
        assert_eq!(loads, vec![11.0, 11.0, 11.0]);
        // Every cell exactly once, each shard in grid order.
        let mut keys: Vec<&str> = p.shards.iter().flat_map(|s| s.cells.iter().map(|c| c.key.as_str())).collect();
        let pos = |k: &str| g.cells.iter().position(|c| c.key == k).unwrap();
        for s in &p.shards {
            let idx: Vec<usize> = s.cells.iter().map(|c| pos(&c.key)).collect();
            assert!(idx.windows(2).all(|w| w[0] < w[1]), "{idx:?}");
        }
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), 9);
        assert_eq!(balance(&g, &f, 3).unwrap(), p, "deterministic");
        assert!(balance(&g, &f, 10).unwrap_err().to_string().contains("need 1 to 9"));
        assert!(balance(&g, &f, 0).is_err());
        assert!(balance(&g, &f[..8], 2).is_err());
    }

    #[test]
    fn a_plan_refuses_another_grid_and_shard_count() {
        let g = grid();
        let p = balance(&g, &[1.0; 9], 2).unwrap();
        let path = Path::new("plan.json");
        assert_eq!(p.cells(&g, 1, 2, path).unwrap().len(), 4);
        assert!(p.cells(&g, 0, 3, path).unwrap_err().to_string().contains("the plan has 2 shards"));
        let other = from_toml("[[cell]]\npreset = \"pusht-d25\"\nvariant = \"hilewm\"\n", "o", &GridOptions::default()).unwrap();
        assert!(p.cells(&other, 0, 2, path).unwrap_err().to_string().contains("the plan is for grid 't'"));
    }

    #[test]
    fn a_plan_must_hold_each_cell_of_its_grid_once() {
        let g = grid();
        let path = Path::new("plan.json");
        let p = balance(&g, &[1.0; 9], 2).unwrap();
        assert!(p.check_cover(Some(&g), path).is_ok() && p.check_cover(None, path).is_ok());
        let (k0, k1) = (p.shards[0].cells[0].key.clone(), p.shards[1].cells[0].key.clone());
        let mut twice = p.clone();
        let c0 = twice.shards[0].cells[0].clone();
        twice.shards[1].cells.push(c0);
        for e in [twice.cells(&g, 1, 2, path).unwrap_err(), twice.check_cover(None, path).unwrap_err()] {
            assert!(e.to_string().contains(&format!("'{k0}' (shards [0, 1])")), "{e}");
        }
        let mut moved = p.clone();
        let c = moved.shards[1].cells.remove(0);
        assert!(moved.cells(&g, 0, 2, path).unwrap_err().to_string().contains(&format!("in no shard (they would never run): '{k1}'")));
        assert!(moved.check_cover(None, path).unwrap_err().to_string().contains("hold 8 distinct cells, the plan's grid has 9"));
        moved.shards[1].cells.insert(0, PlanCell { key: "stranger".into(), ..c });
        let e = moved.cells(&g, 0, 2, path).unwrap_err().to_string();
        assert!(e.contains("not cells of grid 't': 'stranger'") && e.contains(&k1), "{e}");
        let mut empty = p.clone();
        let all = std::mem::take(&mut empty.shards[1].cells);
        empty.shards[0].cells.extend(all);
        assert!(empty.cells(&g, 0, 2, path).unwrap_err().to_string().contains("shards [1] have no cells"));
    }

    #[test]
    fn the_script_runs_one_shard_per_array_task() {
        let g = grid();
        let p = balance(&g, &[1.0; 9], 4).unwrap();
        let o = JobOptions { job_name: "hilewm-t".into(), time: Some("1:00:00".into()), cpus: Some(4), gpus: Some(1), requeue: true, warn_seconds: 120, ..Default::default() };
        let args: Vec<String> = ["t.toml", "--set", "low.cem.samples=64", "--weights", "my model.safetensors"].iter().map(|s| s.to_string()).collect();
        let s = sbatch_script(&p, Path::new("/runs/t"), Path::new("/opt/hilewm"), &args, Path::new("/home/u"), &o).unwrap();
        for want in [
            "#SBATCH --array=0-3",
            "#SBATCH --cpus-per-task=4",
            "#SBATCH --gres=gpu:1",
            "#SBATCH --time=1:00:00",
            "#SBATCH --signal=B:USR1@120",
            "#SBATCH --requeue",
            "#SBATCH --output=/runs/t/logs/shard-%a.log",
            "/opt/hilewm sweep t.toml --set low.cem.samples=64 --weights 'my model.safetensors' --plan /runs/t/plan.json --shard \"$shard/4\" --out \"$out\" &",
            "scontrol requeue \"$SLURM_JOB_ID\"",
        ] {
            assert!(s.contains(want), "missing {want:?} in\n{s}");
        }
        let o = JobOptions { requeue: false, ..o };
        let s = sbatch_script(&p, Path::new("/runs/t"), Path::new("/opt/hilewm"), &args, Path::new("/home/u"), &o).unwrap();
        assert!(s.contains("#SBATCH --no-requeue") && !s.contains("scontrol requeue"), "{s}");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote("a\nb'c"), r"$'a\nb\'c'");
        assert_eq!(sbatch_value("x", "run 5/a\"b").unwrap(), r#""run 5/a\"b""#);
        assert_eq!(flops_text(0.0), "0 FLOP");
        assert_eq!(flops_text(1.234e15), "1.2 PFLOP");
    }

    #[test]
    fn job_options_sbatch_would_misread_are_refused() {
        let ok = JobOptions { job_name: "hilewm-t".into(), time: Some("2-00:00:00".into()), warn_seconds: 300, ..Default::default() };
        ok.validate().unwrap();
        let cases: Vec<(JobOptions, &str)> = vec![
            (JobOptions { job_name: "x\nid".into(), ..ok.clone() }, "--job-name"),
            (JobOptions { job_name: "a b".into(), ..ok.clone() }, "--job-name"),
            (JobOptions { cpus: Some(0), ..ok.clone() }, "--cpus 0"),
            (JobOptions { gpus: Some(0), ..ok.clone() }, "--gpus 0"),
            (JobOptions { mem: Some(String::new()), ..ok.clone() }, "--mem"),
            (JobOptions { mem: Some("16GB".into()), ..ok.clone() }, "--mem"),
            (JobOptions { partition: Some(String::new()), ..ok.clone() }, "--partition"),
            (JobOptions { partition: Some("gpu;id".into()), ..ok.clone() }, "--partition"),
            (JobOptions { time: Some("banana".into()), ..ok.clone() }, "not a Slurm time limit"),
            (JobOptions { time: Some("1:2:3:4".into()), ..ok.clone() }, "not a Slurm time limit"),
            (JobOptions { warn_seconds: 99_999_999, ..ok.clone() }, "at most 65535"),
            (JobOptions { time: Some("5".into()), warn_seconds: 300, ..ok.clone() }, "not before the --time limit"),
            (JobOptions { extra: vec!["--account=a\ntouch X".into()], ..ok.clone() }, "--sbatch"),
            (JobOptions { extra: vec!["touch X".into()], ..ok.clone() }, "--sbatch"),
        ];
        for (o, want) in cases {
            let e = o.validate().unwrap_err().to_string();
            assert!(e.contains(want), "{o:?}: {e}");
        }
        for (t, secs) in [("90", 5400), ("1:30", 90), ("4:00:00", 14400), ("2-3", 183600), ("1-0:01", 86460), ("1-00:00:01", 86401)] {
            assert_eq!(slurm_seconds(t).unwrap(), Some(secs), "{t}");
        }
        assert_eq!(slurm_seconds("UNLIMITED").unwrap(), None);
    }

    #[test]
    fn hostile_paths_and_arguments_stay_quoted_on_their_lines() {
        let g = grid();
        let p = balance(&g, &[1.0; 9], 2).unwrap();
        let o = JobOptions { job_name: "j".into(), ..Default::default() };
        let args: Vec<String> = ["a\ntouch INJECTED #", "$(touch X)", "`id`", "it's"].iter().map(|s| s.to_string()).collect();
        let s = sbatch_script(&p, Path::new("/runs/run 5 \"%x\""), Path::new("/opt/my hilewm"), &args, Path::new("/home/u v"), &o).unwrap();
        assert!(s.contains(r#"#SBATCH --output="/runs/run 5 \"%%x\"/logs/shard-%a.log""#), "{s}");
        assert!(s.contains(r#"#SBATCH --chdir="/home/u v""#), "{s}");
        assert!(s.contains(r"'/opt/my hilewm' sweep $'a\ntouch INJECTED #' '$(touch X)' '`id`' 'it'\''s'"), "{s}");
        assert!(!s.lines().any(|l| l.starts_with("touch")), "{s}");
        let e = sbatch_script(&p, Path::new("/runs/a\nb"), Path::new("/opt/h"), &[], Path::new("/w"), &o).unwrap_err().to_string();
        assert!(e.contains("control character"), "{e}");
    }
}
