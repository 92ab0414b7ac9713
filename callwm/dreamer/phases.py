"""Named phases of an update, timed (and their FLOPs counted) on request.

``Trainer.update`` and ``Behavior.loss`` mark their parts with ``phase(name)``; outside a
``record()`` block that is a no-op, so training pays nothing for it. ``callwm bench
model`` records where an update's time and FLOPs go.
"""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict
from collections.abc import Callable, Iterator

import torch
from torch.utils.flop_counter import FlopCounterMode

PHASES = (
    "wm_forward",  # encoder, posterior loop, decoder and image loss, heads, KL
    "wm_backward",
    "imagination",  # the actor rolled out in the frozen world model
    "ac_heads",  # reward and continue heads on the imagined states
    "ac_losses",  # critic, slow critic, returns, actor and critic losses
    "ac_backward",
    "optimiser",  # gradient clipping and the optimiser steps
)


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA), so a clock reads what it ran."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class Recorder:
    """Seconds (of ``clock``) and (when ``flops``) FLOPs per phase, summed over the
    marked blocks."""

    def __init__(
        self, device: torch.device, flops: bool = False, clock: Callable[[], float] | None = None
    ):
        self.device, self.flops = device, flops
        self.clock = clock or time.perf_counter
        self.seconds: dict[str, float] = defaultdict(float)
        self.flop: dict[str, int] = defaultdict(int)

    @contextlib.contextmanager
    def block(self, name: str) -> Iterator[None]:
        counter = FlopCounterMode(display=False) if self.flops else contextlib.nullcontext()
        synchronize(self.device)
        t0 = self.clock()
        with counter:
            yield
        synchronize(self.device)
        self.seconds[name] += self.clock() - t0
        if self.flops:
            self.flop[name] += counter.get_total_flops()


_active: Recorder | None = None


def phase(name: str) -> contextlib.AbstractContextManager:
    """Mark a block of an update as phase ``name`` (one of ``PHASES``)."""
    return _active.block(name) if _active is not None else contextlib.nullcontext()


@contextlib.contextmanager
def record(
    device: torch.device, flops: bool = False, clock: Callable[[], float] | None = None
) -> Iterator[Recorder]:
    """Record the phases marked inside this block (not nested, one thread), timed by
    ``clock`` (default: ``time.perf_counter``)."""
    global _active
    if _active is not None:
        raise RuntimeError("phases are already being recorded")
    _active = Recorder(device, flops, clock)
    try:
        yield _active
    finally:
        _active = None
