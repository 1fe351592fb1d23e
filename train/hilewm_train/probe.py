"""Linear probe of the state from the latent: the block pose (x, y, cos angle, sin angle) and the
agent's position; least squares (tiny ridge) fitted on frames of training episodes, R^2 measured
on held-out episodes' frames. Tells whether the encoder learned where the block and the pusher
are, independent of the planner."""
from __future__ import annotations

import numpy as np
import torch

from .data import block_pose

TARGETS = ("x", "y", "cos", "sin", "agent_x", "agent_y")


def sample_rows(data, episodes, n: int, seed: int):
    """n (episode, row) pairs drawn uniformly over all rows of `episodes`, seeded."""
    lens = np.array([e.length for e in episodes])
    cum = np.concatenate([[0], np.cumsum(lens)])
    idx = np.sort(np.random.default_rng(seed).choice(int(cum[-1]), size=min(n, int(cum[-1])), replace=False))
    j = np.searchsorted(cum, idx, side="right") - 1
    return [(episodes[a], int(i - cum[a])) for a, i in zip(j, idx)]


def frames_and_poses(data, rows):
    frames = np.stack([data.frames(ep, [r])[0] for ep, r in rows])
    poses = np.stack([np.concatenate([block_pose(data.states(ep)[r]), data.states(ep)[r][:2]]) for ep, r in rows])
    return frames, poses


@torch.no_grad()
def encode(model, frames: np.ndarray, device="cpu", batch: int = 256) -> np.ndarray:
    was = model.training
    model.eval()
    out = []
    for i in range(0, len(frames), batch):
        px = torch.from_numpy(frames[i:i + batch]).to(device)
        out.append(model.encode_pixels(px).float().cpu().numpy())
    model.train(was)
    return np.concatenate(out).astype(np.float64)


def ridge_fit(z, y, ridge: float = 1e-3):
    """(W [D, K], b [K]) with y ~ z W + b: ridge regression on standardized latents (penalty
    ridge * n, the intercept unpenalized), the standardization folded into W and b."""
    mu, sd = z.mean(0), z.std(0) + 1e-8
    x = np.hstack([(z - mu) / sd, np.ones((len(z), 1))])
    reg = ridge * len(x) * np.eye(x.shape[1])
    reg[-1, -1] = 0.0
    w = np.linalg.solve(x.T @ x + reg, x.T @ y)
    return w[:-1] / sd[:, None], w[-1] - (mu / sd) @ w[:-1]


def fit_r2(z_fit, y_fit, z_test, y_test, ridge: float = 1e-3) -> dict:
    w, b = ridge_fit(z_fit, y_fit, ridge)
    pred = z_test @ w + b
    ss_res = ((pred - y_test) ** 2).sum(0)
    ss_tot = ((y_test - y_test.mean(0)) ** 2).sum(0)
    r2 = 1.0 - ss_res / ss_tot
    out = {f"r2_{k}": float(v) for k, v in zip(TARGETS, r2)}
    out["r2_mean"] = float(r2.mean())
    if y_test.shape[1] == len(TARGETS):
        # Median position errors in the targets' units (px for the state poses).
        out["block_px_med"] = float(np.median(np.linalg.norm(pred[:, 0:2] - y_test[:, 0:2], axis=1)))
        out["agent_px_med"] = float(np.median(np.linalg.norm(pred[:, 4:6] - y_test[:, 4:6], axis=1)))
    return out


class PoseProbe:
    """Fixed fit / test frames (drawn once), re-encoded with the current model on each call."""

    def __init__(self, data, train_eps, heldout_eps, n_fit: int = 2000, n_test: int = 1000, seed: int = 0):
        self.fit_frames, self.fit_pose = frames_and_poses(data, sample_rows(data, train_eps, n_fit, seed))
        self.test_frames, self.test_pose = frames_and_poses(data, sample_rows(data, heldout_eps, n_test, seed + 1))

    def __call__(self, model, device="cpu") -> dict:
        z_fit = encode(model, self.fit_frames, device)
        z_test = encode(model, self.test_frames, device)
        return fit_r2(z_fit, self.fit_pose, z_test, self.test_pose)
