"""Training scripts on tiny configs: data windows, loss decrease, resume identity, exports."""
from __future__ import annotations

import contextlib
import io
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import save_file

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train_high  # noqa: E402
import train_lewm  # noqa: E402
from hilewm_train import config as C  # noqa: E402
from hilewm_train.data import ClipSampler, PushTData, action_stats, normalize_actions  # noqa: E402
from hilewm_train.export import load_model  # noqa: E402
from hilewm_train.losses import lewm_loss  # noqa: E402
from hilewm_train.models import HiJEPA, LeWM  # noqa: E402
from hilewm_train.probe import fit_r2  # noqa: E402

LENS = [[100, 93, 61], [120, 95]]  # two shard files, episodes of these lengths
SIZE = 28


def write_dataset(folder: Path, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    ep = 0
    for shard, lens in enumerate(LENS):
        n = sum(lens)
        offs = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
        action = rng.normal(0.1, 0.3, (n, 2)).astype(np.float32)
        action[offs + np.array(lens) - 1] = np.nan
        ep_idx = np.concatenate([np.full(l, ep + i) for i, l in enumerate(lens)]).astype(np.int64)
        step = np.concatenate([np.arange(l) for l in lens]).astype(np.int64)
        state = rng.uniform(50, 450, (n, 7)).astype(np.float32)
        state[:, 4] = rng.uniform(0, 2 * np.pi, n)
        save_file({
            "state": state, "action": action, "episode_idx": ep_idx, "step_idx": step,
            "ep_len": np.array(lens, np.int64), "ep_offset": offs,
            "action_mean": np.zeros(2, np.float32), "action_std": np.ones(2, np.float32),
            "pixels": rng.integers(0, 256, (n, SIZE, SIZE, 3), dtype=np.uint8),
        }, str(folder / f"shard-{shard:05d}.safetensors"), metadata={"format": "hilewm-pusht-dataset", "version": "1"})
        ep += len(lens)
    return folder


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("data") / "ds")


def test_reader_and_split(dataset):
    d = PushTData(dataset)
    assert [e.id for e in d.episodes] == [0, 1, 2, 3, 4]
    assert [e.length for e in d.episodes] == [100, 93, 61, 120, 95]
    train, held = d.split(2)
    assert [e.id for e in held] == [3, 4] and len(train) == 3
    with pytest.raises(ValueError, match="held-out"):
        d.split(5)
    mean, std = action_stats(d, train)
    a = np.concatenate([d.actions(e) for e in train])
    a = a[~np.isnan(a).any(1)].astype(np.float64)
    np.testing.assert_allclose(mean, a.mean(0))
    np.testing.assert_allclose(std, a.std(0))


def test_several_datasets_read_as_one(dataset, tmp_path):
    """A list of datasets (DAgger rounds): each one's ids follow the previous one's, so ids stay
    unique and the held-out episodes are the last dataset's; rows keep each file's content."""
    other = write_dataset(tmp_path / "other", seed=3)
    d = PushTData([dataset, other])
    assert [e.id for e in d.episodes] == list(range(10))
    assert len(d.files) == 2 * len(PushTData(dataset).files)
    train, held = d.split(5)
    assert {d.files[e.file].parent for e in held} == {other}
    one = PushTData(other)
    for a, b in zip(held, one.episodes):
        np.testing.assert_array_equal(d.states(a), one.states(b))
    with pytest.raises(ValueError, match="no dataset"):
        PushTData([])


def test_not_a_dataset(tmp_path):
    p = tmp_path / "x.safetensors"
    save_file({"a": np.zeros(2, np.float32)}, str(p))
    with pytest.raises(ValueError, match="not a hilewm-pusht-dataset"):
        PushTData(p)
    with pytest.raises(ValueError, match="no such"):
        PushTData(tmp_path / "missing")


