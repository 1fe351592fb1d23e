//! Memory a cell needs, estimated from its config and the backend before anything is
//! allocated, and checked against what the machine has: a budget it cannot hold is an error
//! naming the fields that size it, not an allocation abort or an OOM kill minutes later.
//!
//! The estimate adds, per planner level, the CEM's host buffers (candidates, residuals for
//! empirical CEM, costs), the backend's own buffers for one cost call of that shape
//! ([`WorldModel::call_bytes`]) and, for Hi-LeWM-C, the macro bank; then the observation
//! frames and latents of the episode batch. Every episode of a cell runs in one batch, so
//! `episodes` multiplies everything. Levels run one after another, but the CPU backend keeps
//! its per-thread buffers at their largest size, so the levels are summed.
use super::cell::CellConfig;
use crate::backend::{CandShape, Level, WorldModel};
use crate::model::config::ModelConfig;
use crate::plan::config::{CodeSource, HighConfig, SolverConfig};
use crate::Result;
pub use crate::memory::{available_bytes, check_needs, human, Need};

fn mul(xs: &[usize]) -> u128 {
    xs.iter().fold(1u128, |a, &x| a.saturating_mul(x as u128))
}

/// The low level's memory: CEM candidates and costs, and one backend cost call.
pub fn low_need(cfg: &CellConfig, wm: &dyn WorldModel) -> Need {
    let e = cfg.episodes;
    use crate::plan::config::LowSolver;
    let (n, field) = match cfg.low.solver {
        LowSolver::Cem => (cfg.low.cem.samples, "low.cem.samples"),
        LowSolver::Icem => (cfg.low.icem.clone().unwrap_or_default().samples, "low.icem.samples"),
        LowSolver::Mppi => (cfg.low.mppi.clone().unwrap_or_default().samples, "low.mppi.samples"),
    };
    let (h, a) = (cfg.low.horizon, wm.config().block_dim());
    let cem = 4 * (mul(&[e, n, h, a]) + mul(&[e, n]) + 3 * mul(&[e, h, a]));
    let call = wm.call_bytes(CandShape { envs: e, cands: n, horizon: h, dim: a }, Level::Low).host;
    Need { what: format!("low level ({field} = {n}, low.horizon = {h}, episodes = {e})"), bytes: cem.saturating_add(call) }
}

/// The high level's memory for `envs` planned together: candidates (and residuals for
/// empirical CEM), costs, one backend cost call, and the macro bank with its action chunks.
pub fn high_need(high: &HighConfig, envs: usize, wm: &dyn WorldModel) -> Need {
    let mc: &ModelConfig = wm.config();
    let dl = mc.high.as_ref().map_or(0, |h| h.macro_encoder.latent_dim);
    let h = high.horizon;
    let bank_bytes = |size: usize, chunk_len: usize| {
        let span = mul(&[h, chunk_len, mc.frameskip, mc.action_dim]);
        4 * (mul(&[size, h, dl]).saturating_add((size as u128).saturating_mul(span)))
    };
    let (n, bank, field) = match &high.solver {
        SolverConfig::Gaussian(c) => (c.samples, 0, "high.solver.samples"),
        SolverConfig::Icem(c) => (c.samples, 0, "high.solver.samples"),
        SolverConfig::Mppi(c) => (c.samples, 0, "high.solver.samples"),
        SolverConfig::Empirical(c) => (c.samples, bank_bytes(c.bank_size, c.chunk_len), "high.solver.samples"),
        // Candidates are codebook rows; the bank source also holds its bank, as empirical CEM does.
        SolverConfig::Discrete(c) => match c.source {
            CodeSource::Bank => (c.samples, bank_bytes(c.bank_size, c.chunk_len), "high.solver.samples"),
            CodeSource::Codebook => (c.samples, 0, "high.solver.samples"),
        },
    };
    let copies = if matches!(high.solver, SolverConfig::Empirical(_)) { 2 } else { 1 };
    let cem = 4 * (copies * mul(&[envs, n, h, dl]) + mul(&[envs, n]) + 3 * mul(&[envs, h, dl]));
    let call = wm.call_bytes(CandShape { envs, cands: n, horizon: h, dim: dl }, Level::High).host;
    let bank_note = match &high.solver {
        SolverConfig::Empirical(c) => format!(", high.solver.bank_size = {}, high.solver.chunk_len = {}", c.bank_size, c.chunk_len),
        _ => String::new(),
    };
    Need { what: format!("high level ({field} = {n}, high.horizon = {h}{bank_note}, episodes = {envs})"), bytes: cem.saturating_add(call).saturating_add(bank) }
}

/// Every part of a cell's memory.
pub fn cell_needs(cfg: &CellConfig, wm: &dyn WorldModel) -> Vec<Need> {
    let mc = wm.config();
    let e = cfg.episodes;
    let mut needs = vec![low_need(cfg, wm)];
    if let (Some(h), true) = (&cfg.high, cfg.variant != super::Variant::Oracle) {
        needs.push(high_need(h, e, wm));
    }
    // Observations (u8 frames), goal, observation and target latents, stage targets.
    let s = mc.encoder.image_size();
    let frames = mul(&[e, s, s, 3]);
    let latents = 4 * mul(&[e, mc.latent_dim(), 3 + cfg.stages()]);
    needs.push(Need { what: format!("observations (episodes = {e}, image size {s})"), bytes: frames.saturating_add(latents) });
    needs
}

/// Checks a cell's memory against the machine before it runs.
pub fn check_cell(cfg: &CellConfig, wm: &dyn WorldModel) -> Result<()> {
    check_needs("this cell", &cell_needs(cfg, wm), available_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_budget_over_the_limit_names_its_fields_largest_first() {
        let needs = vec![Need { what: "low level (low.cem.samples = 9)".into(), bytes: 3 << 30 }, Need { what: "observations".into(), bytes: 5 << 20 }];
        check_needs("cell", &needs, Some(4 << 30)).unwrap();
        check_needs("cell", &needs, None).unwrap();
        let e = check_needs("cell", &needs, Some(1 << 30)).unwrap_err().to_string();
        assert!(e.contains("about 3.0 GiB") && e.contains("1.0 GiB are available"), "{e}");
        assert!(e.find("low.cem.samples = 9)").unwrap() < e.find("observations").unwrap(), "{e}");
    }

    #[test]
    fn sizes_read_as_people_write_them() {
        assert_eq!(human(512), "512 bytes");
        assert_eq!(human(3 << 20), "3.0 MiB");
        assert_eq!(human(u128::MAX), format!("{:.1} EiB", u128::MAX as f64 / (1u128 << 60) as f64));
    }

    #[test]
    fn this_machine_reports_its_memory() {
        if cfg!(target_os = "linux") {
            assert!(available_bytes().is_some_and(|b| b > 0));
        }
    }
}
