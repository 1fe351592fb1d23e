//! Shared by the parity test binaries: run a backend over a committed fixture
//! (tests/fixtures/NAME, made by train/make_fixtures.py) and compare every output with the
//! float64 PyTorch one: max |a-b| / max |b| per output <= 1e-4.
use hilewm::backend::forward::forward;
use hilewm::backend::WorldModel;
use hilewm::weights::TensorFile;
use hilewm::model::load::LoadedWeights;
use std::path::{Path, PathBuf};

pub const TOL: f32 = 1e-4;

pub fn dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

pub fn weights(name: &str) -> LoadedWeights {
    LoadedWeights::load(dir(name).join("model.safetensors")).unwrap()
}

pub fn rel(a: &[f32], b: &[f32]) -> f32 {
    let num = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
    let den = b.iter().map(|y| y.abs()).fold(0.0, f32::max);
    num / den.max(1e-30)
}

/// Every expected output of fixture `name`, computed by `be`, within `TOL`.
pub fn check(label: &str, name: &str, be: &mut dyn WorldModel) {
    let inp = TensorFile::read(dir(name).join("inputs.safetensors")).unwrap();
    let exp = TensorFile::read(dir(name).join("expected.safetensors")).unwrap();
    let got = forward(be, &inp).unwrap();
    assert_eq!(got.tensors.keys().collect::<Vec<_>>(), exp.tensors.keys().collect::<Vec<_>>(), "{label} {name}: output set");
    for (k, e) in &exp.tensors {
        let (g, e) = (got.f32(k).unwrap(), e.to_f32(k).unwrap());
        assert_eq!(g.shape, e.shape, "{label} {name}/{k} shape");
        let r = rel(&g.data, &e.data);
        eprintln!("{label} {name}/{k}: rel err {r:.2e}");
        assert!(r <= TOL, "{label} {name}/{k}: rel err {r:.3e} > {TOL:e}");
    }
}
