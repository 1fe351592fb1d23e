//! `hilewm slurm` (a sweep as an sbatch job array, shards balanced by FLOPs) and
//! `hilewm sweep-status` (where such a run stands, from its directory alone).
use super::data::shipped_models;
use super::engine::BackendKind;
use super::sweep::{grid_options, SweepArgs, SweepCmd};
use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use hilewm::eval::cost::cell_flops;
use hilewm::eval::slurm::{self, JobOptions, ShardPlan, PLAN_FILE, SCRIPT_FILE};
use hilewm::eval::sweep;
use hilewm::eval::Variant;
use hilewm::model::config::ModelConfig;
use hilewm::weights::TensorFile;
use hilewm::model::load::config_of;
use std::path::{Path, PathBuf};

#[derive(Subcommand)]
pub enum SlurmCmd {
    /// Write an sbatch job array that runs a sweep's grid in N shards (one array task each,
    /// balanced by estimated model FLOPs), into --out DIR; --submit submits it. Arguments
    /// after `--` go to every task's `hilewm sweep` (model, data, grid options, engine).
    Slurm {
        /// Built-in grid name or a TOML grid file (as for `hilewm sweep`).
        grid: String,
        /// Run directory: plan.json, sweep.sbatch, shard-{i}.jsonl results, logs/.
        #[arg(long)]
        out: PathBuf,
        /// Array tasks (shards).
        #[arg(long)]
        shards: usize,
        #[arg(long)]
        partition: Option<String>,
        /// Time limit per task, in Slurm's format (e.g. 4:00:00); the task is told to stop
        /// --warn-seconds before it.
        #[arg(long)]
        time: Option<String>,
        /// CPUs per task (also the sweep's --threads unless given after --).
        #[arg(long)]
        cpus: Option<usize>,
        /// GPUs per task (--gres=gpu:G).
        #[arg(long)]
        gpus: Option<usize>,
        /// Memory per task in Slurm's format (e.g. 16G).
        #[arg(long)]
        mem: Option<String>,
        /// The tasks' --backend.
        #[arg(long, value_enum)]
        backend: Option<BackendKind>,
        /// Requeue a task on preemption or node failure, and before its time limit (with
        /// --time); the requeued task resumes from its results file.
        #[arg(long)]
        requeue: bool,
        /// Seconds before the time limit at which a task stops (abandoning its cell in flight).
        #[arg(long, default_value_t = 300)]
        warn_seconds: u64,
        /// Extra #SBATCH options, verbatim (repeatable), e.g. --sbatch=--account=abc.
        #[arg(long = "sbatch", allow_hyphen_values = true)]
        sbatch_options: Vec<String>,
        #[arg(long)]
        job_name: Option<String>,
        /// The hilewm binary the tasks run (default: this one).
        #[arg(long)]
        hilewm: Option<PathBuf>,
        /// Submit the script with sbatch and print the job id.
        #[arg(long)]
        submit: bool,
        /// `hilewm sweep` arguments for every task (after `--`).
        #[arg(last = true)]
        sweep_args: Vec<String>,
    },
    /// Cells done / in flight / left per shard of a `hilewm slurm` run directory, from its
    /// files alone (plan.json, the shards' results files and in-flight markers).
    SweepStatus { dir: PathBuf },
}

/// Parses the `--` part as `hilewm sweep GRID ARGS` would.
#[derive(Parser)]
#[command(no_binary_name = true)]
struct SweepLine {
    #[command(subcommand)]
    cmd: SweepCmd,
}

/// The model config of a file, for the FLOP estimate.
fn model_config(path: &Path) -> Result<ModelConfig> {
    let f = TensorFile::read(path)?;
    Ok(config_of(&f, path)?)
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
    bail!(
        "{} holds the plan of another run (grid '{}', hash {}, {} shards; this one is grid '{}', hash {}, {} shards, or a model with other FLOPs): use a new --out directory",
        plan_path.display(),
        old.grid,
        old.grid_hash,
        old.shards.len(),
        plan.grid,
        plan.grid_hash,
        plan.shards.len()
    )
}

