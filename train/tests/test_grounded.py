"""The shipped recipe's two stages on the tiny dataset: a state-grounded encoder
(train_encoder.py), then the predictor on its frozen, cached latents (train_predictor.py)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train_encoder  # noqa: E402
import train_predictor  # noqa: E402
from hilewm_train.config import CnnConfig  # noqa: E402
from hilewm_train.data import ClipSampler, PushTData  # noqa: E402
from hilewm_train.export import load_model  # noqa: E402
from test_train import assert_same_state, write_dataset  # noqa: E402

ENC_ARGS = ["--heldout-episodes", "2", "--batch", "8", "--channels", "4,8", "--kernels", "5,3",
            "--enc-width", "16", "--proj-hidden", "32", "--pred-depth", "1", "--pred-mlp", "32",
            "--eval-every", "2", "--ckpt-every", "1", "--log-every", "1", "--probe-fit", "40",
            "--probe-test", "20", "--bn-recal-batches", "2", "--threads", "1"]
PRED_ARGS = ["--heldout-episodes", "2", "--batch", "8", "--eval-every", "2", "--eval-clips", "12",
             "--ckpt-every", "1", "--log-every", "1", "--export-every", "2", "--threads", "1"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("data") / "ds")


def run_encoder(dataset, run, steps, now=None, resume=False):
    argv = ["--run", str(run), "--threads", "1"]
    argv += ["--resume"] if resume else ["--data", str(dataset), "--steps", str(steps)] + ENC_ARGS
    if now is not None:
        argv += ["--max-steps-now", str(now)]
    train_encoder.main(argv)
    return torch.load(run / "ckpt.pt", weights_only=False)


def run_predictor(dataset, encoder, run, steps, now=None, resume=False, extra=()):
    argv = ["--run", str(run), "--threads", "1"]
    if not resume:
        argv += ["--data", str(dataset), "--steps", str(steps)] + PRED_ARGS + list(extra)
        argv += ["--encoder", str(encoder)] if encoder is not None else []
    else:
        argv += ["--resume"]
    if now is not None:
        argv += ["--max-steps-now", str(now)]
    train_predictor.main(argv)
    return torch.load(run / "ckpt.pt", weights_only=False)


def test_state_targets_scale_positions():
    s = np.array([[356.0, 156.0, 256.0, 306.0, np.pi / 2, 5.0, 7.0]], np.float32)
    t = train_encoder.state_targets(s)
    np.testing.assert_allclose(t, [[0.0, 0.5, 0.0, 1.0, 1.0, -1.0]], atol=1e-6)


def test_frame_sampler_gives_each_rows_frame_and_state(dataset):
    d = PushTData(dataset)
    s = train_encoder.FrameSampler(d, d.episodes)
    assert len(s) == sum(e.length for e in d.episodes)
    idx = np.array([5, 0, 468, 5, 300, 101])  # both files, repeats, out of order
    frames, states = s.batch(idx)
    for k, i in enumerate(idx):
        f, r = s.file[i], s.row[i]
        np.testing.assert_array_equal(frames[k], d.cols[f]["pixels"][r])
        np.testing.assert_array_equal(states[k], d.cols[f]["state"][r])


def test_encoder_stage_resumes_identically_and_writes_encoder_pt(dataset, tmp_path):
    whole = run_encoder(dataset, tmp_path / "a", 4)
    run_encoder(dataset, tmp_path / "b", 4, now=2)
    assert not (tmp_path / "b" / "encoder.pt").exists()
    resumed = run_encoder(dataset, tmp_path / "b", 4, resume=True)
    assert_same_state(whole["model"], resumed["model"])
    assert_same_state(whole["head"], resumed["head"])
    enc = torch.load(tmp_path / "a" / "encoder.pt", weights_only=False)
    assert enc["stage"] == "train_encoder" and enc["step"] == 4
    assert enc["config"]["encoder"]["kind"] == "cnn"
    log = (tmp_path / "a" / "log.jsonl").read_text()
    assert '"r2_cos"' in log and '"r2_agent_x"' in log
    with pytest.raises(SystemExit, match="not a multiple of 2"):
        train_encoder.main(["--run", str(tmp_path / "c"), "--data", str(dataset), "--steps", "1",
                            "--channels", "4,8,8", "--kernels", "3,3,3", "--heldout-episodes", "2"])


def test_predictor_stage_on_cached_latents(dataset, tmp_path):
    run_encoder(dataset, tmp_path / "enc", 2)
    enc_pt = tmp_path / "enc" / "encoder.pt"
    whole = run_predictor(dataset, enc_pt, tmp_path / "p1", 4)
    run_predictor(dataset, enc_pt, tmp_path / "p2", 4, now=2)
    resumed = run_predictor(dataset, enc_pt, tmp_path / "p2", 4, resume=True)
    assert_same_state(whole["model"], resumed["model"])
    # the cache holds every row's latent in dataset row order, as the frozen encoder gives it
    enc = torch.load(enc_pt, weights_only=False)
    m = load_model(tmp_path / "p1" / "lewm.safetensors")
    assert isinstance(m.config.encoder, CnnConfig)
    for k, v in enc["model"].items():
        if k.startswith(("encoder.", "projector.")):
            assert torch.equal(m.state_dict()[k], v), f"{k}: the frozen encoder moved"
    z = np.load(tmp_path / "p1" / "latents.npy")
    d = PushTData(dataset)
    s = ClipSampler(d, d.episodes, 4, 5, [0.0, 0.0], [1.0, 1.0])
    b = s.batch([0, len(s) - 1, 17])
    with torch.no_grad():
        m.eval()
        want = m.encode_pixels(torch.from_numpy(b["frames"].reshape(-1, *b["frames"].shape[2:]))).numpy()
    np.testing.assert_allclose(z[b["rows"].ravel()], want, rtol=1e-4, atol=1e-5)
    assert json.loads((tmp_path / "p1" / "latents.json").read_text())["rows"] == len(z)
    log = (tmp_path / "p1" / "log.jsonl").read_text()
    assert '"val_pred_over_copy"' in log and log.count('"event": "latents"') == 1
    with pytest.raises(SystemExit, match="not a train_encoder.py encoder.pt"):
        run_predictor(dataset, tmp_path / "p1" / "ckpt.pt", tmp_path / "p3", 1)


def test_predictor_stage_continues_from_an_exported_lewm(dataset, tmp_path):
    """The committed f16 checkpoint is both the frozen encoder and the start of a new run."""
    from hilewm_train.export import save_model

    run_encoder(dataset, tmp_path / "enc", 2)
    run_predictor(dataset, tmp_path / "enc" / "encoder.pt", tmp_path / "p1", 2)
    ck = tmp_path / "ck.safetensors"
    save_model(load_model(tmp_path / "p1" / "lewm.safetensors"), ck, "f16")
    start = run_predictor(dataset, None, tmp_path / "p2", 1, extra=["--encoder", str(ck), "--init-from", str(ck), "--lr", "0"])
    want = load_model(ck).state_dict()
    for k, v in start["model"].items():
        if k.startswith(("predictor.", "action_encoder.", "pred_proj.net.0", "pred_proj.net.3")):
            assert torch.equal(v, want[k]), k
    assert '"init_from"' in (tmp_path / "p2" / "log.jsonl").read_text()
    with pytest.raises(SystemExit, match="another encoder"):
        run_predictor(dataset, None, tmp_path / "p3", 1,
                      extra=["--encoder", str(tmp_path / "enc" / "encoder.pt"), "--init-from", str(ck)])
    # --adapt-to-encoder: ck's low level starts a run on the latents of another encoder
    start = run_predictor(dataset, None, tmp_path / "p4", 1, extra=["--encoder", str(tmp_path / "enc" / "encoder.pt"),
                                                                   "--init-from", str(ck), "--adapt-to-encoder", "--lr", "0"])
    enc = torch.load(tmp_path / "enc" / "encoder.pt", weights_only=False)["model"]
    for k, v in start["model"].items():
        if k.startswith(("predictor.", "action_encoder.")):
            assert torch.equal(v, want[k]), k
        if k.startswith("encoder."):
            assert torch.equal(v, enc[k]), k


def test_encoder_init_from_refines_a_lewm_files_encoder(dataset, tmp_path):
    """--init-from: the file's config and encoder start the run, its state head is the least
    squares fit of the file's latents (so step 0's probe is the file's), and bad files are named."""
    from hilewm_train.export import save_model

    run_encoder(dataset, tmp_path / "enc", 2)
    run_predictor(dataset, tmp_path / "enc" / "encoder.pt", tmp_path / "p1", 2)
    ck = tmp_path / "p1" / "lewm.safetensors"
    argv = ["--run", str(tmp_path / "r"), "--data", str(dataset), "--steps", "2", "--init-from", str(ck), "--lr", "0"]
    argv += ENC_ARGS[:4] + ENC_ARGS[16:]  # no model flags: the file's config is used
    train_encoder.main(argv)
    st = torch.load(tmp_path / "r" / "ckpt.pt", weights_only=False)
    want = load_model(ck).state_dict()
    for k, v in st["model"].items():
        if k.startswith(("encoder.", "projector.net.0")):
            assert torch.equal(v, want[k]), k
    assert st["config"] == load_model(ck).config.to_json()
    log = [json.loads(x) for x in (tmp_path / "r" / "log.jsonl").read_text().splitlines()]
    assert log[0]["init_from"] == str(ck) and log[1]["event"] == "eval" and "agent_px_med" in log[1]
    # the run starts from the ridge readout of the file's latents (lr 0: the head did not move)
    d = PushTData(dataset)
    head = torch.nn.Linear(st["config"]["projector"]["output_dim"], 6)
    train_encoder.fit_head(head, load_model(ck), train_encoder.FrameSampler(d, d.split(2)[0]), 0, 100.0, 1.0)
    assert_same_state(head.state_dict(), st["head"])
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a model")
    with pytest.raises(SystemExit, match="not a loadable model file"):
        train_encoder.main(["--run", str(tmp_path / "j"), "--data", str(dataset), "--steps", "1", "--init-from", str(junk),
                            "--heldout-episodes", "2"])


