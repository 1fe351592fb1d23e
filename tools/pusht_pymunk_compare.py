"""Compare hilewm's rapier PushT with a pymunk build of the reference env on the same pushes.

Usage (venv with pymunk, numpy, safetensors):
    hilewm collect --episodes 30 --seed 1 --out /tmp/cmp.safetensors
    python tools/pusht_pymunk_compare.py --hilewm target/debug/hilewm --data /tmp/cmp.safetensors

A push = a dataset row where the expert is in contact with the block, plus the next K actions.
Both simulators are set to the row's state (the reference's _set_state, extra substep
included) and run the same K actions open loop; per-step block displacements are compared.
The pymunk side re-creates the reference's setup (gym-pusht / stable-worldmodel PushT):
segment walls of radius 2, kinematic agent, T with mass 1, moment 3000, centre of gravity
(0, 45), damping 0, default iterations, PD k_p=100 k_v=20, 10 substeps of 0.01 s, relative
actions (target = agent + 100 a).
"""
import argparse
import math
import os
import subprocess
import tempfile

import numpy as np
import pymunk
from safetensors.numpy import load_file, save_file


class RefPushT:
    def __init__(self):
        self.space = pymunk.Space()
        self.space.gravity = 0, 0
        self.space.damping = 0
        for a, b in [((5, 506), (5, 5)), ((5, 5), (506, 5)), ((506, 5), (506, 506)), ((5, 506), (506, 506))]:
            self.space.add(pymunk.Segment(self.space.static_body, a, b, 2))
        self.agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.agent.position = (256, 400)
        self.space.add(self.agent, pymunk.Circle(self.agent, 15))
        v1 = [(-60, 30), (60, 30), (60, 0), (-60, 0)]
        v2 = [(-15, 30), (-15, 120), (15, 120), (15, 30)]
        m = pymunk.moment_for_poly(1, vertices=v1)
        self.block = pymunk.Body(1, 2 * m)
        s1, s2 = pymunk.Poly(self.block, v1), pymunk.Poly(self.block, v2)
        self.block.center_of_gravity = (s1.center_of_gravity + s2.center_of_gravity) / 2
        self.block.position = (256, 300)
        self.space.add(self.block, s1, s2)
        self.dt = 0.01

    def set_state(self, s):
        self.agent.velocity = (float(s[5]), float(s[6]))
        self.agent.position = (float(s[0]), float(s[1]))
        self.block.velocity = (0, 0)
        self.block.angular_velocity = 0
        self.block.angle = float(s[4])
        self.block.position = (float(s[2]), float(s[3]))
        self.space.step(self.dt)

    def state(self):
        a, b = self.agent, self.block
        return np.array([a.position.x, a.position.y, b.position.x, b.position.y,
                         b.angle % (2 * math.pi), a.velocity.x, a.velocity.y])

    def step(self, act):
        target = self.agent.position + 100 * pymunk.Vec2d(float(act[0]), float(act[1]))
        for _ in range(10):
            acc = 100 * (target - self.agent.position) + 20 * (pymunk.Vec2d(0, 0) - self.agent.velocity)
            self.agent.velocity += acc * self.dt
            self.space.step(self.dt)
        return self.state()


def wrap(d):
    return (d + math.pi) % (2 * math.pi) - math.pi


def lowest_vertex_y(s):
    c, si = math.cos(s[4]), math.sin(s[4])
    pts = [(-60, 30), (60, 30), (60, 0), (-60, 0), (-15, 120), (15, 120)]
    return max(s[3] + si * x + c * y for x, y in pts)


