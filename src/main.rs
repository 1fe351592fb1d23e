//! The `hilewm` command line: argument parsing and printing only.
mod cli;

use clap::Parser;

#[derive(Parser)]
#[command(name = "hilewm", version, about = "LeWM / Hi-LeWM planning, PushT environment and datasets")]
struct Cli {
    #[command(subcommand)]
    cmd: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    #[command(flatten)]
    Env(cli::env::EnvCmd),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Command::Env(c) => cli::env::run(c),
    }
}
