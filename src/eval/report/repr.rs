//! The representation table (the paper's appendix): the high levels of `train/repr_recipe.sh`
//! side by side, each variant's best hierarchical row at d = 50 and d = 75 beside the paper's
//! numbers and the planner's ceiling on the same protocol and start states.
//!
//! The files hold the cells of several model files, one per variant, which run the same
//! configurations; the ordinary report keys a row by its configuration, so it would pool them
//! (and refuses to). Here each model's files are merged and made rows on their own, and the
//! simulator's files once, for the ceiling. A model's variant is told from what its results
//! header records of its high level (`Identity::high_level`) or, for a header written before
//! that was recorded, from a given model file with the recorded fingerprint.
use super::ceiling;
use super::files::ReportFile;
use super::merge::{check_mergeable, has_learned, merge};
use super::rows::{best, rows_on, Row, HILEWM, HILEWM_C_STAGED};
use super::table::csv_field;
use crate::eval::identity::{is_random, HighLevelKind, Identity};
use crate::eval::sweep::ResultsFile;
use crate::{Error, Result};
use std::fmt::Write as _;

/// One of the paper's high-level designs and its PushT success % at [`OFFSETS`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperVariant {
    /// Its name in `train_high.py --variant` and `train/repr_recipe.sh`.
    pub name: &'static str,
    /// What it is, in a reader's words.
    pub what: &'static str,
    waypoints: &'static str,
    /// d_l; None: any (the VQ designs vary the number of codes, not the code width).
    macro_dim: Option<usize>,
    codebook: Option<usize>,
    pub paper: [f64; 2],
}

/// The offsets of the paper's representation table.
pub const OFFSETS: [usize; 2] = [50, 75];

/// The paper's five designs, in its order (`train_high.py`'s `VARIANTS`).
pub const VARIANTS: [PaperVariant; 5] = [
    PaperVariant { name: "reference", what: "random sorted waypoints, continuous d_l = 32", waypoints: RANDOM_SORTED, macro_dim: Some(32), codebook: None, paper: [46.0, 20.0] },
    PaperVariant { name: "stride", what: "fixed stride (every 5 steps, N = 4), continuous d_l = 32", waypoints: FIXED_STRIDE, macro_dim: Some(32), codebook: None, paper: [42.0, 20.0] },
    PaperVariant { name: "stride-d8", what: "fixed stride (every 5 steps, N = 4), continuous d_l = 8", waypoints: FIXED_STRIDE, macro_dim: Some(8), codebook: None, paper: [42.0, 20.0] },
    PaperVariant { name: "vq16", what: "random sorted waypoints, VQ with 16 codes", waypoints: RANDOM_SORTED, macro_dim: None, codebook: Some(16), paper: [38.0, 20.0] },
    PaperVariant { name: "vq128", what: "random sorted waypoints, VQ with 128 codes", waypoints: RANDOM_SORTED, macro_dim: None, codebook: Some(128), paper: [44.0, 34.0] },
];

const RANDOM_SORTED: &str = "random_sorted";
const FIXED_STRIDE: &str = "fixed_stride";

/// The paper's design a high level is, if any.
pub fn variant_of(k: &HighLevelKind) -> Option<&'static PaperVariant> {
    VARIANTS.iter().find(|v| k.waypoints.as_deref() == Some(v.waypoints) && v.macro_dim.is_none_or(|d| d == k.macro_dim) && v.codebook == k.codebook)
}

/// A high level as recorded: "fixed_stride waypoints, d_l = 8, continuous".
pub fn kind_text(k: &HighLevelKind) -> String {
    let codes = k.codebook.map_or_else(|| "continuous".to_string(), |n| format!("VQ with {n} codes"));
    format!("{} waypoints, d_l = {}, {codes}", k.waypoints.as_deref().unwrap_or("(not recorded)"), k.macro_dim)
}

/// One model's cells: its variant (None: a high level none of the paper's designs is), and
/// its rows.
struct Model {
    variant: Option<&'static PaperVariant>,
    kind: HighLevelKind,
    fingerprint: String,
    /// How the kind was known: "results header" or "model file".
    told_from: &'static str,
    files: Vec<String>,
    rows: Vec<Row>,
    notes: Vec<String>,
}

