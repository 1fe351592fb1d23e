//! The paper's qualitative PushT findings, each tested on the rows that ran: a difference of
//! success rates with its 95 % interval, paired episode by episode where the two rows ran the
//! same start states (same seed, same episode, same dataset row), else as independent samples.
//!
//! Each comparison gets one verdict from its interval of A - B (`Verdict`): "A beats B" is
//! shown when the interval lies above 0; "A is not better than B" when it lies below 0, or
//! spans 0 no wider than `INCONCLUSIVE_WIDTH` (any gain of A is then small); the opposite
//! shown is "reverse holds"; an interval spanning 0 wider than that width is "inconclusive" (the
//! episodes cannot tell: 0 / 4 against 0 / 4 spans [-49, +49]). A finding whose rows did not
//! run is "untested".
use super::rows::{best, method_name, Row, FLAT, HILEWM, HILEWM_C, HILEWM_C_STAGED, HILEWM_STAGED, ORACLE};
use super::stats::{independent_difference, paired_difference, Difference};
use crate::eval::sweep::SweepRecord;
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;

/// Percentage points: an interval of A - B that spans 0 and is wider than this cannot tell
/// "A beats B" from "A is not better than B".
pub const INCONCLUSIVE_WIDTH: f64 = 20.0;

/// What a comparison claims of A against B.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Claim {
    /// A's success rate is higher.
    Beats,
    /// A's success rate is not higher.
    NotBetter,
}

/// What the interval of A - B shows about a claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Holds,
    /// The opposite claim is shown.
    ReverseHolds,
    /// The interval spans 0 wider than `INCONCLUSIVE_WIDTH`.
    Inconclusive,
}

impl Verdict {
    pub fn name(&self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::ReverseHolds => "reverse holds",
            Verdict::Inconclusive => "inconclusive",
        }
    }

    /// The verdict of `claim` on the interval `ci` of A - B (points).
    pub fn of(claim: Claim, ci: (f64, f64)) -> Self {
        let beats = ci.0 > 0.0;
        let not_better = ci.1 < 0.0 || (ci.0 <= 0.0 && ci.1 - ci.0 <= INCONCLUSIVE_WIDTH);
        match (claim, beats, not_better) {
            (Claim::Beats, true, _) | (Claim::NotBetter, _, true) => Verdict::Holds,
            (Claim::Beats, _, true) | (Claim::NotBetter, true, _) => Verdict::ReverseHolds,
            _ => Verdict::Inconclusive,
        }
    }
}

/// One comparison of two rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    pub a: String,
    pub b: String,
    pub claim: Claim,
    /// Successes and episodes of A and of B over the compared episodes.
    pub a_count: (usize, usize),
    pub b_count: (usize, usize),
    /// Episode pairs compared (0: independent samples).
    pub pairs: usize,
    pub difference: Difference,
}

impl Comparison {
    pub fn verdict(&self) -> Verdict {
        Verdict::of(self.claim, self.difference.ci)
    }

    pub fn holds(&self) -> bool {
        self.verdict() == Verdict::Holds
    }
}

/// One finding of the paper and the comparisons that test it.
#[derive(Clone, Debug, PartialEq)]
pub struct Finding {
    pub statement: &'static str,
    pub comparisons: Vec<Comparison>,
    /// Comparisons the finding needs whose rows did not run.
    pub missing: Vec<String>,
}

impl Finding {
    /// "holds" or "reverse holds" when every comparison says so, "untested" without any, else
    /// "inconclusive" with the count of each verdict; then what did not run.
    pub fn verdict(&self) -> String {
        let n = self.comparisons.len();
        let count = |v: Verdict| self.comparisons.iter().filter(|c| c.verdict() == v).count();
        let (held, reverse, open) = (count(Verdict::Holds), count(Verdict::ReverseHolds), count(Verdict::Inconclusive));
        let verdict = match n {
            0 => "untested".to_string(),
            _ if held == n => "holds".to_string(),
            _ if reverse == n => "reverse holds".to_string(),
            _ => format!("inconclusive ({held} of {n} comparisons hold, {reverse} reverse, {open} inconclusive)"),
        };
        if self.missing.is_empty() || n == 0 {
            verdict
        } else {
            format!("{verdict} where it ran; untested: {}", self.missing.join(", "))
        }
    }
}

