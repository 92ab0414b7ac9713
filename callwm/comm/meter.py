"""Bandwidth meter: bytes put on the air and bytes delivered, per step and per agent.

V2V radio is a broadcast medium: a sender that at least one receiver listens to transmits
its message once, whatever the number of receivers; that is the ``on_air`` count the
paper's "MB per 0.1 s" compares. ``delivered`` counts each received copy (per link).
MB are 10^6 bytes.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

import numpy as np


class BandwidthMeter:
    def __init__(
        self,
        dt: float = 0.1,
        split: Callable[[bytes], dict] | None = None,
        kind: Callable[[bytes], str] | None = None,
    ) -> None:
        self.dt = dt
        self.split = split  # payload -> {field: bytes}: per-field accounting when set
        self.kind = kind  # payload -> its kind (keyframe, delta): per-kind accounting when set
        self.field_bytes: Counter = Counter()  # field -> bytes transmitted
        self.kind_bytes: Counter = Counter()  # kind -> bytes transmitted
        self.kind_messages: Counter = Counter()  # kind -> messages transmitted
        self.steps = 0
        self.on_air = 0  # bytes transmitted
        self.delivered = 0  # bytes received, summed over receivers
        self.messages = 0  # messages transmitted
        self.per_agent: dict[int, int] = {}  # receiver id -> bytes received
        self.agent_steps: dict[int, int] = {}  # receiver id -> steps it listened

    def record(
        self, payloads: list[bytes], heard: np.ndarray, delivered: np.ndarray, receivers: np.ndarray
    ) -> None:
        """One step: payloads (S,), heard (A, S) in range, delivered (A, S) after loss."""
        sizes = np.array([len(p) for p in payloads], np.int64)
        self.transmit([payloads[i] for i in np.flatnonzero(heard.any(axis=0))])
        self.steps += 1
        got = delivered.astype(np.int64) @ sizes.astype(np.int64)  # (A,)
        self.delivered += int(got.sum())
        for rid, b in zip(receivers.tolist(), got.tolist(), strict=True):
            self.per_agent[rid] = self.per_agent.get(rid, 0) + b
            self.agent_steps[rid] = self.agent_steps.get(rid, 0) + 1

    def transmit(self, payloads: list[bytes]) -> None:
        """Payloads put on the air, once each: a step's messages that someone hears, and
        the receivers' resync requests (which no agent's received bytes count)."""
        if self.split is not None:
            for p in payloads:
                self.field_bytes.update({k: len(v) for k, v in self.split(p).items()})
        if self.kind is not None:
            for p in payloads:
                k = self.kind(p)
                self.kind_bytes[k] += len(p)
                self.kind_messages[k] += 1
        self.on_air += sum(len(p) for p in payloads)
        self.messages += len(payloads)

    def summary(self) -> dict:
        steps = max(self.steps, 1)
        agent_steps = max(sum(self.agent_steps.values()), 1)
        per_agent = [self.per_agent[i] / self.agent_steps[i] for i in self.per_agent]
        return {
            "steps": self.steps,
            "bytes_per_step": self.on_air / steps,
            "mb_per_step": self.on_air / steps / 1e6,
            "mb_per_second": self.on_air / steps / 1e6 / self.dt,
            "messages_per_step": self.messages / steps,
            "message_bytes": self.on_air / max(self.messages, 1),
            "delivered_bytes_per_step": self.delivered / steps,
            "received_bytes_per_agent_step": self.delivered / agent_steps,
            "max_received_bytes_per_agent_step": max(per_agent, default=0.0),
            "bytes_by_field": {
                k: v / max(self.messages, 1) for k, v in self.field_bytes.items()
            },  # mean per transmitted message
            "mb_per_step_by_kind": {k: v / steps / 1e6 for k, v in self.kind_bytes.items()},
            "messages_per_step_by_kind": {k: v / steps for k, v in self.kind_messages.items()},
        }
