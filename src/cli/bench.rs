//! `hilewm bench`: throughput figures of a backend, printed and written as JSON.
use super::engine::EngineArgs;
use anyhow::Result;
use clap::Args;
use hilewm::eval::bench::BenchOptions;
use hilewm::eval::jobs::bench::BenchRequest;
use hilewm::eval::jobs::{self, Event};
use hilewm::model::predictor::Savings;
use std::path::PathBuf;

#[derive(Args)]
pub struct BenchArgs {
    #[command(flatten)]
    engine: EngineArgs,
    /// Random model of this preset (ignored with --weights).
    #[arg(long, default_value = "lewm-pusht")]
    preset: String,
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Env counts of the flat solves.
    #[arg(long, value_delimiter = ',', default_value = "1,50")]
    envs: Vec<usize>,
    #[arg(long, default_value_t = 300)]
    samples: usize,
    #[arg(long, default_value_t = 30)]
    iterations: usize,
    #[arg(long, default_value_t = 5)]
    horizon: usize,
    #[arg(long, default_value_t = 32)]
    images: usize,
    /// Switch off the exact savings of docs/models.md 1.5 (for comparison).
    #[arg(long)]
    no_savings: bool,
    /// Only the flat (and high-level) solves: no GEMM ceiling, encoder or predictor figures
    /// (timing runs, e.g. train/bench_side_by_side.sh).
    #[arg(long)]
    solves_only: bool,
    /// Candidates per CPU work block (memory vs GEMM size).
    #[arg(long, default_value_t = 384)]
    cpu_block: usize,
    /// The GPU's fp32 peak in TFLOP/s, for the fraction-of-peak figure (default: a table of
    /// known adapters).
    #[arg(long)]
    peak_tflops: Option<f64>,
    /// Env counts of high-level solves (Hi-LeWM weights or presets only; none by default).
    #[arg(long, value_delimiter = ',')]
    high_envs: Vec<usize>,
    #[arg(long, default_value_t = 1500)]
    high_samples: usize,
    #[arg(long, default_value_t = 40)]
    high_iterations: usize,
    #[arg(long, default_value_t = 2)]
    high_horizon: usize,
    /// Also write the figures here as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: BenchArgs) -> Result<()> {
    let options = BenchOptions {
        images: a.images,
        samples: a.samples,
        iterations: a.iterations,
        topk: 30,
        horizon: a.horizon,
        envs: a.envs,
        savings: if a.no_savings { Savings::NONE } else { Savings::ALL },
        solves_only: a.solves_only,
        high_envs: a.high_envs,
        high_samples: a.high_samples,
        high_iterations: a.high_iterations,
        high_horizon: a.high_horizon,
    };
    let req = BenchRequest { engine: a.engine.engine(), preset: a.preset, weights: a.weights, options, cpu_block: a.cpu_block, peak_tflops: a.peak_tflops, out: a.out };
    let outcome = jobs::bench::run(&req, &mut |ev| match ev {
        Event::Opened { backend, device, precision } => println!("backend: {backend} ({device}), precision {precision}"),
        Event::Figure(f) => println!("{}", f.line()),
        Event::Note(n) => eprintln!("{n}"),
        _ => {}
    })?;
    print!("{}", outcome.closing_text(req.out.as_deref()));
    Ok(())
}
