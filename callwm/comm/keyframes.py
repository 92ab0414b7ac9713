"""Send h once: keyframes, deltas, and the receivers' tracked state of each sender.

In DreamerV3, h_t = GRU(h_{t-1}, z_{t-1}, a_{t-1}) is a deterministic function of what came
before, and every vehicle holds the same weights. So under ``comm.h_wire: keyframe`` a
sender sends its full state (h, z) only in a keyframe and otherwise a delta: z and the
action that led to the new state. A receiver that holds the sender's previous (h, z)
rolls h forward itself (``roll``) and decodes as if h had travelled.

Sender side, ``KeyframeSchedule``: a message is a keyframe when the sender's own chain
restarts (it did not send the step before, e.g. at an episode start), when a receiver
that did not hear it the step before hears it now (one that joins its range), or when
``comm.keyframe_every`` messages have gone since its last keyframe (a receiver that
lost a delta gets back on), or, with ``comm.resync``, when a receiver asked for one the
step before (it heard a delta it could not decode). With ``comm.delta_history`` K > 1 it also gives each delta
its history (``repeat``): the (z, action) of up to K - 1 steps before it, back to the
chain's last restart. Periodic and join keyframes are steps of the chain like any other,
so the history reaches across them, and a receiver that lost one rolls over its step.

Receiver side, ``Chains``: one tracked state per sender, advanced in one batch over all
senders (the weights are shared, so every receiver that followed the chain computes the
same h), one roll per step, and a record per (receiver, sender) link of the last message
that receiver took in. Only a message some receiver accepted (``callwm.comm.admission``)
moves a chain; a chain not moved for ``max_age_ms`` is dropped, and at most
``MAX_CHAINS`` are held (the newest), so a flood of senders costs bounded memory. Every
rolled h is checked against the format's bound (``LatentFormat.h_bound``): a chain whose
roll leaves it (or turns non-finite) is dropped and its delta decodes nowhere
(``broken``). A receiver decodes a delta only when the delta's own step and its
history hold every step since the last message it took in of that chain, i.e. when it
could roll its own state forward to the delta from what it holds and what the delta
carries, whatever the tracked state is (it may have taken a keyframe that receiver
lost); after a longer run of losses, refusals or replays, or a lost restart, it decodes
nothing of that sender until the next keyframe, so no one decodes from a state that may
be wrong.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from callwm.comm.message import Messages, within_bound
from callwm.comm.table import KeyTable, link_keys

# h (M, D) float32, z (M, G) indices, action (M,) -> h (M, D) float32 one step later
# (the shared world model's recurrent step: ``callwm.comm.latent_view.roll``)
Roll = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
MAX_CHAINS = 4096  # tracked sender states at most, as the receivers' key cache


class KeyframeSchedule:
    """Decides, per sender and step, whether its message is a keyframe, and what a delta
    repeats of the steps before it."""

    def __init__(self, every: int, history: int = 1) -> None:
        self.every, self.slots = every, history - 1
        self._last_key = KeyTable()  # sender id -> seq of its last keyframe
        self.reset()

    def reset(self) -> None:
        """A new episode: every chain restarts."""
        self._sent = np.zeros(0, np.int64)  # sorted ids that sent the step before
        self._heard = np.zeros(0, np.int64)  # sorted link keys heard the step before
        # what each of those senders' next delta repeats: sorted ids, z (P, K - 1, G) and
        # actions (P, K - 1), as ``Messages.past_z`` and ``past_action``
        none = np.zeros((0, self.slots), np.int64)
        self._past = (np.zeros(0, np.int64), none[..., None], none)

    def due(
        self,
        ids: np.ndarray,
        seq: np.ndarray,
        receivers: np.ndarray,
        heard: np.ndarray,
        asked: np.ndarray = (),
    ) -> np.ndarray:
        """(S,) bool keyframes for senders ``ids`` (S,) sending ``seq`` (S,), given which
        receivers (A,) hear them now, heard (A, S), and the ids of the senders that took in
        a resync request since their last message, ``asked``."""
        ids = np.asarray(ids, np.int64)
        restart = ~np.isin(ids, self._sent)
        a, s = np.nonzero(heard)
        keys = link_keys(receivers[a], ids[s])
        joined = np.zeros(len(ids), bool)
        joined[s[~np.isin(keys, self._heard)]] = True
        period = seq - self._last_key.get(ids, -(1 << 40)) >= self.every
        key = restart | joined | period | np.isin(ids, asked)
        self._last_key.set(ids[key], seq[key])
        self._sent, self._heard = np.unique(ids), np.unique(keys)
        return key

    def repeat(self, msgs: Messages) -> Messages:
        """``msgs``, a step's messages whose keyframes ``due`` marked, with each delta's
        history: the steps before it back to its chain's last restart, at most K - 1.

        A periodic or join keyframe's step is one of them: its z and the action that led
        to it, which the sender holds, so a receiver that lost the keyframe rolls over it.
        A restart's is not, as its h does not follow from the step before."""
        m, slots = len(msgs), self.slots
        past_z = np.zeros((m, slots, msgs.z.shape[1]), np.int64)
        past_action = np.full((m, slots), -1, np.int64)
        ids, z, action = self._past
        at = np.minimum(np.searchsorted(ids, msgs.sender), max(len(ids) - 1, 0))
        went_on = np.flatnonzero(ids[at] == msgs.sender) if len(ids) else at[:0]
        past_z[went_on], past_action[went_on] = z[at[went_on]], action[at[went_on]]
        own = np.full(m, -1, np.int64)  # a restart's step cannot be rolled to
        own[went_on] = msgs.action[went_on]
        order = np.argsort(msgs.sender)
        self._past = (
            msgs.sender[order],
            np.concatenate([msgs.z[:, None], past_z], axis=1)[order, :slots],
            np.concatenate([own[:, None], past_action], axis=1)[order, :slots],
        )
        past_z[msgs.keyframe], past_action[msgs.keyframe] = 0, -1  # a keyframe carries h
        return dataclasses.replace(msgs, past_z=past_z, past_action=past_action)