/// Each episode's (dataset row, success) of a row, keyed by (seed, episode).
fn outcomes(row: &Row, records: &HashMap<&str, &SweepRecord>) -> Outcomes {
    let mut out = BTreeMap::new();
    for k in &row.keys {
        if let Some(r) = records.get(k.as_str()) {
            for e in &r.result.records {
                out.insert((r.result.config.seed, e.episode), (e.start_row, e.success));
            }
        }
    }
    out
}

fn label(r: &Row) -> String {
    format!("{} d = {} ({})", r.method, r.d, r.config)
}

type Outcomes = BTreeMap<(u64, usize), (usize, bool)>;

/// (success of A, success of B) on their common episodes, when those started from the same
/// dataset rows; None when they share no episode or started elsewhere.
fn pairs(oa: &Outcomes, ob: &Outcomes) -> Option<Vec<(bool, bool)>> {
    let common: Vec<((usize, bool), (usize, bool))> = oa.iter().filter_map(|(k, x)| ob.get(k).map(|y| (*x, *y))).collect();
    let same_starts = !common.is_empty() && common.iter().all(|(x, y)| x.0 == y.0);
    same_starts.then(|| common.iter().map(|(x, y)| (x.1, y.1)).collect())
}

/// A against B: paired on their common episodes when those started from the same dataset rows,
/// else independent over all of each.
pub fn compare(a: &Row, b: &Row, claim: Claim, records: &HashMap<&str, &SweepRecord>) -> Comparison {
    let (oa, ob) = (outcomes(a, records), outcomes(b, records));
    let count = |o: &Outcomes| (o.values().filter(|v| v.1).count(), o.len());
    if let Some(common) = pairs(&oa, &ob) {
        let mut t = [0usize; 4];
        for xy in &common {
            t[match *xy {
                (true, true) => 0,
                (true, false) => 1,
                (false, true) => 2,
                (false, false) => 3,
            }] += 1;
        }
        let n = common.len();
        Comparison {
            a: label(a),
            b: label(b),
            claim,
            a_count: (t[0] + t[1], n),
            b_count: (t[0] + t[2], n),
            pairs: n,
            difference: paired_difference(t[0], t[1], t[2], t[3]),
        }
    } else {
        let (ca, cb) = (count(&oa), count(&ob));
        Comparison { a: label(a), b: label(b), claim, a_count: ca, b_count: cb, pairs: 0, difference: independent_difference(ca.0, ca.1, cb.0, cb.1) }
    }
}

/// The runs of A's and B's configurations to compare: of every pair of their runs that started
/// from the same dataset rows, the one with the most paired episodes (a paired difference is
/// the sharper test of the same claim); (A, B) themselves when no runs pair.
fn paired_runs<'a>(rows: &'a [Row], a: &'a Row, b: &'a Row, records: &HashMap<&str, &SweepRecord>) -> (&'a Row, &'a Row) {
    let paired = |x: &Row, y: &Row| pairs(&outcomes(x, records), &outcomes(y, records)).map_or(0, |p| p.len());
    let mut chosen = (a, b, paired(a, b));
    for x in rows.iter().filter(|x| x.same_configuration(a)) {
        for y in rows.iter().filter(|y| y.same_configuration(b)) {
            let n = paired(x, y);
            if n > chosen.2 {
                chosen = (x, y, n);
            }
        }
    }
    (chosen.0, chosen.1)
}

