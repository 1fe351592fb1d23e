//! The `hilewm` command line: argument parsing and printing only.
use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(name = "hilewm", version, about = "Batched CEM planning with LeWM / Hi-LeWM world models; PushT environment and datasets")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    #[command(flatten)]
    Engine(cli::engine::EngineCmd),
    #[command(flatten)]
    Env(cli::env::EnvCmd),
    #[command(flatten)]
    Eval(cli::eval::EvalCmd),
    #[cfg(feature = "gpu")]
    #[command(flatten)]
    Gpu(cli::gpu::GpuCmd),
    #[command(flatten)]
    Sweep(cli::sweep::SweepCmd),
    #[command(flatten)]
    Slurm(cli::slurm::SlurmCmd),
    /// Throughput figures of a backend (printed, and JSON with --out).
    Bench(cli::bench::BenchArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Engine(c) => cli::engine::run(c),
        Cmd::Env(c) => cli::env::run(c),
        Cmd::Eval(c) => cli::eval::run(c),
        #[cfg(feature = "gpu")]
        Cmd::Gpu(c) => cli::gpu::run(c),
        Cmd::Sweep(c) => cli::sweep::run(c),
        Cmd::Slurm(c) => cli::slurm::run(c),
        Cmd::Bench(a) => cli::bench::run(a),
    }
}