class Chains:
    """The receivers' tracked state of each sender and who follows it."""

    def __init__(
        self, roll_step: Roll, max_age_ms: int, history: int = 1, h_bound: float = np.inf
    ) -> None:
        self.roll = roll_step
        self.max_age_ms = max_age_ms
        self.history = history  # K: steps a delta carries at most (its own included)
        self.h_bound = h_bound  # |h| of an honest state (``LatentFormat.h_bound``)
        self.broken = 0  # deltas whose rolled h left the bound, whole run
        self.rolled = 0  # RSSM steps run on tracked states, whole run (one per step)
        self.rolled_links = 0  # steps rolled per receiving link: each receiver's own rolls
        self.roll_s = 0.0  # seconds spent rolling
        self.reset()

    def reset(self) -> None:
        self._ids = np.zeros(0, np.int64)  # (K,) sorted sender ids tracked
        self._seq = np.zeros(0, np.int64)  # (K,) seq of the state held
        self._when = np.zeros(0, np.int64)  # (K,) its timestamp
        self._h: np.ndarray | None = None  # (K, D) float32
        self._z: np.ndarray | None = None  # (K, G)
        self._links = KeyTable()  # (receiver, sender) -> seq of the last message taken in

    def __len__(self) -> int:
        """Senders tracked."""
        return len(self._ids)

    @property
    def links(self) -> int:
        """(receiver, sender) links that can still follow their sender's chain."""
        return len(self._links.keys)

    @property
    def nbytes(self) -> int:
        """Bytes the tracked states and the link records hold."""
        held = [self._ids, self._seq, self._when, self._links.keys, self._links.values]
        return sum(a.nbytes for a in held + [a for a in (self._h, self._z) if a is not None])

    def _held(self, senders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P,) row of each sender's chain and the seq held (-2 where none is)."""
        if not len(self._ids):
            return np.zeros(len(senders), np.int64), np.full(len(senders), -2, np.int64)
        at = np.minimum(np.searchsorted(self._ids, senders), len(self._ids) - 1)
        return at, np.where(self._ids[at] == senders, self._seq[at], -2)

    def follow(
        self, now_ms: int, receivers: np.ndarray, msgs: Messages, accepted: np.ndarray
    ) -> tuple[Messages, np.ndarray]:
        """Take in authentic messages ``msgs`` (M,) that receivers (A,) accepted (A, M).

        Returns the messages with each decodable delta's h filled in from its sender's
        tracked state, and accepted (A, M) narrowed to the links that can decode. Messages
        no receiver accepted move no chain.
        """
        taken = np.flatnonzero(accepted.any(axis=0))
        part, ok = self._follow(now_ms, receivers, msgs.take(taken), accepted[:, taken])
        h, out = msgs.h.copy(), np.zeros_like(accepted)
        h[taken], out[:, taken] = part.h, ok
        return dataclasses.replace(msgs, h=h), out

    def _follow(
        self, now_ms: int, receivers: np.ndarray, msgs: Messages, accepted: np.ndarray
    ) -> tuple[Messages, np.ndarray]:
        """``follow`` on messages every one of which some receiver accepted."""
        m = len(msgs)
        if self._h is None:
            self._h = np.zeros((0, msgs.h.shape[1]), np.float32)
            self._z = np.zeros((0, msgs.z.shape[1]), np.int64)
        # one head row per sender, its newest message here; older copies are replays
        order = np.lexsort((-msgs.seq, msgs.sender))
        start = np.diff(msgs.sender[order], prepend=-1) != 0
        first = order[start]
        same = np.empty(m, np.int64)  # row -> its sender's head row
        same[order] = first[np.cumsum(start) - 1]
        head = np.zeros(m, bool)
        head[first] = True
        at, held = self._held(msgs.sender)
        # a delta continues its sender's chain when its own step and its history hold every
        # step after the state held; a keyframe newer than the state held replaces it
        key = msgs.keyframe
        steps = 1 + (msgs.past_action >= 0).sum(axis=1)  # (M,) steps a delta carries
        behind = msgs.seq - held  # steps to roll
        cont = head & ~key & (held >= 0) & (behind >= 1) & (behind <= steps)
        sync = head & key & (msgs.seq > held)
        h = msgs.h.copy()
        rows = np.flatnonzero(cont)
        broken = np.zeros(m, bool)
        if len(rows):
            start = time.perf_counter()
            h[rows], broken[rows] = self._roll(msgs.take(rows), at[rows], behind[rows])
            self.roll_s += time.perf_counter() - start
            self.rolled += int(behind[rows].sum())
            self.broken += int(broken.sum())
            cont &= ~broken
            h[broken] = 0.0  # decoded nowhere
        rolled = ~key & (msgs.seq == msgs.seq[same]) & cont[same]  # and copies of those heads
        h[rolled] = h[same[rolled]]
        # a receiver decodes a delta when the delta carries every step since the last
        # message of that chain it took in: when it could roll its own state to the delta,
        # even where the tracked state took a keyframe this receiver lost
        a, j = np.nonzero(accepted)
        keys = link_keys(receivers[a], msgs.sender[j])
        gone = msgs.seq[j] - self._links.get(keys, -(1 << 40))  # steps it missed, plus one
        ok = key[j] | (rolled[j] & (gone >= 1) & (gone <= steps[j]))
        out = accepted.copy()
        out[a[~ok], j[~ok]] = False
        self.rolled_links += int(gone[ok & ~key[j]].sum())
        self._links.set(keys[ok], msgs.seq[j[ok]])  # one accepted copy per link
        # chains move to their new heads; one with a gap its deltas do not fill is no
        # longer held
        moved = np.flatnonzero(cont | sync)
        gap = (head & ~key & (held >= 0) & (behind > steps)) | broken
        drop = np.isin(self._ids, np.r_[msgs.sender[gap], msgs.sender[moved]])
        drop |= self._when < now_ms - self.max_age_ms  # too old for any delta to continue
        ids = np.r_[self._ids[~drop], msgs.sender[moved]]
        when = np.r_[self._when[~drop], msgs.time_ms[moved]]
        order = np.argsort(ids)
        if len(ids) > MAX_CHAINS:  # keep the newest
            newest = np.sort(np.argsort(-when, kind="stable")[:MAX_CHAINS])
            order = newest[np.argsort(ids[newest])]
        self._ids = ids[order]
        self._seq = np.r_[self._seq[~drop], msgs.seq[moved]][order]
        self._when = when[order]
        self._h = np.concatenate([self._h[~drop], h[moved]])[order]
        self._z = np.concatenate([self._z[~drop], msgs.z[moved]])[order]
        # links that fell K steps behind their sender's chain can decode nothing until a
        # keyframe
        links = self._links
        _, held = self._held(links.keys & 0xFFFFFFFF)
        keep = (links.values <= held) & (links.values > held - self.history)
        links.keys, links.values = links.keys[keep], links.values[keep]
        return dataclasses.replace(msgs, h=h), out

    def _roll(
        self, deltas: Messages, at: np.ndarray, behind: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """h of ``deltas`` (R,), each ``behind`` (R,) steps after the state of chain row
        ``at`` (R,): one batched roll per step, oldest first, through the deltas' history.
        Also (R,) bool: the rolls that left ``h_bound`` at some step (they roll no further)."""
        h, z = self._h[at], self._z[at]
        broken = np.zeros(len(at), bool)
        # (R, K) z and action of each step, newest first: the delta's own, then its history
        all_z = np.concatenate([deltas.z[:, None], deltas.past_z], axis=1)
        all_action = np.concatenate([deltas.action[:, None], deltas.past_action], axis=1)
        for back in range(int(behind.max()) - 1, -1, -1):  # the slot of the step rolled to
            go = np.flatnonzero((behind > back) & ~broken)
            h[go] = self.roll(h[go], z[go], all_action[go, back])
            z[go] = all_z[go, back]
            broken[go] = ~within_bound(h[go], self.h_bound)
        return h, broken
