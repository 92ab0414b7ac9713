"""callwm bench comm: message sizes, bandwidth per information setting, fusion time.

Every byte is counted from encoded messages (``callwm.comm``). The scene (``--scene``)
is SUMO traffic on the built-in four-lane map (``sumo``, the default: agents take the
idle action, states are recorded after 10 settling steps) or a synthetic straight
highway with vehicles at a mean gap (``highway``, no SUMO). Message contents are random
(no compression is applied, so sizes do not depend on them) and so are the decoded
vehicle layers (warping costs the same whatever the pixels): the world model's decoder is
timed by ``callwm bench model``, not here.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
import typing

import numpy as np
import torch

from callwm.bench.comm_flood import flood
from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.bev.observer import make_observer
from callwm.bev.visibility import visible
from callwm.comm.auth import SUITES, Keyring, Scheme
from callwm.comm.bev_message import BevCodec
from callwm.comm.channel import Channel
from callwm.comm.codec import Codec
from callwm.comm.latent_view import VEHICLE_CHANNELS, layer_decoder, roll
from callwm.comm.link import V2VLink, within_reach
from callwm.comm.message import WAYPOINT_GRID, LatentFormat, Messages
from callwm.comm.meter import BandwidthMeter
from callwm.config import CommConfig, load_config
from callwm.dreamer.sizes import SIZES
from callwm.dreamer.world_model import WorldModel
from callwm.errors import UserError
from callwm.settings import SETTINGS
from callwm.sim.dynamics import ACTIONS
from callwm.sim.env import make_env
from callwm.sim.world_state import RoadGeometry, WorldState

PAPER_MB_PER_STEP = {"lsi": 0.106, "full": 5.417}  # 230 vehicles, per 0.1 s
DT = 0.1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicles", type=int, default=230, help="vehicles in the scene")
    parser.add_argument("--agents", type=int, default=10, help="learning agents among them")
    parser.add_argument("--steps", type=int, default=20, help="0.1 s steps to meter")
    parser.add_argument(
        "--range",
        type=float,
        default=CommConfig().fixed_range,
        help="listening range in m (inf: all)",
    )
    parser.add_argument(
        "--model-size", default="L", choices=sorted(SIZES), help="sets D, the size of h"
    )
    parser.add_argument("--h-dtype", default="float16", choices=["float16", "float32", "int8"])
    parser.add_argument(
        "--h-wire",
        default="full",
        choices=["full", "keyframe"],
        help="h in every message (today's format) or in keyframes only (docs/keyframes.md)",
    )
    parser.add_argument(
        "--keyframe-every",
        type=int,
        default=CommConfig().keyframe_every,
        help="--h-wire keyframe: messages between a sender's periodic keyframes",
    )
    parser.add_argument(
        "--delta-history",
        type=int,
        default=CommConfig().delta_history,
        help="--h-wire keyframe: steps whose (z, action) a delta carries, its own included",
    )
    parser.add_argument(
        "--resync",
        action=argparse.BooleanOptionalAction,
        default=CommConfig().resync,
        help="--h-wire keyframe: receivers that lack a sender's chain ask it for a keyframe",
    )
    parser.add_argument(
        "--auth", default=CommConfig().auth, choices=typing.get_args(Scheme), help="message tags"
    )
    parser.add_argument(
        "--waypoints", type=int, default=10, help="W: planned waypoints per vehicle"
    )
    parser.add_argument("--bev-size", type=int, default=128, help="BEV pixels per side")
    parser.add_argument(
        "--gap", type=float, default=10.0, help="mean gap between vehicles in a lane (m)"
    )
    parser.add_argument("--lanes", type=int, default=4)
    parser.add_argument("--drop", type=float, default=0.0, help="message loss probability")
    parser.add_argument(
        "--connected-rate", type=float, default=1.0, help="share of background vehicles that send"
    )
    parser.add_argument("--scene", default="sumo", choices=["sumo", "highway"])
    parser.add_argument(
        "--time-decoder",
        action="store_true",
        help="also time the world model's decoder (--model-size, --image) per message",
    )
    parser.add_argument("--image", type=int, default=64, help="model resolution for --time-decoder")
    parser.add_argument(
        "--quality",
        action="store_true",
        help="also score lsi with perfect decoding against the oracle view (at --drop)",
    )
    parser.add_argument(
        "--flood",
        type=int,
        default=0,
        metavar="N",
        help="also time the receive side with N forged messages a step, per scheme",
    )
    parser.add_argument("--seed", type=int, default=0)


def highway(args: argparse.Namespace, rng: np.random.Generator) -> WorldState:
    """The scene at step 0: vehicles spread over ``lanes`` lanes, ``gap`` m apart on average."""
    n, lanes = args.vehicles, args.lanes
    per_lane = math.ceil(n / lanes)
    x = (
        np.arange(per_lane)[None, :] * args.gap
        + rng.uniform(-0.3, 0.3, (lanes, per_lane)) * args.gap
    )
    y = np.broadcast_to(np.arange(lanes)[:, None] * 3.5, x.shape)
    pos = np.stack([x.ravel(), y.ravel()], 1)[:n]
    is_agent = np.zeros(n, bool)
    is_agent[rng.choice(n, args.agents, replace=False)] = True
    length = per_lane * args.gap
    road = RoadGeometry(
        "bench-highway", (), (), np.full(lanes, 3.5), (), (0.0, 0.0, length, lanes * 3.5)
    )
    return WorldState(
        step=0,
        time=0.0,
        ids=np.arange(n, dtype=np.int64),
        pos=pos,
        yaw=np.zeros(n),
        speed=rng.uniform(8.0, 14.0, n),
        size=np.tile([4.6, 2.0], (n, 1)),
        is_agent=is_agent,
        is_connected=is_agent | (rng.random(n) < args.connected_rate),
        waypoints=np.zeros((n, args.waypoints, 2)),
        waypoints_valid=np.ones((n, args.waypoints), bool),
        road=road,
    )


def advance(s0: WorldState, t: int, spacing: float = 3.0) -> WorldState:
    pos = s0.pos + np.stack([s0.speed * DT * t, np.zeros(s0.n)], 1)
    ahead = spacing * np.arange(1, s0.waypoints.shape[1] + 1)
    wp = pos[:, None, :] + np.stack([ahead, np.zeros_like(ahead)], 1)[None]
    return dataclasses.replace(s0, step=t, time=t * DT, pos=pos, waypoints=wp)


def sumo_states(args: argparse.Namespace) -> list[WorldState]:
    """``steps`` recorded states of SUMO traffic with ``vehicles`` vehicles in all."""
    overrides = [
        f"sim.vehicles={args.vehicles - args.agents}",
        f"sim.agents={args.agents}",
        f"sim.waypoints={args.waypoints}",
        f"sim.connected_rate={args.connected_rate}",
        f"seed={args.seed}",
    ]
    env = make_env(load_config("quick", overrides=overrides))
    try:
        env.reset(seed=args.seed)
        for _ in range(10):
            env.step({})
        states = []
        for _ in range(args.steps):
            env.step({})
            states.append(env.world_state)
        return states
    finally:
        env.close()


def scene(args: argparse.Namespace) -> list[WorldState]:
    if args.scene == "sumo":
        return sumo_states(args)
    s0 = highway(args, np.random.default_rng(args.seed))
    return [advance(s0, t) for t in range(args.steps)]


class SenderLatents:
    """What the senders share each step: z drawn at random (its content does not change
    a size), the action that led to the state drawn at random, and h rolled forward by the
    model's RSSM from the sender's previous (h, z, action), so that a receiver can roll it
    too; z's first two indices name the sender (its row in the state, mod 1024), for the
    bench to check what a receiver decoded."""

    def __init__(self, model: WorldModel, fmt: LatentFormat, seed: int) -> None:
        self.model, self.fmt, self.seed = model, fmt, seed
        self.step_h = roll(model)

    def __call__(self, states: list[WorldState], radius: float) -> list[tuple]:
        """Per state: (rows, z, h, actions) of the vehicles within ``radius`` of an agent."""
        fmt, rng = self.fmt, np.random.default_rng(self.seed)
        h0 = self.model.initial(1).h[0].detach().float().numpy()
        prev: dict[int, tuple] = {}
        out = []
        for s in states:
            rows = np.flatnonzero(within_reach(s, radius))
            ids = s.ids[rows]
            z = rng.integers(0, fmt.classes, (len(rows), fmt.groups))
            z[:, 0], z[:, 1] = np.divmod(rows % 1024, 32)
            act = rng.integers(0, fmt.actions, len(rows))
            h = np.tile(h0, (len(rows), 1))
            go = np.array([int(i) in prev for i in ids], bool)
            if go.any():
                last = [prev[int(i)] for i in ids[go]]
                h[go] = self.step_h(
                    np.stack([p[0] for p in last]), np.stack([p[1] for p in last]), act[go]
                )
            prev = {int(i): (h[k], z[k]) for k, i in enumerate(ids)}
            out.append((rows, z, h, act))
        return out


def _latent_run(args, states, latents, fmt, rng, intentions, wire="full", model=None):
    cfg = CommConfig(
        drop_prob=args.drop,
        auth=args.auth,
        h_wire=wire,
        keyframe_every=args.keyframe_every,
        delta_history=args.delta_history,
        resync=args.resync,
    )
    frame = BevFrame(size=args.bev_size)
    link = V2VLink(cfg, frame, fmt, rng, intentions, DT, None if model is None else roll(model))
    most = max(s.n for s in states)
    pool = (rng.random((most, frame.size, frame.size)) > 0.9).astype(np.uint8) * 255
    decoded = []  # per step: (sender rows mod 1024, z, h) decoded
    send_s = fuse_s = 0.0

    def layers(z, h):
        decoded[-1] = (z[:, 0] * 32 + z[:, 1], z, h)
        return pool[: len(z)]

    for s, (rows, z, h, act) in zip(states, latents, strict=True):
        n_agents = len(s.agent_rows)
        ranges = np.full(n_agents, args.range)
        t0 = time.perf_counter()
        link.send(s, rows, z, h, ranges, actions=act)
        t1 = time.perf_counter()
        bev = np.zeros((n_agents, len(CHANNELS), frame.size, frame.size), np.uint8)
        decoded.append((np.zeros(0, np.int64), z[:0], h[:0]))
        link.deliver(s, bev, layers if fmt.deter else None)
        fuse_s += time.perf_counter() - t1
        send_s += t1 - t0
    out = _summary(link.meter)
    out["links_accepted_per_step"] = link.accepted / args.steps
    out["links_fused_per_step"] = link.fused / args.steps  # within window reach
    out["dropped"] = dict(link.rejected)
    return out, 1000 * send_s / args.steps, 1000 * fuse_s / args.steps, link, decoded


def _keyframe_costs(args, latents, runs, model, agents: float) -> dict:
    """What the keyframe wire costs and buys beside today's format, on the same latents.

    ``runs``: (link, decoded) of the keyframe run and today's; ``decoded`` per step
    (sender rows mod 1024, z, h) as the receivers decoded them.
    """
    (link, decoded), (_, full_decoded) = runs
    m = link.meter.summary()
    kinds, count = m["mb_per_step_by_kind"], m["messages_per_step_by_kind"]
    refused = link.rejected.get("chain", 0)
    out = {
        "keyframe_every": args.keyframe_every,
        "delta_history": args.delta_history,
        "resync": args.resync,
        "keyframes_per_step": count.get("keyframe", 0.0),
        "deltas_per_step": count.get("delta", 0.0),
        "keyframe_mb_per_step": kinds.get("keyframe", 0.0),
        "delta_mb_per_step": kinds.get("delta", 0.0),
        "delta_bytes": link.meter.kind_bytes["delta"] / max(link.meter.kind_messages["delta"], 1),
        # resync requests, included in the MB per step
        "requests_per_step": count.get("request", 0.0),
        "request_bytes_per_step": 1e6 * kinds.get("request", 0.0),
        # of the links that passed every check, the share whose sender's h was known
        "decodable_share": link.accepted / max(link.accepted + refused, 1),
        # each receiver rolls every sender it follows: one RSSM step per step it rolls
        "rssm_steps_per_agent_step": link.chains.rolled_links / args.steps / agents,
        "rssm_steps_shared_per_step": link.chains.rolled / args.steps,  # once per sender
    }
    err_tx = err_full = 0.0
    sample = []  # (z, h decoded from keyframes, h today's format decodes)
    for (rows, _, h, _), (ids, z, h_rx), (ids_f, _, h_f) in zip(
        latents, decoded, full_decoded, strict=True
    ):
        at = {int(r) % 1024: k for k, r in enumerate(rows)}
        if len(ids):
            err_tx = max(err_tx, float(np.abs(h_rx - h[[at[int(i)] for i in ids]]).max()))
        full = {int(i): k for k, i in enumerate(ids_f)}
        both = [k for k, i in enumerate(ids) if int(i) in full]
        if both:
            h_today = h_f[[full[int(ids[k])] for k in both]]
            err_full = max(err_full, float(np.abs(h_rx[both] - h_today).max()))
            sample += [(z[k], h_rx[k], h_today[n]) for n, k in enumerate(both[:2])]
    out["h_max_abs_error_vs_sender"] = err_tx
    out["h_max_abs_error_vs_full"] = err_full
    if sample:
        z, h_rx, h_today = (torch.as_tensor(np.stack(c)) for c in zip(*sample[:32], strict=True))
        vehicles = [CHANNEL_INDEX[c] for c in VEHICLE_CHANNELS]
        with torch.no_grad():
            a = model.decode(z, h_rx.float())[:, vehicles] > 0
            b = model.decode(z, h_today.float())[:, vehicles] > 0
        out["decoded_compared"] = len(a)
        out["decoded_px_differ_share"] = float((a != b).float().mean())
    return out


def _full_run(args, states, rng, packed):
    shape = (len(CHANNELS), args.bev_size, args.bev_size)
    keyring = None if args.auth == "none" else Keyring(args.auth)
    codec = BevCodec(shape, keyring, packed=packed)
    meter = BandwidthMeter(DT, split=codec.split)
    channel = Channel(rng, 0, args.drop, meter)
    bev = np.zeros((max(s.n for s in states), *shape), np.uint8)  # content: no effect on size
    for s in states:
        t, agents = s.step, s.agent_rows
        rows = np.flatnonzero(s.is_connected | s.is_agent)
        pose = np.column_stack([s.pos[rows], s.yaw[rows]])
        seq = np.full(len(rows), t)
        payloads = codec.encode(s.ids[rows], seq, np.full(len(rows), t * 100), pose, bev[rows])
        ranges = np.full(len(agents), np.inf)
        channel.send(t, payloads, s.ids[rows], s.pos[rows], s.ids[agents], s.pos[agents], ranges)
        channel.receive(t)
    return _summary(meter)


def _decode_ms_per_message(args, fmt: LatentFormat, batch: int = 16) -> float:
    """Best of three: a batch of messages through the world model's decoder, per message."""
    torch.manual_seed(args.seed)
    model = WorldModel(SIZES[args.model_size], len(CHANNELS), args.image, len(ACTIONS)).eval()
    decode = layer_decoder(model, BevFrame(size=args.bev_size))
    rng = np.random.default_rng(args.seed)
    z = rng.integers(0, fmt.classes, (batch, fmt.groups))
    h = rng.normal(0, 1, (batch, fmt.deter)).astype(np.float32)
    decode(z[:1], h[:1])  # warm-up
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        decode(z, h)
        best = min(best, time.perf_counter() - start)
    return 1000 * best / batch


