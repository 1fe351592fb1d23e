"""The latent-to-pixel decoder probe (train_decoder.py, hilewm_train/decoder.py) on the tiny
dataset: resume identity, the loss falls, the predicted-latent phase and its weight, the export,
the latent cache shared with train_predictor.py, bad inputs, and the committed fixture."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train_decoder  # noqa: E402
from hilewm_train import config as C  # noqa: E402
from hilewm_train.data import ClipSampler, PushTData  # noqa: E402
from hilewm_train.decoder import (DecoderConfig, LatentDecoder, load_decoder, normalize_frames, psnr,  # noqa: E402
                                  save_decoder, ssim, to_unit)
from hilewm_train.export import randomize_, save_model  # noqa: E402
from hilewm_train.losses import chunks_between, sample_waypoints_random_sorted  # noqa: E402
from hilewm_train.models import HiJEPA, LeWM  # noqa: E402
from make_fixtures import DECODER_FIXTURES  # noqa: E402
from test_train import LENS, SIZE, assert_same_state, write_dataset  # noqa: E402
from train_predictor import load_encoder_run  # noqa: E402

FIXTURES = Path(__file__).resolve().parents[2] / "tests" / "fixtures"
ROWS = sum(map(sum, LENS))
ARGS = ["--batch", "6", "--pred-batch", "4", "--patch", "7", "--width", "16", "--depth", "1", "--heads", "2",
        "--mlp-ratio", "2", "--eval-every", "2", "--eval-clips", "8", "--ckpt-every", "1", "--export-every", "2",
        "--log-every", "1", "--threads", "1", "--lr", "1e-3"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("data") / "ds")


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A random tiny LeWM (the frozen encoder) and a Hi-LeWM on the same encoder and low level."""
    d = tmp_path_factory.mktemp("models")
    hi = HiJEPA(C.tiny())
    randomize_(hi, 3)
    lewm = LeWM(C.tiny().lewm_only())
    sd = lewm.state_dict()
    for k, v in hi.state_dict().items():
        k2 = k.replace("low_predictor.", "predictor.").replace("low_pred_proj.", "pred_proj.")
        if k2 in sd:
            sd[k2] = v
    lewm.load_state_dict(sd)
    save_model(lewm, d / "lewm.safetensors")
    save_model(hi, d / "hilewm.safetensors")
    return d / "lewm.safetensors", d / "hilewm.safetensors"


def run(dataset, models, r, steps, now=None, resume=False, extra=()):
    argv = ["--run", str(r), "--threads", "1"]
    if resume:
        argv += ["--resume"]
    else:
        argv += ["--data", str(dataset), "--encoder", str(models[0]), "--high", str(models[1]),
                 "--steps", str(steps)] + ARGS + list(extra)
    if now is not None:
        argv += ["--max-steps-now", str(now)]
    train_decoder.main(argv)
    return torch.load(r / "ckpt.pt", weights_only=False)


def records(r):
    return [json.loads(line) for line in (r / "log.jsonl").read_text().splitlines()]


def test_resume_is_identical_across_the_phase_change(dataset, models, tmp_path):
    whole = run(dataset, models, tmp_path / "a", 4, extra=["--pred-from", "2"])
    run(dataset, models, tmp_path / "b", 4, now=1, extra=["--pred-from", "2"])
    resumed = run(dataset, models, tmp_path / "b", 4, resume=True)
    assert whole["step"] == resumed["step"] == 4
    assert_same_state(whole["decoder"], resumed["decoder"])
    with pytest.raises(SystemExit, match="exists"):
        run(dataset, models, tmp_path / "a", 4)
    log = records(tmp_path / "a")
    steps = {r["step"]: r for r in log if "loss" in r}
    # phase 1 trains on encoded latents only, phase 2 adds the predicted ones with weight 0.5
    assert "loss_pred" not in steps[1] and "loss_pred" not in steps[2]
    for s in (3, 4):
        assert steps[s]["loss"] == pytest.approx(steps[s]["loss_true"] + 0.5 * steps[s]["loss_pred"], rel=1e-6)
    ev = [r for r in log if r.get("event") == "eval"]
    assert [r["step"] for r in ev] == [2, 4]
    for r in ev:
        assert np.isfinite(r["val_psnr"]) and 0 < r["val_ssim"] <= 1
        assert np.isfinite(r["val_pred_psnr"]) and np.isfinite(r["val_pred_true_psnr"])
    assert log[-1]["event"] == "done"


