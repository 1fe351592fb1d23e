//! What produced a results file: the model files, the episode and bank data, the binary, the
//! precision and the backend. A results file records it in its header; a resumed run must
//! match it, so one file never mixes records of different models, data or builds.
use crate::data::checksum;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Identity {
    /// Fingerprint of the model file of the hierarchical (and, without a flat model, every) cell.
    pub weights: Option<String>,
    /// Fingerprint of the flat cells' own model file, when there is one.
    pub flat_weights: Option<String>,
    /// Fingerprint of the trajectories the episodes come from.
    pub dataset: String,
    /// Fingerprint of the trajectories the macro bank is built from, when not the dataset.
    pub bank: Option<String>,
    /// `hilewm VERSION`.
    pub binary: String,
    /// The backend's `--precision` ("f32" for the simulator).
    pub precision: String,
    /// "cpu" or "gpu".
    pub backend: String,
    /// What the high level of the `weights` file is (None for a file without one, and in
    /// headers written before it was recorded): the representation table tells its variants
    /// apart by it without the model files, which stay out of the tree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high_level: Option<HighLevelKind>,
}

/// A high level in the terms the paper's representation variants differ in (`train_high.py
/// --variant`): how its training drew waypoints, the macro latent's width d_l, and the VQ
/// codebook's size.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct HighLevelKind {
    /// `random_sorted` or `fixed_stride`, as the file's training metadata records it (None
    /// when it does not).
    pub waypoints: Option<String>,
    /// d_l.
    pub macro_dim: usize,
    /// Codes of the VQ codebook; None for continuous macro latents.
    pub codebook: Option<usize>,
}

/// The metadata key `train/train_high.py` writes its run's facts under (JSON).
pub const TRAIN_METADATA: &str = "hilewm_train";

/// The [`HighLevelKind`] of the model file at `path`; None for a model without a high level.
pub fn high_level_of(path: &Path) -> Result<Option<HighLevelKind>> {
    let file = crate::weights::TensorFile::read(path)?;
    let Some(high) = crate::model::load::config_of(&file, path)?.high else { return Ok(None) };
    let waypoints = match file.metadata.get(TRAIN_METADATA) {
        None => None,
        Some(text) => {
            let v: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::config(format!("{}: its metadata '{TRAIN_METADATA}' is not JSON: {e}", path.display())))?;
            v.get("waypoints").and_then(|w| w.as_str()).map(String::from)
        }
    };
    let m = &high.macro_encoder;
    Ok(Some(HighLevelKind { waypoints, macro_dim: m.latent_dim, codebook: m.vq.as_ref().map(|q| q.codebook_size) }))
}

impl Identity {
    /// The model file the flat cells ran with: their own, else the main one.
    pub fn flat_model(&self) -> Option<&String> {
        self.flat_weights.as_ref().or(self.weights.as_ref())
    }

    /// Differences from `other`, as "field: this vs other".
    pub fn differences(&self, other: &Identity) -> Vec<String> {
        let a = serde_json::to_value(self).expect("identities serialize");
        let b = serde_json::to_value(other).expect("identities serialize");
        let (a, b) = (a.as_object().expect("an object"), b.as_object().expect("an object"));
        let absent = |v: Option<&serde_json::Value>| v.map_or("absent".to_string(), show);
        // A field one side lacks (`high_level` in an older header) differs too.
        let only_b = b.keys().filter(|k| !a.contains_key(*k));
        a.keys()
            .chain(only_b)
            .filter(|k| a.get(*k) != b.get(*k))
            .map(|k| format!("{k}: {} vs {}", absent(a.get(k)), absent(b.get(k))))
            .collect()
    }
}

/// A file and its [`fingerprint`], taken once however many re-runs read it.
#[derive(Clone, Debug)]
pub struct Fingerprinted {
    pub path: std::path::PathBuf,
    pub fingerprint: String,
}

impl Fingerprinted {
    pub fn of(path: &Path) -> Result<Self> {
        Ok(Fingerprinted { path: path.into(), fingerprint: fingerprint(path)? })
    }
}