impl Model {
    fn name(&self) -> String {
        self.variant.map_or_else(|| format!("other ({})", kind_text(&self.kind)), |v| v.name.to_string())
    }

    /// Its best hierarchical row at offset `d`: the highest success among its Hi-LeWM (-C)
    /// rows there (ties: the first in table order; a configuration run at several episode
    /// counts competes with its largest run, as in the report's best table).
    fn best_at(&self, d: usize) -> Option<&Row> {
        let b = best(&self.rows);
        let mut found: Option<&Row> = None;
        for (_, (r, _)) in b.range((HILEWM, d)..=(HILEWM_C_STAGED, d)).filter(|((_, rd), _)| *rd == d) {
            if found.is_none_or(|f| r.est.mean > f.est.mean) {
                found = Some(r);
            }
        }
        found
    }
}

/// The identity of a file's header, or an error naming the file.
fn identity_of(f: &ResultsFile) -> Result<&Identity> {
    f.header.as_ref().and_then(|h| h.identity.as_ref()).ok_or_else(|| {
        Error::input(format!("{}: its header records no run identity (a version 1 file, or none at all), so no model can be told from it", f.path.display()))
    })
}

/// The files grouped by the hierarchical model their learned cells ran on, and the simulator's
/// files (no learned cell).
fn split(files: &[ResultsFile]) -> Result<(Vec<(String, Vec<&ResultsFile>)>, Vec<&ResultsFile>)> {
    let (mut models, mut simulator): (Vec<(String, Vec<&ResultsFile>)>, Vec<&ResultsFile>) = (Vec::new(), Vec::new());
    for f in files {
        if has_learned(&f.records, true) {
            return Err(Error::input(format!("{}: holds flat cells of a learned model; the representation table compares high levels: give their hierarchical cells and the simulator's", f.path.display())));
        }
        if !has_learned(&f.records, false) {
            simulator.push(f);
            continue;
        }
        let fp = identity_of(f)?.weights.clone().ok_or_else(|| Error::input(format!("{}: its header records no model file for its hierarchical cells", f.path.display())))?;
        match models.iter_mut().find(|(m, _)| *m == fp) {
            Some((_, v)) => v.push(f),
            None => models.push((fp, vec![f])),
        }
    }
    Ok((models, simulator))
}

/// Refuses files of other episodes or banks than the first's: the variants are compared on the
/// same start states (within one model, `check_mergeable` says so too).
fn check_same_data(files: &[ResultsFile]) -> Result<()> {
    let mut ids = files.iter().filter_map(|f| f.header.as_ref()?.identity.as_ref().map(|i| (f, (&i.dataset, &i.bank))));
    let Some((f0, d0)) = ids.next() else { return Ok(()) };
    match ids.find(|(_, d)| *d != d0) {
        Some((f, _)) => Err(Error::input(format!(
            "{} and {} were run on different episodes or macro banks (their headers' dataset and bank differ): the variants are compared on the same start states",
            f0.path.display(),
            f.path.display()
        ))),
        None => Ok(()),
    }
}

/// What the high level of model `fp` is: its files' header, else a known model file.
fn kind_of(fp: &str, group: &[&ResultsFile], known: &[(String, HighLevelKind)]) -> Result<(HighLevelKind, &'static str)> {
    if let Some(k) = group.iter().find_map(|f| f.header.as_ref()?.identity.as_ref()?.high_level.clone()) {
        return Ok((k, "results header"));
    }
    if let Some((_, k)) = known.iter().find(|(f, _)| f == fp) {
        return Ok((k.clone(), "model file"));
    }
    Err(Error::input(format!(
        "{}: its header does not record what its high level is (written before hilewm recorded it), and no --weights file has its model's fingerprint {fp}: give --weights, the file it ran on",
        group[0].path.display()
    )))
}

