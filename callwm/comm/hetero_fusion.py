"""Hetero fusion: the ``hetero`` setting, agents whose world models differ (Appendix F).

The agents fall into model groups (``model.groups``); the rollout tells the fusion each
agent's group every step (``set_groups``, through ``callwm.comm.sharing``), and the
connected background vehicles are group 0's (they run its world model, as in ``lsi``).
Each group has a ``LatentFusion`` of its own model: its senders step their states with it
and send (z, h) and waypoints over its link, heard only by the agents of the same group,
which decode them with that model as ``lsi`` does. Every sender also sends its local BEV
(``LocalBevCodec``: its own occluded view and its route, ``FUSED_CHANNELS``, ``deflate``)
over a ``BevLink``, heard only by the agents of other groups, which warp and fuse it into
their BEVs (``fuse_bevs``) before their encoders see them. Both kinds travel over the same
range-limited channel model (range, latency, loss), pass the same admission checks (self,
range, stale, replay) and carry a tag of the same keyring (group 0's link's); a BEV
message that fails is refused, counted by reason, and changes nothing. ``on_air`` gives
the bytes of each kind (``latent``, ``bev``), which the metering logs per step.

With one group there is no BEV link at all: the fusion is group 0's ``LatentFusion``
alone, so ``hetero`` is ``lsi`` exactly. Agents joining in a step (all of them at a reset)
are taken to fill the free slots in row order, as the rollout assigns them at a reset.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from callwm.bev.frame import BevFrame
from callwm.bev.observer import Fusion
from callwm.comm.admission import Admission
from callwm.comm.auth import Keyring
from callwm.comm.bev_fusion import FUSED_CHANNELS, fuse_bevs
from callwm.comm.bev_message import BevMessages, LocalBevCodec
from callwm.comm.channel import Channel
from callwm.comm.latent_fusion import LatentFusion
from callwm.comm.link import per_agent, within_reach
from callwm.comm.meter import BandwidthMeter
from callwm.comm.overlay import Overlay
from callwm.comm.table import KeyTable
from callwm.config import Config
from callwm.dreamer.protocol import WorldModelProtocol
from callwm.errors import UserError
from callwm.sim.world_state import WorldState


class BevLink:
    """Local BEV messages over a range-limited channel: encode, send, receive, check."""

    def __init__(
        self,
        cfg: Config,
        frame: BevFrame,
        keyring: Keyring | None,
        rng: np.random.Generator,
    ) -> None:
        comm, dt = cfg.comm, cfg.sim.dt
        self.frame = frame
        self.codec = LocalBevCodec(cfg.bev.size, keyring, channels=FUSED_CHANNELS)
        self.meter = BandwidthMeter(dt, split=self.codec.split, kind=lambda _: "bev")
        self.channel = Channel(rng, comm.latency_steps, comm.drop_prob, self.meter)
        self.admission = Admission(round(comm.max_age_steps * dt * 1000))
        self.rejected: Counter = Counter()  # as ``V2VLink.rejected``
        self.accepted = 0  # (receiver, message) pairs that passed every check
        self.fused = 0  # of those, pairs whose sender's window reaches the receiver's
        self._seq = KeyTable()  # vehicle id -> last sequence number sent: the run's

    def reset(self) -> None:
        self.channel.reset()

    def send(
        self,
        state: WorldState,
        now_ms: int,
        rows: np.ndarray,
        bevs: np.ndarray,
        sender_group: np.ndarray,
        receiver_group: np.ndarray,
        ranges: np.ndarray,
    ) -> list[bytes]:
        """The vehicles at ``rows`` (S,) of groups ``sender_group`` (S,) send their local
        BEVs ``bevs`` (S, C, H, W); the agents, of ``receiver_group`` (A,), hear those of
        other groups within their ``ranges`` (A,)."""
        ids, pos = state.ids[rows], state.pos[rows]
        seq = self._seq.get(ids, -1) + 1
        self._seq.set(ids, seq)
        pose = np.column_stack([pos, state.yaw[rows]])
        times = np.full(len(rows), now_ms, np.int64)
        payloads = self.codec.encode(ids, seq, times, pose, bevs)
        agents = state.agent_rows
        for g in np.unique(sender_group):  # each group's radios, heard by the other groups
            own = np.flatnonzero(sender_group == g)
            self.channel.send(
                state.step,
                [payloads[i] for i in own],
                ids[own],
                pos[own],
                state.ids[agents],
                state.pos[agents],
                np.where(receiver_group != g, ranges, -1.0),
            )
        return payloads

    def receive(self, state: WorldState, now_ms: int) -> tuple[BevMessages, np.ndarray]:
        """The BEV messages due now that pass every check, and accepted (A, M) per agent."""
        agents = state.ids[state.agent_rows]
        row_of = {vid: a for a, vid in enumerate(agents.tolist())}
        parts, masks = [], []
        for d in self.channel.receive(state.step):
            got = np.flatnonzero(d.mask.any(axis=0))
            msgs, idx, rejected = self.codec.decode([d.payloads[i] for i in got])
            ok, refused = self.admission.admit(
                now_ms, d.receivers, d.receiver_pos, d.ranges, msgs, d.mask[:, got[idx]]
            )
            self.rejected.update(rejected)
            self.rejected.update(+refused)
            parts.append(msgs)
            masks.append(per_agent(row_of, d.receivers, ok))
        if not parts:
            return self.codec.decode([])[0], np.zeros((len(agents), 0), bool)
        msgs = BevMessages(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))
        accepted = np.concatenate(masks, axis=1)
        self.accepted += int(accepted.sum())
        return msgs, accepted

    def deliver(self, state: WorldState, now_ms: int, bev: np.ndarray) -> np.ndarray:
        """Receive, check and fuse into the agents' BEVs (A, C, H, W); returns them."""
        msgs, accepted = self.receive(state, now_ms)
        if not len(msgs):
            return bev
        agents = state.agent_rows
        pose = np.column_stack([state.pos[agents], state.yaw[agents]])
        sender_pose = msgs.pose.astype(np.float64)
        self.fused += int((accepted & Overlay(self.frame).reachable(pose, sender_pose)).sum())
        return fuse_bevs(self.frame, bev, pose, sender_pose, msgs.masks, accepted)

    def seq_state(self) -> dict[str, list[int]]:
        return {"senders": self._seq.keys.tolist(), "seq": self._seq.values.tolist()}

    def load_seq_state(self, state: Any) -> None:
        ok = isinstance(state, dict) and all(isinstance(state.get(k), list) for k in _SEQ)
        if not ok or len(state["senders"]) != len(state["seq"]):
            raise UserError("its 'link' entry has no BEV link's sequence numbers")
        self._seq = KeyTable()
        self._seq.set(np.array(state["senders"], np.int64), np.array(state["seq"], np.int64))


