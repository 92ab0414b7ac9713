"""The V2V channel: range-limited delivery, whole-step latency and random loss.

Receiver i hears a sender when the sender is within i's current range r_i at send time
(positions are where the radios are, not what the payload claims). Each heard copy is
lost independently with ``drop_prob``; the rest arrive ``latency_steps`` steps later.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from callwm.comm.meter import BandwidthMeter


@dataclass(frozen=True, eq=False)
class Delivery:
    """What one step's transmissions brought to the receivers of that step."""

    sent_step: int
    payloads: list[bytes]  # (S,) one per sender
    receivers: np.ndarray  # (A,) receiver vehicle ids at send time
    receiver_pos: np.ndarray  # (A, 2) where they were
    ranges: np.ndarray  # (A,) the range each listened with
    mask: np.ndarray  # (A, S) bool: receiver a got payload s


class Channel:
    def __init__(
        self,
        rng: np.random.Generator,
        latency_steps: int = 0,
        drop_prob: float = 0.0,
        meter: BandwidthMeter | None = None,
    ) -> None:
        if latency_steps < 0:
            raise ValueError("latency_steps must be >= 0")
        self.rng = rng
        self.latency = latency_steps
        self.drop_prob = drop_prob
        self.meter = meter
        self._queue: deque[tuple[int, Delivery]] = deque()

    def send(
        self,
        step: int,
        payloads: list[bytes],
        sender_ids: np.ndarray,
        sender_pos: np.ndarray,
        receivers: np.ndarray,
        receiver_pos: np.ndarray,
        ranges: np.ndarray,
    ) -> None:
        """sender_ids (S,), sender_pos (S, 2), receivers (A,), receiver_pos (A, 2), ranges (A,)."""
        heard = self.heard(sender_ids, sender_pos, receivers, receiver_pos, ranges)
        lost = self.rng.random(heard.shape) < self.drop_prob
        mask = heard & ~lost
        if self.meter is not None:
            self.meter.record(payloads, heard, mask, receivers)
        delivery = Delivery(step, payloads, receivers, receiver_pos, ranges, mask)
        self._queue.append((step + self.latency, delivery))

    @staticmethod
    def heard(
        sender_ids: np.ndarray,
        sender_pos: np.ndarray,
        receivers: np.ndarray,
        receiver_pos: np.ndarray,
        ranges: np.ndarray,
    ) -> np.ndarray:
        """(A, S) bool: receiver a is in range of sender s (before loss)."""
        dist = np.linalg.norm(receiver_pos[:, None, :] - sender_pos[None, :, :], axis=-1)
        return (dist <= ranges[:, None]) & (receivers[:, None] != sender_ids[None, :])

    def receive(self, step: int) -> list[Delivery]:
        """Deliveries due at ``step`` (sent ``latency_steps`` earlier), oldest first."""
        out = []
        while self._queue and self._queue[0][0] <= step:
            out.append(self._queue.popleft()[1])
        return out

    def reset(self) -> None:
        self._queue.clear()
