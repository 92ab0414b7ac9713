"""The V2V link: one step of communication for all agents: send, channel, check, decode,
overlay.

``V2VLink`` is what the settings that send messages run each step
(``callwm.comm.latent_fusion``): ``lss`` (states only), ``lsi`` (states and intentions,
CALL) and ``local_wp`` (intentions only). Senders are the agents and the connected
background vehicles; each sends the (z, h) its world model computed from its own local
BEV (a format without latents, ``groups`` and ``deter`` 0, sends neither) and, with
``intentions``, its planned waypoints; under ``comm.h_wire: keyframe`` h travels in keyframes only
and receivers roll it forward from the deltas in between (``callwm.comm.keyframes``);
with ``comm.resync`` a receiver that hears a delta it cannot decode sends that sender a
signed resync request over a channel of its own (same loss, one step more latency), and
the sender's next message is a keyframe when the requester is within range of it and has
not had one in the last keyframe period (``callwm.comm.resync``). Every receiver decodes
an accepted message's latents
into a vehicle layer (once per sender: the weights are shared, so the image is the same
for every receiver), and the ``Overlay`` warps it into the receiver's frame and draws it.

The run clock (``clock_ms``) and the senders' sequence numbers only go forward for the
link's whole life: a state whose step is earlier than the last one seen starts a new
episode (as ``reset`` does), whether or not anyone called ``reset``, so an env driven
through any API keeps them monotonic. A link holds its keyring, which cannot be pickled.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from callwm.bev.frame import BevFrame
from callwm.comm.admission import Admission
from callwm.comm.auth import Keyring
from callwm.comm.channel import Channel
from callwm.comm.codec import Codec
from callwm.comm.keyframes import Chains, KeyframeSchedule, Roll
from callwm.comm.message import LatentFormat, Messages, quantise_waypoints
from callwm.comm.meter import BandwidthMeter
from callwm.comm.overlay import Overlay
from callwm.comm.resync import RESYNC_MARGIN_M, Resync
from callwm.comm.table import KeyTable
from callwm.config import CommConfig
from callwm.errors import UserError
from callwm.sim.world_state import WorldState

# (M, G) z indices, (M, D) h -> (M, H, W) uint8 vehicle layers in each sender's frame
LayerDecoder = Callable[[np.ndarray, np.ndarray], np.ndarray]


def within_reach(state: WorldState, radius: float) -> np.ndarray:
    """(N,) bool: vehicles that can send (agents, connected) within ``radius`` of an agent.

    The cost notes' rule: only these need their world model run each step.
    """
    agents = state.pos[state.agent_rows]  # (A, 2)
    if agents.shape[0] == 0:
        return np.zeros(state.n, bool)
    dist = np.linalg.norm(state.pos[:, None, :] - agents[None, :, :], axis=-1).min(axis=1)
    return (state.is_agent | state.is_connected) & (dist <= radius)


def per_agent(row_of: dict[int, int], receivers: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(A, M) bool: ``ok`` (R, M) of the ``receivers`` (R,) a delivery was sent to, by the
    rows ``row_of`` (vehicle id -> row) of the agents now; one that left has none."""
    out = np.zeros((len(row_of), ok.shape[1]), bool)
    for a, vid in enumerate(receivers.tolist()):
        if vid in row_of:
            out[row_of[vid]] = ok[a]
    return out