def test_fit_head_reads_a_linear_latent_exactly():
    """The ridge fit with the standardization folded into the head's weights and bias."""
    rng = np.random.default_rng(0)
    states = np.zeros((600, 7), np.float32)
    states[:, [0, 1, 2, 3]] = rng.uniform(50, 450, (600, 4))
    states[:, 4] = rng.uniform(-np.pi, np.pi, 600)
    t = train_encoder.state_targets(states)
    z = (t @ rng.normal(size=(6, 24)) * rng.uniform(0.1, 10, 24) + rng.normal(size=24)).astype(np.float32)

    class Latent(torch.nn.Module):  # "frames" are the latents themselves
        def encode_pixels(self, px):
            return px

    class Rows:
        def __len__(self):
            return len(z)

        def batch(self, idx):
            return z[idx], states[idx]

    head = torch.nn.Linear(24, 6)
    train_encoder.fit_head(head, Latent(), Rows(), 0, 100.0, 1.0, n=600)
    with torch.no_grad():
        out = head(torch.from_numpy(z)).numpy()
    np.testing.assert_allclose(out, t, atol=0.02)
    # the targets in the success test's units
    u = train_encoder.state_targets(states, 20.0, 0.349)
    np.testing.assert_allclose(u[:, [0, 1, 4, 5]], t[:, [0, 1, 4, 5]] * 5, rtol=1e-5)
    np.testing.assert_allclose(u[:, [2, 3]], t[:, [2, 3]] / 0.349, rtol=1e-5)


