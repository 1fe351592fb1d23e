//! `hilewm slurm` (a sweep as an sbatch job array, shards balanced by FLOPs) and
//! `hilewm sweep-status` (where such a run stands, from its directory alone).
use super::engine::BackendKind;
use super::sweep::{SweepArgs, SweepCmd};
use hilewm::eval::jobs::sweep::grid_options;
use anyhow::{bail, Result};
use clap::{Parser, Subcommand, ValueEnum};
use hilewm::eval::jobs::{self, slurm::SlurmRequest};
use hilewm::eval::slurm::{self, JobOptions};
use std::path::PathBuf;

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
            let job = JobOptions { job_name: job_name.unwrap_or_default(), partition, time, cpus, gpus, mem, requeue, warn_seconds, extra: sbatch_options };
            let options = grid_options(episodes, seeds, &sets, engine.precision)?;
            let req = SlurmRequest { grid, options, weights, flat_weights, out, shards, job, hilewm, task_args: sweep_args, submit };
            let o = jobs::slurm::run(&req)?;
            let (plan, dir) = (&o.plan, &o.dir);
            let total: f64 = plan.shards.iter().map(|s| s.flops).sum();
            println!("grid {} (hash {}): {} cells, {} estimated, in {shards} shard{}:", plan.grid, o.grid_hash, o.cells, slurm::flops_text(total), if shards == 1 { "" } else { "s" });
            for (i, s) in plan.shards.iter().enumerate() {
                println!("  shard {i}: {} cells, {} -> {}", s.cells.len(), slurm::flops_text(s.flops), dir.join(&s.results).display());
            }
            println!("longest shard {:.2}x the mean (round robin's would be {:.2}x)", o.imbalance, o.round_robin_imbalance);
            println!("wrote {} and {}", o.plan_path.display(), o.script_path.display());
            match &o.job_id {
                Some(id) => println!("submitted job {id} (array 0-{}); `hilewm sweep-status {}` shows progress", shards - 1, dir.display()),
                None => println!("submit with: sbatch {}", o.script_path.display()),
            }
            Ok(())
        }
    }
}