@pytest.mark.parametrize("frames,last_block", [(4, True), (18, True), (6, False)])
def test_sampler_never_crosses_episodes(dataset, frames, last_block):
    d = PushTData(dataset)
    mean, std = [0.1, 0.1], [0.3, 0.3]
    s = ClipSampler(d, d.episodes, frames, 5, mean, std, last_block=last_block)
    window = frames * 5 if last_block else (frames - 1) * 5 + 1
    assert len(s) == sum(max(0, e.length - window + 1) for e in d.episodes)
    seen = set()
    for i in range(len(s)):
        ep, start = s.locate(i)
        assert 0 <= start and start + window <= ep.length
        seen.add((ep.id, start))
        if i % 7 == 0:
            c = s.clip(i)
            rows = start + 5 * np.arange(frames)
            np.testing.assert_array_equal(c["states"], d.states(ep)[rows])
            np.testing.assert_array_equal(c["frames"], d.frames(ep, rows))
            blocks = frames if last_block else frames - 1
            want = normalize_actions(d.actions(ep)[start:start + 5 * blocks], mean, std).reshape(blocks, 10)
            np.testing.assert_array_equal(c["actions"][:blocks], want)
            if not last_block:  # the last frame is only a target: no block after it
                np.testing.assert_array_equal(c["actions"][-1], np.zeros(10, np.float32))
            assert np.isfinite(c["actions"]).all()
    assert len(seen) == len(s)  # every valid window exactly once
    # a batch (both files, repeats, any order) is the clips stacked, with and without pixels
    idx = np.random.default_rng(0).integers(0, len(s), 40)
    for pixels in (True, False):
        b = s.batch(idx, pixels)
        clips = [s.clip(int(i), pixels) for i in idx]
        assert sorted(b) == sorted(clips[0])
        for k in b:
            want = np.stack([np.asarray(c[k]) for c in clips])
            assert b[k].dtype == want.dtype, k
            np.testing.assert_array_equal(b[k], want)


def tiny_lewm_config():
    c = C.tiny().lewm_only()
    c.encoder = C.VitConfig(SIZE, 7, 32, 1, 2, 64)
    c.predictor.dropout = 0.1
    return c


def test_one_step_lowers_loss():
    torch.manual_seed(0)
    model = LeWM(tiny_lewm_config()).train()
    frames = torch.randn(8, 4, 3, SIZE, SIZE)
    actions = torch.randn(8, 4, 10)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-3)

    def loss():
        torch.manual_seed(1)
        return lewm_loss(model, frames, actions, 0.09, torch.Generator().manual_seed(2))["loss"]

    before = loss()
    opt.zero_grad()
    before.backward()
    opt.step()
    with torch.no_grad():
        after = loss()
    assert after.item() < before.item()


LEWM_ARGS = ["--heldout-episodes", "2", "--batch", "4", "--patch", "7", "--enc-layers", "1", "--enc-width", "32",
             "--enc-heads", "2", "--enc-mlp", "64", "--pred-depth", "1", "--pred-heads", "2", "--pred-dim-head", "16",
             "--pred-mlp", "64", "--proj-hidden", "64", "--eval-every", "2", "--eval-clips", "6",
             "--probe-fit", "40", "--probe-test", "20", "--ckpt-every", "1", "--export-every", "2", "--log-every", "1",
             "--bn-recal-batches", "2", "--bn-recal-batch", "8"]


def run_lewm(dataset, run, steps, now=None, resume=False, extra=()):
    argv = ["--run", str(run), "--threads", "1"]
    argv += ["--resume"] if resume else ["--data", str(dataset), "--steps", str(steps)] + LEWM_ARGS + list(extra)
    if now is not None:
        argv += ["--max-steps-now", str(now)]
    train_lewm.main(argv)
    return torch.load(run / "ckpt.pt", weights_only=False)