/// One model's rows from its files (beside the simulator's, for the data check).
fn model(fp: String, group: Vec<&ResultsFile>, simulator: &[&ResultsFile], known: &[(String, HighLevelKind)]) -> Result<Model> {
    let owned: Vec<ResultsFile> = group.iter().chain(simulator).map(|f| (*f).clone()).collect();
    check_mergeable(&owned)?;
    let (kind, told_from) = kind_of(&fp, &group, known)?;
    let m = merge(&owned[..group.len()]);
    let random: Vec<bool> = (0..m.records.len()).map(|i| m.on_random_weights(i)).collect();
    let rows = rows_on(&m.records, &random);
    let variant = variant_of(&kind);
    let files = group.iter().map(|f| f.path.display().to_string()).collect();
    let mut notes = m.notes.clone();
    let mut other: Vec<String> = rows.iter().filter(|r| !OFFSETS.contains(&r.d) || !(HILEWM..=HILEWM_C_STAGED).contains(&r.rank)).map(|r| format!("{} d = {}", r.method, r.d)).collect();
    other.dedup();
    if !other.is_empty() {
        notes.push(format!("rows not in this table (not a Hi-LeWM (-C) row at d = 50 or 75): {}", other.join(", ")));
    }
    Ok(Model { variant, kind, fingerprint: fp, told_from, files, rows, notes })
}

/// The models, the paper's variants first in its order (each once), then any other high level.
fn models(files: &[ResultsFile], known: &[(String, HighLevelKind)]) -> Result<(Vec<Model>, Vec<Row>, Vec<String>)> {
    check_same_data(files)?;
    let (groups, simulator) = split(files)?;
    let mut out = Vec::new();
    for (fp, group) in groups {
        let m = model(fp, group, &simulator, known)?;
        if let Some(o) = out.iter().find(|o: &&Model| o.variant.is_some() && o.variant == m.variant) {
            return Err(Error::input(format!(
                "{} and {} both hold {} cells, of two model files ({} and {}): the table has one model per variant",
                o.files[0],
                m.files[0],
                m.name(),
                o.fingerprint,
                m.fingerprint
            )));
        }
        out.push(m);
    }
    let order = |m: &Model| m.variant.and_then(|v| VARIANTS.iter().position(|x| x == v)).unwrap_or(VARIANTS.len());
    out.sort_by_key(order);
    let sim: Vec<ResultsFile> = simulator.into_iter().cloned().collect();
    let s = merge(&sim);
    Ok((out, rows_on(&s.records, &[]), s.notes))
}

/// "25.0 (5 / 20) [11.2, 46.9] (wilson)", or "not run".
fn success(r: Option<&Row>) -> String {
    r.map_or_else(|| "not run".into(), |r| format!("{:.1} ({} / {}) [{:.1}, {:.1}] ({})", r.est.mean, r.est.successes, r.est.episodes, r.est.ci.0, r.est.ci.1, r.est.ci_kind))
}

/// One line of the table per paper variant (its numbers, or "not run") and per other model.
struct Line<'a> {
    name: String,
    what: String,
    paper: Option<[f64; 2]>,
    model: Option<&'a Model>,
}

fn lines(models: &[Model]) -> Vec<Line<'_>> {
    let mut v: Vec<Line> = VARIANTS
        .iter()
        .map(|p| Line { name: p.name.into(), what: p.what.into(), paper: Some(p.paper), model: models.iter().find(|m| m.variant == Some(p)) })
        .collect();
    v.extend(models.iter().filter(|m| m.variant.is_none()).map(|m| Line { name: m.name(), what: kind_text(&m.kind), paper: None, model: Some(m) }));
    v
}

fn paper_text(p: Option<[f64; 2]>, i: usize) -> String {
    p.map_or_else(|| "-".into(), |p| format!("{:.1}", p[i]))
}