def _quality(args, states: list[WorldState]) -> dict:
    """Shared-channel recall and precision of ``lsi`` against the ``oracle`` view when
    decoding is perfect: each message's "latent" names its sender, whose true vehicle
    layer (itself and what it sees) is drawn by the BEV rasteriser."""
    overrides = [f"bev.size={args.bev_size}", f"comm.fixed_range={args.range}"]
    oracle = make_observer(load_config("quick", overrides=[*overrides, "setting=oracle"]))
    local = make_observer(load_config("quick", overrides=[*overrides, "setting=local"]))
    local.reset(states[0])
    fmt = LatentFormat(deter=1, max_waypoints=args.waypoints)
    frame = local.frame
    link = V2VLink(
        CommConfig(drop_prob=args.drop, auth=args.auth, h_wire="full"),  # z names the sender
        frame,
        fmt,
        np.random.default_rng(args.seed),
        True,
    )
    shared = CHANNEL_INDEX["shared"]
    hits = truth = drawn = 0
    for s in states:
        rows = np.flatnonzero(within_reach(s, args.range))
        none = np.zeros((len(rows), s.n), bool)
        views = local.rasteriser.render(s, rows, visible(s, rows, local.sensor), none, none)
        layers = np.zeros((s.n, frame.size, frame.size), np.uint8)
        layers[rows] = np.maximum(views[:, CHANNEL_INDEX["ego"]], views[:, CHANNEL_INDEX["seen"]])
        z = np.zeros((len(rows), fmt.groups), np.int64)
        z[:, 0], z[:, 1] = np.divmod(rows, fmt.classes)
        link.send(
            s, rows, z, np.zeros((len(rows), 1), np.float32), np.full(len(s.agent_rows), args.range)
        )
        fused = link.deliver(
            s, local.batch(s).rasters, lambda z, h, v=layers: v[z[:, 0] * 32 + z[:, 1]]
        )
        want, got = oracle.batch(s).rasters[:, shared] > 0, fused[:, shared] > 0
        hits, truth, drawn = hits + (got & want).sum(), truth + want.sum(), drawn + got.sum()
    return {
        "shared_recall": hits / max(truth, 1),
        "shared_precision": hits / max(drawn, 1),
        "oracle_shared_px_per_step": truth / len(states),
    }


