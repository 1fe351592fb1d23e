//! Mutated inputs meet a clean error or correct handling: never a panic, an abort or an
//! allocation beyond a stated bound. Valid weight files and their configs, datasets, grid TOML,
//! results lines and Slurm plan files are mutated (bytes flipped, cut short, numbers in their
//! JSON / TOML replaced by extreme ones) by proptest from a fixed seed, and each mutant goes
//! through the library's reader. Its own test binary: a counting global allocator measures the
//! peak heap each mutant takes.
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Live heap bytes and their peak since the last reset.
struct Counting;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// The heap a reader may take beyond what is live before it: the inputs here are at most a few
/// hundred KB, so 64 MiB is generous for any honest reading and far below what a size field
/// taken at its word (gigabytes) would allocate.
const BOUND: usize = 64 << 20;

/// Runs `f` on one mutant: it must return (Ok or a clean Err), not panic, and stay in `BOUND`.
fn holds<T>(what: &str, f: impl FnOnce() -> hilewm::Result<T>) -> std::result::Result<(), TestCaseError> {
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    let peak = PEAK.load(Ordering::Relaxed).saturating_sub(base);
    prop_assert!(r.is_ok(), "{what}: panicked");
    if let Ok(Err(e)) = &r {
        prop_assert!(!e.to_string().is_empty(), "{what}: an error without a message");
    }
    prop_assert!(peak <= BOUND, "{what}: took {peak} bytes of heap (bound {BOUND})");
    Ok(())
}

/// The peak is process-wide: the tests of this binary run one at a time.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn runner() -> TestRunner {
    TestRunner::new_with_rng(Config { cases: 96, failure_persistence: None, ..Config::default() }, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
}

fn tmp(name: &str) -> PathBuf {
    // Cleared once per process: a recycled process id may find an earlier run's files here.
    static FRESH: std::sync::Once = std::sync::Once::new();
    let dir = std::env::temp_dir().join(format!("hilewm-property-{}", std::process::id()));
    FRESH.call_once(|| {
        let _ = std::fs::remove_dir_all(&dir);
    });
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// A mutation of bytes: some flipped, or cut short, or both.
#[derive(Clone, Debug)]
struct ByteEdit {
    flips: Vec<(usize, u8)>,
    cut: Option<usize>,
}

fn byte_edit(len: usize, focus: usize) -> impl Strategy<Value = ByteEdit> {
    // Most flips land in the first `focus` bytes (headers), the rest anywhere.
    let pos = prop_oneof![3 => 0..focus.max(1), 1 => 0..len.max(1)];
    (proptest::collection::vec((pos, any::<u8>()), 0..6), proptest::option::of(0..len.max(1))).prop_map(|(flips, cut)| ByteEdit { flips, cut })
}

fn apply(bytes: &[u8], e: &ByteEdit) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for &(i, v) in &e.flips {
        if i < b.len() {
            b[i] ^= v | 1;
        }
    }
    if let Some(c) = e.cut {
        b.truncate(c);
    }
    b
}

/// Numbers a size field could be given.
fn extreme() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("1e308".to_string()),
        Just("18446744073709551615".to_string()),
        Just("1000000000".to_string()),
        Just("30064771072".to_string()),
        Just("NaN".to_string()),
        (1u64..100_000).prop_map(|v| v.to_string()),
    ]
}

/// `text` with its `k`-th run of digits replaced by `v`.
fn replace_number(text: &str, k: usize, v: &str) -> String {
    let bytes = text.as_bytes();
    let runs: Vec<(usize, usize)> = {
        let mut runs = Vec::new();
        let mut i = 0;
        while i < bytes.len() {
            if bytes[i].is_ascii_digit() {
                let s = i;
                while i < bytes.len() && bytes[i].is_ascii_digit() {
                    i += 1;
                }
                runs.push((s, i));
            } else {
                i += 1;
            }
        }
        runs
    };
    if runs.is_empty() {
        return text.to_string();
    }
    let (s, e) = runs[k % runs.len()];
    format!("{}{v}{}", &text[..s], &text[e..])
}

