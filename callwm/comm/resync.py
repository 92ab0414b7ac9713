"""Resync requests: a receiver that hears a delta it cannot decode asks its sender for a
keyframe (``comm.resync``, under ``comm.h_wire: keyframe``).

A request (``callwm.comm.message.Requests``, signed by its requester) travels over a
channel of its own: sent while the requester receives step t, it reaches its sender for
step t + 1 (plus the latency), subject to the same loss, and is checked for age (one step
more than messages: its channel is a step slower) and replay apart from the messages.
The sender's next message is a keyframe when the ``ResyncGate`` answers the request.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from callwm.comm.admission import POSE_TOLERANCE_M, Admission
from callwm.comm.channel import Channel
from callwm.comm.codec import Codec
from callwm.comm.message import Requests
from callwm.comm.meter import BandwidthMeter
from callwm.comm.table import KeyTable, link_keys
from callwm.config import CommConfig
from callwm.sim.world_state import WorldState

RESYNC_MARGIN_M = POSE_TOLERANCE_M  # beyond its range a requester cannot hear the keyframe


class ResyncGate:
    """Which resync requests a sender answers with a keyframe: those of a requester that
    is, as the sender sends, within its own range of the sender (plus
    ``RESYNC_MARGIN_M``), at most once per keyframe period per (requester, sender) link.
    A requester farther off could not hear the keyframe it asks for; one that asks more
    often gets the period's keyframe. So a receiver can add at most one keyframe per
    period to each sender it hears."""

    def __init__(self, period_ms: int) -> None:
        self.period_ms = period_ms
        self._answered = KeyTable()  # (requester, sender) link key -> ms of the answer

    def answer(
        self,
        now_ms: int,
        requesters: np.ndarray,
        targets: np.ndarray,
        receivers: np.ndarray,
        senders: np.ndarray,
        near: np.ndarray,
    ) -> tuple[np.ndarray, dict[str, int]]:
        """Requests (R,) of ``requesters`` to ``targets``, authentic and fresh; the agents
        ``receivers`` (A,) and the ``senders`` (S,) of this step, near (A, S): within the
        receiver's range plus the margin. Returns the ids of the senders that answer, and
        the refusals counted by reason."""
        table = self._answered
        recent = table.values > now_ms - self.period_ms
        table.keys, table.values = table.keys[recent], table.values[recent]
        keys, first = np.unique(link_keys(requesters, targets), return_index=True)
        requesters, targets = requesters[first], targets[first]
        rows, cols = KeyTable(), KeyTable()  # agent id -> row, sender id -> column
        rows.set(receivers, np.arange(len(receivers)))
        cols.set(senders, np.arange(len(senders)))
        a, j = rows.get(requesters, -1), cols.get(targets, -1)
        known = (a >= 0) & (j >= 0)
        known[known] = near[a[known], j[known]]
        often = known & (table.get(keys, -(1 << 62)) > now_ms - self.period_ms)
        ok = known & ~often
        table.set(keys[ok], np.full(int(ok.sum()), now_ms, np.int64))
        refused = {"request_range": int((~known).sum()), "request_often": int(often.sum())}
        return np.unique(targets[ok]), {k: v for k, v in refused.items() if v}


class Resync:
    """The link's resync requests: receivers ``ask``, senders take in what reached them
    and ``answer``. Request bytes count on the link's ``meter``."""

    def __init__(
        self,
        cfg: CommConfig,
        rng: np.random.Generator,
        codec: Codec,
        meter: BandwidthMeter,
        max_age_ms: int,
        step_ms: int,
    ) -> None:
        self.codec, self.meter = codec, meter
        self.channel = Channel(rng, cfg.latency_steps + 1, cfg.drop_prob)
        self.admission = Admission(max_age_ms + step_ms)
        self.gate = ResyncGate(cfg.keyframe_every * step_ms)
        self._seq = KeyTable()  # requester id -> last request seq

    def reset(self) -> None:
        """A new episode: the requests in flight are lost."""
        self.channel.reset()

    def ask(
        self,
        state: WorldState,
        now_ms: int,
        requesters: np.ndarray,
        targets: np.ndarray,
        ranges: np.ndarray,
    ) -> None:
        """Send one request per (requester, target) link: the requester heard a delta of
        ``target`` it could not decode, over its range ``ranges``."""
        _, first = np.unique(link_keys(requesters, targets), return_index=True)
        here = np.isin(targets[first], state.ids) & np.isin(requesters[first], state.ids)
        first = first[here]  # both still in the world
        if not len(first):
            return
        requesters, targets, ranges = requesters[first], targets[first], ranges[first]
        seq = self._seq.get(requesters, -1) + 1  # one number per requester and step
        asking, at = np.unique(requesters, return_index=True)
        self._seq.set(asking, seq[at])
        requests = Requests(
            sender=requesters,
            seq=seq,
            time_ms=np.full(len(requesters), now_ms, np.int64),
            target=targets,
        )
        payloads = self.codec.encode_requests(requests)
        self.meter.transmit(payloads)
        row = {vid: r for r, vid in enumerate(state.ids.tolist())}
        pos = state.pos[[row[int(v)] for v in np.r_[requesters, targets]]]
        n = len(requesters)
        # receiver row i is request i's target, listening over its requester's range
        self.channel.send(state.step, payloads, requesters, pos[:n], targets, pos[n:], ranges)

    def answer(
        self,
        state: WorldState,
        now_ms: int,
        receivers: np.ndarray,
        senders: np.ndarray,
        near: np.ndarray,
    ) -> tuple[np.ndarray, Counter]:
        """The ids of the ``senders`` (S,) of this step whose message answers a request
        with a keyframe, given the agents ``receivers`` (A,) and near (A, S) (as
        ``ResyncGate.answer``); and the refused requests counted by reason."""
        requesters, targets, refused = self._taken(state, now_ms)
        keyframes, gated = self.gate.answer(now_ms, requesters, targets, receivers, senders, near)
        refused.update(gated)
        return keyframes, refused

    def _taken(self, state: WorldState, now_ms: int) -> tuple[np.ndarray, np.ndarray, Counter]:
        """The (requester, sender) ids of the authentic, fresh requests (each its own
        target's copy) the senders took in since their last message, and the refused
        ones counted by reason."""
        asked, refused = [np.zeros((2, 0), np.int64)], Counter()
        for d in self.channel.receive(state.step):
            got = np.flatnonzero(np.diagonal(d.mask))
            requests, idx, rejected = self.codec.decode_requests([d.payloads[i] for i in got])
            targets = d.receivers[got[idx]]  # the vehicle that got each copy
            mask = np.diag(requests.target == targets)
            ok, late = self.admission.timely(now_ms, targets, requests, mask)
            refused.update({f"request_{k}": v for k, v in (rejected + late).items()})
            took = ok.any(axis=0)
            asked.append(np.stack([requests.sender[took], requests.target[took]]))
        requesters, targets = np.concatenate(asked, axis=1)
        return requesters, targets, refused
