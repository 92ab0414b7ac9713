"""Bytes and time of each mask encoding of a local BEV message, on real local BEVs.

Drives a preset's world (SUMO, idle agents) and renders, every ``--every`` steps after
a warm-up, the local BEVs (the sender's own sensor, with occlusion) of up to ``--per-step``
senders drawn among the vehicles that would send (agents and connected vehicles within
``comm.fixed_range`` of an agent), until ``--bevs`` are collected. Each encoding of
``callwm.comm.mask_codec`` then encodes and decodes every one of them, checked exact,
for all channels and for the channels a receiver fuses (``FUSED_CHANNELS``).

    python -m scripts.measure.bev_codec [--preset quick] [--set bev.size=128 ...]
        [--bevs 400] [--rounds 3] > out.json

``payload_bytes``: the encoded masks, mean and p95 over the BEVs; ``message_bytes`` adds
the 25 B of header, ids and pose and a 64 B Ed25519 tag. ``encode_us`` and ``decode_us``
are per message, the best of ``--rounds`` rounds over all BEVs (the tag excluded: it is
the same for every encoding). ``latent_message_bytes`` is a keyframe of the preset's
world model (float16 h, 10 waypoints, the same tag), for comparison.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time

import numpy as np

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.bev.observer import make_observer
from callwm.bev.raster import Rasteriser
from callwm.bev.road import RoadCanvas
from callwm.bev.visibility import Sensor, visible
from callwm.comm.bev_fusion import FUSED_CHANNELS
from callwm.comm.codec import HEADER_BYTES, Codec
from callwm.comm.link import within_reach
from callwm.comm.mask_codec import ENCODINGS
from callwm.comm.message import LatentFormat
from callwm.config import load_config
from callwm.dreamer.sizes import get_size
from callwm.sim.env import make_env

TAG_BYTES = 64  # Ed25519, comm.auth's default


def collect(cfg, count: int, every: int, per_step: int, rng) -> np.ndarray:
    """(count, C, S, S) local BEVs of senders in the preset's world."""
    frame, sensor = BevFrame.from_config(cfg.bev), Sensor.from_config(cfg.bev)
    env = make_env(cfg, observer=make_observer(cfg))
    out, raster, road, step = [], None, None, 0
    try:
        env.reset(seed=cfg.seed)
        while sum(len(b) for b in out) < count:
            env.step({})
            step += 1
            if not env.agents:
                env.reset()
            if step < 20 or step % every:
                continue
            state = env.world_state
            send = np.flatnonzero(within_reach(state, cfg.comm.fixed_range))
            if not len(send):
                continue
            send = rng.choice(send, min(per_step, len(send)), replace=False)
            if road is not state.road:
                road, raster = state.road, Rasteriser(frame, RoadCanvas(state.road, frame.ppm))
            none = np.zeros((len(send), state.n), bool)
            out.append(raster.render(state, send, visible(state, send, sensor), none, none))
    finally:
        env.close()
    return np.concatenate(out)[:count]


def measure(bevs: np.ndarray, rounds: int) -> dict:
    out = {}
    for name, enc in ENCODINGS.items():
        best_enc = best_dec = np.inf
        for _ in range(rounds):
            start = time.perf_counter()
            data = [enc.encode(b) for b in bevs]
            mid = time.perf_counter()
            back = [enc.decode(d, b.shape) for d, b in zip(data, bevs, strict=True)]
            end = time.perf_counter()
            best_enc, best_dec = min(best_enc, mid - start), min(best_dec, end - mid)
        assert all(np.array_equal(a, b) for a, b in zip(back, bevs, strict=True)), name
        sizes = np.array([len(d) for d in data])
        head = sum(HEADER_BYTES.values()) + TAG_BYTES
        out[name] = {
            "payload_bytes_mean": round(float(sizes.mean()), 1),
            "payload_bytes_p95": round(float(np.percentile(sizes, 95)), 1),
            "message_bytes_mean": round(float(sizes.mean()) + head, 1),
            "message_bytes_p95": round(float(np.percentile(sizes, 95)) + head, 1),
            "encode_us": round(1e6 * best_enc / len(bevs), 1),
            "decode_us": round(1e6 * best_dec / len(bevs), 1),
            "encode_decode_us": round(1e6 * (best_enc + best_dec) / len(bevs), 1),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--bevs", type=int, default=400)
    parser.add_argument("--every", type=int, default=2, help="env steps between samples")
    parser.add_argument("--per-step", type=int, default=8, help="senders sampled per step")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    cfg = load_config(args.preset, overrides=["setting=local", *args.overrides])
    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):  # libsumo's import warnings: stdout is JSON
        bevs = collect(cfg, args.bevs, args.every, args.per_step, rng)
    collect_s = time.perf_counter() - start
    fused = bevs[:, [CHANNEL_INDEX[c] for c in FUSED_CHANNELS]]
    size = get_size(cfg.model.size)
    fmt = LatentFormat(size.stoch, size.classes, size.deter, cfg.comm.h_dtype)
    result = {
        "preset": args.preset,
        "overrides": args.overrides,
        "bev_shape": list(bevs.shape[1:]),
        "bevs": len(bevs),
        "collect_s": round(collect_s, 1),
        "pixels_set_share": {
            c: round(float((bevs[:, i] > 0).mean()), 4) for i, c in enumerate(CHANNELS)
        },
        "tag_bytes": TAG_BYTES,
        "latent_message_bytes": Codec(fmt).length(10) + TAG_BYTES,
        "channels": {
            "all": measure(bevs, args.rounds),
            "fused": {"names": list(FUSED_CHANNELS), **measure(fused, args.rounds)},
        },
    }
    json.dump(result, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
