"""Data-parallel updates over the ranks of ``torch.distributed``'s default process group.

The group is started by an engine (``torchrun``'s elastic agent or Ray Train, see
``callwm.marl.learners``), never here. Every rank computes the loss of its share of one
batch; the gradients are averaged in one flat all-reduce per optimiser before clipping,
so the update every rank applies is the one a single process makes on the combined
batch (the losses are means over equal shares). The percentiles of the return
normalisation are taken over the returns of all ranks, gathered. The DDP module wrapper
is not used: it reduces the gradients of one ``forward``, and a DreamerV3 update calls
the world model's and the actor-critic's parts separately.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
import torch.distributed as dist
from torch._utils import _flatten_dense_tensors, _unflatten_dense_tensors


class DataParallel:
    """This process's rank in the default group, and the collectives an update needs."""

    def __init__(self) -> None:
        if not dist.is_initialized():
            raise RuntimeError("torch.distributed is not initialised: start the ranks first")
        self.rank, self.world = dist.get_rank(), dist.get_world_size()

    def average_gradients(self, params: Iterable[torch.nn.Parameter]) -> None:
        """Replace each gradient by its mean over the ranks (one all-reduce)."""
        grads = [p.grad for p in params if p.grad is not None]
        if not grads:
            return
        flat = _flatten_dense_tensors(grads)
        dist.all_reduce(flat)
        flat.div_(self.world)
        for grad, mean in zip(grads, _unflatten_dense_tensors(flat, grads), strict=True):
            grad.copy_(mean)

    def gather(self, x: torch.Tensor) -> torch.Tensor:
        """Every rank's (n, ...) ``x`` (equal shapes), concatenated in rank order."""
        parts = [torch.empty_like(x) for _ in range(self.world)]
        dist.all_gather(parts, x.contiguous())
        return torch.cat(parts)