def squeeze(hilewm):
    """A central push straight down into the bottom wall (wall face at y = 504)."""
    s0 = np.array([256.0, 300.0, 256.0, 330.0, 0.0, 0.0, 0.0])
    acts = np.tile(np.array([[0.0, 0.5]], np.float32), (12, 1))
    with tempfile.TemporaryDirectory() as tmp:
        ap_, op_ = os.path.join(tmp, "a.safetensors"), os.path.join(tmp, "o.safetensors")
        save_file({"actions": acts}, ap_)
        subprocess.run([hilewm, "sim", "--state", ",".join(repr(float(x)) for x in s0), "--actions", ap_, "--out", op_], check=True, capture_output=True)
        ours = load_file(op_)["states"]
    env = RefPushT()
    env.set_state(s0)
    ref = [env.state()] + [env.step(a) for a in acts]
    print("| step | agent y | block y ours / ref | angle ours / ref (rad) | lowest T vertex y ours / ref |")
    print("|---|---|---|---|---|")
    for t in range(len(ref)):
        print(f"| {t} | {ours[t, 1]:.1f} | {ours[t, 3]:.1f} / {ref[t][3]:.1f} | {ours[t, 4]:.3f} / {ref[t][4]:.3f} | "
              f"{lowest_vertex_y(ours[t]):.1f} / {lowest_vertex_y(ref[t]):.1f} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--hilewm", required=True)
    ap.add_argument("--data")
    ap.add_argument("--squeeze", action="store_true", help="only the wall-squeeze example")
    ap.add_argument("--pushes", type=int, default=300)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.squeeze:
        return squeeze(args.hilewm)
    if not args.data:
        ap.error("--data is required unless --squeeze")
    d = load_file(args.data)
    st, act, ep_len, ep_off = d["state"], d["action"], d["ep_len"], d["ep_offset"]
    k = args.steps
    # Rows with K real actions ahead whose block moves in the expert's next step (a push).
    cand = []
    for off, n in zip(ep_off, ep_len):
        for r in range(off, off + n - k - 1):
            if np.linalg.norm(st[r + 1, 2:4] - st[r, 2:4]) > 2.0:
                cand.append(r)
    rng = np.random.default_rng(args.seed)
    rows = np.sort(rng.choice(len(cand), size=min(args.pushes, len(cand)), replace=False))
    rows = [cand[i] for i in rows]
    ours, ref = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in rows:
            a = act[r:r + k].astype(np.float32)
            ap_, op_ = os.path.join(tmp, "a.safetensors"), os.path.join(tmp, "o.safetensors")
            save_file({"actions": a}, ap_)
            s = ",".join(repr(float(x)) for x in st[r])
            subprocess.run([args.hilewm, "sim", "--state", s, "--actions", ap_, "--out", op_], check=True, capture_output=True)
            ours.append(load_file(op_)["states"])
            env = RefPushT()
            env.set_state(st[r].astype(np.float64))
            traj = [env.state()]
            for t in range(k):
                traj.append(env.step(a[t]))
            ref.append(np.array(traj))
    ours, ref = np.array(ours), np.array(ref)  # [P, K+1, 7]
    dq = np.diff(ours, axis=1)
    dr = np.diff(ref, axis=1)
    for arr in (dq, dr):
        arr[..., 4] = wrap(arr[..., 4])
    print(f"{len(rows)} pushes of {k} steps from {args.data}")
    print("| step | ref block disp. mean (px) | ours | abs. diff of disp. vectors mean / p90 (px) | rel. diff | ref rotation mean (deg) | abs. rot. diff mean (deg) | agent pos diff max (px) |")
    print("|---|---|---|---|---|---|---|---|")
    for t in range(k):
        mr = np.linalg.norm(dr[:, t, 2:4], axis=1)
        mq = np.linalg.norm(dq[:, t, 2:4], axis=1)
        diff = np.linalg.norm(dq[:, t, 2:4] - dr[:, t, 2:4], axis=1)
        rot_r = np.degrees(np.abs(dr[:, t, 4]))
        rot_d = np.degrees(np.abs(dq[:, t, 4] - dr[:, t, 4]))
        agent = np.abs(ours[:, t + 1, 0:2] - ref[:, t + 1, 0:2]).max()
        print(f"| {t + 1} | {mr.mean():.2f} | {mq.mean():.2f} | {diff.mean():.2f} / {np.quantile(diff, 0.9):.2f} | "
              f"{diff.sum() / max(mr.sum(), 1e-9):.3f} | {rot_r.mean():.2f} | {rot_d.mean():.2f} | {agent:.2e} |")
    end = np.linalg.norm(ours[:, -1, 2:4] - ref[:, -1, 2:4], axis=1)
    ang = np.degrees(np.abs(wrap(ours[:, -1, 4] - ref[:, -1, 4])))
    tot = np.linalg.norm(ref[:, -1, 2:4] - ref[:, 0, 2:4], axis=1)
    print(f"after {k} steps: block position diff mean {end.mean():.2f} px (median {np.median(end):.2f}, p90 {np.quantile(end, 0.9):.2f}) "
          f"for a mean reference displacement of {tot.mean():.2f} px; angle diff mean {ang.mean():.2f} deg (median {np.median(ang):.2f})")
    same = np.mean([np.dot(dq[i, 0, 2:4], dr[i, 0, 2:4]) / (np.linalg.norm(dq[i, 0, 2:4]) * np.linalg.norm(dr[i, 0, 2:4]) + 1e-9) for i in range(len(rows))])
    print(f"first-step displacement direction cosine, mean: {same:.3f}")


if __name__ == "__main__":
    main()