def test_export_loads_back_and_reproduces_the_trained_decoder(dataset, models, tmp_path):
    ck = run(dataset, models, tmp_path / "a", 2, extra=["--pred-weight", "0"])
    dec = LatentDecoder(DecoderConfig.from_json(ck["config"]))
    dec.load_state_dict(ck["decoder"])
    dec.eval()
    z = torch.randn(3, 32, generator=torch.Generator().manual_seed(0))
    got = load_decoder(tmp_path / "a" / "decoder.safetensors")
    assert got.config == DecoderConfig(32, SIZE, 7, 16, 1, 2, 2)
    with torch.no_grad():
        assert torch.equal(got(z), dec(z))
    run(dataset, models, tmp_path / "h", 2, extra=["--pred-weight", "0", "--export-dtype", "f16"])
    assert {v.dtype for v in load_file(str(tmp_path / "h" / "decoder.safetensors")).values()} == {torch.float16}
    with torch.no_grad():
        half = load_decoder(tmp_path / "h" / "decoder.safetensors")(z)
        assert (half - dec(z)).abs().max() / dec(z).abs().max() < 1e-2


def test_bf16_autocast_trains_close_to_f32(dataset, models, tmp_path):
    run(dataset, models, tmp_path / "f", 2, extra=["--pred-from", "1"])
    run(dataset, models, tmp_path / "b", 2, extra=["--pred-from", "1", "--bf16"])
    f, b = ({r["step"]: r for r in records(tmp_path / x) if "loss" in r} for x in "fb")
    for s in (1, 2):
        assert b[s]["loss"] == pytest.approx(f[s]["loss"], rel=2e-2)
        assert b[s]["loss"] != f[s]["loss"]
    assert json.loads((tmp_path / "b" / "args.json").read_text())["bf16"] is True


def test_one_step_lowers_the_loss(dataset, models):
    data = PushTData(dataset)
    z = load_encoder_run(models[0], "cpu").eval().encode_pixels(torch.from_numpy(train_decoder.frames_at(data, range(ROWS)))).detach().numpy()
    torch.manual_seed(0)
    dec = LatentDecoder(DecoderConfig(32, SIZE, 7, 16, 1, 2, 2))
    opt = torch.optim.AdamW(dec.parameters(), lr=1e-3, weight_decay=1e-4)
    rows = np.array([0, 7, 150, 300, 401, ROWS - 1])
    before = train_decoder.batch_loss(dec, data, z, rows, "cpu")["loss"]
    opt.zero_grad()
    before.backward()
    opt.step()
    with torch.no_grad():
        after = train_decoder.batch_loss(dec, data, z, rows, "cpu")["loss"]
    assert after.item() < before.item()


def test_predicted_latents_are_the_planners_first_waypoint(dataset, models):
    """The phase-2 latent is high_rollout's first waypoint from the true context latent with the
    macro of the true chunk, and its target the frame of the waypoint's row; the loss adds it
    with the given weight."""
    data = PushTData(dataset)
    hi = train_decoder.load_high(str(models[1]), load_encoder_run(models[0], "cpu"), "cpu")
    z = hi.encode_pixels(torch.from_numpy(train_decoder.frames_at(data, range(ROWS)))).numpy()
    s = ClipSampler(data, data.episodes, train_decoder.CLIP_FRAMES, 5, [0.0, 0.0], [1.0, 1.0])
    idx = np.array([0, 12, 30, 50])
    pred, rows = train_decoder.predicted_latents(hi, z, s, idx, torch.Generator().manual_seed(5), "cpu")
    b = s.batch(idx, pixels=False)
    tau = sample_waypoints_random_sorted(4, torch.Generator().manual_seed(5))[:, :2]
    chunks, lens = chunks_between(torch.from_numpy(b["actions"]), tau, 15)
    for i in range(4):
        assert rows[i] == b["rows"][i, tau[i, 1]]
        with torch.no_grad():
            m = hi.encode_macros(chunks[i:i + 1, 0], lens[i:i + 1, 0])
            want = hi.high_rollout(torch.from_numpy(z[b["rows"][i, tau[i, 0]]])[None], m[:, None, None])[0, 0, 0]
        torch.testing.assert_close(pred[i], want, rtol=1e-5, atol=1e-6)
    dec = LatentDecoder(DecoderConfig(32, SIZE, 7, 16, 1, 2, 2)).eval()
    with torch.no_grad():
        out = train_decoder.batch_loss(dec, data, z, np.array([3, 9]), "cpu", hi, s, idx, torch.Generator().manual_seed(5), 0.5)
        want_pred = torch.mean((dec(pred) - normalize_frames(torch.from_numpy(train_decoder.frames_at(data, rows)))) ** 2)
    torch.testing.assert_close(out["pred"], want_pred)
    assert out["loss"].item() == pytest.approx(out["true"].item() + 0.5 * out["pred"].item(), rel=1e-6)


