//! `hilewm eval`: one cell (variant + preset + overrides) over one or more seeds.
use anyhow::{Context, Result};
use clap::Subcommand;
use super::engine::EngineArgs;
use super::data::{weights_for, DataArgs};
use hilewm::eval::presets;
use hilewm::eval::run::{check_cell, run_cell, run_cell_on_simulator};
use hilewm::eval::{mean_std, CellConfig, Variant};
use hilewm::weights::LoadedWeights;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::Write;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum EvalCmd {
    /// Evaluate one planner configuration on PushT (E episodes batched through one backend).
    Eval {
        /// Model file (LeWM for flat; Hi-LeWM for hierarchical variants). Default: the
        /// shipped one in weights/pusht/.
        #[arg(long, conflicts_with = "simulator")]
        weights: Option<PathBuf>,
        /// Plan with PushT's own simulator as the world model (true states as latents): the
        /// planner's ceiling. The flat variant only; no weights, no backend.
        #[arg(long)]
        simulator: bool,
        #[command(flatten)]
        data: DataArgs,
        /// flat, hilewm, hilewm-c or oracle.
        #[arg(long, required_unless_present = "list_presets")]
        variant: Option<String>,
        /// A paper configuration, e.g. pusht-d50 or pusht-d50-staged (`--list-presets`).
        #[arg(long, default_value = "pusht-d50")]
        preset: String,
        #[arg(long)]
        episodes: Option<usize>,
        /// Comma-separated seeds; several give mean +- sample std.
        #[arg(long, value_delimiter = ',')]
        seeds: Vec<u64>,
        /// Run the high level staged (plan once, follow targets by stage).
        #[arg(long)]
        staged: bool,
        /// TOML file of overrides (any cell config field).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override one field, e.g. --set low.cem.samples=64 (repeatable).
        #[arg(long = "set")]
        sets: Vec<String>,
        #[command(flatten)]
        engine: EngineArgs,
        /// Append one JSON line per cell (config, records, summary) to this file.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the resolved config and exit.
        #[arg(long)]
        dry_run: bool,
        /// Print the names of the paper configurations (`--preset`) and exit.
        #[arg(long)]
        list_presets: bool,
    },
}

pub fn run(cmd: EvalCmd) -> Result<()> {
    let EvalCmd::Eval { weights, simulator, data, variant, preset, episodes, seeds, staged, config, sets, engine, out, dry_run, list_presets } = cmd;
    if list_presets {
        for n in presets::names().into_iter().chain(presets::solver_names()) {
            println!("{n}");
        }
        return Ok(());
    }
    let variant = Variant::parse(&variant.context("--variant is required")?)?;
    let p = presets::find(&preset)?;
    let mut cfg = p.cell(variant)?;
    if let Some(path) = &config {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let t: toml::Table = toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        cfg = cfg.with_overrides(&t)?;
    }
    cfg = cfg.with_overrides(&CellConfig::parse_sets(&sets)?)?;
    if let Some(n) = episodes {
        cfg.episodes = n;
    }
    if staged {
        cfg.staged = true;
    }
    cfg.validate()?;
    let seeds = if seeds.is_empty() { vec![cfg.seed] } else { seeds };
    if dry_run {
        println!("{}", toml::to_string(&cfg)?);
        return Ok(());
    }
    let ds = data.load()?;
    let mut be = if simulator {
        None
    } else {
        let weights = weights_for(weights, variant)?;
        let w = LoadedWeights::load(&weights)?;
        let be = engine.open(&w)?;
        for &s in &seeds {
            check_cell(&CellConfig { seed: s, ..cfg.clone() }, be.as_ref(), &ds)?;
        }
        Some(be)
    };
    let mut rates = Vec::new();
    for &s in &seeds {
        let c = CellConfig { seed: s, ..cfg.clone() };
        let bar = ProgressBar::new(c.budget() as u64);
        bar.set_style(ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} steps, {msg}, eta {eta}").expect("static template"));
        bar.set_prefix(format!("{} {} seed {s}", variant.name(), preset));
        let n = c.episodes;
        let mut tick = |step: usize, _budget: usize, k: usize| {
            bar.set_position(step as u64);
            bar.set_message(format!("success {k}/{n}"));
        };
        let r = match be.as_mut() {
            Some(be) => run_cell(&c, be.as_mut(), &ds, &mut tick)?,
            None => run_cell_on_simulator(&c, &ds, &mut tick)?,
        };
        bar.finish_and_clear();
        let sm = &r.summary;
        println!(
            "{} {preset} seed {s}: success {:.1}% ({}/{}), mean final pos error {:.1}, {:.3} s/step (overhead {:.2} ms/step), plan {:.1} s of {:.1} s, {} rollout steps per episode",
            variant.name(),
            sm.success_rate,
            sm.successes,
            sm.episodes,
            sm.mean_final_pos_error,
            sm.wall_seconds_per_step,
            sm.overhead_seconds_per_step * 1e3,
            sm.plan_seconds,
            sm.wall_seconds,
            sm.low_rollout_steps + sm.high_rollout_steps
        );
        rates.push(sm.success_rate);
        if let Some(path) = &out {
            let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).with_context(|| format!("opening {}", path.display()))?;
            writeln!(f, "{}", serde_json::to_string(&r)?)?;
        }
    }
    let (m, sd) = mean_std(&rates);
    let paper = p.paper(variant).map(|v| format!(" (paper {v:.1})")).unwrap_or_default();
    println!("{} {preset}: {m:.1} +- {sd:.1} % over {} seed(s){paper}", variant.name(), seeds.len());
    Ok(())
}