def test_rollout_objective_is_the_planners_rollout(dataset, tmp_path):
    """--rollout H trains on exactly what low_rollout computes (eval mode, the same windows),
    resumes identically, and logs the H-th step's error against "no change"."""
    run_encoder(dataset, tmp_path / "enc", 2)
    enc_pt = tmp_path / "enc" / "encoder.pt"
    run_predictor(dataset, enc_pt, tmp_path / "tf", 2)
    init = ["--init-from", str(tmp_path / "tf" / "lewm.safetensors"), "--rollout", "4"]
    whole = run_predictor(dataset, enc_pt, tmp_path / "r1", 4, extra=init)
    run_predictor(dataset, enc_pt, tmp_path / "r2", 4, now=2, extra=init)
    resumed = run_predictor(dataset, enc_pt, tmp_path / "r2", 4, resume=True)
    assert_same_state(whole["model"], resumed["model"])
    log = (tmp_path / "r1" / "log.jsonl").read_text()
    assert '"val_roll_over_copy"' in log
    # the objective's last predicted latent is low_rollout's, to float rounding
    m = load_model(tmp_path / "r1" / "lewm.safetensors").eval()
    g = torch.Generator().manual_seed(0)
    z0 = torch.randn(3, m.config.latent_dim, generator=g)
    act = torch.randn(3, 4, m.config.action_dim * m.config.frameskip, generator=g)
    with torch.no_grad():
        mine = train_predictor.rollout_latents(m, z0, act)
        want = m.low_rollout(z0, act[:, None])[:, 0]
    assert mine.shape == (3, 4, m.config.latent_dim)
    torch.testing.assert_close(mine[:, -1], want, rtol=0, atol=1e-6)
    # a rollout run keeps the BatchNorm statistics it trains with (nothing recalibrates them)
    tf = load_model(tmp_path / "tf" / "lewm.safetensors")
    for k in ("pred_proj.net.1.running_mean", "pred_proj.net.1.running_var"):
        assert torch.equal(m.state_dict()[k], tf.state_dict()[k]), k
    with pytest.raises(SystemExit, match="--rollout must be >= 0"):
        run_predictor(dataset, enc_pt, tmp_path / "r3", 1, extra=["--rollout", "-1"])