pub fn run(cmd: SlurmCmd) -> Result<()> {
    match cmd {
        SlurmCmd::SweepStatus { dir } => {
            let (plan, states) = slurm::status(&dir)?;
            let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
            print!("{}", slurm::status_table(&plan, &states, now));
            Ok(())
        }
        SlurmCmd::Slurm { grid, out, shards, partition, time, cpus, gpus, mem, backend, requeue, warn_seconds, sbatch_options, job_name, hilewm, submit, mut sweep_args } => {
            let line: Vec<String> = ["sweep".to_string(), grid.clone()].into_iter().chain(sweep_args.iter().cloned()).collect();
            let parsed = SweepLine::try_parse_from(&line).map_err(|e| anyhow::anyhow!("the sweep arguments after `--`: {}", e.render()))?;
            let SweepCmd::Sweep(SweepArgs { weights, flat_weights, out: o, shard, plan, episodes, seeds, sets, engine, dry_run, list, .. }) = parsed.cmd else {
                unreachable!("parsed as the sweep subcommand")
            };
            if o.is_some() || shard.is_some() || plan.is_some() || dry_run || list {
                bail!("after `--` give no --out, --shard, --plan, --dry-run or --list: each task's are set by the script");
            }
            let given = |flag: &str| sweep_args.iter().any(|a| a == flag || a.starts_with(&format!("{flag}=")));
            let (has_backend, has_threads) = (given("--backend"), given("--threads"));
            if let Some(b) = backend {
                if has_backend {
                    bail!("--backend is given twice (before and after `--`)");
                }
                sweep_args.extend(["--backend".to_string(), b.to_possible_value().expect("no hidden variants").get_name().to_string()]);
            }
            if let (Some(c), false) = (cpus, has_threads) {
                sweep_args.extend(["--threads".to_string(), c.to_string()]);
            }
            let g = sweep::load(&grid, &grid_options(episodes, seeds, &sets, engine.precision)?)?;
            // The FLOP estimate needs each cell's model config (flat cells: the flat model).
            let (weights, flat_weights) = shipped_models(weights, flat_weights);
            let main = weights.as_deref().map(model_config).transpose()?;
            let flat = flat_weights.as_deref().map(model_config).transpose()?;
            let mut flops = Vec::with_capacity(g.cells.len());
            for c in &g.cells {
                let m = if c.config.variant == Variant::Flat { flat.as_ref().or(main.as_ref()) } else { main.as_ref() };
                let m = m.context("the FLOP balance reads the model config: give --weights (and --flat-weights) after `--`")?;
                flops.push(cell_flops(&c.config, m).with_context(|| format!("cell {} (preset {})", c.key, c.preset))?);
            }
            let plan = slurm::balance(&g, &flops, shards)?;
            // Everything that can fail is checked and the script composed before a file is
            // written: a refused run leaves nothing that a corrected rerun would trip over.
            let exe = match hilewm {
                Some(p) => p.canonicalize().with_context(|| format!("--hilewm {}", p.display()))?,
                None => std::env::current_exe().context("locating this hilewm binary")?,
            };
            let workdir = std::env::current_dir().context("the working directory")?;
            let name: String = g.name.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect();
            let job = JobOptions {
                job_name: job_name.unwrap_or_else(|| format!("hilewm-{name}")),
                partition,
                time,
                cpus,
                gpus,
                mem,
                requeue,
                warn_seconds,
                extra: sbatch_options,
            };
            job.validate()?;
            std::fs::create_dir_all(out.join("logs")).with_context(|| format!("creating {}", out.join("logs").display()))?;
            let dir = out.canonicalize().with_context(|| format!("resolving {}", out.display()))?;
            // The tasks get the grid first (a grid file by its absolute path), then the rest.
            let grid_arg = if Path::new(&grid).is_file() { Path::new(&grid).canonicalize().with_context(|| format!("resolving {grid}"))?.display().to_string() } else { grid.clone() };
            let task_args: Vec<String> = std::iter::once(grid_arg).chain(sweep_args).collect();
            let script = slurm::sbatch_script(&plan, &dir, &exe, &task_args, &workdir, &job)?;
            let plan_path = dir.join(PLAN_FILE);
            check_replaceable(&plan_path, &plan)?;
            let fresh = !plan_path.exists();
            plan.write(&plan_path)?;
            let script_path = dir.join(SCRIPT_FILE);
            hilewm::outfile::write_atomic(&script_path, script.as_bytes())?;
            let total: f64 = plan.shards.iter().map(|s| s.flops).sum();
            let most = plan.shards.iter().map(|s| s.flops).fold(0.0, f64::max);
            let rr = (0..shards).map(|i| g.shard(i, shards).map(|cs| cs.iter().map(|c| flops[g.cells.iter().position(|x| x.key == c.key).expect("own cell")]).sum::<f64>())).collect::<hilewm::Result<Vec<f64>>>()?;
            println!("grid {} (hash {}): {} cells, {} estimated, in {shards} shard{}:", g.name, g.hash(), g.cells.len(), slurm::flops_text(total), if shards == 1 { "" } else { "s" });
            for (i, s) in plan.shards.iter().enumerate() {
                println!("  shard {i}: {} cells, {} -> {}", s.cells.len(), slurm::flops_text(s.flops), dir.join(&s.results).display());
            }
            let mean = total / shards as f64;
            println!(
                "longest shard {:.2}x the mean (round robin's would be {:.2}x)",
                if mean > 0.0 { most / mean } else { 1.0 },
                if mean > 0.0 { rr.iter().cloned().fold(0.0, f64::max) / mean } else { 1.0 }
            );
            println!("wrote {} and {}", plan_path.display(), script_path.display());
            if submit {
                let o = std::process::Command::new("sbatch").arg("--parsable").arg(&script_path).output();
                let failed = match &o {
                    Err(e) => Some(format!("running sbatch (is this a Slurm submit host?): {e}")),
                    Ok(o) if !o.status.success() => Some(format!("sbatch failed ({}): {}", o.status, String::from_utf8_lossy(&o.stderr).trim())),
                    Ok(_) => None,
                };
                if let Some(why) = failed {
                    // Nothing was submitted: a plan this run wrote would only block a corrected rerun.
                    if fresh {
                        let _ = std::fs::remove_file(&plan_path);
                        let _ = std::fs::remove_file(&script_path);
                    }
                    bail!("{why}");
                }
                let o = o.expect("checked above");
                let id = String::from_utf8_lossy(&o.stdout).trim().split(';').next().unwrap_or_default().to_string();
                println!("submitted job {id} (array 0-{}); `hilewm sweep-status {}` shows progress", shards - 1, dir.display());
            } else {
                println!("submit with: sbatch {}", script_path.display());
            }
            Ok(())
        }
    }
}
