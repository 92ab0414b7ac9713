"""Receiver-side checks of authentic, well-formed messages: range, age and replay.

A message is refused by a receiver when its claimed pose lies farther from the receiver
than the range it arrived over, when it is older than ``max_age_ms`` or from the
future, or when its sequence number is not newer than the last one accepted from that
sender (a replay).
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from callwm.comm.message import Messages

POSE_TOLERANCE_M = 0.5  # float32 pose rounding and clock jitter


class Admission:
    def __init__(self, max_age_ms: int) -> None:
        self.max_age_ms = max_age_ms
        self._last_seq: dict[tuple[int, int], int] = {}  # (receiver, sender) -> seq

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
        age = now_ms - msgs.time_ms  # (M,)
        stale = (age > self.max_age_ms) | (age < 0)
        dist = np.linalg.norm(receiver_pos[:, None, :] - msgs.pose[None, :, :2], axis=-1)
        far = dist > ranges[:, None] + POSE_TOLERANCE_M  # (A, M)
        refused = Counter(
            stale=int((mask & stale[None, :]).sum()),
            range=int((mask & ~stale[None, :] & far).sum()),
        )
        ok = mask & ~stale[None, :] & ~far
        for a, m in zip(*np.nonzero(ok), strict=True):
            key = (int(receivers[a]), int(msgs.sender[m]))
            seq = int(msgs.seq[m])
            if seq <= self._last_seq.get(key, -1):
                ok[a, m] = False
                refused["replay"] += 1
            else:
                self._last_seq[key] = seq
        return ok, +refused

    def reset(self) -> None:
        self._last_seq.clear()
