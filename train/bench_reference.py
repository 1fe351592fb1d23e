"""The reference way of planning on this CPU, for the side-by-side benchmark in BENCHMARKS.md.

PyTorch fp32 CEM flat solve as stable-worldmodel's `CEMSolver` runs it with batch_size 1:
envs one after another, each a batch of `--samples` candidates; per iteration sample
N(mean, std) candidates of `--horizon` action blocks (the first candidate is the mean), cost
them with the world model's rollout + terminal cost, keep the `--topk` cheapest, refit mean and
std (unbiased, as torch.std). Context and goal latents are encoded once per env before its
solve (history 1) and cached, as `get_cost` caches `emb` / `goal_emb`; encoding is timed apart.

`--impl upstream` costs candidates with stable-worldmodel's own `LeWM.rollout` + `criterion`
(needs stable-worldmodel and transformers); `--impl twin` with hilewm_train's `low_cost`
(numerically the same, see README); `auto` takes upstream when it is installed.

    /work/venv/bin/python train/bench_reference.py --envs 50 --threads 2 [--weights W]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hilewm_train as hl  # noqa: E402
from hilewm_train.export import randomize_  # noqa: E402


def make_cost_fn(impl: str, model):
    if impl == "twin":
        return lambda ctx, goal, cands: model.low_cost(ctx, goal, cands)
    from compare_upstream import to_upstream_names, upstream_cost, upstream_lewm
    c = model.config
    up = upstream_lewm(c, c.predictor, c.pred_proj).eval()
    st = {}
    for k, v in model.state_dict().items():
        for ours, theirs in ((c.low_predictor_prefix + ".", "predictor."), (c.low_pred_proj_prefix + ".", "pred_proj.")):
            if k.startswith(ours):
                k = theirs + k[len(ours):]
        if k.split(".")[0] in ("encoder", "projector", "action_encoder", "predictor", "pred_proj"):
            st[k] = v
    up.load_state_dict(to_upstream_names(st, set(up.state_dict())), strict=True)
    hist = c.predictor.num_frames
    return lambda ctx, goal, cands: upstream_cost(up, ctx, goal, cands, hist)[1]


@torch.inference_mode()
def cem_solve(cost_fn, ctx, goal, horizon, block, samples, iters, topk, gen):
    mean = torch.zeros(1, horizon, block)
    std = torch.ones(1, horizon, block)
    for _ in range(iters):
        cands = torch.randn(1, samples, horizon, block, generator=gen) * std[:, None] + mean[:, None]
        cands[:, 0] = mean
        costs = cost_fn(ctx, goal, cands)
        _, idx = torch.topk(costs, k=topk, dim=1, largest=False)
        elite = cands[0, idx[0]][None]
        mean, std = elite.mean(dim=1), elite.std(dim=1)
    return mean


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--samples", type=int, default=300)
    ap.add_argument("--iters", type=int, default=30)
    ap.add_argument("--topk", type=int, default=30)
    ap.add_argument("--horizon", type=int, default=5)
    ap.add_argument("--impl", choices=["auto", "upstream", "twin"], default="auto")
    ap.add_argument("--weights", help="a hilewm safetensors file (default: random published LeWM)")
    ap.add_argument("--preset", default="lewm-pusht")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the result here")
    args = ap.parse_args()
    if min(args.envs, args.threads, args.samples, args.iters, args.topk, args.horizon) < 1 or args.topk > args.samples:
        ap.error("envs, threads, samples, iters, horizon must be >= 1 and 1 <= topk <= samples")
    torch.set_num_threads(args.threads)
    if args.weights:
        model = hl.load_model(args.weights)
    else:
        model = hl.build(hl.preset(args.preset))
        randomize_(model, args.seed)
    model = model.float().eval()
    impl = args.impl
    if impl == "auto":
        import importlib.util
        have = importlib.util.find_spec("stable_worldmodel") and importlib.util.find_spec("transformers")
        impl = "upstream" if have else "twin"
    cost_fn = make_cost_fn(impl, model)
    c = model.config
    gen = torch.Generator().manual_seed(args.seed)
    s = c.encoder.image_size
    per_env, enc_s = [], 0.0
    for e in range(args.envs):
        px = torch.randint(0, 256, (2, s, s, 3), generator=gen, dtype=torch.uint8)
        t0 = time.perf_counter()
        with torch.inference_mode():
            lat = model.encode_pixels(px)
        enc_s += time.perf_counter() - t0
        ctx, goal = lat[:1], lat[1:]
        t0 = time.perf_counter()
        cem_solve(cost_fn, ctx, goal, args.horizon, c.block_dim, args.samples, args.iters, args.topk, gen)
        per_env.append(time.perf_counter() - t0)
        print(f"env {e}: {per_env[-1]:.3f} s", flush=True)
    total = sum(per_env)
    res = {"impl": impl, "envs": args.envs, "threads": args.threads, "samples": args.samples,
           "iters": args.iters, "topk": args.topk, "horizon": args.horizon,
           "s_per_env_solve": total / args.envs, "total_solve_s": total, "encode_s": enc_s,
           "torch": torch.__version__, "weights": args.weights or f"random {args.preset} seed {args.seed}"}
    print(f"{impl}: {res['s_per_env_solve']:.3f} s per env-solve, {total:.3f} s total for {args.envs} envs "
          f"({args.threads} threads; encoding {enc_s:.3f} s apart)")
    print(json.dumps(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