def assert_same_state(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_lewm_resume_identical_and_export(dataset, tmp_path):
    whole = run_lewm(dataset, tmp_path / "a", 4)
    run_lewm(dataset, tmp_path / "b", 4, now=2)
    resumed = run_lewm(dataset, tmp_path / "b", 4, resume=True)
    assert whole["step"] == resumed["step"] == 4
    assert_same_state(whole["model"], resumed["model"])
    # the export is the trained model, loadable by the twin with its config and action stats
    m = load_model(tmp_path / "a" / "lewm.safetensors")
    assert isinstance(m, LeWM) and m.config.action_stats is not None
    assert m.config.encoder.image_size == SIZE and m.config.predictor.dropout == 0.1
    sd = m.state_dict()
    for k, v in whole["model"].items():
        if k.endswith(("running_mean", "running_var")):
            assert not torch.equal(sd[k], v), f"{k}: BatchNorm statistics were not recalibrated"
        elif not k.endswith("num_batches_tracked"):
            assert torch.equal(sd[k], v), k
    log = (tmp_path / "a" / "log.jsonl").read_text()
    assert '"val_pred"' in log and '"r2_mean"' in log
    with pytest.raises(SystemExit, match="exists"):
        run_lewm(dataset, tmp_path / "a", 4)


HIGH_ARGS = ["--heldout-episodes", "2", "--batch", "4", "--high-depth", "1", "--high-heads", "2",
             "--high-dim-head", "16", "--high-mlp", "64", "--macro-dim", "8", "--eval-every", "2",
             "--eval-clips", "6", "--ckpt-every", "1", "--export-every", "2", "--log-every", "1", "--phases", "0", "3",
             "--bn-recal-batches", "2"]


@pytest.mark.parametrize("waypoints", ["random_sorted", "fixed_stride"])
def test_high_resume_identical_and_export(dataset, tmp_path, waypoints):
    run_lewm(dataset, tmp_path / "low", 2)
    lewm = tmp_path / "low" / "lewm.safetensors"

    def run(r, now=None, resume=False):
        argv = ["--run", str(r), "--threads", "1"]
        argv += ["--resume"] if resume else ["--lewm", str(lewm), "--data", str(dataset), "--steps", "4",
                                             "--waypoints", waypoints] + HIGH_ARGS
        if now is not None:
            argv += ["--max-steps-now", str(now)]
        train_high.main(argv)
        return torch.load(r / "ckpt.pt", weights_only=False)

    whole = run(tmp_path / "h1")
    run(tmp_path / "h2", now=2)
    resumed = run(tmp_path / "h2", resume=True)
    for name in HiJEPA.HIGH_MODULES:
        assert_same_state(whole["high"][name], resumed["high"][name])
    hi = load_model(tmp_path / "h1" / "hilewm.safetensors")
    low = load_model(lewm)
    assert isinstance(hi, HiJEPA)
    # the LeWM parts are the frozen LeWM's, renamed; the high level is the trained one
    for (k, v) in low.predictor.state_dict().items():
        assert torch.equal(hi.low_predictor.state_dict()[k], v), k
    for (k, v) in low.projector.state_dict().items():
        assert torch.equal(hi.projector.state_dict()[k], v), k
    for (k, v) in whole["high"]["high_predictor"].items():
        assert torch.equal(hi.high_predictor.state_dict()[k], v), k
    assert torch.equal(hi.high_pred_proj.net[0].weight, whole["high"]["high_pred_proj"]["net.0.weight"])
    check_eval_high(tmp_path / "h1", lewm)


def check_eval_high(run, lewm):
    """eval_high.py on a run's final export reproduces the run's last held-out evaluation (the
    export is the deployed model, its BatchNorm statistics already recomputed); a file without
    a high level is refused."""
    import json

    import eval_high

    last = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines() if '"eval"' in line][-1]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        eval_high.main(["--run", str(run), "--weights", str(run / "hilewm.safetensors")])
    got = json.loads(out.getvalue())
    for k in ("val_loss", "val_copy", "val_loss_over_copy"):
        assert got[k] == pytest.approx(last[k], rel=1e-6), k
    with pytest.raises(SystemExit, match="no high level"):
        eval_high.main(["--run", str(run), "--weights", str(lewm)])


