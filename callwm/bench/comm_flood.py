"""callwm bench comm --flood N: what a receiver pays when a radio floods the channel.

Each step, beside the honest senders, an attacker's radio next to the first agent sends
N forged keyframes, well formed, within every nearby agent's range and stamped with the
current run clock: what passes every check that does not need a key. Under ``none``
each claims a sender id never seen before (what grows the receivers' tables the most);
under a signing scheme each claims a certified sender's id and carries a well-formed tag
made with the attacker's own credentials (what makes a receiver run the most complete
checks: an uncertified id is refused without one, and a malformed signature is refused
before the curve arithmetic). The attacker's own encoding and signing are not timed. Per scheme, with and without
the flood: the receive side's time per step (decode, verify, admission, chains, overlay:
``V2VLink.deliver``), the forged messages accepted, and what the receivers hold after the
run (replay table entries, tracked chains, cached keys and the bytes of those tables).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from callwm.bev.frame import CHANNELS, BevFrame
from callwm.comm.auth import SUITES, Keyring
from callwm.comm.codec import Codec
from callwm.comm.keyframes import Roll
from callwm.comm.link import V2VLink
from callwm.comm.message import LatentFormat, Messages
from callwm.config import CommConfig
from callwm.sim.world_state import WorldState

FORGED_ID0 = 1 << 30  # forged sender ids under ``none`` start here, clear of the world's


def flood(
    args: argparse.Namespace,
    states: list[WorldState],
    latents: list[tuple],
    fmt: LatentFormat,
    roll_step: Roll | None,
    dt: float,
) -> dict:
    """Per scheme: the receive side with ``args.flood`` forged messages a step and with
    none, on the senders' ``latents`` of every state."""
    out = {"forged_per_step": args.flood}
    for scheme in ("none", "hmac", *SUITES):
        clean = _run(args, states, latents, fmt, roll_step, dt, scheme, 0)
        flooded = _run(args, states, latents, fmt, roll_step, dt, scheme, args.flood)
        extra = flooded["receive_ms_per_step"] - clean["receive_ms_per_step"]
        accepted = flooded["links_accepted_per_step"] - clean["links_accepted_per_step"]
        out[scheme] = {
            **flooded,
            "unflooded_receive_ms_per_step": clean["receive_ms_per_step"],
            "unflooded_table_bytes": clean["table_bytes"],
            "receive_ms_per_forged_message": extra / max(args.flood, 1),
            "forged_links_accepted_per_step": accepted,
        }
    return out


def _forged(
    rng: np.random.Generator, fmt: LatentFormat, n: int, ids: np.ndarray, now_ms: int, at
) -> Messages:
    """``n`` keyframes claiming ``ids``, stamped ``now_ms``, posed at ``at`` (2,)."""
    pose = np.zeros((n, 3), np.float32)
    pose[:, :2] = at
    return Messages(
        sender=ids.astype(np.int64),
        seq=np.full(n, 1 << 31, np.int64),  # newer than any honest number
        time_ms=np.full(n, now_ms, np.int64),
        pose=pose,
        z=rng.integers(0, fmt.classes, (n, fmt.groups)),
        h=rng.uniform(-1, 1, (n, fmt.deter)).astype(np.float32),
        waypoints=np.zeros((n, fmt.max_waypoints, 2), np.int64),
        n_waypoints=np.zeros(n, np.int64),
        action=np.zeros(n, np.int64),
        keyframe=np.ones(n, bool),
    )


def _run(args, states, latents, fmt, roll_step, dt, scheme: str, n: int) -> dict:
    cfg = CommConfig(
        drop_prob=args.drop,
        auth=scheme,
        h_wire=args.h_wire,
        keyframe_every=args.keyframe_every,
        delta_history=args.delta_history,
        resync=args.resync,
    )
    frame = BevFrame(size=args.bev_size)
    rng = np.random.default_rng(args.seed)  # the channel's, as in the run without flood
    attacker = np.random.default_rng(args.seed + 1)
    keyed = args.h_wire == "keyframe"
    link = V2VLink(cfg, frame, fmt, rng, True, dt, roll_step if keyed else None)
    # the attacker's codec, signing with credentials of its own making
    ring = None if scheme == "none" else Keyring(scheme, cfg.tag_bytes)
    forger = Codec(fmt, ring, args.delta_history)
    receive_s = 0.0

    def layers(z, h):
        return np.zeros((len(z), frame.size, frame.size), np.uint8)

    for t, (s, (rows, z, h, act)) in enumerate(zip(states, latents, strict=True)):
        agents = s.agent_rows
        radio = s.pos[agents[0]] + 1.0
        extra = []
        if n:
            if scheme == "none":
                ids = FORGED_ID0 + t * n + np.arange(n)
            else:  # certified ids, each one verification
                ids = s.ids[rows][np.arange(n) % max(len(rows), 1)]
            forged = forger.encode(_forged(attacker, fmt, n, ids, link.clock_ms(s), radio))
            extra = [(p, radio) for p in forged]
        ranges = np.full(len(agents), args.range)
        link.send(s, rows, z, h, ranges, extra, actions=act)
        bev = np.zeros((len(agents), len(CHANNELS), frame.size, frame.size), np.uint8)
        t0 = time.perf_counter()
        link.deliver(s, bev, layers)
        receive_s += time.perf_counter() - t0
    chains, steps = link.chains, len(states)
    agents = float(np.mean([len(s.agent_rows) for s in states]))
    return {
        "receive_ms_per_step": 1000 * receive_s / steps,
        "receive_ms_per_agent_step": 1000 * receive_s / steps / agents,
        "links_accepted_per_step": link.accepted / steps,
        "refused": dict(link.rejected),
        "replay_entries": len(link.admission),
        "chains": 0 if chains is None else len(chains),
        "chain_links": 0 if chains is None else chains.links,
        "cached_keys": 0 if link.keyring is None else link.keyring.cached,
        # the arrays receivers keep across steps: replay tables and tracked chains
        "table_bytes": link.admission.nbytes + (0 if chains is None else chains.nbytes),
    }
