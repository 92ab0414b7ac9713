"""Drift of a receiver's rolled-forward h from the sender's own h (comm.h_wire: keyframe).

A sender steps its world-model state (``SenderStates``, as ``LatentFusion`` does) on a
sequence of local BEVs with random actions; a receiver takes the keyframe at step 0 (h
as it travels in ``comm.h_dtype``) and rolls h forward from every later (z, action) with
``keyframes.roll``, in a batch of another size and order than the sender's. Reported per
model size, precision (fp32, bf16 autocast) and start (the float16 wire h, or the exact
float32 h): max |h_rx - h_tx| and the relative error ||h_rx - h_tx|| / ||h_tx|| at 10,
100 and 1000 steps, beside what today's format costs at every step (float16 rounding of
h), and the decoded vehicle-layer pixels (at 0.5) that differ from decoding the sender's
own h. The BEVs are local views of the smoke map's traffic (SUMO), looped.

    python -m scripts.measure.keyframe_drift [--steps 1000] [--sizes S,L] > out.json
"""

import argparse
import json
import platform
import sys
import time

import numpy as np
import torch

from callwm.bev.frame import CHANNEL_INDEX
from callwm.bev.observer import make_observer
from callwm.comm.latent_view import roll
from callwm.comm.senders import SenderStates
from callwm.config import load_config
from callwm.dreamer.sizes import get_size
from callwm.dreamer.world_model import WorldModel
from callwm.sim.env import make_env

STEPS, SENDERS, MARKS = 1000, 8, (10, 100, 1000)


def local_views(frames: int, agents: int) -> np.ndarray:
    """(frames, agents, C, H, W) local BEVs of the smoke traffic, episodes back to back."""
    cfg = load_config("smoke", overrides=[f"sim.agents={agents}", "setting=local"])
    env = make_env(cfg, observer=make_observer(cfg))
    out = []
    try:
        obs, _ = env.reset(seed=0)
        while len(out) < frames:
            if len(obs) >= agents:
                out.append(np.stack([obs[a] for a in sorted(obs)[:agents]]))
            obs, *_ = env.step({})
            if not env.agents:
                obs, _ = env.reset()
    finally:
        env.close()
    return np.stack(out)


def measure(model: WorldModel, views: np.ndarray, bf16: bool, steps: int) -> dict:
    rng = np.random.default_rng(0)
    ids = np.arange(SENDERS)
    actions = rng.integers(0, model.actions, (steps + 1, SENDERS))
    senders, step = SenderStates(model), roll(model)
    context = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else torch.no_grad()
    hs, zs = [], []
    with context:
        for t in range(steps + 1):
            z, h = senders.step(ids, views[t % len(views)], actions[t])
            hs.append(h)
            zs.append(z)
    h_tx, z_tx = np.stack(hs), np.stack(zs)  # (T, S, D), (T, S, G)
    out = {}
    # the receiver's batch: the senders in reverse order beside as many unrelated rows
    filler = rng.normal(0, 0.5, (SENDERS, h_tx.shape[2])).astype(np.float32)
    for start in ("float16", "float32"):
        h = h_tx[0].astype(start).astype(np.float32)[::-1]
        err, t0 = [], time.perf_counter()
        with context:
            for t in range(1, steps + 1):
                batch = np.concatenate([h, filler])
                zb = np.concatenate([z_tx[t - 1][::-1], z_tx[t - 1][:SENDERS]])
                ab = np.concatenate([actions[t][::-1], actions[t]])
                h = step(batch, zb, ab)[:SENDERS]
                err.append(h[::-1] - h_tx[t])
        rolled_s = time.perf_counter() - t0
        err = np.stack(err)  # (steps, S, D): err[k - 1] after k steps
        norm = np.linalg.norm(h_tx[1:], axis=-1)
        rel = np.linalg.norm(err, axis=-1) / norm
        out[start] = {
            f"{k}": {
                "max_abs": float(np.abs(err[:k]).max()),
                "max_rel": float(rel[:k].max()),
                "mean_rel": float(rel[:k].mean()),
            }
            for k in MARKS
            if k <= steps
        }
        out[start]["roll_ms_per_sender_step"] = 1000 * rolled_s / steps / (2 * SENDERS)
        out[start]["px_differ"] = pixels_differ(model, z_tx[1:], h_tx[1:], err)
    # what today's format costs each step: h rounded to float16
    f16 = h_tx.astype(np.float16).astype(np.float32) - h_tx
    rel = np.linalg.norm(f16, axis=-1) / np.linalg.norm(h_tx, axis=-1)
    out["full_float16"] = {
        "max_abs": float(np.abs(f16).max()),
        "max_rel": float(rel.max()),
        "mean_rel": float(rel.mean()),
        "px_differ": pixels_differ(model, z_tx[1:], h_tx[1:], f16[1:]),
    }
    return out


@torch.no_grad()
def pixels_differ(model: WorldModel, z: np.ndarray, h: np.ndarray, err: np.ndarray) -> dict:
    """Vehicle-layer pixels (ego, seen; at 0.5) decoded from h + err against from h, k steps
    after the keyframe: z, h, err (steps, S, ...) are steps 1 to ``steps``."""
    vehicles = [CHANNEL_INDEX["ego"], CHANNEL_INDEX["seen"]]
    out = {}
    for k in (k for k in MARKS if k <= len(err)):
        zt, ht = torch.as_tensor(z[k - 1]), torch.as_tensor(h[k - 1])
        a = model.decode(zt, ht)[:, vehicles] > 0
        b = model.decode(zt, ht + torch.as_tensor(err[k - 1]))[:, vehicles] > 0
        out[f"{k}"] = {"pixels": int((a != b).sum()), "of": int(a.numel())}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=STEPS, help="steps rolled after the keyframe")
    parser.add_argument("--sizes", default="S,L", help="model sizes, comma-separated")
    args = parser.parse_args()
    steps = args.steps
    cfg = load_config("smoke")
    torch.manual_seed(0)
    views = local_views(min(200, steps + 1), SENDERS)
    report = {
        "what": "drift of the receivers' rolled h from the senders' h, comm.h_wire keyframe",
        "command": "python -m scripts.measure.keyframe_drift",
        "cpu": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "steps": steps,
        "senders": SENDERS,
        "obs": f"smoke-map SUMO local BEVs ({len(views)} frames of {SENDERS} agents, looped), "
        "random actions",
        "weights": "initialised (torch seed 0); the smoke config's image size",
        "models": {},
    }
    for size in args.sizes.split(","):
        model = WorldModel(get_size(size), views.shape[2], cfg.model.image, 15).eval()
        report["models"][size] = {
            name: measure(model, views, bf16, steps) for name, bf16 in (("fp32", 0), ("bf16", 1))
        }
        print(size, "done", file=sys.stderr, flush=True)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