def _auth_costs(args, fmt: LatentFormat, senders: int, verified_per_agent_step: float) -> dict:
    """Per scheme: tag bytes, and the best of three rounds of signing and verifying
    ``senders`` lsi messages, per message; a receiver verifies every message it accepts."""
    rng = np.random.default_rng(args.seed)
    w = fmt.max_waypoints
    msgs = Messages(
        sender=np.arange(senders),
        seq=np.zeros(senders, np.int64),
        time_ms=np.zeros(senders, np.int64),
        pose=rng.normal(0, 50, (senders, 3)).astype(np.float32),
        z=rng.integers(0, fmt.classes, (senders, fmt.groups)),
        h=rng.normal(0, 1, (senders, fmt.deter)).astype(np.float32),
        waypoints=rng.integers(0, WAYPOINT_GRID, (senders, w, 2)),
        n_waypoints=np.full(senders, w),
        action=np.zeros(senders, np.int64),
        keyframe=np.ones(senders, bool),
    )
    bodies = Codec(fmt).encode(msgs)
    out = {}
    for scheme in ("hmac", *SUITES):
        ring = Keyring(scheme)
        sign = verify = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            tags = [ring.tag(i, b) for i, b in enumerate(bodies)]
            t1 = time.perf_counter()
            ok = [ring.verify(i, b, t) for i, (b, t) in enumerate(zip(bodies, tags, strict=True))]
            t2 = time.perf_counter()
            assert all(ok)
            sign, verify = min(sign, t1 - t0), min(verify, t2 - t1)
        per_message = 1000 * verify / senders
        out[scheme] = {
            "tag_bytes": ring.tag_bytes,
            "sign_ms_per_message": 1000 * sign / senders,
            "verify_ms_per_message": per_message,
            "verify_ms_per_agent_step": per_message * verified_per_agent_step,
        }
    return out