def test_readout_recovers_positions_from_linear_latents(dataset):
    """fit_readout: on latents that are an exact linear image of the state, reading a latent
    difference gives the position difference in units of 100 px."""
    d = PushTData(dataset, pixels=False)
    states = np.concatenate([c["state"] for c in d.cols]).astype(np.float64)
    mix = np.random.default_rng(0).normal(size=(7, 12))
    z = (states @ mix).astype(np.float32)
    r = train_predictor.fit_readout(z, d, d.episodes, seed=0, rows=200)
    assert r.shape == (12, 4)
    diff = (z[10] - z[3]) @ r
    np.testing.assert_allclose(diff, (states[10, :4] - states[3, :4]) / 100.0, atol=2e-3)


def test_state_weight_adds_the_position_error_and_logs_it_in_px(dataset, tmp_path):
    """--state-weight changes training; every rollout eval logs the px error of the positions read
    from the H-th predicted latent; a negative weight is refused."""
    run_encoder(dataset, tmp_path / "enc", 2)
    enc_pt = tmp_path / "enc" / "encoder.pt"
    roll = ["--rollout", "3"]
    plain = run_predictor(dataset, enc_pt, tmp_path / "p", 2, extra=roll)
    weighted = run_predictor(dataset, enc_pt, tmp_path / "w", 2, extra=roll + ["--state-weight", "1.0"])
    assert any(not torch.equal(v, plain["model"][k]) for k, v in weighted["model"].items())
    evals = [json.loads(l) for l in (tmp_path / "w" / "log.jsonl").read_text().splitlines() if '"eval"' in l]
    assert evals and all(l["val_roll_agent_px"] > 0 and l["val_roll_block_px"] > 0 for l in evals)
    with pytest.raises(SystemExit, match="--state-weight must be >= 0"):
        run_predictor(dataset, enc_pt, tmp_path / "bad", 1, extra=roll + ["--state-weight", "-1"])


