"""The distributions DreamerV3 uses: symlog two-hot, unimix categoricals, their KL.

Plain functions on logits instead of ``torch.distributions`` objects: fewer small
kernels and no per-call validation on the hot path.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(torch.abs(x))


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(torch.abs(x))


class TwoHot:
    """Two-hot encoding over ``bins`` equally spaced symlog bins in [-20, 20].

    A scalar head outputs ``bins`` logits; its mean is ``symexp(sum(p * bins))`` and its
    loss the cross-entropy against the two-hot code of ``symlog(target)``.
    """

    def __init__(self, bins: int = 255, low: float = -20.0, high: float = 20.0):
        self.bins = bins
        self.low = low
        self.high = high
        self._values: dict[tuple, torch.Tensor] = {}

    def values(self, like: torch.Tensor) -> torch.Tensor:
        key = (like.device, like.dtype)
        if key not in self._values:
            self._values[key] = torch.linspace(
                self.low, self.high, self.bins, device=like.device, dtype=like.dtype
            )
        return self._values[key]  # (bins,)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(...,) raw targets -> (..., bins) two-hot weights of symlog(x)."""
        y = symlog(x.float()).clamp(self.low, self.high)
        pos = (y - self.low) / (self.high - self.low) * (self.bins - 1)  # fractional bin
        lo = pos.floor().clamp(0, self.bins - 2)
        w_hi = (pos - lo).unsqueeze(-1)  # (..., 1)
        lo = lo.long().unsqueeze(-1)
        code = torch.zeros(*x.shape, self.bins, device=x.device)
        code.scatter_(-1, lo, 1.0 - w_hi)
        code.scatter_add_(-1, lo + 1, w_hi)
        return code

    def decode(self, probs: torch.Tensor) -> torch.Tensor:
        """(..., bins) weights or probabilities -> (...,) raw values."""
        return symexp((probs * self.values(probs)).sum(-1))

    def mean(self, logits: torch.Tensor) -> torch.Tensor:
        """(..., bins) logits -> (...,) expected raw value."""
        return self.decode(torch.softmax(logits.float(), -1))

    def log_prob(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(..., bins) logits, (...,) raw targets -> (...,) two-hot log-likelihood."""
        return self.log_likelihood(logits, self.encode(target))

    def log_likelihood(self, logits: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        """(..., bins) logits, (..., bins) weights (a two-hot code, or a weighted sum of
        codes: the same sum of their log-likelihoods) -> (...,)."""
        return (code * F.log_softmax(logits.float(), -1)).sum(-1)


def unimix_logits(logits: torch.Tensor, unimix: float) -> torch.Tensor:
    """Log-probabilities of (1 - unimix) * softmax(logits) + unimix * uniform."""
    return unimix_probs(logits, unimix)[1]


def unimix_probs(
    logits: torch.Tensor, unimix: float, log: bool = True
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The probabilities (1 - unimix) * softmax(logits) + unimix * uniform, and (where
    ``log``) their logs."""
    if unimix <= 0.0:
        if not log:
            return torch.softmax(logits, -1, dtype=torch.float32), None
        logp = F.log_softmax(logits, -1, dtype=torch.float32)
        return logp.exp(), logp
    probs = torch.softmax(logits, -1, dtype=torch.float32)
    probs = (1.0 - unimix) * probs + unimix / logits.shape[-1]
    return probs, torch.log(probs) if log else None


def sample_classes(
    probs: torch.Tensor, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., K) probabilities -> a (..., K) one-hot sample with straight-through gradients
    (where ``probs`` has a gradient) and its (...,) int64 class.

    The class is found by inverting the cumulative distribution at one uniform number
    per categorical (K times fewer random numbers than Gumbel-max, and no argmax, which
    is slow over a short last dimension on a CPU)."""
    k = probs.shape[-1]
    u = torch.rand((*probs.shape[:-1], 1), device=probs.device, generator=generator)
    # the first class whose cumulative probability reaches u (rounding may leave the
    # last cumulative value a little under 1: such a u takes the last class)
    cdf = probs.detach().cumsum(-1)
    index = torch.searchsorted(cdf, u).squeeze(-1).clamp_(max=k - 1)
    hard = torch.zeros_like(cdf).scatter_(-1, index.unsqueeze(-1), 1.0)
    if probs.requires_grad:
        hard = _StraightThrough.apply(hard, probs)
    return hard, index


class _StraightThrough(torch.autograd.Function):
    """``hard``'s values with ``probs``' gradient: hard + probs - probs.detach() in one
    node (and exactly one-hot)."""

    @staticmethod
    def forward(ctx, hard: torch.Tensor, probs: torch.Tensor) -> torch.Tensor:
        return hard.view_as(hard)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        return None, grad


def sample_unimix(
    logits: torch.Tensor, unimix: float, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., K) logits -> a (..., K) float32 one-hot drawn from their unimix
    probabilities, and its (...,) int64 class; no gradient. ``sample_classes`` of
    ``unimix_probs``, with the mixture applied to the cumulative distribution (two
    passes fewer over the probabilities)."""
    k = logits.shape[-1]
    u = torch.rand((*logits.shape[:-1], 1), device=logits.device, generator=generator)
    cdf = torch.softmax(logits.detach(), -1, dtype=torch.float32).cumsum_(-1)
    if unimix > 0.0:
        ramp = torch.arange(1, k + 1, device=logits.device) * (unimix / k)
        cdf = torch.add(ramp, cdf, alpha=1.0 - unimix)
    index = torch.searchsorted(cdf, u).squeeze(-1).clamp_(max=k - 1)
    return torch.zeros_like(cdf).scatter_(-1, index.unsqueeze(-1), 1.0), index


def sample_onehot(logp: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """(..., K) log-probs -> (..., K) one-hot sample with straight-through gradients
    (``sample_classes``)."""
    return sample_classes(logp.exp(), generator)[0]


def mode_classes(logp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., K) log-probs (or probabilities) -> (..., K) one-hot of the most likely
    class, and the class."""
    index = logp.argmax(-1)
    return F.one_hot(index, logp.shape[-1]).to(logp.dtype), index


def mode_onehot(logp: torch.Tensor) -> torch.Tensor:
    """(..., K) log-probs -> (..., K) one-hot of the most likely class."""
    return mode_classes(logp)[0]


def categorical_kl(logp: torch.Tensor, logq: torch.Tensor) -> torch.Tensor:
    """KL(p || q) for (..., L, K) log-probs, summed over the L latents -> (...,)."""
    return (logp.exp() * (logp - logq)).sum((-1, -2))


def free_bits(kl: torch.Tensor, free: float) -> torch.Tensor:
    """max(free, kl): below ``free`` nats the loss is constant and has no gradient."""
    return torch.clamp(kl, min=free)