def _summary(meter: BandwidthMeter) -> dict:
    s = meter.summary()
    return {
        "bytes_by_field": s["bytes_by_field"],
        "message_bytes": s["message_bytes"],
        "messages_per_step": s["messages_per_step"],
        "mb_per_step": s["mb_per_step"],
        "delivered_mb_per_step": s["delivered_bytes_per_step"] / 1e6,
        "received_mb_per_agent_step": s["received_bytes_per_agent_step"] / 1e6,
        "max_received_mb_per_agent_step": s["max_received_bytes_per_agent_step"] / 1e6,
    }


def run(args: argparse.Namespace) -> dict:
    if args.vehicles < 1 or not 1 <= args.agents <= args.vehicles:
        raise UserError("bench comm needs --vehicles >= 1 and 1 <= --agents <= --vehicles")
    if args.keyframe_every < 1 or args.delta_history < 1:
        raise UserError("bench comm needs --keyframe-every >= 1 and --delta-history >= 1")
    if args.h_wire == "keyframe" and args.vehicles > 1024:
        raise UserError("bench comm --h-wire keyframe checks at most 1024 --vehicles")
    if args.steps < 1 or not 0.0 <= args.drop <= 1.0 or not 0.0 <= args.connected_rate <= 1.0:
        raise UserError("bench comm needs --steps >= 1, --drop and --connected-rate in [0, 1]")
    if args.flood < 0:
        raise UserError("bench comm needs --flood >= 0")
    if args.scene == "sumo" and args.agents > 32:
        raise UserError("bench comm --scene sumo takes at most 32 agents (sim.agents)")
    states = scene(args)
    fmt = LatentFormat(
        deter=SIZES[args.model_size].deter, h_dtype=args.h_dtype, max_waypoints=args.waypoints
    )
    local = {"bytes_by_field": {}, "message_bytes": 0, "messages_per_step": 0, "mb_per_step": 0.0}
    torch.manual_seed(args.seed)
    model = WorldModel(SIZES[args.model_size], len(CHANNELS), args.image, fmt.actions).eval()
    latents = SenderLatents(model, fmt, args.seed)(states, args.range)
    keyed = model if args.h_wire == "keyframe" else None

    def latent_run(intentions, wire=args.h_wire, with_latents=True):
        rng = np.random.default_rng(args.seed)
        if with_latents:
            return _latent_run(args, states, latents, fmt, rng, intentions, wire, keyed)
        bare = dataclasses.replace(fmt, groups=0, deter=0)  # messages without z and h
        none = [(rows, z[:, :0], h[:, :0], act) for rows, z, h, act in latents]
        return _latent_run(args, states, none, bare, rng, intentions, wire)

    # the registered settings, by what they send
    sent = {
        s.name: latent_run(s.intentions, with_latents=s.latents)
        for s in SETTINGS.values()
        if s.sends == "messages"
    }
    lsi, send_ms, fuse_ms, link, decoded = sent["lsi"]
    full = _full_run(args, states, np.random.default_rng(args.seed), packed=False)
    full_packed = _full_run(args, states, np.random.default_rng(args.seed), packed=True)
    agents = float(np.mean([len(s.agent_rows) for s in states]))  # SUMO lets agents join
    out = {
        "scene": args.scene,
        "vehicles": args.vehicles,
        "vehicles_present": float(np.mean([s.n for s in states])),
        "agents": args.agents,
        "agents_present": agents,
        "range_m": args.range,
        "steps": args.steps,
        "model_size": args.model_size,
        "h_dim": fmt.deter,
        "h_dtype": args.h_dtype,
        "h_wire": args.h_wire,
        "bev_size": args.bev_size,
        "drop": args.drop,
        "connected_rate": args.connected_rate,
        **{s.name: local for s in SETTINGS.values() if s.sends == "nothing"},
        **{name: run[0] for name, run in sent.items()},
        **{s.name: full for s in SETTINGS.values() if s.sends == "raw_bev"},
        "full_packed": full_packed,
        "send_ms_per_step": send_ms,  # encode, sign, transmit and meter
        "fuse_ms_per_step": fuse_ms,
        # what one receiving vehicle pays per step without the shared decode: its own
        # fusion share and one decode per message it accepted
        "fuse_ms_per_agent_step": fuse_ms / agents,
        "decodes_per_agent_step": lsi["links_fused_per_step"] / agents,
        "paper_mb_per_step": PAPER_MB_PER_STEP,
    }
    if args.h_wire == "keyframe":
        today = latent_run(True, "full")
        runs = (link, decoded), (today[3], today[4])
        out["keyframes"] = _keyframe_costs(args, latents, runs, model, agents)
        out["keyframes"]["full_mb_per_step"] = today[0]["mb_per_step"]
        out["keyframes"]["roll_ms_per_step"] = 1000 * link.chains.roll_s / args.steps
    senders = max(1, round(lsi["messages_per_step"]))
    out["auth"] = args.auth
    out["auth_costs"] = _auth_costs(args, fmt, senders, lsi["links_accepted_per_step"] / agents)
    if args.flood:
        out["flood"] = flood(args, states, latents, fmt, roll(model), DT)
    if args.quality:
        out["lsi_perfect_decoding"] = _quality(args, states)
    if args.time_decoder:
        ms = _decode_ms_per_message(args, fmt)
        out["decode_ms_per_message"] = ms
        out["receiver_ms_per_agent_step"] = (
            out["fuse_ms_per_agent_step"] + out["decodes_per_agent_step"] * ms
        )
    return out
