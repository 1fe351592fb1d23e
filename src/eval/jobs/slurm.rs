//! `hilewm slurm` as a library call: a sweep's grid split into shards balanced by estimated
//! model FLOPs, written as plan.json and an sbatch job-array script, optionally submitted.
use super::inputs::shipped_models;
use crate::eval::cell::Variant;
use crate::eval::cost::cell_flops;
use crate::eval::slurm::{self, JobOptions, ShardPlan, PLAN_FILE, SCRIPT_FILE};
use crate::eval::sweep::{self, GridOptions};
use crate::model::config::ModelConfig;
use crate::model::load::config_of;
use crate::weights::TensorFile;
use crate::{Error, Result, Within};
use std::path::{Path, PathBuf};

/// One job array to write.
#[derive(Clone, Debug)]
pub struct SlurmRequest {
    /// Built-in grid name or a TOML grid file (as for a sweep).
    pub grid: String,
    pub options: GridOptions,
    /// The models the FLOP estimate reads (None both: the shipped ones).
    pub weights: Option<PathBuf>,
    pub flat_weights: Option<PathBuf>,
    /// Run directory: plan.json, sweep.sbatch, the shards' results files, logs/.
    pub out: PathBuf,
    pub shards: usize,
    /// The job's options; an empty `job_name` becomes `hilewm-GRID`.
    pub job: JobOptions,
    /// The binary the tasks run (None: this process's).
    pub hilewm: Option<PathBuf>,
    /// Every task's `hilewm sweep` arguments after the grid.
    pub task_args: Vec<String>,
    /// Submit the script with sbatch.
    pub submit: bool,
}

/// What was written (and submitted).
#[derive(Clone, Debug)]
pub struct SlurmOutcome {
    pub plan: ShardPlan,
    /// The grid's cell count and hash.
    pub cells: usize,
    pub grid_hash: String,
    pub dir: PathBuf,
    pub plan_path: PathBuf,
    pub script_path: PathBuf,
    /// The longest shard's FLOPs over the mean: the balanced plan's, and round robin's.
    pub imbalance: f64,
    pub round_robin_imbalance: f64,
    /// The job id sbatch gave, when submitted.
    pub job_id: Option<String>,
}

/// Every task's `hilewm sweep` arguments: `given` (after the grid) with the tasks' backend
/// (`--backend` of the job, refused when `given` has one too) and, unless `given` sets
/// `--threads`, the job's CPUs per task as the sweep's threads.
pub fn task_args(mut given: Vec<String>, backend: Option<&str>, cpus: Option<usize>) -> Result<Vec<String>> {
    let has = |args: &[String], flag: &str| args.iter().any(|a| a == flag || a.starts_with(&format!("{flag}=")));
    let has_threads = has(&given, "--threads");
    if let Some(b) = backend {
        if has(&given, "--backend") {
            return Err(Error::input("--backend is given twice (before and after `--`)"));
        }
        given.extend(["--backend".to_string(), b.to_string()]);
    }
    if let (Some(c), false) = (cpus, has_threads) {
        given.extend(["--threads".to_string(), c.to_string()]);
    }
    Ok(given)
}

impl SlurmOutcome {
    /// What was written, for people: the shards' cells and FLOPs, the balance, the files, and
    /// the job id or how to submit.
    pub fn summary(&self) -> String {
        let (plan, dir, shards) = (&self.plan, &self.dir, self.plan.shards.len());
        let total: f64 = plan.shards.iter().map(|s| s.flops).sum();
        let mut t = format!("grid {} (hash {}): {} cells, {} estimated, in {shards} shard{}:\n", plan.grid, self.grid_hash, self.cells, slurm::flops_text(total), if shards == 1 { "" } else { "s" });
        for (i, s) in plan.shards.iter().enumerate() {
            t += &format!("  shard {i}: {} cells, {} -> {}\n", s.cells.len(), slurm::flops_text(s.flops), dir.join(&s.results).display());
        }
        t += &format!("longest shard {:.2}x the mean (round robin's would be {:.2}x)\n", self.imbalance, self.round_robin_imbalance);
        t += &format!("wrote {} and {}\n", self.plan_path.display(), self.script_path.display());
        t + &match &self.job_id {
            Some(id) => format!("submitted job {id} (array 0-{}); `hilewm sweep-status {}` shows progress\n", shards.saturating_sub(1), dir.display()),
            None => format!("submit with: sbatch {}\n", self.script_path.display()),
        }
    }
}

/// The model config of a file, for the FLOP estimate.
fn model_config(path: &Path) -> Result<ModelConfig> {
    config_of(&TensorFile::read(path)?, path)
}

/// An existing plan in the run directory may be replaced only by the same plan: tasks of it
/// may be queued or running, and read it when they start.
fn check_replaceable(plan_path: &Path, plan: &ShardPlan) -> Result<()> {
    if !plan_path.exists() {
        return Ok(());
    }
    let old = ShardPlan::read(plan_path)?;
    let keys = |p: &ShardPlan| p.shards.iter().map(|s| s.cells.iter().map(|c| c.key.clone()).collect::<Vec<_>>()).collect::<Vec<_>>();
    if keys(&old) == keys(plan) {
        return Ok(());
    }
    Err(Error::input(format!(
        "{} holds the plan of another run (grid '{}', hash {}, {} shards; this one is grid '{}', hash {}, {} shards, or a model with other FLOPs): use a new --out directory",
        plan_path.display(),
        old.grid,
        old.grid_hash,
        old.shards.len(),
        plan.grid,
        plan.grid_hash,
        plan.shards.len()
    )))
}

