//! Reports of sweep results: merged shards, the paper-style table (markdown and CSV) with the
//! paper's own numbers beside ours, per-cell CSV, and an SVG of success against offset.
//!
//! One table row = one configuration (every field but the seed); its success is the mean and
//! sample std over seeds of the per-seed success rates, as the paper reports. The 95 %
//! interval is Student's t over the seeds, or Wilson's score interval on the episodes when
//! there is only one seed.
use super::cell::{mean_std, CellConfig, Variant};
use super::sweep::{preset_of, row_hash, Header, ResultsFile, SweepRecord};
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;

/// Records of several results files with duplicates dropped, and what was noticed.
#[derive(Clone, Debug, Default)]
pub struct Merged {
    pub records: Vec<SweepRecord>,
    pub grids: Vec<Header>,
    pub notes: Vec<String>,
}

/// Refuses files of different grids (name or hash): shards of one run merge, other grids'
/// results would mix configurations the report cannot tell apart. Files without a sweep
/// header (`hilewm eval --out`) are not checked.
pub fn check_one_grid(files: &[ResultsFile]) -> crate::Result<()> {
    let mut first: Option<(&Header, &ResultsFile)> = None;
    for f in files {
        let Some(h) = &f.header else { continue };
        match first {
            None => first = Some((h, f)),
            Some((h0, f0)) if h0.grid != h.grid || h0.grid_hash != h.grid_hash => {
                return Err(crate::Error::input(format!(
                    "{} holds grid '{}' (hash {}) but {} holds grid '{}' (hash {}): report the shards of one grid at a time",
                    f0.path.display(),
                    h0.grid,
                    h0.grid_hash,
                    f.path.display(),
                    h.grid,
                    h.grid_hash
                )))
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// Merges shard files: each cell key once (the first file's record wins).
pub fn merge(files: &[ResultsFile]) -> Merged {
    let mut m = Merged::default();
    let mut seen: HashMap<String, (usize, String)> = HashMap::new();
    let mut per_grid: HashMap<(String, String), usize> = HashMap::new();
    for (fi, f) in files.iter().enumerate() {
        if f.partial_tail > 0 {
            m.notes.push(format!("{}: ignored a partial last line ({} bytes; a run killed mid-write, its cell reruns on resume)", f.path.display(), f.partial_tail));
        }
        if let Some(h) = &f.header {
            if !m.grids.contains(h) {
                m.grids.push(h.clone());
            }
        } else {
            m.notes.push(format!("{}: no sweep header (a `hilewm eval --out` file?): its cells have no preset name, so no paper number", f.path.display()));
        }
        for r in &f.records {
            let sig = format!("{:?}", r.result.records.iter().map(|e| (e.success, e.first_success_step)).collect::<Vec<_>>());
            match seen.get(&r.key) {
                Some((first, s)) => {
                    let how = if *s == sig { "the same outcomes" } else { "DIFFERENT outcomes (the first is kept)" };
                    m.notes.push(format!("cell {} appears in {} and {} with {how}", r.key, files[*first].path.display(), f.path.display()));
                }
                None => {
                    seen.insert(r.key.clone(), (fi, sig));
                    if let Some(h) = &f.header {
                        *per_grid.entry((h.grid.clone(), h.grid_hash.clone())).or_default() += 1;
                    }
                    m.records.push(r.clone());
                }
            }
        }
    }
    if m.grids.len() > 1 {
        let names: Vec<String> = m.grids.iter().map(|h| format!("{} ({})", h.grid, h.grid_hash)).collect();
        m.notes.push(format!("merged results of {} different grids: {}", m.grids.len(), names.join(", ")));
    }
    for h in &m.grids {
        let have = per_grid.get(&(h.grid.clone(), h.grid_hash.clone())).copied().unwrap_or(0);
        if have < h.cells {
            m.notes.push(format!("grid {}: {have} of its {} cells are present (unfinished, or shards missing)", h.grid, h.cells));
        }
    }
    m
}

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

/// The 95 % interval of a row: t over per-seed rates (>= 2 seeds), else Wilson; percent.
/// Seeds that all agree give t a zero width, so then Wilson on the pooled episodes is used.
pub fn interval(rates: &[f64], successes: usize, episodes: usize) -> ((f64, f64), &'static str) {
    if rates.len() < 2 {
        return (wilson(successes, episodes), "wilson");
    }
    let (m, s) = mean_std(rates);
    if s == 0.0 {
        return (wilson(successes, episodes), "wilson-pooled");
    }
    let half = t975(rates.len() - 1) * s / (rates.len() as f64).sqrt();
    (((m - half).max(0.0), (m + half).min(100.0)), "t")
}

/// The method a config belongs to: its name and its place in tables and plots.
pub fn method(cfg: &CellConfig) -> (&'static str, usize) {
    match (cfg.variant, cfg.staged) {
        _ if cfg.simulator => ("Simulator (ceiling)", 6),
        (Variant::Flat, _) => ("LeWM", 0),
        (Variant::Hilewm, false) => ("Hi-LeWM", 1),
        (Variant::HilewmC, false) => ("Hi-LeWM-C", 2),
        (Variant::Hilewm, true) => ("Hi-LeWM staged", 3),
        (Variant::HilewmC, true) => ("Hi-LeWM-C staged", 4),
        (Variant::Oracle, _) => ("Oracle subgoals", 5),
    }
}

/// The planner shape of a config in the paper's column terms.
pub fn describe(cfg: &CellConfig) -> String {
    match (&cfg.high, cfg.variant) {
        (None, _) => format!("h={} r={}", cfg.low.horizon, cfg.low.receding),
        (Some(h), Variant::Oracle) => format!("h_h={} h_l={} r_l={}", h.horizon, cfg.low.horizon, cfg.low.receding),
        (Some(h), _) => format!("h_h={} h_replan={} h_l={} r_l={}", h.horizon, h.replan_every, cfg.low.horizon, cfg.low.receding),
    }
}

fn flatten(prefix: &str, v: &serde_json::Value, out: &mut BTreeMap<String, String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                flatten(&if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, x, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.to_string().trim_matches('"').to_string());
        }
    }
}

/// Fields (dotted, `key=value`) where `cfg` differs from its preset, seed and episodes aside.
pub fn changes(cfg: &CellConfig, preset: &str) -> Option<String> {
    let base = preset_of(preset)?.cell(cfg.variant).ok()?;
    let norm = |c: &CellConfig| {
        let mut m = BTreeMap::new();
        flatten("", &serde_json::to_value(CellConfig { seed: 0, episodes: 0, ..c.clone() }).expect("configs serialize"), &mut m);
        m
    };
    let (a, b) = (norm(cfg), norm(&base));
    let mut diffs = Vec::new();
    for (k, v) in &a {
        if b.get(k) != Some(v) {
            diffs.push(format!("{k}={v}"));
        }
    }
    for k in b.keys().filter(|k| !a.contains_key(*k)) {
        diffs.push(format!("{k}=(none)"));
    }
    Some(diffs.join(" "))
}

/// One configuration over its seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub d: usize,
    pub method: String,
    pub rank: usize,
    pub variant: Variant,
    pub staged: bool,
    pub preset: String,
    pub config: String,
    /// Fields changed from the preset ("" when none; "?" when the preset is unknown).
    pub changes: String,
    pub seeds: Vec<u64>,
    pub episodes_per_seed: usize,
    /// Per-seed success %, in seed order.
    pub rates: Vec<f64>,
    pub mean: f64,
    pub std: f64,
    pub ci: (f64, f64),
    pub ci_kind: &'static str,
    pub successes: usize,
    pub episodes: usize,
    /// The paper's PushT success % for the preset with this variant.
    pub paper: Option<f64>,
    pub wall_seconds_per_step: f64,
    pub keys: Vec<String>,
}

/// Groups records into rows (configuration without the seed), sorted by offset, method, the
/// preset's place in the paper's tables, then config.
pub fn rows(records: &[SweepRecord]) -> Vec<Row> {
    let mut groups: BTreeMap<(String, u64), Vec<&SweepRecord>> = BTreeMap::new();
    for r in records {
        groups.entry((r.preset.clone(), row_hash(&r.result.config))).or_default().push(r);
    }
    let order: HashMap<String, usize> = super::presets::names().into_iter().enumerate().map(|(i, n)| (n, i)).collect();
    let mut out: Vec<(usize, Row)> = groups
        .into_values()
        .map(|mut g| {
            g.sort_by_key(|r| r.result.config.seed);
            let cfg = &g[0].result.config;
            let (name, rank) = method(cfg);
            let rates: Vec<f64> = g.iter().map(|r| r.result.summary.success_rate).collect();
            let (mean, std) = mean_std(&rates);
            let successes = g.iter().map(|r| r.result.summary.successes).sum();
            let episodes = g.iter().map(|r| r.result.summary.episodes).sum();
            let (ci, ci_kind) = interval(&rates, successes, episodes);
            let preset = g[0].preset.clone();
            let paper = preset_of(&preset).and_then(|p| p.paper(cfg.variant));
            let row = Row {
                d: cfg.offset,
                method: name.to_string(),
                rank,
                variant: cfg.variant,
                staged: cfg.staged,
                changes: changes(cfg, &preset).unwrap_or_else(|| "?".into()),
                preset,
                config: describe(cfg),
                seeds: g.iter().map(|r| r.result.config.seed).collect(),
                episodes_per_seed: cfg.episodes,
                mean,
                std,
                ci,
                ci_kind,
                successes,
                episodes,
                paper,
                wall_seconds_per_step: g.iter().map(|r| r.result.summary.wall_seconds_per_step).sum::<f64>() / g.len() as f64,
                keys: g.iter().map(|r| r.key.clone()).collect(),
                rates,
            };
            (order.get(&row.preset).copied().unwrap_or(usize::MAX), row)
        })
        .collect();
    out.sort_by(|(oa, a), (ob, b)| (a.d, a.rank, oa, &a.config, &a.changes).cmp(&(b.d, b.rank, ob, &b.config, &b.changes)));
    out.into_iter().map(|(_, r)| r).collect()
}

/// Per method and offset, the row with the highest mean (ties: the first in table order),
/// and the best paper number among that method's rows at that offset.
pub fn best(rows: &[Row]) -> BTreeMap<(usize, usize), (&Row, Option<f64>)> {
    let mut out: BTreeMap<(usize, usize), (&Row, Option<f64>)> = BTreeMap::new();
    for r in rows {
        let e = out.entry((r.rank, r.d)).or_insert((r, r.paper));
        if r.mean > e.0.mean {
            e.0 = r;
        }
        e.1 = match (e.1, r.paper) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
    }
    out
}

fn pct(v: f64) -> String {
    format!("{v:.1}")
}

fn opt(v: Option<f64>) -> String {
    v.map(pct).unwrap_or_else(|| "-".into())
}

/// The markdown report: provenance, the full table, the best-per-method table, notes.
pub fn markdown(m: &Merged, rows: &[Row]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# PushT sweep report\n");
    for h in &m.grids {
        let _ = writeln!(s, "Grid `{}` (hash {}, {} cells).", h.grid, h.grid_hash, h.cells);
    }
    let eps: usize = rows.iter().map(|r| r.episodes).sum();
    let _ = writeln!(s, "{} cells, {} configurations, {eps} episodes.\n", m.records.len(), rows.len());
    let _ = writeln!(
        s,
        "Success % = mean +- sample std over seeds of each seed's success rate; 95 % CI = Student's t over seeds (Wilson's score interval on the episodes for one seed, or on the pooled episodes when all seeds agree). \
         Paper % = the paper's PushT number for the preset (its mean over seeds 42, 123, 321 with 50 episodes each); `changes` lists fields that differ from the preset.\n"
    );
    let _ = writeln!(s, "## Every configuration\n");
    let _ = writeln!(s, "| d | method | config | preset | changes | seeds | episodes/seed | success % | 95 % CI | paper % |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} +- {} | [{}, {}] ({}) | {} |",
            r.d,
            r.method,
            r.config,
            if r.preset.is_empty() { "-" } else { &r.preset },
            if r.changes.is_empty() { "-" } else { &r.changes },
            r.seeds.len(),
            r.episodes_per_seed,
            pct(r.mean),
            pct(r.std),
            pct(r.ci.0),
            pct(r.ci.1),
            r.ci_kind,
            opt(r.paper)
        );
    }
    let b = best(rows);
    let ds: Vec<usize> = {
        let mut v: Vec<usize> = rows.iter().map(|r| r.d).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let _ = writeln!(s, "\n## Best configuration per method and offset (ours / paper)\n");
    let _ = writeln!(s, "| method | {} |", ds.iter().map(|d| format!("d = {d}")).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(ds.len()));
    let mut ranks: Vec<(usize, &str)> = rows.iter().map(|r| (r.rank, r.method.as_str())).collect();
    ranks.sort_unstable();
    ranks.dedup();
    for (rank, name) in ranks {
        let cells: Vec<String> = ds
            .iter()
            .map(|d| match b.get(&(rank, *d)) {
                Some((r, p)) => format!("{} +- {} / {} ({})", pct(r.mean), pct(r.std), opt(*p), r.config),
                None => "-".into(),
            })
            .collect();
        let _ = writeln!(s, "| {name} | {} |", cells.join(" | "));
    }
    if !m.notes.is_empty() {
        let _ = writeln!(s, "\n## Notes\n");
        for n in &m.notes {
            let _ = writeln!(s, "- {n}");
        }
    }
    s
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The table as CSV, one line per configuration.
pub fn csv(rows: &[Row]) -> String {
    let mut s = String::from("d,method,variant,staged,preset,config,changes,seeds,n_seeds,episodes_per_seed,success_mean,success_std,ci_low,ci_high,ci_kind,successes,episodes,paper,wall_s_per_step\n");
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
            format!("{:.4}", r.mean),
            format!("{:.4}", r.std),
            format!("{:.4}", r.ci.0),
            format!("{:.4}", r.ci.1),
            r.ci_kind.to_string(),
            r.successes.to_string(),
            r.episodes.to_string(),
            r.paper.map(|p| format!("{p:.1}")).unwrap_or_default(),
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
        let (c, sm) = (&r.result.config, &r.result.summary);
        let fields = [
            r.key.clone(),
            r.preset.clone(),
            method(c).0.to_string(),
            describe(c),
            c.offset.to_string(),
            c.seed.to_string(),
            sm.episodes.to_string(),
            sm.successes.to_string(),
            format!("{:.4}", sm.success_rate),
            sm.mean_first_success_step.map(|v| format!("{v:.2}")).unwrap_or_default(),
            format!("{:.4}", sm.mean_final_pos_error),
            format!("{:.6}", sm.wall_seconds_per_step),
        ];
        let _ = writeln!(s, "{}", fields.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(","));
    }
    s
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

const COLORS: [&str; 7] = ["#222222", "#1f77b4", "#d62728", "#7fb3e0", "#2ca02c", "#9467bd", "#ff7f0e"];

/// Success % against offset d per method (the best row per offset, with +- std bars), our
/// numbers solid and filled, the paper's dashed and hollow: like the paper's PushT figure.
pub fn svg(rows: &[Row], title: &str) -> String {
    let (w, h) = (720.0, 420.0);
    let (left, right, top, bottom) = (60.0, 200.0, 40.0, 50.0);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let mut ds: Vec<usize> = rows.iter().map(|r| r.d).collect();
    ds.sort_unstable();
    ds.dedup();
    let (dmin, dmax) = (*ds.first().unwrap_or(&0) as f64, *ds.last().unwrap_or(&1) as f64);
    let span = if dmax > dmin { dmax - dmin } else { 1.0 };
    let x = |d: usize| if ds.len() < 2 { left + pw / 2.0 } else { left + 0.08 * pw + 0.84 * pw * (d as f64 - dmin) / span };
    let y = |v: f64| top + ph * (1.0 - v.clamp(0.0, 100.0) / 100.0);
    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#);
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{}" y="22" text-anchor="middle" font-size="14">{}</text>"#, left + pw / 2.0, xml(title));
    for k in 0..=5 {
        let v = 20.0 * k as f64;
        let _ = writeln!(s, r##"<line x1="{left}" x2="{}" y1="{1:.1}" y2="{1:.1}" stroke="#e5e5e5"/>"##, left + pw, y(v));
        let _ = writeln!(s, r#"<text x="{}" y="{:.1}" text-anchor="end">{v:.0}</text>"#, left - 6.0, y(v) + 4.0);
    }
    for &d in &ds {
        let _ = writeln!(s, r#"<text x="{:.1}" y="{}" text-anchor="middle">{d}</text>"#, x(d), top + ph + 18.0);
    }
    let _ = writeln!(s, r##"<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##);
    let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">goal offset d (env steps)</text>"#, left + pw / 2.0, h - 10.0);
    let _ = writeln!(s, r#"<text transform="translate(16 {}) rotate(-90)" text-anchor="middle">success rate (%)</text>"#, top + ph / 2.0);
    let b = best(rows);
    let mut ranks: Vec<(usize, &str)> = rows.iter().map(|r| (r.rank, r.method.as_str())).collect();
    ranks.sort_unstable();
    ranks.dedup();
    for (li, (rank, name)) in ranks.iter().enumerate() {
        let c = COLORS[rank % COLORS.len()];
        let pts: Vec<(usize, &Row, Option<f64>)> = ds.iter().filter_map(|d| b.get(&(*rank, *d)).map(|(r, p)| (*d, *r, *p))).collect();
        let ours: Vec<String> = pts.iter().map(|(d, r, _)| format!("{:.1},{:.1}", x(*d), y(r.mean))).collect();
        if ours.len() > 1 {
            let _ = writeln!(s, r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="2"/>"#, ours.join(" "));
        }
        let paper: Vec<String> = pts.iter().filter_map(|(d, _, p)| p.map(|p| format!("{:.1},{:.1}", x(*d), y(p)))).collect();
        if paper.len() > 1 {
            let _ = writeln!(s, r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="1.5" stroke-dasharray="5 4"/>"#, paper.join(" "));
        }
        for (d, r, p) in &pts {
            let (cx, cy) = (x(*d), y(r.mean));
            if r.std > 0.0 {
                let _ = writeln!(s, r#"<line x1="{cx:.1}" x2="{cx:.1}" y1="{:.1}" y2="{:.1}" stroke="{c}"/>"#, y(r.mean - r.std), y(r.mean + r.std));
            }
            let _ = writeln!(s, r#"<circle cx="{cx:.1}" cy="{cy:.1}" r="4" fill="{c}"><title>{} d={d}: {:.1} +- {:.1} % ({})</title></circle>"#, xml(name), r.mean, r.std, xml(&r.config));
            if let Some(p) = p {
                let _ = writeln!(s, r#"<circle cx="{cx:.1}" cy="{:.1}" r="4" fill="white" stroke="{c}" stroke-width="1.5"><title>paper {} d={d}: {p:.1} %</title></circle>"#, y(*p), xml(name));
            }
        }
        let ly = top + 14.0 + 20.0 * li as f64;
        let lx = left + pw + 14.0;
        let _ = writeln!(s, r#"<line x1="{lx}" x2="{}" y1="{ly}" y2="{ly}" stroke="{c}" stroke-width="2"/><circle cx="{}" cy="{ly}" r="4" fill="{c}"/>"#, lx + 24.0, lx + 12.0);
        let _ = writeln!(s, r#"<text x="{}" y="{}">{}</text>"#, lx + 30.0, ly + 4.0, xml(name));
    }
    let ly = top + 14.0 + 20.0 * ranks.len() as f64 + 10.0;
    let lx = left + pw + 14.0;
    let _ = writeln!(s, r##"<line x1="{lx}" x2="{}" y1="{ly}" y2="{ly}" stroke="#444" stroke-width="1.5" stroke-dasharray="5 4"/><circle cx="{}" cy="{ly}" r="4" fill="white" stroke="#444"/>"##, lx + 24.0, lx + 12.0);
    let _ = writeln!(s, r#"<text x="{}" y="{}">paper</text>"#, lx + 30.0, ly + 4.0);
    let _ = writeln!(s, "</svg>");
    s
}
