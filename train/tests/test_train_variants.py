"""train_high.py's representation variants (the paper's appendix): fixed-stride waypoints
(N = 4, every 5 tokens), d_l = 8, and VQ macro-actions, on the tiny dataset."""
from __future__ import annotations

import json

import pytest
import torch
from safetensors import safe_open

import train_high
from hilewm_train.export import load_model
from hilewm_train.models import HiJEPA
from test_train import HIGH_ARGS, assert_same_state, run_lewm, write_dataset

# HIGH_ARGS without the d_l it sets, so a variant can choose it.
i = HIGH_ARGS.index("--macro-dim")
ARGS = HIGH_ARGS[:i] + HIGH_ARGS[i + 2:]


@pytest.fixture(scope="module")
def lewm(tmp_path_factory):
    root = tmp_path_factory.mktemp("variants")
    data = write_dataset(root / "ds")
    run_lewm(data, root / "low", 2)
    return data, root / "low" / "lewm.safetensors"


def run(lewm, r, extra, now=None, resume=False, steps=4):
    data, low = lewm
    argv = ["--run", str(r), "--threads", "1"]
    argv += ["--resume"] if resume else ["--lewm", str(low), "--data", str(data), "--steps", str(steps)] + ARGS + extra
    if now is not None:
        argv += ["--max-steps-now", str(now)]
    train_high.main(argv)
    return torch.load(r / "ckpt.pt", weights_only=False)


def evals(r):
    return [json.loads(line) for line in (r / "log.jsonl").read_text().splitlines() if '"eval"' in line]


def test_variants_set_their_fields_and_refuse_conflicts():
    def parsed(*argv):
        argv = ["--run", "r", *argv]
        return train_high.apply_variant(train_high.parser().parse_args(argv), argv)

    a = parsed("--variant", "stride-d8")
    assert (a.waypoints, a.macro_dim, a.codebook_size) == ("fixed_stride", 8, 0)
    a = parsed("--variant", "vq128", "--codebook-size", "128")
    assert (a.waypoints, a.macro_dim, a.codebook_size) == ("random_sorted", 32, 128)
    with pytest.raises(SystemExit, match="--variant stride sets --waypoints fixed_stride, but random_sorted was given"):
        parsed("--variant", "stride", "--waypoints", "random_sorted")
    with pytest.raises(SystemExit, match="sets --macro-dim 8, but 32 was given"):
        parsed("--variant", "stride-d8", "--macro-dim", "32")


def test_fixed_stride_every_5_steps_with_4_waypoints():
    tau = train_high.make_tau_for("fixed_stride")(3, torch.Generator().manual_seed(0))
    assert tau.tolist() == [[2, 7, 12, 17]] * 3  # span (N - 1) x 5 = 15, the reference's largest
    assert int(tau.max()) < train_high.CLIP_FRAMES


def test_stride_d8_run_exports_an_8_wide_macro_latent(lewm, tmp_path):
    run(lewm, tmp_path / "s", ["--variant", "stride-d8"], steps=2)
    hi = load_model(tmp_path / "s" / "hilewm.safetensors")
    g = hi.config.high.macro_encoder
    assert (g.latent_dim, g.vq) == (8, None)
    assert hi.macro_to_condition.in_features == 8
    with safe_open(str(tmp_path / "s" / "hilewm.safetensors"), framework="pt") as f:
        assert json.loads(f.metadata()["hilewm_train"])["waypoints"] == "fixed_stride"
    assert "perplexity" not in evals(tmp_path / "s")[-1]


def test_vq_run_resumes_identically_exports_its_codebook_and_reports_usage(lewm, tmp_path):
    whole = run(lewm, tmp_path / "v1", ["--variant", "vq16", "--macro-dim", "32"])
    run(lewm, tmp_path / "v2", ["--variant", "vq16"], now=2)
    resumed = run(lewm, tmp_path / "v2", [], resume=True)
    for name in HiJEPA.HIGH_MODULES:
        assert_same_state(whole["high"][name], resumed["high"][name])
    assert_same_state(whole["extra"]["decoder"], resumed["extra"]["decoder"])
    # The export holds the checkpoint's codebook and no decoder.
    cb = whole["high"]["latent_action_encoder"]["codebook.weight"]
    assert cb.shape == (16, 32)
    hi = load_model(tmp_path / "v1" / "hilewm.safetensors")
    assert hi.config.high.macro_encoder.vq.codebook_size == 16
    assert torch.equal(hi.latent_action_encoder.codebook.weight, cb)
    assert not any("decoder" in k for k in hi.state_dict())
    last = evals(tmp_path / "v1")[-1]
    assert 1.0 <= last["perplexity"] <= 16.0 and last["dead_codes"] + last["codes_used"] == 16