/// The files a re-run of one recorded cell reads (`report --video`).
#[derive(Clone, Copy, Debug)]
pub struct RerunFiles<'a> {
    /// The model file the cell's variant is planned with (None: none was given or shipped).
    pub model: Option<&'a Fingerprinted>,
    pub dataset: &'a Fingerprinted,
    pub bank: Option<&'a Fingerprinted>,
}

impl Identity {
    /// Checks a re-run of a cell of this identity reads the files its records came from (the
    /// model of its kind, `flat` or hierarchical, unless it is a `simulator` cell; the
    /// dataset; the bank), so it shows that cell and not another model's episode. Refuses
    /// naming the file that differs and the fingerprint the header recorded. On success,
    /// returns a tag of those fingerprints, which names what the re-run was drawn from.
    pub fn check_rerun(&self, flat: bool, simulator: bool, files: RerunFiles) -> Result<String> {
        let mut used = Vec::new();
        if !simulator {
            let (recorded, flag) = if flat { (self.flat_model(), "--flat-weights (or --weights)") } else { (self.weights.as_ref(), "--weights") };
            let recorded = recorded.ok_or_else(|| Error::input(format!("the results header records no model file for this {} cell, so no re-run can be shown to be its", if flat { "flat" } else { "hierarchical" })))?;
            let file = files.model.ok_or_else(|| Error::input(format!("the re-run needs the model the cell ran with: give {flag}, the file of fingerprint {recorded} (the results header's)")))?;
            used.push(same_file("model file", file, recorded)?);
        }
        used.push(same_file("dataset", files.dataset, &self.dataset)?);
        match (files.bank, &self.bank) {
            (Some(b), Some(fp)) => used.push(same_file("bank dataset", b, fp)?),
            (None, None) => {}
            (Some(b), None) => return Err(Error::input(format!("bank dataset {}: the results header records no bank (it was built from the dataset); give the --dataset / --bank the cell ran with", b.path.display()))),
            (None, Some(fp)) => return Err(Error::input(format!("the results header records a bank dataset of fingerprint {fp}, and this re-run builds its bank from the dataset: give --bank (the file the cell ran with)"))),
        }
        Ok(format!("{:08x}", checksum(used.join("\n").as_bytes()) as u32))
    }
}

/// The fingerprint of `file` when it is `recorded`, else an error naming both.
fn same_file(what: &str, file: &Fingerprinted, recorded: &str) -> Result<String> {
    if file.fingerprint != recorded {
        return Err(Error::input(format!(
            "{what} {} (fingerprint {}) is not the one the results header records ({recorded}): a re-run on it would show another model's or data's episode; give the file the cell ran with",
            file.path.display(),
            file.fingerprint
        )));
    }
    Ok(file.fingerprint.clone())
}

fn show(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "none".into(),
        serde_json::Value::String(s) => s.clone(),
        o => o.to_string(),
    }
}

/// The binary's name and version.
pub fn binary() -> String {
    format!("hilewm {}", env!("CARGO_PKG_VERSION"))
}

