//! What a weight file holds, for people (`hilewm inspect`): its shards and low level, config,
//! trainable parameters per module, tensor dtypes, and whether it validates.
use super::load::ModelSource;
use super::names::{expected_tensors, param_counts};
use crate::Result;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

/// The modules of a Hi-LeWM file that its high level trains; the rest is its LeWM.
const HIGH_MODULES: [&str; 4] = ["high_predictor", "high_pred_proj", "latent_action_encoder", "macro_to_condition"];

/// A weight file described: `text` ends with the validation line, `valid` says how it went.
pub struct Inspection {
    pub text: String,
    pub valid: bool,
}

/// Reads `path` (and the files it names) and describes it.
pub fn inspect(path: &Path) -> Result<Inspection> {
    let src = ModelSource::read(path)?;
    let cfg = &src.config;
    let mut t = format!("file: {}\n", path.display());
    for shard in &src.shards {
        let _ = writeln!(t, "shard: {} (sha256 as recorded)", shard.display());
    }
    if let Some(low) = &src.low_level {
        let _ = writeln!(t, "low level: {} (sha256 {}, as recorded)", low.path.display(), low.sha256);
    }
    let _ = writeln!(t, "layout: {:?}", cfg.layout);
    if let Some(q) = cfg.high.as_ref().and_then(|h| h.macro_encoder.vq.as_ref()) {
        let _ = writeln!(t, "macro codebook (VQ): {} codes x {}", q.codebook_size, q.code_dim);
    }
    let json = serde_json::to_string_pretty(&cfg.to_json()).map_err(|e| crate::Error::Input(format!("{}: config: {e}", path.display())))?;
    let _ = writeln!(t, "config: {json}");
    t.push_str(&parameter_table(cfg));
    t.push_str(&dtype_line(&src));
    let valid = match src.validate() {
        Ok(_) => {
            t.push_str("validation: ok\n");
            true
        }
        Err(e) => {
            let _ = writeln!(t, "validation: FAILED\n{e}");
            false
        }
    };
    Ok(Inspection { text: t, valid })
}

/// Trainable parameters per module, with the high / low split of a Hi-LeWM file.
fn parameter_table(cfg: &super::config::ModelConfig) -> String {
    let counts = param_counts(&expected_tensors(cfg));
    let total: usize = counts.iter().map(|(_, c)| c).sum();
    let mut t = String::from("parameters (trainable) per module:\n");
    let mut row = |name: &str, n: usize| {
        let _ = writeln!(t, "  {name:<24} {:>12}", thousands(n));
    };
    for (m, c) in &counts {
        row(m, *c);
    }
    if cfg.high.is_some() {
        let high: usize = counts.iter().filter(|(m, _)| HIGH_MODULES.contains(&m.as_str())).map(|(_, c)| c).sum();
        row("high level (trainable)", high);
        row("low level (LeWM)", total - high);
    }
    row("total", total);
    t
}

/// "tensors: N (a F16, b F32)" over the file and its low level.
fn dtype_line(src: &ModelSource) -> String {
    let mut dtypes: BTreeMap<String, usize> = BTreeMap::new();
    let files = std::iter::once(&src.file).chain(src.low_level.as_ref().map(|l| &l.file));
    let entries: Vec<_> = files.flat_map(|f| f.tensors.values()).collect();
    for e in &entries {
        *dtypes.entry(format!("{:?}", e.dtype)).or_default() += 1;
    }
    format!("tensors: {} ({})\n", entries.len(), dtypes.iter().map(|(d, n)| format!("{n} {d}")).collect::<Vec<_>>().join(", "))
}

/// 18034478 -> "18,034,478".
fn thousands(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn thousands_are_grouped_by_commas() {
        assert_eq!(super::thousands(18034478), "18,034,478");
        assert_eq!(super::thousands(999), "999");
        assert_eq!(super::thousands(1000), "1,000");
    }
}
