//! The solver a config names, and the two CEM solvers (Gaussian, empirical-macro) behind the
//! `Solver` trait (iCEM and MPPI implement it in their own files).
use super::cem::{gaussian, PlanShape, Solution};
use super::config::{CemConfig, EmpiricalConfig, SolverConfig};
use super::empirical::{empirical, MacroBank};
use super::icem::Icem;
use super::mppi::Mppi;
use super::solver::{configured, Bounds, CostFn, Solver, WarmStart};
use crate::{Error, Result};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// The solver of `cfg`; `bank` is required by empirical-macro CEM.
pub fn build(cfg: &SolverConfig, bank: Option<Arc<MacroBank>>) -> Result<Box<dyn Solver>> {
    cfg.validate("solver")?;
    Ok(match cfg {
        SolverConfig::Gaussian(c) => Box::new(GaussianCem::new(c.clone())),
        SolverConfig::Empirical(c) => {
            let bank = bank.ok_or_else(|| Error::input("empirical-macro CEM needs a macro bank (build one from the training actions)"))?;
            Box::new(EmpiricalCem { cfg: c.clone(), bank, shape: None })
        }
        SolverConfig::Icem(c) => Box::new(Icem::new(c.clone())),
        SolverConfig::Mppi(c) => Box::new(Mppi::new(c.clone())),
        SolverConfig::Discrete(_) => {
            return Err(Error::input("the discrete solver plans over a VQ model's codebook: it is a high-level solver, built by the high level from its model"))
        }
    })
}

/// Gaussian CEM ([`gaussian`]) behind the trait: the warm start is the last plan (mean, or
/// best with `return_best`) shifted and zero-padded.
pub struct GaussianCem {
    cfg: CemConfig,
    shape: Option<PlanShape>,
    warm: WarmStart,
}

impl GaussianCem {
    pub fn new(cfg: CemConfig) -> Self {
        GaussianCem { cfg, shape: None, warm: WarmStart::default() }
    }
}

impl Solver for GaussianCem {
    fn name(&self) -> &'static str {
        "cem"
    }
    fn configure(&mut self, shape: PlanShape, _bounds: Option<Bounds>) -> Result<()> {
        self.shape = Some(shape);
        self.forget();
        Ok(())
    }
    fn solve(&mut self, rngs: &mut [ChaCha8Rng], cost: &mut CostFn<'_>) -> Result<Solution> {
        let shape = configured(self.shape, "CEM")?;
        let init = self.warm.take();
        let sol = gaussian(&self.cfg, shape, init.as_deref(), rngs, |c, s| cost(c, s))?;
        self.warm.record(sol.plan.clone());
        Ok(sol)
    }
    fn shift(&mut self, executed: usize) {
        self.warm.shift(self.shape, executed);
    }
    fn forget(&mut self) {
        self.warm.forget();
    }
}

/// Empirical-macro CEM ([`empirical`]) behind the trait. It has no warm start: every solve
/// redraws its anchors from the bank.
pub struct EmpiricalCem {
    cfg: EmpiricalConfig,
    bank: Arc<MacroBank>,
    shape: Option<PlanShape>,
}

impl Solver for EmpiricalCem {
    fn name(&self) -> &'static str {
        "empirical"
    }
    fn configure(&mut self, shape: PlanShape, _bounds: Option<Bounds>) -> Result<()> {
        self.shape = Some(shape);
        Ok(())
    }
    fn solve(&mut self, rngs: &mut [ChaCha8Rng], cost: &mut CostFn<'_>) -> Result<Solution> {
        let shape = configured(self.shape, "empirical CEM")?;
        empirical(&self.cfg, &self.bank, shape, rngs, |c, s| cost(c, s))
    }
    fn shift(&mut self, _executed: usize) {}
    fn forget(&mut self) {}
}
