//! The paper-style table (markdown and CSV, the paper's own numbers beside ours) and the per-cell CSV.
use super::merge::Merged;
use super::rows::{best, describe, method, Row};
use super::stats::T_MIN_SEEDS;
use crate::eval::sweep::SweepRecord;
use std::fmt::Write as _;

fn pct(v: f64) -> String {
    format!("{v:.1}")
}

fn opt(v: Option<f64>) -> String {
    v.map(pct).unwrap_or_else(|| "-".into())
}

/// The paper's number, or why it is not shown beside this row.
fn paper_cell(r: &Row) -> String {
    if r.random_weights {
        super::label::random_weights_text(&r.paper_differs)
    } else if r.paper_differs.is_empty() {
        opt(r.paper)
    } else {
        format!("differs from the paper's preset: {}", r.paper_differs.join(" "))
    }
}

/// The markdown report: provenance, the full table, the best-per-method table, notes.
pub fn markdown(m: &Merged, rows: &[Row]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# PushT sweep report\n");
    for h in &m.grids {
        let _ = writeln!(s, "Grid `{}` (hash {}, {} cells).", h.grid, h.grid_hash, h.cells);
    }
    let eps: usize = rows.iter().map(|r| r.est.episodes).sum();
    let _ = writeln!(s, "{} cells, {} configurations, {eps} episodes.\n", m.records.len(), rows.len());
    let _ = writeln!(
        s,
        "Success % = the mean over seeds of each seed's success rate (k / n: successes of the pooled episodes); std = the sample std over seeds (n/a when zero: one seed, or seeds that agree). \
         95 % CI: with fewer than {T_MIN_SEEDS} seeds Wilson's score interval on the pooled episodes (wilson), from {T_MIN_SEEDS} seeds Student's t over the seeds (t). \
         Every table, CSV and plot of this report shows these same numbers. \
         Paper % = the paper's PushT number for the preset (its mean over seeds 42, 123, 321 with 50 episodes each), shown only when the configuration is the preset's \
         (seed, episodes and retire_solved aside: they do not change an outcome), else the fields that differ; `changes` lists every field that differs from the preset. \
         Config = the planner's shape, each level's solver and budget (samples x iterations, top k), and the precision.\n"
    );
    let _ = writeln!(s, "## Every configuration\n");
    let _ = writeln!(s, "| d | method | config | preset | changes | seeds | episodes/seed | success % (k / n) | std | 95 % CI | paper % |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} ({} / {}) | {} | [{}, {}] ({}) | {} |",
            r.d,
            r.method,
            r.config,
            if r.preset.is_empty() { "-" } else { &r.preset },
            if r.changes.is_empty() { "-" } else { &r.changes },
            r.seeds.len(),
            r.episodes_per_seed,
            pct(r.est.mean),
            r.est.successes,
            r.est.episodes,
            r.est.std_text(),
            pct(r.est.ci.0),
            pct(r.est.ci.1),
            r.est.ci_kind,
            paper_cell(r)
        );
    }
    let b = best(rows);
    let ds: Vec<usize> = {
        let mut v: Vec<usize> = rows.iter().map(|r| r.d).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let _ = writeln!(s, "\n## Best configuration per method and offset (ours [95 % CI] / paper)\n");
    let _ = writeln!(s, "| method | {} |", ds.iter().map(|d| format!("d = {d}")).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(ds.len()));
    let mut ranks: Vec<(usize, &str)> = rows.iter().map(|r| (r.rank, r.method.as_str())).collect();
    ranks.sort_unstable();
    ranks.dedup();
    for (rank, name) in ranks {
        let cells: Vec<String> = ds
            .iter()
            .map(|d| match b.get(&(rank, *d)) {
                Some((r, p)) => format!("{} / {} ({})", r.est.with_ci(), opt(*p), r.config),
                None => "-".into(),
            })
            .collect();
        let _ = writeln!(s, "| {name} | {} |", cells.join(" | "));
    }
    if let Some(c) = super::ceiling::markdown(rows) {
        let _ = write!(s, "\n{c}");
    }
    if !m.notes.is_empty() {
        let _ = writeln!(s, "\n## Notes\n");
        for n in &m.notes {
            let _ = writeln!(s, "- {n}");
        }
    }
    s
}

pub(super) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The table as CSV, one line per configuration.
pub fn csv(rows: &[Row]) -> String {
    let mut s = String::from("d,method,variant,staged,preset,config,changes,seeds,n_seeds,episodes_per_seed,success_mean,success_std,ci_low,ci_high,ci_kind,successes,episodes,paper,paper_differs,wall_s_per_step\n");
    for r in rows {
        let seeds: Vec<String> = r.seeds.iter().map(u64::to_string).collect();
        let fields = [
            r.d.to_string(),
            r.method.clone(),
            r.variant.name().to_string(),
            r.staged.to_string(),
            r.preset.clone(),
            r.config.clone(),
            r.changes.clone(),
            seeds.join(" "),
            r.seeds.len().to_string(),
            r.episodes_per_seed.to_string(),
            format!("{:.4}", r.est.mean),
            r.est.std.map(|v| format!("{v:.4}")).unwrap_or_else(|| "n/a".into()),
            format!("{:.4}", r.est.ci.0),
            format!("{:.4}", r.est.ci.1),
            r.est.ci_kind.to_string(),
            r.est.successes.to_string(),
            r.est.episodes.to_string(),
            r.paper.map(|p| format!("{p:.1}")).unwrap_or_default(),
            r.paper_differs.join(" "),
            format!("{:.6}", r.wall_seconds_per_step),
        ];
        let _ = writeln!(s, "{}", fields.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(","));
    }
    s
}

/// One line per cell (per seed): the keys `report --video` selects by.
pub fn cells_csv(records: &[SweepRecord]) -> String {
    let mut s = String::from("key,preset,method,config,d,seed,episodes,successes,success_rate,mean_first_success_step,mean_final_pos_error,wall_s_per_step\n");
    let mut recs: Vec<&SweepRecord> = records.iter().collect();
    recs.sort_by(|a, b| (a.result.config.offset, method(&a.result.config).1, &a.key).cmp(&(b.result.config.offset, method(&b.result.config).1, &b.key)));
    for r in recs {
        let (c, sm, o) = (&r.result.config, &r.result.summary, r.result.outcome());
        let fields = [
            r.key.clone(),
            r.preset.clone(),
            method(c).0.to_string(),
            describe(c),
            c.offset.to_string(),
            c.seed.to_string(),
            o.episodes.to_string(),
            o.successes.to_string(),
            format!("{:.4}", o.success_rate),
            o.mean_first_success_step.map(|v| format!("{v:.2}")).unwrap_or_default(),
            format!("{:.4}", o.mean_final_pos_error),
            format!("{:.6}", sm.wall_seconds_per_step),
        ];
        let _ = writeln!(s, "{}", fields.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(","));
    }
    s
}
