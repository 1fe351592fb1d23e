"""Reading `hilewm collect` output (one safetensors file or a folder of shards) for training.

Layout per file (src/data/io.rs): `state [N,7]`, `action [N,2]` (NaN on each episode's last
row), `episode_idx`, `step_idx` [N], `ep_len`, `ep_offset` [E] (offsets local to the file),
optional `pixels [N,P,P,3]` uint8. Pixels are memory-mapped (a 2000-episode 64 px dataset is
~4 GB), everything else is read into memory.

A clip of `frames` frames at `frameskip` covers `frames * frameskip` consecutive rows of one
episode: frame k is row `start + k*frameskip`, action token k is the `frameskip` actions of rows
`start + k*frameskip ..` flattened to `[x0,y0,...]` (the upstream dataset's windowing), z-scored
per dimension with the training split's statistics, NaN -> 0.
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_NP = {"F32": np.float32, "F64": np.float64, "I64": np.int64, "U8": np.uint8}


def _read_header(path: Path):
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
    return header, 8 + n


def _open_file(path: Path, want_pixels: bool):
    header, base = _read_header(path)
    meta = header.pop("__metadata__", {}) or {}
    if meta.get("format") != "hilewm-pusht-dataset":
        raise ValueError(f"{path}: not a hilewm-pusht-dataset file (format {meta.get('format')!r})")
    cols = {}
    for name, h in header.items():
        dt = _NP.get(h["dtype"])
        if dt is None:
            raise ValueError(f"{path}: tensor {name} has unsupported dtype {h['dtype']}")
        start, end = h["data_offsets"]
        shape = tuple(h["shape"])
        if name == "pixels":
            if want_pixels:
                cols[name] = np.memmap(path, dtype=dt, mode="r", offset=base + start, shape=shape)
            continue
        cols[name] = np.fromfile(path, dtype=dt, count=int(np.prod(shape)), offset=base + start).reshape(shape)
    for need in ("state", "action", "episode_idx", "ep_len", "ep_offset"):
        if need not in cols:
            raise ValueError(f"{path}: missing tensor '{need}'")
    return cols


def dataset_files(path) -> list[Path]:
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("shard-*.safetensors"))
        if not files:
            raise ValueError(f"{p}: folder has no shard-*.safetensors files")
        return files
    if not p.exists():
        raise ValueError(f"{p}: no such dataset file or folder")
    return [p]


@dataclass
class Episode:
    id: int          # global episode index
    file: int        # which file
    offset: int      # first row in that file
    length: int


class PushTData:
    """All episodes of a dataset; `pixels(file)` gives that file's frames (memory-mapped).

    `path` is one dataset (a file or a folder of shards) or a list of them, e.g. the recordings
    of several DAgger rounds. Within one dataset the episode ids are its own (global across its
    shards); each further dataset's ids follow the previous ones', so the last episodes (what
    `split` holds out) are the last dataset's."""

    def __init__(self, path, pixels: bool = True):
        sources = list(path) if isinstance(path, (list, tuple)) else [path]
        if not sources:
            raise ValueError("no dataset given")
        self.files, self.cols, self.episodes = [], [], []
        base = 0
        for src in sources:
            eps = []
            for f in dataset_files(src):
                fi = len(self.files)
                self.files.append(f)
                c = _open_file(f, pixels)
                self.cols.append(c)
                for off, ln in zip(c["ep_offset"].tolist(), c["ep_len"].tolist()):
                    eps.append(Episode(int(c["episode_idx"][off]), fi, off, ln))
            ids = [e.id for e in eps]
            if len(set(ids)) != len(ids):
                raise ValueError(f"{src}: episode ids repeat across files")
            for e in eps:
                e.id += base
            base = max((e.id for e in eps), default=base - 1) + 1
            self.episodes += eps
        self.episodes.sort(key=lambda e: e.id)
        # first row of each file in the dataset's row order (file 0's rows, then file 1's, ...):
        # the index of per-row arrays over the whole dataset, such as cached latents
        self.file_base = np.concatenate([[0], np.cumsum([len(c["state"]) for c in self.cols])])[:-1]
        self.has_pixels = pixels and all("pixels" in c for c in self.cols)
        if pixels and not self.has_pixels:
            raise ValueError(f"{path}: dataset has no frames (collect with --image-size)")
        self.image_size = int(self.cols[0]["pixels"].shape[1]) if self.has_pixels else None

    def split(self, heldout: int):
        """(train, heldout) episode lists: the last `heldout` episode ids are held out."""
        if not 0 < heldout < len(self.episodes):
            raise ValueError(f"held-out episodes {heldout} must lie in 1..{len(self.episodes) - 1}")
        return self.episodes[:-heldout], self.episodes[-heldout:]

    def rows(self, ep: Episode) -> np.ndarray:
        """The episode's rows in the whole dataset's row order."""
        return self.file_base[ep.file] + ep.offset + np.arange(ep.length)

    def actions(self, ep: Episode) -> np.ndarray:
        return self.cols[ep.file]["action"][ep.offset:ep.offset + ep.length]

    def states(self, ep: Episode) -> np.ndarray:
        return self.cols[ep.file]["state"][ep.offset:ep.offset + ep.length]

    def frames(self, ep: Episode, rows) -> np.ndarray:
        return np.asarray(self.cols[ep.file]["pixels"][ep.offset + np.asarray(rows)])