def test_extra_data_mixes_into_every_batch_and_is_evaluated_apart(dataset, tmp_path):
    """--extra-data: a share of each batch from a second dataset (its own latent cache), its
    held-out clips logged as val_extra_*, resumable like a plain run; bad shares refused."""
    extra_ds = write_dataset(tmp_path / "extra", seed=7)
    run_encoder(dataset, tmp_path / "enc", 2)
    enc_pt = tmp_path / "enc" / "encoder.pt"
    mix = ["--extra-data", str(extra_ds), "--extra-fraction", "0.25", "--extra-heldout-episodes", "2"]
    whole = run_predictor(dataset, enc_pt, tmp_path / "m1", 4, extra=mix)
    run_predictor(dataset, enc_pt, tmp_path / "m2", 4, now=2, extra=mix)
    resumed = run_predictor(dataset, enc_pt, tmp_path / "m2", 4, resume=True)
    assert_same_state(whole["model"], resumed["model"])
    plain = run_predictor(dataset, enc_pt, tmp_path / "p", 4)
    assert any(not torch.equal(v, plain["model"][k]) for k, v in whole["model"].items()), "the extra clips change training"
    lines = [json.loads(l) for l in (tmp_path / "m1" / "log.jsonl").read_text().splitlines()]
    ev = [l for l in lines if l.get("event") == "extra_data"]
    assert len(ev) == 1 and ev[0]["fraction"] == 0.25
    evals = [l for l in lines if l.get("event") == "eval"]
    assert evals and all("val_extra_pred_over_copy" in l and "val_pred_over_copy" in l for l in evals)
    # the extra cache holds the extra dataset's rows, encoded by the same frozen encoder
    z = np.load(tmp_path / "m1" / "latents-extra.npy")
    assert len(z) == sum(len(c["state"]) for c in PushTData(extra_ds).cols)
    # several recordings are one extra dataset, cached together
    two = run_predictor(dataset, enc_pt, tmp_path / "m3", 1, extra=["--extra-data", str(extra_ds), str(dataset), "--extra-heldout-episodes", "2"])
    assert two["step"] == 1
    z3 = np.load(tmp_path / "m3" / "latents-extra.npy")
    assert len(z3) == len(z) + sum(len(c["state"]) for c in PushTData(dataset).cols)
    for bad, msg in (("1.0", "must lie in"), ("0.01", "no clip")):
        with pytest.raises(SystemExit, match=msg):
            run_predictor(dataset, enc_pt, tmp_path / f"bad{bad}", 1, extra=["--extra-data", str(extra_ds), "--extra-fraction", bad])


def test_ema_exports_the_average_of_the_trained_weights_and_resumes(dataset, tmp_path):
    """--ema D: each step the average moves (1 - D) of the way to the new weights; it is what the
    run evaluates and exports, it survives a resume exactly, and the weights themselves are
    logged beside it (raw_*); a decay outside [0, 1) is refused."""
    run_encoder(dataset, tmp_path / "enc", 2)
    enc_pt = tmp_path / "enc" / "encoder.pt"
    opts = ["--rollout", "2", "--ema", "0.75", "--lr", "1e-2"]
    whole = run_predictor(dataset, enc_pt, tmp_path / "w", 3, extra=opts)
    one = run_predictor(dataset, enc_pt, tmp_path / "r", 3, now=2, extra=opts)
    resumed = run_predictor(dataset, enc_pt, tmp_path / "r", 3, resume=True)
    assert_same_state(whole["model"], resumed["model"])
    assert_same_state(whole["ema"], resumed["ema"])
    moved = False
    for k, e in resumed["ema"].items():
        if k.startswith(("predictor.", "action_encoder.", "pred_proj.")) and e.is_floating_point():
            want = one["ema"][k] + 0.25 * (resumed["model"][k] - one["ema"][k])
            torch.testing.assert_close(e, want, rtol=0, atol=1e-7)
            moved |= not torch.equal(e, resumed["model"][k])
        else:
            assert torch.equal(e, resumed["model"][k]), f"{k}: only the trained weights are averaged"
    assert moved, "the average lags the weights"
    exported = load_model(tmp_path / "w" / "lewm.safetensors").state_dict()
    for k, e in whole["ema"].items():
        if e.is_floating_point():
            assert torch.equal(exported[k], e), f"{k}: the export is the average"
    evals = [json.loads(l) for l in (tmp_path / "w" / "log.jsonl").read_text().splitlines() if '"eval"' in l]
    assert evals and all("raw_val_roll_over_copy" in l and "val_roll_over_copy" in l for l in evals)
    with pytest.raises(SystemExit, match="--ema must lie in"):
        run_predictor(dataset, enc_pt, tmp_path / "bad", 1, extra=["--ema", "1.0"])
