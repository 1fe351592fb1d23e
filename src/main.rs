//! The `hilewm` command line: argument parsing and printing only.
use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(name = "hilewm", version, about = "Batched CEM planning with LeWM / Hi-LeWM world models")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    #[command(flatten)]
    Engine(cli::engine::EngineCmd),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Engine(c) => cli::engine::run(c),
    }
}
