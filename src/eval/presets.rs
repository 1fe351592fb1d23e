//! The paper's planning configurations as named presets (docs/planning.md sections 3, 4, 7).
//!
//! Names: `pusht-d{d}` (the best online row for d), `pusht-d{d}-staged` (the staged row),
//! every sweep row as `pusht-d{d}-hh{h_h}-hr{h_replan}-hl{h_l}-rl{r_l}[-staged]`, and every
//! flat-LeWM row as `pusht-d{d}-flat-h{h}-r{r}`. A hierarchical row used with the flat variant
//! runs the best flat config of its offset. `pusht-d{d}-icem` and `pusht-d{d}-mppi` are
//! `pusht-d{d}` with the low level's solver replaced by iCEM or MPPI (not in the paper).
use super::cell::{CellConfig, Variant};
use crate::plan::config::{BankSampling, CemConfig, EmpiricalConfig, HighConfig, SolverConfig, IcemConfig, LowConfig, LowSolver, MppiConfig};
use crate::{Error, Result};

/// One row of the hierarchical sweep with the paper's PushT success % (Hi-LeWM, Hi-LeWM-C).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HierRow {
    pub d: usize,
    pub h_h: usize,
    pub h_replan: usize,
    pub h_l: usize,
    pub r_l: usize,
    pub staged: bool,
    pub paper: (f64, f64),
}

/// One flat-LeWM row with the paper's PushT success %.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatRow {
    pub d: usize,
    pub h: usize,
    pub r: usize,
    pub paper: f64,
}

#[allow(clippy::too_many_arguments)] // one table row, in the table's column order
const fn row(d: usize, h_h: usize, h_replan: usize, h_l: usize, r_l: usize, staged: bool, a: f64, b: f64) -> HierRow {
    HierRow { d, h_h, h_replan, h_l, r_l, staged, paper: (a, b) }
}

/// Section 7, PushT columns.
pub const HIER_ROWS: &[HierRow] = &[
    row(25, 1, 5, 2, 1, false, 89.3, 88.7),
    row(25, 2, 5, 2, 1, false, 28.0, 28.7),
    row(25, 1, 5, 3, 1, false, 70.7, 75.3),
    row(25, 1, 5, 5, 1, false, 44.0, 40.7),
    row(25, 1, 5, 5, 5, false, 79.3, 80.7),
    row(25, 2, 5, 2, 2, false, 23.3, 24.0),
    row(25, 2, 5, 2, 1, true, 90.7, 70.7),
    row(50, 1, 5, 2, 1, false, 38.7, 48.7),
    row(50, 2, 5, 2, 2, false, 27.3, 32.0),
    row(50, 2, 5, 2, 1, false, 35.3, 34.7),
    row(50, 2, 5, 5, 1, false, 16.0, 22.0),
    row(50, 2, 5, 5, 5, false, 20.7, 18.7),
    row(50, 2, 5, 2, 1, true, 42.0, 64.0),
    row(50, 2, 3, 2, 1, false, 34.0, 38.7),
    row(50, 3, 5, 2, 1, false, 24.0, 20.7),
    row(75, 1, 5, 2, 1, false, 12.7, 19.3),
    row(75, 2, 5, 2, 2, false, 13.3, 18.7),
    row(75, 2, 5, 2, 1, false, 15.3, 32.7),
    row(75, 2, 5, 5, 1, false, 10.0, 16.0),
    row(75, 2, 5, 5, 5, false, 10.7, 17.3),
    row(75, 2, 5, 2, 1, true, 15.3, 22.0),
    row(75, 2, 3, 2, 1, false, 13.3, 25.3),
    row(75, 3, 5, 2, 1, false, 14.0, 12.7),
];

/// Section 3.
pub const FLAT_ROWS: &[FlatRow] = &[
    FlatRow { d: 25, h: 5, r: 5, paper: 94.0 },
    FlatRow { d: 50, h: 5, r: 1, paper: 36.0 },
    FlatRow { d: 50, h: 5, r: 5, paper: 52.7 },
    FlatRow { d: 50, h: 10, r: 5, paper: 22.0 },
    FlatRow { d: 75, h: 5, r: 5, paper: 18.0 },
    FlatRow { d: 75, h: 10, r: 5, paper: 10.7 },
    FlatRow { d: 75, h: 15, r: 5, paper: 3.3 },
];

