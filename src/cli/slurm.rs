//! `hilewm slurm` (a sweep as an sbatch job array, shards balanced by FLOPs) and
//! `hilewm sweep-status` (where such a run stands, from its directory alone).
use super::engine::BackendKind;
use super::sweep::SweepCmd;
use anyhow::{bail, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use hilewm::eval::jobs::slurm::{task_args, SlurmRequest};
use hilewm::eval::jobs::{self};
use hilewm::eval::slurm::{self, JobOptions};
use std::path::PathBuf;

// Parsed once per run: the size of the larger variant costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
pub enum SlurmCmd {
    /// Write an sbatch job array that runs a sweep's grid in N shards (one array task each,
    /// balanced by estimated model FLOPs), into --out DIR; --submit submits it. Arguments
    /// after `--` go to every task's `hilewm sweep` (model, data, grid options, engine).
    Slurm(SlurmArgs),
    /// Cells done / in flight / left per shard of a `hilewm slurm` run directory, from its
    /// files alone (plan.json, the shards' results files and in-flight markers).
    SweepStatus(SweepStatusArgs),
}

#[derive(Args)]
pub struct SlurmArgs {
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
}

#[derive(Args)]
pub struct SweepStatusArgs {
    dir: PathBuf,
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
        SlurmCmd::SweepStatus(a) => {
            print!("{}", slurm::status_text(&a.dir)?);
            Ok(())
        }
        SlurmCmd::Slurm(a) => {
            let req = request(a)?;
            print!("{}", jobs::slurm::run(&req)?.summary());
            Ok(())
        }
    }
}

/// The library request: the `--` part parsed as a sweep's (for the grid options the FLOP
/// estimate needs), and checked for the flags each task's script sets itself.
fn request(a: SlurmArgs) -> Result<SlurmRequest> {
    let line: Vec<String> = ["sweep".to_string(), a.grid.clone()].into_iter().chain(a.sweep_args.iter().cloned()).collect();
    let parsed = SweepLine::try_parse_from(&line).map_err(|e| anyhow::anyhow!("the sweep arguments after `--`: {}", e.render()))?;
    let SweepCmd::Sweep(sweep) = parsed.cmd else { unreachable!("parsed as the sweep subcommand") };
    if sweep.run.out.is_some() || sweep.shard.is_some() || sweep.plan.is_some() || sweep.dry_run || sweep.list {
        bail!("after `--` give no --out, --shard, --plan, --dry-run or --list: each task's are set by the script");
    }
    let backend = a.backend.map(|b| b.to_possible_value().expect("no hidden variants").get_name().to_string());
    let task_args = task_args(a.sweep_args, backend.as_deref(), a.cpus)?;
    let job = JobOptions { job_name: a.job_name.unwrap_or_default(), partition: a.partition, time: a.time, cpus: a.cpus, gpus: a.gpus, mem: a.mem, requeue: a.requeue, warn_seconds: a.warn_seconds, extra: a.sbatch_options };
    let s = sweep.request()?;
    Ok(SlurmRequest { grid: a.grid, options: s.options, weights: s.weights, flat_weights: s.flat_weights, out: a.out, shards: a.shards, job, hilewm: a.hilewm, task_args, submit: a.submit })
}
