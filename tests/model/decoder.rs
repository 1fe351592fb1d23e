//! The latent decoder probe (src/model/decoder.rs) against PyTorch float64 on the committed
//! fixture tests/fixtures/tiny-decoder (train/make_fixtures.py), and its file checks.
use crate::fixture_support;
use crate::parity::CPU_TOL;
use hilewm::model::decoder::Decoder;
use hilewm::weights::{Entry, TensorFile};

fn fixture() -> std::path::PathBuf {
    fixture_support::dir("tiny-decoder")
}

#[test]
fn decoder_matches_pytorch() {
    let dec = Decoder::load(fixture().join("model.safetensors")).unwrap();
    let z = TensorFile::read(fixture().join("inputs.safetensors")).unwrap().f32("latents").unwrap();
    let want = TensorFile::read(fixture().join("expected.safetensors")).unwrap().f32("images").unwrap();
    let got = dec.forward(&z.data, z.shape[0]).unwrap();
    let s = dec.config.image_size;
    assert_eq!(want.shape, vec![z.shape[0], s, s, 3]);
    fixture_support::check_close("cpu tiny-decoder/images", &got, &want.data, CPU_TOL);
    assert!(dec.forward(&z.data[1..], z.shape[0]).unwrap_err().to_string().contains("decoder latents: expected shape [3, 32]"));
}

#[test]
fn a_world_model_file_is_not_a_decoder() {
    let err = Decoder::load(fixture_support::dir("tiny").join("model.safetensors")).unwrap_err().to_string();
    assert!(err.contains("is not a usable latent decoder file") && err.contains("not \"latent_decoder\""), "{err}");
    // and the world model loader names a decoder file for what it is
    let err = hilewm::model::load::LoadedWeights::load(fixture().join("model.safetensors")).err().unwrap().to_string();
    assert!(err.contains("is a latent decoder file") && err.contains("--decoder"), "{err}");
}

#[test]
fn missing_and_misshaped_tensors_are_each_named() {
    let mut f = TensorFile::read(fixture().join("model.safetensors")).unwrap();
    f.tensors.remove("head.bias");
    f.insert("latent_proj.weight", Entry::from_f32(vec![24, 16], &[0.0; 24 * 16]));
    f.insert("extra.weight", Entry::from_f32(vec![2], &[0.0; 2]));
    let dir = std::env::temp_dir().join(format!("hilewm-decoder-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("bad.safetensors");
    f.write(&p).unwrap();
    let err = Decoder::load(&p).unwrap_err().to_string();
    assert!(err.contains("(3 problems)"), "{err}");
    assert!(err.contains("missing: 'head.bias' [147]"), "{err}");
    assert!(err.contains("wrong shape: 'latent_proj.weight' is [24, 16], expected [24, 32]"), "{err}");
    assert!(err.contains("unexpected: 'extra.weight'"), "{err}");
}

#[test]
fn a_decoder_for_other_latents_or_frames_is_refused() {
    let dec = Decoder::load(fixture().join("model.safetensors")).unwrap();
    dec.check_fits(32, 28, "the model").unwrap();
    let err = dec.check_fits(192, 28, "M.safetensors").unwrap_err().to_string();
    assert!(err.contains("the decoder decodes 32-dim latents, but M.safetensors has 192-dim latents"), "{err}");
    let err = dec.check_fits(32, 64, "M").unwrap_err().to_string();
    assert!(err.contains("draws 28 px images, but M encodes 64 px frames"), "{err}");
}