class V2VLink:
    def __init__(
        self,
        cfg: CommConfig,
        frame: BevFrame,
        fmt: LatentFormat,
        rng: np.random.Generator,
        intentions: bool,
        dt: float = 0.1,
        roll: Roll | None = None,
    ) -> None:
        """``roll``: the shared world model's recurrent step (``keyframes.roll``), which
        ``comm.h_wire: keyframe`` needs to roll the senders' h forward."""
        if cfg.latency_steps < 0 or cfg.max_age_steps < 0:
            raise UserError("comm.latency_steps and comm.max_age_steps must be >= 0")
        if cfg.max_age_steps < cfg.latency_steps:
            raise UserError(
                f"comm.max_age_steps ({cfg.max_age_steps}) is below comm.latency_steps "
                f"({cfg.latency_steps}): every message would arrive stale"
            )
        keyframes = cfg.h_wire == "keyframe" and fmt.deter > 0  # no h: nothing to key
        if keyframes and roll is None:
            raise ValueError("comm.h_wire keyframe needs the shared world model's roll")
        self.cfg, self.frame, self.fmt, self.intentions = cfg, frame, fmt, intentions
        self.keyring = None if cfg.auth == "none" else Keyring(cfg.auth, cfg.tag_bytes)
        history = cfg.delta_history
        self.codec = Codec(fmt, self.keyring, history)
        self.meter = BandwidthMeter(dt, split=self.codec.split, kind=self.codec.kind)
        self.channel = Channel(rng, cfg.latency_steps, cfg.drop_prob, self.meter)
        max_age_ms = self._max_age_ms = round(cfg.max_age_steps * dt * 1000)
        self.admission = Admission(max_age_ms)
        self.schedule = KeyframeSchedule(cfg.keyframe_every, history) if keyframes else None
        self.chains = Chains(roll, max_age_ms, history, fmt.h_bound) if keyframes else None
        self._step_ms = round(dt * 1000)
        self.resync: Resync | None = None  # keyframes only: else every message carries h
        if keyframes and cfg.resync:
            self.resync = Resync(cfg, rng, self.codec, self.meter, max_age_ms, self._step_ms)
        self.overlay = Overlay(frame)
        # dropped messages by reason, whole run: malformed or unauthentic payloads once
        # each (they are decoded once per sender), range/stale/replay per receiving link
        self.rejected: Counter = Counter()
        self.accepted = 0  # (receiver, message) pairs that passed every check, whole run
        self.fused = 0  # of those, pairs whose sender's window reaches the receiver's
        # the run's replay protection outlives episodes: sequence numbers go on rising per
        # sender and timestamps come from a run clock that starts each episode past
        # max_age, so a recorded message is a replay within its episode and stale after
        self._seq = KeyTable()  # vehicle id -> last sequence number sent
        self._epoch_ms = 0  # run clock at the start of this episode's clock
        self._now_ms = 0  # run clock at the latest step seen
        self._last_step = -1  # step of the latest state seen; -1: an episode starts

    def reset(self) -> None:
        """A new episode: what is in flight is lost; the run clock goes on ``max_age`` and
        a step later."""
        self._new_episode()
        self._last_step = -1

    def _new_episode(self) -> None:
        self.channel.reset()
        if self.resync is not None:
            self.resync.reset()
        if self.schedule is not None:
            self.schedule.reset()
            self.chains.reset()
        # more than max_age after the last step seen: nothing of an earlier episode is
        # fresh in this one
        self._epoch_ms = self._now_ms + self._max_age_ms + self._step_ms

    def clock_state(self) -> dict[str, Any]:
        """The run clock and each sender's last sequence number, JSON-safe: what a resumed
        run goes on from (``load_clock_state``)."""
        return {
            "clock_ms": self._now_ms,
            "senders": self._seq.keys.tolist(),
            "seq": self._seq.values.tolist(),
        }

    def load_clock_state(self, state: Any) -> None:
        """Go on from a ``clock_state``: the next step starts a new episode past its clock
        and every sender numbers on from its last message. A damaged state raises
        ``UserError`` saying what is wrong."""
        ok = isinstance(state, dict) and isinstance(state.get("clock_ms"), int)
        senders, seq = (state.get(k) for k in ("senders", "seq")) if ok else (None, None)
        ok = ok and isinstance(senders, list) and isinstance(seq, list)
        if (
            not ok
            or len(senders) != len(seq)
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in senders + seq)
        ):
            raise UserError("its 'link' entry is not a link's clock state")
        self._now_ms = state["clock_ms"]
        self._seq = KeyTable()
        self._seq.set(np.array(senders, np.int64), np.array(seq, np.int64))
        self.reset()

    def clock_ms(self, state: WorldState) -> int:
        """The run clock at ``state``: ms since the run started, across episodes; a state
        earlier than the last one seen begins a new episode."""
        if state.step < self._last_step:  # the world was reset behind the link's back
            self._new_episode()
        self._last_step = state.step
        self._now_ms = self._epoch_ms + round(state.time * 1000)
        return self._now_ms

    def messages(
        self,
        state: WorldState,
        rows: np.ndarray,
        z: np.ndarray,
        h: np.ndarray,
        actions: np.ndarray | None = None,
        keyframe: np.ndarray | None = None,
    ) -> Messages:
        """The messages of the vehicles at ``rows`` (S,), with z (S, G), h (S, D), the
        actions (S,) that led to them (None: 0) and which are keyframes (None: all)."""
        ids = state.ids[rows]
        seq = self._seq.get(ids, -1) + 1  # (S,) per-sender counters
        self._seq.set(ids, seq)
        pose = np.column_stack([state.pos[rows], state.yaw[rows]])  # (S, 3)
        w = self.fmt.max_waypoints
        cells, n = np.zeros((len(rows), w, 2), np.int64), np.zeros(len(rows), np.int64)
        if self.intentions:
            pts, valid = state.waypoints[rows, :w], state.waypoints_valid[rows, :w]
            cells[:, : pts.shape[1]], n = quantise_waypoints(self.frame, pts, valid, pose)
        return Messages(
            sender=ids.astype(np.int64),
            seq=seq,
            time_ms=np.full(len(rows), self.clock_ms(state), np.int64),
            pose=pose.astype(np.float32),
            z=np.asarray(z, np.int64),
            h=np.asarray(h, np.float32),
            waypoints=cells,
            n_waypoints=n,
            action=np.zeros(len(rows), np.int64) if actions is None else np.asarray(actions),
            keyframe=np.ones(len(rows), bool) if keyframe is None else keyframe,
        )

    def send(
        self,
        state: WorldState,
        rows: np.ndarray,
        z: np.ndarray,
        h: np.ndarray,
        ranges: np.ndarray,
        extra: list[tuple[bytes, np.ndarray]] = (),
        actions: np.ndarray | None = None,
    ) -> list[bytes]:
        """Encode and transmit; ``ranges`` (A,) are the agents' current ranges, ``actions``
        (S,) the senders' actions that led to z and h (None: 0).

        ``extra`` are raw transmissions (payload, transmitter position (2,)) from radios
        that are not vehicles of the world, e.g. an attacker's.
        """
        ids, pos = state.ids[rows], state.pos[rows]
        agents = state.agent_rows
        msgs = self.messages(state, rows, z, h, actions)
        if self.schedule is not None:
            receivers, where = state.ids[agents], state.pos[agents]
            heard = self.channel.heard(ids, pos, receivers, where, ranges)
            asked = np.zeros(0, np.int64)
            if self.resync is not None:
                near = self.channel.heard(ids, pos, receivers, where, ranges + RESYNC_MARGIN_M)
                asked, refused = self.resync.answer(
                    state, self.clock_ms(state), receivers, ids, near
                )
                self.rejected.update(refused)
            key = self.schedule.due(ids, msgs.seq, receivers, heard, asked)
            msgs = self.schedule.repeat(dataclasses.replace(msgs, keyframe=key))
        payloads = self.codec.encode(msgs)
        if extra:
            payloads = payloads + [p for p, _ in extra]
            ids = np.concatenate([ids, np.full(len(extra), -1)])
            pos = np.concatenate([pos, np.array([xy for _, xy in extra]).reshape(-1, 2)])
        self.channel.send(
            state.step, payloads, ids, pos, state.ids[agents], state.pos[agents], ranges
        )
        return payloads

    def receive(self, state: WorldState) -> tuple[Messages, np.ndarray]:
        """Messages due now that pass every check, and accepted (A, M) per current agent."""
        agents = state.ids[state.agent_rows]
        row_of = {vid: a for a, vid in enumerate(agents.tolist())}
        parts, masks, lacking = [], [], []
        now = self.clock_ms(state)
        for d in self.channel.receive(state.step):
            got = np.flatnonzero(d.mask.any(axis=0))  # payloads someone received
            msgs, idx, rejected = self.codec.decode([d.payloads[i] for i in got])
            ok, refused = self.admission.admit(
                now, d.receivers, d.receiver_pos, d.ranges, msgs, d.mask[:, got[idx]]
            )
            if self.chains is not None:
                taken = ok
                msgs, ok = self.chains.follow(now, d.receivers, msgs, ok)
                refused["chain"] = int(taken.sum() - ok.sum())  # deltas of a chain they lost
                a, j = np.nonzero(taken & ~ok)
                lacking.append((d.receivers[a], msgs.sender[j], d.ranges[a]))
            self.rejected.update(rejected)
            self.rejected.update(+refused)
            parts.append(msgs)
            masks.append(per_agent(row_of, d.receivers, ok))
        if self.resync is not None and lacking:
            self.resync.ask(state, now, *(np.concatenate(c) for c in zip(*lacking, strict=True)))
        msgs = Messages.concat(parts, self.fmt)
        accepted = np.concatenate(masks, axis=1) if masks else np.zeros((len(agents), 0), bool)
        used = accepted.any(axis=0)
        self.accepted += int(accepted.sum())
        return msgs.take(used), accepted[:, used]

    def deliver(
        self,
        state: WorldState,
        bev: np.ndarray,
        decode_layers: LayerDecoder | None,
    ) -> np.ndarray:
        """Receive, decode and overlay onto the agents' local BEVs (A, C, H, W); returns
        the updated BEVs. Without ``decode_layers`` (messages without latents) only the
        waypoints are drawn."""
        msgs, accepted = self.receive(state)
        agents = state.agent_rows
        pose = np.column_stack([state.pos[agents], state.yaw[agents]])
        # decode only what can show in some receiver's window
        accepted &= self.overlay.reachable(pose, msgs.pose.astype(np.float64))
        used = accepted.any(axis=0)
        msgs, accepted = msgs.take(used), accepted[:, used]
        self.fused += int(accepted.sum())
        layers = None
        if len(msgs) and decode_layers is not None:
            layers = decode_layers(msgs.z, msgs.h)
        wp = (msgs.waypoints, msgs.n_waypoints) if self.intentions else (None, None)
        return self.overlay.draw(bev, pose, accepted, msgs.pose.astype(np.float64), layers, *wp)