/// Oracle-subgoal acting at d = 50 (section 8).
pub const ORACLE_PAPER_D50: f64 = 73.3;

/// The paper's empirical-bank settings (docs/planning.md section 5).
pub const PAPER_BANK_SIZE: usize = 65_536;
pub const PAPER_LAMBDA_RES: f32 = 0.2;

impl HierRow {
    pub fn name(&self) -> String {
        format!("pusht-d{}-hh{}-hr{}-hl{}-rl{}{}", self.d, self.h_h, self.h_replan, self.h_l, self.r_l, if self.staged { "-staged" } else { "" })
    }
}

impl FlatRow {
    pub fn name(&self) -> String {
        format!("pusht-d{}-flat-h{}-r{}", self.d, self.h, self.r)
    }
}

/// A resolved preset name.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Preset {
    Hier(HierRow),
    Flat(FlatRow),
    /// `pusht-d{d}-icem` / `-mppi`: the `pusht-d{d}` row (for the flat variant: the best flat
    /// row) with the low level's solver replaced; the high level keeps its solver.
    Solver(HierRow, LowSolver),
}

/// The low-level iCEM of the solver presets: 300 samples decaying by 1.25 per iteration over
/// 10 iterations (about 1,450 candidates per solve, 16 % of flat CEM's 300 x 30), iCEM's
/// paper defaults otherwise.
pub fn preset_icem() -> IcemConfig {
    IcemConfig { samples: 300, iterations: 10, topk: 30, ..IcemConfig::default() }
}

/// The low-level MPPI of the solver presets: 300 samples x 10 iterations (a third of flat
/// CEM's candidates), weights over the 30 best at temperature 0.1 of the normalized costs.
pub fn preset_mppi() -> MppiConfig {
    MppiConfig { samples: 300, iterations: 10, topk: 30, ..MppiConfig::default() }
}

/// The best flat row of an offset (bold in section 3).
pub fn best_flat(d: usize) -> Option<FlatRow> {
    FLAT_ROWS.iter().filter(|r| r.d == d).copied().max_by(|a, b| a.paper.total_cmp(&b.paper))
}

/// Every preset name of the paper's configurations.
pub fn names() -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for d in [25, 50, 75] {
        v.push(format!("pusht-d{d}"));
        v.push(format!("pusht-d{d}-staged"));
    }
    v.extend(HIER_ROWS.iter().map(HierRow::name));
    v.extend(FLAT_ROWS.iter().map(FlatRow::name));
    v
}

/// The solver presets (not the paper's): `pusht-d{d}-icem` and `pusht-d{d}-mppi`.
pub fn solver_names() -> Vec<String> {
    [25, 50, 75].iter().flat_map(|d| [format!("pusht-d{d}-icem"), format!("pusht-d{d}-mppi")]).collect()
}

/// Every preset name, the paper's rows then the solver variants: `--list-presets`.
pub fn all_names() -> Vec<String> {
    names().into_iter().chain(solver_names()).collect()
}

pub fn find(name: &str) -> Result<Preset> {
    let alias = |d: usize, staged: bool| {
        // The best online row (same for both solvers at every d) or the staged row.
        let best = HIER_ROWS.iter().filter(|r| r.d == d && r.staged == staged).max_by(|a, b| a.paper.1.total_cmp(&b.paper.1));
        best.copied().map(Preset::Hier)
    };
    let found = match name {
        "pusht-d25" => alias(25, false),
        "pusht-d50" => alias(50, false),
        "pusht-d75" => alias(75, false),
        "pusht-d25-staged" => alias(25, true),
        "pusht-d50-staged" => alias(50, true),
        "pusht-d75-staged" => alias(75, true),
        _ if name.ends_with("-icem") || name.ends_with("-mppi") => {
            let (base, solver) = name.rsplit_once('-').expect("checked suffix");
            let solver = if solver == "icem" { LowSolver::Icem } else { LowSolver::Mppi };
            match base {
                "pusht-d25" => alias(25, false),
                "pusht-d50" => alias(50, false),
                "pusht-d75" => alias(75, false),
                _ => None,
            }
            .and_then(|p| match p {
                Preset::Hier(r) => Some(Preset::Solver(r, solver)),
                _ => None,
            })
        }
        _ => HIER_ROWS.iter().find(|r| r.name() == name).map(|r| Preset::Hier(*r)).or_else(|| FLAT_ROWS.iter().find(|r| r.name() == name).map(|r| Preset::Flat(*r))),
    };
    found.ok_or_else(|| Error::config(format!("unknown preset '{name}' (known: {}, {})", names().join(", "), solver_names().join(", "))))
}