/// The five findings of the paper's PushT study, tested on `rows` (best row per method and
/// offset) with the episodes of `records`.
pub fn findings(rows: &[Row], records: &[SweepRecord]) -> Vec<Finding> {
    let recs: HashMap<&str, &SweepRecord> = records.iter().map(|r| (r.key.as_str(), r)).collect();
    let learned: Vec<Row> = rows.iter().filter(|r| r.rank <= ORACLE).cloned().collect();
    let top = best(&learned);
    let get = |rank: usize, d: usize| top.get(&(rank, d)).map(|(r, _)| *r);
    // A finding from (A, B, what is missing when either row is absent) triples.
    let finding = |statement: &'static str, claim: Claim, pairs: Vec<(Option<&Row>, Option<&Row>, String)>| {
        let mut f = Finding { statement, comparisons: Vec::new(), missing: Vec::new() };
        for (a, b, missing) in pairs {
            match (a, b) {
                (Some(a), Some(b)) => {
                    let (a, b) = paired_runs(rows, a, b, &recs);
                    f.comparisons.push(compare(a, b, claim, &recs))
                }
                _ => f.missing.push(missing),
            }
        }
        f
    };
    // (A rank, B rank, d) triples of the table's best rows.
    let ranked = |pairs: &[(usize, usize, usize)]| pairs.iter().map(|&(ra, rb, d)| (get(ra, d), get(rb, d), format!("{} vs {} at d = {d}", method_name(ra), method_name(rb)))).collect::<Vec<_>>();
    // The best hierarchical row at d, chosen on these same episodes.
    let top_hier = |d: usize| {
        [HILEWM, HILEWM_C, HILEWM_STAGED, HILEWM_C_STAGED].iter().filter_map(|&k| get(k, d)).fold(None::<&Row>, |m, r| match m {
            Some(m) if m.est.mean >= r.est.mean => Some(m),
            _ => Some(r),
        })
    };
    vec![
        // Each offset against the next larger one.
        finding(
            "flat LeWM's success falls as the goal offset d grows",
            Claim::Beats,
            [(25, 50), (50, 75)].iter().map(|&(d0, d1)| (get(FLAT, d0), get(FLAT, d1), format!("LeWM at d = {d0} vs d = {d1}"))).collect(),
        ),
        finding(
            "unconstrained Hi-LeWM (latent macro-actions, no empirical bank) is not better than flat LeWM at d = 50",
            Claim::NotBetter,
            ranked(&[(HILEWM, FLAT, 50), (HILEWM_STAGED, FLAT, 50)]),
        ),
        finding(
            "Hi-LeWM-C beats Hi-LeWM",
            Claim::Beats,
            ranked(&[(HILEWM_C, HILEWM, 25), (HILEWM_C_STAGED, HILEWM_STAGED, 25), (HILEWM_C, HILEWM, 50), (HILEWM_C_STAGED, HILEWM_STAGED, 50), (HILEWM_C, HILEWM, 75), (HILEWM_C_STAGED, HILEWM_STAGED, 75)]),
        ),
        finding(
            "the best hierarchical configuration beats flat LeWM at d = 50 and d = 75",
            Claim::Beats,
            [50, 75].iter().map(|&d| (top_hier(d), get(FLAT, d), format!("best hierarchical vs LeWM at d = {d}"))).collect(),
        ),
        finding(
            "oracle subgoals beat generated ones (the staged schedule with the dataset's true waypoints against the high level's)",
            Claim::Beats,
            ranked(&[(ORACLE, HILEWM_STAGED, 50), (ORACLE, HILEWM_C_STAGED, 50)]),
        ),
        // The paper's oracle row (73.3 against flat's 52.7 at d = 50): whether the protocol
        // itself pays on these models, before any high level enters.
        finding("oracle subgoals beat flat LeWM", Claim::Beats, ranked(&[(ORACLE, FLAT, 50), (ORACLE, FLAT, 75)])),
    ]
}

fn pct(v: f64) -> String {
    format!("{v:+.1}")
}

/// The findings as a markdown section.
pub fn markdown(findings: &[Finding]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "## The paper's findings, tested\n");
    let _ = writeln!(
        s,
        "Difference = A's success % minus B's, in points, with Newcombe's hybrid score 95 % interval (his method 10): paired episode by episode where A and B ran the same start states \
         (pairs > 0), else as independent samples. \"A beats B\" holds when the whole interval is above 0; \"A is not better than B\" holds when it is below 0, \
         or spans 0 no wider than {INCONCLUSIVE_WIDTH:.0} points; \"reverse holds\" when the opposite claim does; an interval across 0 wider than {INCONCLUSIVE_WIDTH:.0} points is inconclusive. \
         The best hierarchical configuration is chosen on the same episodes it is then compared on, which favours it.\n"
    );
    for (i, f) in findings.iter().enumerate() {
        let _ = writeln!(s, "{}. **{}**: {}", i + 1, f.statement, f.verdict());
    }
    let _ = writeln!(s, "\n| finding | A | B | claim | A successes | B successes | pairs | difference | 95 % CI | verdict |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
    for (i, f) in findings.iter().enumerate() {
        for c in &f.comparisons {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} / {} | {} / {} | {} | {} | [{}, {}] | {} |",
                i + 1,
                c.a,
                c.b,
                match c.claim {
                    Claim::Beats => "A beats B",
                    Claim::NotBetter => "A not better",
                },
                c.a_count.0,
                c.a_count.1,
                c.b_count.0,
                c.b_count.1,
                c.pairs,
                pct(c.difference.diff),
                pct(c.difference.ci.0),
                pct(c.difference.ci.1),
                c.verdict().name()
            );
        }
    }
    s
}
