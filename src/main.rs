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

fn run() -> anyhow::Result<()> {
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

/// An error as the user reads it: the message, then each cause that says something the text
/// before it does not (a context that quotes its cause would otherwise say it twice), then the
/// backtrace when RUST_BACKTRACE asked for one.
fn error_text(e: &anyhow::Error) -> String {
    let mut out = format!("Error: {e}");
    let mut said = e.to_string();
    let mut causes = Vec::new();
    for c in e.chain().skip(1).map(|c| c.to_string()) {
        if !said.contains(&c) {
            said.push_str(&c);
            causes.push(c);
        }
    }
    if !causes.is_empty() {
        out.push_str("\n\nCaused by:");
        for c in causes {
            out.push_str(&format!("\n    {c}"));
        }
    }
    let bt = e.backtrace();
    if bt.status() == std::backtrace::BacktraceStatus::Captured {
        out.push_str(&format!("\n\nStack backtrace:\n{bt}"));
    }
    out
}

/// Whether a panic is `print!`'s on a closed stdout (`hilewm ... | head`).
fn is_closed_pipe(payload: &(dyn std::any::Any + Send)) -> bool {
    let text = payload.downcast_ref::<String>().map(String::as_str).or_else(|| payload.downcast_ref::<&str>().copied()).unwrap_or("");
    text.starts_with("failed printing to std") && text.contains("Broken pipe")
}

/// Exit code for output cut off by its reader: what a process killed by SIGPIPE reports.
const CLOSED_PIPE_EXIT: u8 = 128 + 13;

/// A reader that stops early (`| head -1`) closes the pipe, and `println!` panics. That panic
/// is silenced and unwinds to here (so temporaries and markers are removed on the way), and
/// the run ends quietly with 141, like any program its reader stopped; other panics stay as
/// they are.
fn main() -> std::process::ExitCode {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !is_closed_pipe(info.payload()) {
            default(info)
        }
    }));
    match std::panic::catch_unwind(run) {
        Ok(Ok(())) => std::process::ExitCode::SUCCESS,
        Ok(Err(e)) => {
            eprintln!("{}", error_text(&e));
            std::process::ExitCode::FAILURE
        }
        Err(p) if is_closed_pipe(&*p) => std::process::ExitCode::from(CLOSED_PIPE_EXIT),
        Err(p) => std::panic::resume_unwind(p),
    }
}