/// Section 4's high / low CEM budgets per offset.
fn hier_budgets(d: usize) -> ((usize, usize, usize), (usize, usize, usize)) {
    match d {
        25 => ((900, 20, 10), (300, 30, 150)),
        50 => ((1500, 40, 10), (900, 30, 150)),
        _ => ((1200, 60, 10), (1200, 30, 150)),
    }
}

fn flat_low(r: &FlatRow) -> LowConfig {
    LowConfig::new(r.h, r.r, CemConfig::new(300, 30, 30))
}

impl Preset {
    pub fn d(&self) -> usize {
        match self {
            Preset::Hier(r) | Preset::Solver(r, _) => r.d,
            Preset::Flat(r) => r.d,
        }
    }

    /// The paper's PushT success % of this preset run with `variant`, when reported.
    pub fn paper(&self, variant: Variant) -> Option<f64> {
        match (self, variant) {
            (Preset::Flat(r), Variant::Flat) => Some(r.paper),
            (Preset::Hier(r), Variant::Flat) => best_flat(r.d).map(|f| f.paper),
            (Preset::Hier(r), Variant::Hilewm) => Some(r.paper.0),
            (Preset::Hier(r), Variant::HilewmC) => Some(r.paper.1),
            (Preset::Hier(r), Variant::Oracle) if r.d == 50 => Some(ORACLE_PAPER_D50),
            // The paper ran CEM only.
            (Preset::Solver(..), _) => None,
            _ => None,
        }
    }

    /// The full cell config of this preset for `variant` (seed 42, 50 episodes).
    pub fn cell(&self, variant: Variant) -> Result<CellConfig> {
        let d = self.d();
        let mut c = CellConfig::base(variant, d);
        match (self, variant) {
            (Preset::Flat(r), Variant::Flat) => c.low = flat_low(r),
            (Preset::Hier(r), Variant::Flat) => c.low = flat_low(&best_flat(r.d).ok_or_else(|| Error::config(format!("no flat row for d = {}", r.d)))?),
            (Preset::Flat(r), _) => {
                return Err(Error::config(format!("preset '{}' is a flat-LeWM row; use --variant flat or a hierarchical preset", r.name())))
            }
            (Preset::Solver(r, solver), v) => {
                c = Preset::Hier(*r).cell(v)?;
                c.low.solver = *solver;
                match solver {
                    LowSolver::Icem => c.low.icem = Some(preset_icem()),
                    LowSolver::Mppi => c.low.mppi = Some(preset_mppi()),
                    LowSolver::Cem => {}
                }
            }
            (Preset::Hier(r), v) => {
                let ((hs, hi, hk), (ls, li, lk)) = hier_budgets(r.d);
                c.low = LowConfig::new(r.h_l, r.r_l, CemConfig::new(ls, li, lk));
                let solver = match v {
                    Variant::HilewmC => SolverConfig::Empirical(EmpiricalConfig {
                        samples: hs,
                        iterations: hi,
                        topk: hk,
                        lambda_res: PAPER_LAMBDA_RES,
                        bank_size: PAPER_BANK_SIZE,
                        chunk_len: 5,
                        sampling: BankSampling::Sequence,
                    }),
                    _ => SolverConfig::Gaussian(CemConfig::new(hs, hi, hk)),
                };
                c.high = Some(HighConfig { horizon: r.h_h, replan_every: r.h_replan, warm_start: true, warm_shift: 1, follow_new_subgoal: false, solver });
                // Oracle acting is staged by construction.
                c.staged = r.staged || v == Variant::Oracle;
            }
        }
        Ok(c)
    }
}