def test_a_linked_latent_cache_is_reused(dataset, models, tmp_path):
    run(dataset, models, tmp_path / "a", 1, extra=["--pred-weight", "0"])
    assert any(r.get("event") == "latents" for r in records(tmp_path / "a"))
    (tmp_path / "b").mkdir()
    for name in ("latents.npy", "latents.json"):
        os.link(tmp_path / "a" / name, tmp_path / "b" / name)
    run(dataset, models, tmp_path / "b", 1, extra=["--pred-weight", "0"])
    assert not any(r.get("event") == "latents" for r in records(tmp_path / "b"))


def test_bad_inputs_are_clear_errors(dataset, models, tmp_path):
    with pytest.raises(SystemExit, match="needs --high"):
        train_decoder.main(["--run", str(tmp_path / "a"), "--data", str(dataset), "--encoder", str(models[0]),
                            "--steps", "2"] + ARGS)
    with pytest.raises(SystemExit, match="is a LeWM file"):
        run(dataset, (models[0], models[0]), tmp_path / "b", 2)
    other = tmp_path / "other.safetensors"
    hi = HiJEPA(C.tiny())
    randomize_(hi, 9)
    save_model(hi, other)
    with pytest.raises(SystemExit, match="another encoder"):
        run(dataset, (models[0], other), tmp_path / "c", 2)
    with pytest.raises(SystemExit, match="not a multiple of patch_size"):
        run(dataset, models, tmp_path / "d", 2, extra=["--patch", "6"])
    with pytest.raises(SystemExit, match="--hilewm"):
        run(dataset, models, tmp_path / "e", 2, extra=["--hilewm", "hilewm"])


def test_a_file_that_is_not_a_decoder_is_refused(models, tmp_path):
    with pytest.raises(ValueError, match="not a latent decoder config"):
        load_decoder(models[0])
    dec = LatentDecoder(DecoderConfig(32, SIZE, 7, 16, 1, 2, 2))
    save_decoder(dec, tmp_path / "d.safetensors")
    t = load_file(str(tmp_path / "d.safetensors"))
    del t["head.bias"]
    t["latent_proj.weight"] = torch.zeros(16, 8)
    meta = {"config": json.dumps(dec.config.to_json())}
    save_file(t, str(tmp_path / "bad.safetensors"), metadata=meta)
    with pytest.raises(ValueError, match=r"missing head.bias; latent_proj.weight: file \[16, 8\] != model \[16, 32\]"):
        load_decoder(tmp_path / "bad.safetensors")


def test_quality_measures():
    x = torch.rand(2, 20, 20, 3, generator=torch.Generator().manual_seed(0))
    assert ssim(x, x).tolist() == pytest.approx([1.0, 1.0])
    assert psnr(x * 0 + 0.5, x * 0 + 0.4).tolist() == pytest.approx([20.0, 20.0])
    assert ssim(x, torch.rand(2, 20, 20, 3)).max() < 0.2
    u8 = torch.randint(0, 256, (2, 4, 4, 3), dtype=torch.uint8)
    torch.testing.assert_close(to_unit(normalize_frames(u8)), u8.float() / 255.0)


@pytest.mark.parametrize("name", sorted(DECODER_FIXTURES))
def test_decoder_fixture_is_current(name):
    d = FIXTURES / name
    z = load_file(str(d / "inputs.safetensors"))["latents"]
    exp = load_file(str(d / "expected.safetensors"))["images"]
    with torch.no_grad():
        got = load_decoder(d / "model.safetensors", torch.float64)(z.double())
    assert got.shape == exp.shape
    assert ((got - exp.double()).abs().max() / exp.abs().max()).item() < 1e-6