def test_probe_r2_linear_and_noise():
    rng = np.random.default_rng(0)
    y = rng.normal(size=(600, 4))
    z = np.hstack([y @ rng.normal(size=(4, 12)), rng.normal(size=(600, 4))])
    r = fit_r2(z[:400], y[:400], z[400:], y[400:])
    assert r["r2_mean"] > 0.99
    r = fit_r2(rng.normal(size=(400, 16)), y[:400], rng.normal(size=(200, 16)), y[400:])
    assert r["r2_mean"] < 0.1


def test_recalibrated_bn_statistics_are_the_batch_averages():
    torch.manual_seed(0)
    model = LeWM(tiny_lewm_config())
    batches = [(torch.randn(4, 4, 3, SIZE, SIZE), torch.randn(4, 4, 10)) for _ in range(3)]
    from hilewm_train.training import recalibrate_lewm
    recalibrate_lewm(model, batches)
    model.eval()
    with torch.no_grad():
        h = torch.cat([model.projector.net[0](model.encoder.embed(f.flatten(0, 1))) for f, _ in batches])
    bn = model.projector.net[1]
    torch.testing.assert_close(bn.running_mean, h.mean(0), rtol=1e-5, atol=1e-6)
    # the average of per-batch unbiased variances (equal batch sizes)
    v = torch.stack([h[i * 16:(i + 1) * 16].var(0) for i in range(3)]).mean(0)
    torch.testing.assert_close(bn.running_var, v, rtol=1e-4, atol=1e-6)
    assert bn.momentum == 0.1 and not bn.training


def test_lewm_reschedule_on_resume(dataset, tmp_path):
    run_lewm(dataset, tmp_path / "r", 6, now=2)
    train_lewm.main(["--run", str(tmp_path / "r"), "--resume", "--reschedule-steps", "3", "--threads", "1"])
    s = torch.load(tmp_path / "r" / "ckpt.pt", weights_only=False)
    assert s["step"] == 3 and s["args"]["steps"] == 3
    assert '"rescheduled": true' in (tmp_path / "r" / "log.jsonl").read_text()
    with pytest.raises(SystemExit, match="before the checkpoint"):
        train_lewm.main(["--run", str(tmp_path / "r"), "--resume", "--reschedule-steps", "1"])


def test_lewm_init_from_starts_a_new_schedule(dataset, tmp_path):
    first = run_lewm(dataset, tmp_path / "a", 2)
    # one step at lr 0 leaves the weights as loaded (BatchNorm statistics still move in train mode)
    start = run_lewm(dataset, tmp_path / "b", 1, extra=["--init-from", str(tmp_path / "a"), "--lr", "0"])
    assert start["step"] == 1 and start["sched"]["last_epoch"] == 1
    for k, v in first["model"].items():
        if not k.endswith(("running_mean", "running_var", "num_batches_tracked")):
            assert torch.equal(start["model"][k], v), k
    assert '"init_from"' in (tmp_path / "b" / "log.jsonl").read_text()
    with pytest.raises(SystemExit, match="does not exist"):
        run_lewm(dataset, tmp_path / "c", 1, extra=["--init-from", str(tmp_path / "none")])
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(SystemExit, match="not a readable checkpoint"):
        run_lewm(dataset, tmp_path / "e", 1, extra=["--init-from", str(tmp_path / "junk.pt")])
    with pytest.raises(SystemExit, match="does not fit"):
        run_lewm(dataset, tmp_path / "d", 1, extra=["--init-from", str(tmp_path / "a"), "--enc-layers", "2"])


def test_a_device_that_is_not_there_is_a_clear_error(dataset, tmp_path):
    from hilewm_train.training import select_device

    assert select_device("cpu", 1) == torch.device("cpu")
    with pytest.raises(SystemExit, match="--device gpu0"):
        select_device("gpu0", 1)
    if not torch.cuda.is_available():
        with pytest.raises(SystemExit, match="no CUDA device"):
            run_lewm(dataset, tmp_path / "r", 1, extra=["--device", "cuda"])