fn markdown(models: &[Model], sim: &[Row], notes: &[String]) -> String {
    let mut s = String::from("# Representation variants\n\n");
    let cells: usize = models.iter().map(|m| m.rows.iter().map(|r| r.keys.len()).sum::<usize>()).sum();
    let n = |k: usize, what: &str| format!("{k} {what}{}", if k == 1 { "" } else { "s" });
    let _ = writeln!(s, "{}, {} of theirs; {} for the ceiling.\n", n(models.len(), "model file"), n(cells, "cell"), n(sim.len(), "simulator configuration"));
    s.push_str(
        "The paper's high-level designs (its appendix), each a high level trained on the same LeWM and data, told apart by what its results header records \
         of its high level (how its training drew waypoints, d_l, the VQ codebook) or, for an older header, by the given model file with the recorded fingerprint. \
         Per variant and offset: its best Hi-LeWM (-C) row (the highest success among its rows there; a configuration run at several episode counts counts \
         its largest run), success % (k / n) with its 95 % interval by the report's one rule (pooled Wilson below 3 seeds, Student's t over the seeds from 3), \
         beside the paper's success %; \"not run\": the files hold no cell of the variant at that offset.\n\n",
    );
    let _ = writeln!(s, "## Representation variants (the paper's appendix)\n");
    let _ = writeln!(s, "| variant | high level | d = 50: success % (k / n) [95 % CI] | paper % | d = 75: success % (k / n) [95 % CI] | paper % |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    let lines = lines(models);
    for l in &lines {
        let at = |d: usize| success(l.model.and_then(|m| m.best_at(d)));
        let _ = writeln!(s, "| {} | {} | {} | {} | {} | {} |", l.name, l.what, at(OFFSETS[0]), paper_text(l.paper, 0), at(OFFSETS[1]), paper_text(l.paper, 1));
    }
    let best: Vec<(&str, &Row)> = lines.iter().flat_map(|l| OFFSETS.iter().filter_map(|&d| Some((l.name.as_str(), l.model?.best_at(d)?)))).collect();
    if !best.is_empty() {
        let _ = writeln!(s, "\n## The rows, beside the planner's ceiling\n");
        s.push_str(
            "Each row above with what it ran, beside the same protocol planned with PushT's own simulator as the world model (a staged row with the dataset's own \
             states as its subgoals: perfect high level, perfect dynamics), the same scored by the model's latent cost, and its low level alone (flat with its h_l, \
             r_l and budget). Each ceiling cell names its solver and says when it ran other start states; \"-\": no such simulator row in the files.\n\n",
        );
        let _ = writeln!(s, "| variant | d | method | config | changes | success % (k / n) | same protocol, simulator | same protocol, simulator with the model's latent cost | low level alone, simulator |");
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
        for &(name, r) in &best {
            let [same, latent, low] = ceiling::cells(sim, r);
            let changes = if r.changes.is_empty() { "-" } else { &r.changes };
            let _ = writeln!(s, "| {name} | {} | {} | {} | {changes} | {:.1} ({} / {}) | {same} | {latent} | {low} |", r.d, r.method, r.config, r.est.mean, r.est.successes, r.est.episodes);
        }
    }
    let _ = writeln!(s, "\n## What the rows ran on\n");
    let _ = writeln!(s, "| variant | model (fingerprint as recorded) | high level | told from | results files |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    for m in models {
        let random = if is_random(&m.fingerprint) { "random weights (init-random), " } else { "" };
        let _ = writeln!(s, "| {} | model {} | {random}{} | {} | {} |", m.name(), m.fingerprint, kind_text(&m.kind), m.told_from, m.files.join(", "));
    }
    let mut all: Vec<String> = models.iter().flat_map(|m| m.notes.iter().map(move |n| format!("{}: {n}", m.name()))).chain(notes.iter().map(|n| format!("simulator: {n}"))).collect();
    all.extend(starts_note(&best));
    if !all.is_empty() {
        let _ = writeln!(s, "\n## Notes\n");
        for n in all {
            let _ = writeln!(s, "- {n}");
        }
    }
    s
}

/// A note when the table's rows ran on different start states (seeds and episode counts draw
/// them from the one dataset), so their differences are not those of the variants alone.
fn starts_note(best: &[(&str, &Row)]) -> Option<String> {
    let starts = |r: &Row| format!("seeds {:?} x {} episodes", r.seeds, r.episodes_per_seed);
    let first = starts(best.first()?.1);
    best.iter().any(|(_, r)| starts(r) != first).then(|| {
        let each: Vec<String> = best.iter().map(|(n, r)| format!("{n} d = {}: {}", r.d, starts(r))).collect();
        format!("the rows ran on different start states, so they are not compared episode by episode: {}", each.join("; "))
    })
}

/// The table as CSV: one line per variant and offset ("not run" lines have no numbers).
fn csv(models: &[Model]) -> String {
    let mut s = String::from("variant,high_level,d,successes,episodes,success_mean,ci_low,ci_high,ci_kind,paper,method,config,model\n");
    for l in lines(models) {
        for (i, &d) in OFFSETS.iter().enumerate() {
            let r = l.model.and_then(|m| m.best_at(d));
            let num = |f: fn(&Row) -> String| r.map(f).unwrap_or_default();
            let fields = [
                l.name.clone(),
                l.what.clone(),
                d.to_string(),
                num(|r| r.est.successes.to_string()),
                num(|r| r.est.episodes.to_string()),
                num(|r| format!("{:.4}", r.est.mean)),
                num(|r| format!("{:.4}", r.est.ci.0)),
                num(|r| format!("{:.4}", r.est.ci.1)),
                num(|r| r.est.ci_kind.to_string()),
                l.paper.map(|p| format!("{:.1}", p[i])).unwrap_or_default(),
                num(|r| r.method.clone()),
                num(|r| r.config.clone()),
                l.model.map(|m| m.fingerprint.clone()).unwrap_or_default(),
            ];
            let _ = writeln!(s, "{}", fields.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(","));
        }
    }
    s
}

/// The files of a representation report of `files`: `report.md` (the table, its rows beside the
/// planner's ceiling, the models) and `representation.csv`. `known`: (fingerprint, high level)
/// of model files given, for headers that do not record their high level.
pub fn representation_files(files: &[ResultsFile], known: &[(String, HighLevelKind)]) -> Result<Vec<ReportFile>> {
    let (models, sim, notes) = models(files, known)?;
    if models.is_empty() {
        return Err(Error::input("no hierarchical cell of a learned model in the results files: the representation table compares the high levels' cells"));
    }
    Ok(vec![ReportFile { name: "report.md", text: markdown(&models, &sim, &notes) }, ReportFile { name: "representation.csv", text: csv(&models) }])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kind(waypoints: Option<&str>, macro_dim: usize, codebook: Option<usize>) -> HighLevelKind {
        HighLevelKind { waypoints: waypoints.map(String::from), macro_dim, codebook }
    }

    #[test]
    fn each_paper_design_is_told_from_its_waypoints_width_and_codebook() {
        let name = |k: HighLevelKind| variant_of(&k).map(|v| v.name);
        assert_eq!(name(kind(Some("random_sorted"), 32, None)), Some("reference"));
        assert_eq!(name(kind(Some("fixed_stride"), 32, None)), Some("stride"));
        assert_eq!(name(kind(Some("fixed_stride"), 8, None)), Some("stride-d8"));
        // The VQ designs vary the codes, whatever their width.
        assert_eq!(name(kind(Some("random_sorted"), 32, Some(16))), Some("vq16"));
        assert_eq!(name(kind(Some("random_sorted"), 8, Some(128))), Some("vq128"));
        // None of the paper's: another width, codebook or waypoint rule, or none recorded.
        assert_eq!(name(kind(Some("random_sorted"), 8, None)), None);
        assert_eq!(name(kind(Some("random_sorted"), 32, Some(64))), None);
        assert_eq!(name(kind(Some("fixed_stride"), 32, Some(16))), None);
        assert_eq!(name(kind(None, 32, None)), None);
        assert_eq!(kind_text(&kind(None, 32, Some(64))), "(not recorded) waypoints, d_l = 32, VQ with 64 codes");
        assert_eq!(VARIANTS.map(|v| v.paper), [[46.0, 20.0], [42.0, 20.0], [42.0, 20.0], [38.0, 20.0], [44.0, 34.0]]);
    }
}