#[test]
fn weight_files_and_configs() {
    let _serial = serial();
    let path = fixture("tests/fixtures/tiny/model.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    let header = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let out = tmp("weights.safetensors");
    runner()
        .run(&byte_edit(bytes.len(), header), |e| {
            let b = apply(&bytes, &e);
            std::fs::write(&out, &b).unwrap();
            holds("mutated weight file", || hilewm::model::load::LoadedWeights::load(&out))
        })
        .unwrap();
    let file = hilewm::weights::TensorFile::read(&path).unwrap();
    let config = file.metadata["config"].clone();
    runner()
        .run(&(0usize..400, extreme()), |(k, v)| {
            let mut f = file.clone();
            f.metadata.insert("config".into(), replace_number(&config, k, &v));
            f.write(&out).unwrap();
            holds(&format!("config number {k} = {v}"), || hilewm::model::load::LoadedWeights::load(&out))
        })
        .unwrap();
}

#[test]
fn datasets() {
    let _serial = serial();
    let ds_path = tmp("ds.safetensors");
    let opts = hilewm::data::CollectOptions {
        episodes: 3,
        seed: 1,
        image_size: Some(16),
        shard_episodes: 3,
        expert: hilewm::env::pusht::expert::ExpertConfig { min_steps: 10, max_steps: 15, ..Default::default() },
        progress: false,
    };
    hilewm::data::collect(&ds_path, &opts).unwrap();
    let bytes = std::fs::read(&ds_path).unwrap();
    let header = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let out = tmp("ds-mutant.safetensors");
    runner()
        .run(&byte_edit(bytes.len(), header), |e| {
            std::fs::write(&out, apply(&bytes, &e)).unwrap();
            holds("mutated dataset", || hilewm::data::read_dataset(&out))
        })
        .unwrap();
}

const GRID: &str = "name = \"g\"\nseeds = [42, 7]\nepisodes = 4\n\n[[cell]]\npreset = \"pusht-d25\"\nvariant = \"flat\"\nset = [\"low.cem.samples=8\", \"low.cem.iterations=2\", \"low.cem.topk=2\"]\n\n[[cell]]\npreset = \"pusht-d50-staged\"\nvariant = \"hilewm-c\"\n";

#[test]
fn grid_toml() {
    let _serial = serial();
    let opts = hilewm::eval::sweep::GridOptions { episodes: None, seeds: None, overrides: Default::default() };
    hilewm::eval::sweep::from_toml(GRID, "g", &opts).unwrap();
    runner()
        .run(&(0usize..40, extreme(), byte_edit(GRID.len(), GRID.len())), |(k, v, e)| {
            let text = replace_number(GRID, k, &v);
            holds(&format!("grid number {k} = {v}"), || hilewm::eval::sweep::from_toml(&text, "g", &opts))?;
            let bytes = apply(GRID.as_bytes(), &e);
            let text = String::from_utf8_lossy(&bytes);
            holds("mutated grid", || hilewm::eval::sweep::from_toml(&text, "g", &opts))
        })
        .unwrap();
}

/// Mutants of the file `src` (a number replaced, bytes flipped or cut) written to `out` and
/// read by `read`: the numbers are the first `numbers` digit runs, flips focus on the first
/// `focus` bytes.
fn file_mutants<T>(what: &str, src: &Path, out: &Path, numbers: usize, focus: usize, read: impl Fn(&Path) -> hilewm::Result<T>) {
    let text = std::fs::read_to_string(src).unwrap();
    runner()
        .run(&(0usize..numbers, extreme(), byte_edit(text.len(), focus)), |(k, v, e)| {
            std::fs::write(out, replace_number(&text, k, &v)).unwrap();
            holds(&format!("{what} number {k} = {v}"), || read(out))?;
            std::fs::write(out, apply(text.as_bytes(), &e)).unwrap();
            holds(&format!("mutated {what}"), || read(out))
        })
        .unwrap();
}

#[test]
fn results_lines() {
    let _serial = serial();
    file_mutants("results", &fixture("results/pusht/d50-s42.jsonl"), &tmp("r.jsonl"), 5000, 4000, hilewm::eval::sweep::read_results);
}

#[test]
fn slurm_plans() {
    let _serial = serial();
    let src = fixture("results/pusht/d50-s42-bf16.plan.json");
    hilewm::eval::slurm::ShardPlan::read(&src).unwrap();
    let len = std::fs::metadata(&src).unwrap().len() as usize;
    file_mutants("plan", &src, &tmp("plan.json"), 200, len, hilewm::eval::slurm::ShardPlan::read);
}