/// Writes the plan and the script. Everything that can fail is checked and the script
/// composed before a file is written: a refused run leaves nothing that a corrected rerun
/// would trip over.
pub fn run(req: &SlurmRequest) -> Result<SlurmOutcome> {
    let g = sweep::load(&req.grid, &req.options)?;
    // The FLOP estimate needs each cell's model config (flat cells: the flat model).
    let (weights, flat_weights) = shipped_models(req.weights.clone(), req.flat_weights.clone());
    let main = weights.as_deref().map(model_config).transpose()?;
    let flat = flat_weights.as_deref().map(model_config).transpose()?;
    let mut flops = Vec::with_capacity(g.cells.len());
    for c in &g.cells {
        let m = if c.config.variant == Variant::Flat { flat.as_ref().or(main.as_ref()) } else { main.as_ref() };
        let m = m.ok_or_else(|| Error::input("the FLOP balance reads the model config: give --weights (and --flat-weights) after `--`"))?;
        flops.push(cell_flops(&c.config, m).within(format!("cell {} (preset {})", c.key, c.preset))?);
    }
    let plan = slurm::balance(&g, &flops, req.shards)?;
    let exe = match &req.hilewm {
        Some(p) => p.canonicalize().map_err(|e| Error::io(p, e)).within(format!("--hilewm {}", p.display()))?,
        None => std::env::current_exe().map_err(|e| Error::io("this hilewm binary", e))?,
    };
    let workdir = std::env::current_dir().map_err(|e| Error::io("the working directory", e))?;
    let name: String = g.name.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect();
    let job = JobOptions { job_name: if req.job.job_name.is_empty() { format!("hilewm-{name}") } else { req.job.job_name.clone() }, ..req.job.clone() };
    job.validate()?;
    let logs = req.out.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| Error::io(&logs, e))?;
    let dir = req.out.canonicalize().map_err(|e| Error::io(&req.out, e))?;
    // The tasks get the grid first (a grid file by its absolute path), then the rest.
    let grid_path = Path::new(&req.grid);
    let grid_arg = if grid_path.is_file() { grid_path.canonicalize().map_err(|e| Error::io(grid_path, e))?.display().to_string() } else { req.grid.clone() };
    let task_args: Vec<String> = std::iter::once(grid_arg).chain(req.task_args.iter().cloned()).collect();
    let script = slurm::sbatch_script(&plan, &dir, &exe, &task_args, &workdir, &job)?;
    let plan_path = dir.join(PLAN_FILE);
    check_replaceable(&plan_path, &plan)?;
    let fresh = !plan_path.exists();
    plan.write(&plan_path)?;
    let script_path = dir.join(SCRIPT_FILE);
    crate::outfile::write_atomic(&script_path, script.as_bytes())?;
    let mean = plan.shards.iter().map(|s| s.flops).sum::<f64>() / req.shards as f64;
    let most = plan.shards.iter().map(|s| s.flops).fold(0.0, f64::max);
    let flops_of = |key: &str| flops[g.cells.iter().position(|x| x.key == key).expect("own cell")];
    let rr = (0..req.shards).map(|i| g.shard(i, req.shards).map(|cs| cs.iter().map(|c| flops_of(&c.key)).sum::<f64>())).collect::<Result<Vec<f64>>>()?;
    let ratio = |x: f64| if mean > 0.0 { x / mean } else { 1.0 };
    let job_id = if req.submit { Some(submit(&script_path, &plan_path, fresh)?) } else { None };
    Ok(SlurmOutcome {
        cells: g.cells.len(),
        grid_hash: g.hash(),
        imbalance: ratio(most),
        round_robin_imbalance: ratio(rr.iter().cloned().fold(0.0, f64::max)),
        plan,
        dir,
        plan_path,
        script_path,
        job_id,
    })
}

/// Submits the script; on failure nothing was submitted, so a plan this run wrote (`fresh`)
/// is removed: it would only block a corrected rerun.
fn submit(script_path: &Path, plan_path: &Path, fresh: bool) -> Result<String> {
    let failed = |why: String| {
        if fresh {
            let _ = std::fs::remove_file(plan_path);
            let _ = std::fs::remove_file(script_path);
        }
        Err(Error::input(why))
    };
    match std::process::Command::new("sbatch").arg("--parsable").arg(script_path).output() {
        Err(e) => failed(format!("running sbatch (is this a Slurm submit host?): {e}")),
        Ok(o) if !o.status.success() => failed(format!("sbatch failed ({}): {}", o.status, String::from_utf8_lossy(&o.stderr).trim())),
        Ok(o) => Ok(String::from_utf8_lossy(&o.stdout).trim().split(';').next().unwrap_or_default().to_string()),
    }
}
