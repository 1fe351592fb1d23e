"""Python vs CLI on the same flat solve: the solve `hilewm bench --solves-only` times (Gaussian
CEM, top-k 30, random context / goal latents, one cost call per iteration for all envs),
called through the Python package. Usage:
  python scripts/bench_python.py [--weights W] [--envs 50] [--samples 300] [--iterations 2] [--horizon 5]
Prints one line per run; compare with the CLI's flat-solve-E{envs} figure on the same machine."""
import argparse
import json
import time

import numpy as np

import hilewm
from hilewm._hilewm import Solver

p = argparse.ArgumentParser()
p.add_argument("--weights", default=hilewm.shipped("lewm.safetensors"))
p.add_argument("--envs", type=int, default=50)
p.add_argument("--samples", type=int, default=300)
p.add_argument("--iterations", type=int, default=2)
p.add_argument("--horizon", type=int, default=5)
p.add_argument("--threads", type=int, default=None)
a = p.parse_args()

m = hilewm.load(a.weights, threads=a.threads)
rng = np.random.default_rng(0)
ctx = rng.uniform(-1, 1, (a.envs, m.latent_dim)).astype(np.float32)
goal = rng.uniform(-1, 1, (a.envs, m.latent_dim)).astype(np.float32)
s = Solver("cem", json.dumps({"samples": a.samples, "iterations": a.iterations, "topk": min(30, a.samples)}), 0)
s.configure(a.envs, a.horizon, m.block_dim)
t = time.perf_counter()
s.solve(m._m, ctx, goal)
print(f"python flat-solve-E{a.envs}: {time.perf_counter() - t:.2f} s ({a.samples} x {a.iterations} x h {a.horizon}, {m.describe()['device']})")
