//! The one statistics rule of a report: a success rate's point estimate, its spread over seeds
//! and its 95 % interval, computed once per configuration and drawn by every table, CSV and plot.
//!
//! Fewer than `T_MIN_SEEDS` seeds: Wilson's score interval on the pooled episodes (t on two
//! seeds has one degree of freedom, a quantile of 12.7, and says next to nothing); from
//! `T_MIN_SEEDS` seeds: Student's t over the per-seed rates, as the paper reports them. A std
//! that is zero (one seed, or seeds that agree) is not a measured spread: it is shown "n/a".
use crate::eval::cell::mean_std;

/// Seeds from which a row's interval is Student's t over the seeds (below: pooled Wilson).
pub const T_MIN_SEEDS: usize = 3;

/// Wilson's 95 % score interval of k successes in n trials, in percent.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 100.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let denom = 1.0 + z * z / nf;
    let center = (p + z * z / (2.0 * nf)) / denom;
    let half = z / denom * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt();
    (100.0 * (center - half).max(0.0), 100.0 * (center + half).min(1.0))
}

/// A difference of two success rates, `a - b`, in percentage points, with its 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Difference {
    pub diff: f64,
    pub ci: (f64, f64),
}

/// Newcombe's hybrid score interval of p_a - p_b (his method 10, Statistics in Medicine 1998):
/// it combines the two rates' Wilson intervals, so it stays inside [-100, 100] and keeps its
/// coverage at rates near 0 or 1 and at 20-50 episodes, where the normal interval fails.
/// `phi` is the correlation of the paired outcomes (0 for independent samples).
fn newcombe(ka: usize, na: usize, kb: usize, nb: usize, phi: f64) -> Difference {
    let (pa, pb) = (100.0 * ka as f64 / na as f64, 100.0 * kb as f64 / nb as f64);
    let ((la, ua), (lb, ub)) = (wilson(ka, na), wilson(kb, nb));
    let (dla, dua, dlb, dub) = (pa - la, ua - pa, pb - lb, ub - pb);
    let below = (dla * dla - 2.0 * phi * dla * dub + dub * dub).max(0.0).sqrt();
    let above = (dua * dua - 2.0 * phi * dua * dlb + dlb * dlb).max(0.0).sqrt();
    let diff = pa - pb;
    Difference { diff, ci: (diff - below, diff + above) }
}

/// The difference of two methods run on the same episodes: `both` succeeded, `only_a`,
/// `only_b`, `neither`. Pairing removes the episodes' own difficulty from the comparison.
pub fn paired_difference(both: usize, only_a: usize, only_b: usize, neither: usize) -> Difference {
    let n = both + only_a + only_b + neither;
    let (a, b, c, d) = (both as f64, only_a as f64, only_b as f64, neither as f64);
    let margins = (a + b) * (c + d) * (a + c) * (b + d);
    let phi = if margins > 0.0 { (a * d - b * c) / margins.sqrt() } else { 0.0 };
    newcombe(both + only_a, n, both + only_b, n, phi)
}

/// The difference of two methods run on different episodes (e.g. at different offsets).
pub fn independent_difference(ka: usize, na: usize, kb: usize, nb: usize) -> Difference {
    newcombe(ka, na, kb, nb, 0.0)
}

/// The two-sided 95 % quantile of Student's t with `df` degrees of freedom.
pub fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069,
        2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    if df == 0 {
        return f64::INFINITY;
    }
    if df <= 30 {
        return T[df - 1];
    }
    // Cornish-Fisher expansion around the normal quantile; < 1e-3 off beyond 30 df.
    let (z, n) = (1.959_963_984_540_054_f64, df as f64);
    z + (z.powi(3) + z) / (4.0 * n) + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * n * n)
}

/// The 95 % interval of a row, percent, and its kind: "t" over the per-seed rates from
/// `T_MIN_SEEDS` seeds, else "wilson" on the pooled episodes. Seeds that all agree give t a
/// zero width, so then pooled Wilson too.
pub fn interval(rates: &[f64], successes: usize, episodes: usize) -> ((f64, f64), &'static str) {
    let (m, s) = mean_std(rates);
    if rates.len() < T_MIN_SEEDS || s == 0.0 {
        return (wilson(successes, episodes), "wilson");
    }
    let half = t975(rates.len() - 1) * s / (rates.len() as f64).sqrt();
    (((m - half).max(0.0), (m + half).min(100.0)), "t")
}

/// A configuration's success over its seeds: what every table, CSV and plot of a report shows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Mean of the per-seed success rates, percent (the pooled rate: seeds run equal episodes).
    pub mean: f64,
    /// Sample std over seeds; None when it is zero (one seed, or seeds that agree).
    pub std: Option<f64>,
    pub ci: (f64, f64),
    /// "t" or "wilson" (see `interval`).
    pub ci_kind: &'static str,
    pub successes: usize,
    pub episodes: usize,
}

impl Estimate {
    /// From per-seed rates (percent) and the pooled successes and episodes.
    pub fn of(rates: &[f64], successes: usize, episodes: usize) -> Self {
        let (mean, std) = mean_std(rates);
        let (ci, ci_kind) = interval(rates, successes, episodes);
        Estimate { mean, std: (std > 0.0).then_some(std), ci, ci_kind, successes, episodes }
    }

    /// The std as the tables print it: one decimal, or "n/a".
    pub fn std_text(&self) -> String {
        self.std.map_or_else(|| "n/a".into(), |s| format!("{s:.1}"))
    }

    /// "82.0 [72.2, 88.2]": the mean with its interval, one decimal.
    pub fn with_ci(&self) -> String {
        format!("{:.1} [{:.1}, {:.1}]", self.mean, self.ci.0, self.ci.1)
    }
}

