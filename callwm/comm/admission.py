"""Receiver-side checks of authentic, well-formed messages: own, range, age and replay.

A message is refused by a receiver when it claims the receiver itself as its sender (its
own message reflected back: ``self``), when its claimed pose lies farther from the receiver
than the range it arrived over, when it is older than ``max_age_ms`` or from the
future, or when its sequence number is not newer than the last one accepted from that
sender (a replay). A resync request (``callwm.comm.message.Requests``) claims no pose:
``timely`` checks it for age and replay only, in an ``Admission`` of its own, keyed by
(asked sender, requester).

The replay table lives for the whole run (timestamps come from a run clock and sequence
numbers never restart), and it stays small: a (receiver, sender) entry whose newest
accepted message is older than ``max_age_ms`` is dropped, since every message it
would guard against (an authentic one with an older sequence number, so an older
timestamp) is refused as stale anyway.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from callwm.comm.message import Messages, Requests
from callwm.comm.table import KeyTable, link_keys

POSE_TOLERANCE_M = 0.5  # float32 pose rounding and clock jitter
_GROUP = np.int64(1) << 33  # > any uint32 sequence number: separates groups in one array


class Admission:
    def __init__(self, max_age_ms: int) -> None:
        self.max_age_ms = max_age_ms
        # per (receiver, sender), keyed receiver << 32 | sender: the last accepted sequence
        # number, and the timestamp of the newest message accepted (same keys, same order)
        self._last = KeyTable()
        self._when = KeyTable()

    def __len__(self) -> int:
        """(receiver, sender) entries held."""
        return len(self._last.keys)

    @property
    def nbytes(self) -> int:
        """Bytes the table holds."""
        return sum(a.nbytes for t in (self._last, self._when) for a in (t.keys, t.values))

    def _forget(self, now_ms: int) -> None:
        """Drop the entries no unexpired message can match."""
        keep = self._when.values >= now_ms - self.max_age_ms
        for table in (self._last, self._when):
            table.keys, table.values = table.keys[keep], table.values[keep]

    def _fresh(self, key: np.ndarray, seq: np.ndarray, time_ms: np.ndarray) -> np.ndarray:
        """(P,) bool: seq newer than the last accepted for its key, earlier pairs first.

        Pairs are taken in order, so of two copies in one call only the first passes.
        """
        if len(key) == 0:
            return np.zeros(0, bool)
        prev = self._last.get(key, -1)
        order = np.lexsort((np.arange(len(key)), key))  # by key, then arrival
        k, q, p = key[order], seq[order], prev[order]
        start = np.r_[True, k[1:] != k[:-1]]  # (P,) first pair of each key
        group = np.cumsum(start) - 1
        running = np.maximum.accumulate(group * _GROUP + q) - group * _GROUP  # max so far
        before = np.where(start, -1, np.r_[-1, running[:-1]])  # max of the earlier copies
        fresh = np.empty(len(key), bool)
        fresh[order] = q > np.maximum(p, before)
        end = np.r_[start[1:], True]  # the last pair of each key: its newest number
        self._last.set(k[end], np.maximum(p[end], running[end]))
        newest = np.maximum.reduceat(
            np.where(fresh[order], time_ms[order], -1), np.flatnonzero(start)
        )
        self._when.set(k[end], np.maximum(self._when.get(k[end], -1), newest))
        return fresh

    def admit(
        self,
        now_ms: int,
        receivers: np.ndarray,
        receiver_pos: np.ndarray,
        ranges: np.ndarray,
        msgs: Messages,
        mask: np.ndarray,
    ) -> tuple[np.ndarray, Counter]:
        """receivers (A,), receiver_pos (A, 2) at send time, ranges (A,), mask (A, M).

        Returns accepted (A, M) and the refusals counted by reason.
        """
        own = receivers[:, None] == msgs.sender[None, :]  # (A, M) reflected back
        refused = Counter(self=int((mask & own).sum()))
        mask = mask & ~own
        stale = self._stale(now_ms, msgs)
        dist = np.linalg.norm(receiver_pos[:, None, :] - msgs.pose[None, :, :2], axis=-1)
        far = (dist > ranges[:, None] + POSE_TOLERANCE_M) & ~stale[None, :]  # (A, M)
        ok, timely = self.timely(now_ms, receivers, msgs, mask & ~far)
        refused.update(timely)
        refused["range"] = int((mask & far).sum())
        return ok, +refused

    def _stale(self, now_ms: int, msgs: Messages | Requests) -> np.ndarray:
        """(M,) bool: older than ``max_age_ms``, or from the future."""
        age = now_ms - msgs.time_ms
        return (age > self.max_age_ms) | (age < 0)

    def timely(
        self, now_ms: int, receivers: np.ndarray, msgs: Messages | Requests, mask: np.ndarray
    ) -> tuple[np.ndarray, Counter]:
        """The age and replay checks alone: receivers (A,), mask (A, M) received.

        Returns accepted (A, M) and the refusals counted by reason.
        """
        stale = self._stale(now_ms, msgs)
        refused = Counter(stale=int((mask & stale[None, :]).sum()))
        ok = mask & ~stale[None, :]
        a, m = np.nonzero(ok)  # (P,) pairs, receiver by receiver
        key = link_keys(receivers[a], msgs.sender[m])
        self._forget(now_ms)
        fresh = self._fresh(key, msgs.seq[m].astype(np.int64), msgs.time_ms[m])
        ok[a[~fresh], m[~fresh]] = False
        refused["replay"] = int((~fresh).sum())
        return ok, +refused