def action_stats(data: PushTData, episodes) -> tuple[list, list]:
    """Per-dimension mean and population std over non-NaN action rows (f64 accumulation)."""
    a = np.concatenate([data.actions(e) for e in episodes]).astype(np.float64)
    a = a[~np.isnan(a).any(axis=1)]
    if len(a) == 0:
        raise ValueError("no finite actions to compute statistics from")
    return a.mean(0).tolist(), a.std(0).tolist()


def normalize_actions(a: np.ndarray, mean, std) -> np.ndarray:
    out = (a - np.asarray(mean, np.float32)) / np.asarray(std, np.float32)
    return np.nan_to_num(out, nan=0.0).astype(np.float32)


class ClipSampler:
    """Uniform clips of `frames` frames at `frameskip`, never crossing an episode end.

    A clip spans `frames * frameskip` rows: every frame with the action block that follows it.
    With `last_block=False` it spans `(frames - 1) * frameskip + 1`: the last frame is only a
    target (no objective here feeds the action block after the last frame), and its block is
    zeros. That admits episodes exactly one rollout long, as `hilewm eval --record-probes` writes.
    """

    def __init__(self, data: PushTData, episodes, frames: int, frameskip: int, mean, std, last_block: bool = True):
        self.data, self.frames_n, self.skip = data, frames, frameskip
        self.mean, self.std = mean, std
        self.last_block = last_block
        self.window = frames * frameskip if last_block else (frames - 1) * frameskip + 1
        self.eps = [e for e in episodes if e.length >= self.window]
        if not self.eps:
            raise ValueError(f"no episode has the {self.window} rows a clip needs")
        counts = np.array([e.length - self.window + 1 for e in self.eps], dtype=np.int64)
        self.cum = np.concatenate([[0], np.cumsum(counts)])
        # per episode, for gathering a batch without a Python loop
        self.ep_file = np.array([e.file for e in self.eps], dtype=np.int64)
        self.ep_offset = np.array([e.offset for e in self.eps], dtype=np.int64)
        self.ep_id = np.array([e.id for e in self.eps], dtype=np.int64)
        self.file_base = data.file_base

    def __len__(self) -> int:
        return int(self.cum[-1])

    def locate(self, i: int):
        """Clip index -> (episode, start row within the episode)."""
        j = int(np.searchsorted(self.cum, i, side="right") - 1)
        return self.eps[j], int(i - self.cum[j])

    def clip(self, i: int, pixels: bool = True):
        """One clip: `batch([i])` without its batch axis."""
        b = self.batch([i], pixels)
        out = {k: v[0] for k, v in b.items()}
        out["episode"], out["start"] = int(out["episode"]), int(out["start"])
        return out

    def batch(self, idx, pixels: bool = True):
        """The clips `idx` stacked: actions [B,F,A*skip] z-scored, states [B,F,7], episode ids and
        start rows [B], `rows` [B,F] (each frame's row in the whole dataset, files in order: the
        index into latents cached per row), frames [B,F,P,P,3] uint8; gathered with one fancy index per file (a
        Python loop over 256 clips cost ~40 ms a step, more than a GPU step)."""
        idx = np.asarray(idx, dtype=np.int64)
        j = np.searchsorted(self.cum, idx, side="right") - 1
        start = idx - self.cum[j]
        file = self.ep_file[j]
        first = self.ep_offset[j] + start  # row in its file
        window = first[:, None] + np.arange(self.window)
        frame_rows = first[:, None] + self.skip * np.arange(self.frames_n)
        b = len(idx)
        c0 = self.data.cols[0]
        # without the last block its rows (beyond the clip) stay NaN: zero tokens, as a last row's
        act = np.full((b, self.frames_n * self.skip, *c0["action"].shape[1:]), np.nan, c0["action"].dtype)
        blocks = self.window if self.last_block else self.window - 1
        states = np.empty((b, self.frames_n, *c0["state"].shape[1:]), c0["state"].dtype)
        if pixels:
            frames = np.empty((b, self.frames_n, *c0["pixels"].shape[1:]), c0["pixels"].dtype)
        for f in np.unique(file):
            sel = file == f
            cols = self.data.cols[f]
            act[sel, :blocks] = cols["action"][window[sel][:, :blocks]]
            states[sel] = cols["state"][frame_rows[sel]]
            if pixels:
                frames[sel] = cols["pixels"][frame_rows[sel].ravel()].reshape(-1, *frames.shape[1:])
        tokens = normalize_actions(act, self.mean, self.std).reshape(b, self.frames_n, -1)
        out = {"actions": tokens, "states": states, "rows": self.file_base[file][:, None] + frame_rows,
               "episode": self.ep_id[j], "start": start}
        if pixels:
            out["frames"] = frames
        return out


def block_pose(states: np.ndarray) -> np.ndarray:
    """state [..., 7] (agent x, y, block x, y, angle, agent vx, vy) -> [..., 4] x, y, cos, sin."""
    ang = states[..., 4]
    return np.stack([states[..., 2], states[..., 3], np.cos(ang), np.sin(ang)], axis=-1)