/// A file's content fingerprint: FNV-1a of its bytes, with its length. A folder (a collected
/// dataset) is fingerprinted by every file in it, by name, in name order.
pub fn fingerprint(path: &Path) -> Result<String> {
    if path.is_dir() {
        let mut names: Vec<_> = std::fs::read_dir(path).map_err(|e| Error::io(path, e))?.filter_map(|e| e.ok()).map(|e| e.file_name()).collect();
        names.sort();
        let mut all = String::new();
        for n in names.iter().filter(|n| !n.to_string_lossy().starts_with('.')) {
            let p = path.join(n);
            if p.is_file() {
                all.push_str(&format!("{}={}\n", n.to_string_lossy(), fingerprint(&p)?));
            }
        }
        return Ok(format!("dir-{:016x}", checksum(all.as_bytes())));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let random = if marked_random(&bytes) { RANDOM_SUFFIX } else { "" };
    Ok(format!("{:016x}-{}{random}", checksum(&bytes), bytes.len()))
}

/// The end of the fingerprint of a model file `init-random` wrote, so that a results header
/// says its records ran on random weights.
const RANDOM_SUFFIX: &str = "-random";

/// Whether a file's bytes are a safetensors file with the `init-random` marker.
fn marked_random(bytes: &[u8]) -> bool {
    safetensors::SafeTensors::read_metadata(bytes).is_ok_and(|(_, m)| m.metadata().as_ref().is_some_and(|m| m.contains_key(crate::model::load::RANDOM_INIT)))
}

/// Whether a fingerprint (as a results header records it) is of random weights.
pub fn is_random(fingerprint: &str) -> bool {
    fingerprint.ends_with(RANDOM_SUFFIX)
}

/// Whether the model file at `path` holds random weights written by `init-random`.
pub fn written_by_init_random(path: &Path) -> bool {
    std::fs::read(path).is_ok_and(|b| marked_random(&b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_follow_content_and_differences_name_fields() {
        let d = std::env::temp_dir().join(format!("hilewm-identity-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let (a, b) = (d.join("a"), d.join("b"));
        std::fs::write(&a, b"same").unwrap();
        std::fs::write(&b, b"same").unwrap();
        assert_eq!(fingerprint(&a).unwrap(), fingerprint(&b).unwrap());
        std::fs::write(&b, b"other").unwrap();
        assert_ne!(fingerprint(&a).unwrap(), fingerprint(&b).unwrap());
        let id = Identity { weights: Some("w1".into()), flat_weights: None, dataset: "d".into(), bank: None, binary: binary(), precision: "f32".into(), backend: "cpu".into(), high_level: None };
        let other = Identity { weights: Some("w2".into()), backend: "gpu".into(), ..id.clone() };
        assert!(id.differences(&id).is_empty());
        assert_eq!(id.differences(&other), vec!["backend: cpu vs gpu".to_string(), "weights: w1 vs w2".to_string()]);
        let described = Identity { high_level: Some(HighLevelKind { waypoints: None, macro_dim: 8, codebook: Some(16) }), ..id.clone() };
        assert_eq!(id.differences(&described), vec![r#"high_level: absent vs {"codebook":16,"macro_dim":8,"waypoints":null}"#.to_string()]);
    }

    #[test]
    fn a_rerun_reads_the_recorded_files_or_is_refused() {
        let d = std::env::temp_dir().join(format!("hilewm-identity-rerun-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let file = |n: &str, bytes: &[u8]| {
            std::fs::write(d.join(n), bytes).unwrap();
            Fingerprinted::of(&d.join(n)).unwrap()
        };
        let (m, other, ds, bank) = (file("m", b"model"), file("o", b"other"), file("ds", b"data"), file("bank", b"bank"));
        let id = Identity { weights: Some(m.fingerprint.clone()), flat_weights: None, dataset: ds.fingerprint.clone(), bank: None, binary: binary(), precision: "f32".into(), backend: "cpu".into(), high_level: None };
        let files = RerunFiles { model: Some(&m), dataset: &ds, bank: None };
        let tag = id.check_rerun(false, false, files).unwrap();
        assert_eq!(id.check_rerun(true, false, files).unwrap(), tag, "flat cells fall back to the main model");
        let e = id.check_rerun(false, false, RerunFiles { model: Some(&other), ..files }).unwrap_err().to_string();
        assert!(e.contains("model file") && e.contains(&other.fingerprint) && e.contains(&m.fingerprint), "{e}");
        assert!(id.check_rerun(false, false, RerunFiles { model: None, ..files }).unwrap_err().to_string().contains("give --weights"));
        assert!(id.check_rerun(false, false, RerunFiles { dataset: &other, ..files }).unwrap_err().to_string().contains("dataset"));
        assert!(id.check_rerun(false, false, RerunFiles { bank: Some(&bank), ..files }).unwrap_err().to_string().contains("records no bank"));
        // A simulator cell reads no model, so it tags only its data.
        let sim = id.check_rerun(false, true, RerunFiles { model: None, ..files }).unwrap();
        assert_ne!(sim, tag);
        let with_bank = Identity { bank: Some(bank.fingerprint.clone()), ..id.clone() };
        assert!(with_bank.check_rerun(false, false, files).unwrap_err().to_string().contains("give --bank"));
        assert_ne!(with_bank.check_rerun(false, false, RerunFiles { bank: Some(&bank), ..files }).unwrap(), tag);
        let _ = std::fs::remove_dir_all(&d);
    }
}
