//! Shared by the parity test binaries: run a backend over a committed fixture
//! (tests/fixtures/NAME, made by train/make_fixtures.py) and compare every output with the
//! float64 PyTorch one: max |a-b| / max |b| per output within the caller's tolerance, every
//! value finite (`hilewm::tensor::compare`: a NaN fails naming its position).
use hilewm::backend::forward::forward;
use hilewm::backend::WorldModel;
use hilewm::weights::TensorFile;
use hilewm::model::load::LoadedWeights;
use hilewm::tensor::{assert_close, Floor};
use std::path::{Path, PathBuf};


pub fn dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

pub fn weights(name: &str) -> LoadedWeights {
    LoadedWeights::load(dir(name).join("model.safetensors")).unwrap()
}

/// max |got - want| / max |want|, every value finite, within `tol` (else a panic naming `what`).
pub fn check_close(what: &str, got: &[f32], want: &[f32], tol: f64) -> f64 {
    let r = assert_close(what, got, want, Floor::OfScale(1.0), tol);
    eprintln!("{what}: rel err {r:.2e} (tolerance {tol:.1e})");
    r
}

/// Every expected output of fixture `name`, computed by `be`, within `tol`.
pub fn check(label: &str, name: &str, be: &mut dyn WorldModel, tol: f64) {
    let inp = TensorFile::read(dir(name).join("inputs.safetensors")).unwrap();
    let exp = TensorFile::read(dir(name).join("expected.safetensors")).unwrap();
    let got = forward(be, &inp).unwrap();
    assert_eq!(got.tensors.keys().collect::<Vec<_>>(), exp.tensors.keys().collect::<Vec<_>>(), "{label} {name}: output set");
    for (k, e) in &exp.tensors {
        if !e.is_float() {
            // Integer outputs (a VQ encoder's chosen codes) match exactly.
            let g = got.get(k).unwrap().to_i64(k).unwrap();
            assert_eq!(g, e.to_i64(k).unwrap(), "{label} {name}/{k}");
            eprintln!("{label} {name}/{k}: {} values equal", g.len());
            continue;
        }
        let (g, e) = (got.f32(k).unwrap(), e.to_f32(k).unwrap());
        assert_eq!(g.shape, e.shape, "{label} {name}/{k} shape");
        check_close(&format!("{label} {name}/{k}"), &g.data, &e.data, tol);
    }
}