_FIELDS = ("sender", "seq", "time_ms", "pose", "masks")
_SEQ = ("senders", "seq")


class HeteroFusion(Fusion):
    """The observer's fusion under ``hetero``: a ``LatentFusion`` per model group and,
    with several groups, a ``BevLink`` between them."""

    def __init__(
        self, cfg: Config, models: Sequence[WorldModelProtocol], rng: np.random.Generator
    ) -> None:
        self._args = cfg, tuple(models), rng  # what a pickled copy is built from
        seeds = rng.bit_generator.seed_seq.spawn(len(models)) if len(models) > 1 else []
        rngs = [rng] + [np.random.default_rng(s) for s in seeds[1:]]
        self.parts = [LatentFusion(cfg, m, r) for m, r in zip(models, rngs, strict=True)]
        self.link = self.parts[0].link  # group 0's: the run clock
        self.bev = None
        if len(models) > 1:
            self.bev = BevLink(
                cfg, self.link.frame, self.link.keyring, np.random.default_rng(seeds[0])
            )
        self._groups = KeyTable()  # agent vehicle id -> its group
        self._joining = np.zeros(0, np.int64)  # the groups of the free slots, in order

    def __reduce__(self):
        return HeteroFusion, self._args

    def set_groups(self, ids: np.ndarray, groups: np.ndarray, joining: np.ndarray) -> None:
        self._groups = KeyTable()
        self._groups.set(np.asarray(ids, np.int64), np.asarray(groups, np.int64))
        self._joining = np.asarray(joining, np.int64)

    def set_actions(self, actions: dict[int, int]) -> None:
        for part in self.parts:
            part.set_actions(actions)

    def reset(self) -> None:
        for part in self.parts:
            part.reset()
        if self.bev is not None:
            self.bev.reset()

    def on_air(self) -> dict[str, int]:
        out = {"latent": sum(p.link.meter.on_air for p in self.parts)}
        if self.bev is not None:
            out["bev"] = self.bev.meter.on_air
        return out

    def refused(self) -> Counter:
        out = sum((p.link.rejected for p in self.parts), Counter())
        return out + self.bev.rejected if self.bev is not None else out

    def clock_state(self) -> dict[str, Any]:
        out = self.link.clock_state()
        if self.bev is not None:
            out["groups"] = [p.link.clock_state() for p in self.parts[1:]]
            out["bev"] = self.bev.seq_state()
        return out

    def load_clock_state(self, state: Any) -> None:
        self.link.load_clock_state(state)
        if self.bev is None:
            return
        groups = state.get("groups")
        if not isinstance(groups, list) or len(groups) != len(self.parts) - 1:
            raise UserError(f"its 'link' entry is not the clock state of {len(self.parts)} groups")
        for part, s in zip(self.parts[1:], groups, strict=True):
            part.link.load_clock_state(s)
        self.bev.load_seq_state(state.get("bev"))

    def group_of(self, state: WorldState, rows: np.ndarray) -> np.ndarray:
        """(R,) the group of the vehicles at ``rows``: background vehicles are group 0's;
        agents not yet in a slot take the free slots' groups in row order."""
        out = self._groups.get(state.ids[rows], -1)
        out[~state.is_agent[rows]] = 0
        new = np.flatnonzero(out < 0)
        slots = self._joining[: len(new)]
        out[new] = 0
        out[new[: len(slots)]] = slots
        return out

    def __call__(
        self, state: WorldState, rows: np.ndarray, rasters: np.ndarray, ranges: np.ndarray
    ) -> None:
        first = self.parts[0]
        if self.bev is None:  # one group: lsi
            first(state, rows, rasters, ranges)
            return
        send = np.flatnonzero(within_reach(state, first.reach))
        views = first.local_views(state, send, rows, rasters)  # before anything is fused
        sender_group, receiver_group = self.group_of(state, send), self.group_of(state, rows)
        for g, part in enumerate(self.parts):
            mine = sender_group == g
            own = None if views is None else views[mine]
            part.transmit(state, send[mine], own, np.where(receiver_group == g, ranges, -1.0))
        now = self.link.clock_ms(state)
        if len(send):
            self.bev.send(state, now, send, views, sender_group, receiver_group, ranges)
        for part in self.parts:
            rasters[:] = part.link.deliver(state, rasters, part.decode)
        rasters[:] = self.bev.deliver(state, now, rasters)
