"""Network building blocks: LayerNorm+SiLU dense and conv stacks, the image codec.

Every hidden layer is Linear/Conv (no bias) -> LayerNorm -> SiLU, as in DreamerV3.
Convolutions normalise over channels only (LayerNorm at each pixel).

A layer that reads a model state's features ``concat(h, flatten(z))`` takes the
``State`` itself (``state_linear``): z is one-hot, so inside ``onehot_lookup`` (an
update's forward passes) its S*K columns of the weight are looked up (S columns summed
per row) instead of multiplied, which is the same sum without the S*K-wide matmul
(1,024 of the XS model's 1,280 inputs).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import torch
from torch import nn
from torch.nn import functional as F

from callwm.dreamer.protocol import State
from callwm.errors import UserError

MIN_RES = 4  # the encoder halves the image until it is 4x4


def init_weights(module: nn.Module) -> None:
    """Truncated normal with fan-average variance, zero biases (DreamerV3's init)."""
    for m in module.modules():
        if isinstance(m, nn.Linear | nn.Conv2d | nn.ConvTranspose2d):
            w = m.weight
            if isinstance(m, nn.Linear):
                fan_in, fan_out = w.shape[1], w.shape[0]
            else:
                space = w[0, 0].numel()
                fan_in, fan_out = w.shape[1] * space, w.shape[0] * space
                if isinstance(m, nn.ConvTranspose2d):
                    fan_in, fan_out = fan_out, fan_in
            std = math.sqrt(1.0 / ((fan_in + fan_out) / 2)) / 0.87962566103423978
            nn.init.trunc_normal_(w, 0.0, std, -2.0 * std, 2.0 * std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def zero_init(layer: nn.Linear) -> nn.Linear:
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


class ChannelNorm(nn.Module):
    """LayerNorm over the channels of a (B, C, H, W) map, separately at each pixel."""

    def __init__(self, channels: int, eps: float = 1e-3):
        super().__init__()
        self.norm = nn.LayerNorm(channels, eps=eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.permute(0, 2, 3, 1)
        if x.dtype == torch.float32 or x.shape[-1] % LN_ROW == 0:
            return self.norm(x).permute(0, 3, 1, 2)
        return self.norm(x.float()).to(x.dtype).permute(0, 3, 1, 2)


# torch's CPU LayerNorm in bfloat16 is 2-3x slower over rows whose length is not a
# multiple of this (24 channels: 3.1 against 1.4 ms forward in float32 for 786k values);
# over such rows ChannelNorm normalises in float32 (elsewhere the casts cost more)
LN_ROW = 16


# while ``onehot_lookup`` is active: each layer's z columns transposed to (S*K, O) rows,
# and (without grad) its weight's slices cast to the autocast dtype
_rows: dict[tuple, torch.Tensor] | None = None
# rows below which a one-hot whose classes are not known is multiplied even inside
# ``onehot_lookup``: a small batch's matmul costs less than finding its classes
LOOKUP_ROWS = 512
_EXPANDED_GRAD = 1 << 21  # elements: below, the weight gradient is one index_add
_GRAD_BLOCK = 1 << 19  # elements of the gradient's rows added a latent at a time


@contextlib.contextmanager
def onehot_lookup() -> Iterator[None]:
    """Within this block the weights must not change: one-hot inputs are looked up in a
    transposed copy of each layer's z columns, made once per layer, and the slices of a
    weight that a loop without grad reads are cast once. Outside it they are multiplied
    (a copy per call would cost more than a small batch's matmul)."""
    global _rows
    if _rows is not None:  # nested: the outer block's copies stay valid
        yield
        return
    _rows = {}
    try:
        yield
    finally:
        _rows = None


def _autocast_dtype(t: torch.Tensor) -> torch.dtype:
    """The dtype autocast gives a matmul of ``t`` (``t``'s own where it is off)."""
    device = t.device.type
    return torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else t.dtype


def _rows_of(layer: nn.Linear, start: int, stop: int) -> torch.Tensor:
    """(stop - start, O) contiguous copy of the weight's columns start:stop, no grad, in
    the autocast dtype (a lookup then rounds as a matmul of the one-hot would)."""
    dtype = _autocast_dtype(layer.weight)
    key = (id(layer), start, stop, dtype, "rows")
    rows = _rows.get(key)
    if rows is None:
        rows = layer.weight.detach()[:, start:stop].t().to(dtype).contiguous()
        _rows[key] = rows
    return rows


def _offsets(s: int, k: int, device: torch.device) -> torch.Tensor:
    """(S,) first column of each latent's K in a flattened one-hot."""
    key = (s, k, device)
    offsets = _rows.get(key)
    if offsets is None:
        offsets = _rows[key] = torch.arange(0, s * k, k, device=device)
    return offsets


def weight_columns(layer: nn.Linear, start: int, stop: int) -> torch.Tensor:
    """``layer.weight[:, start:stop]``; inside ``onehot_lookup`` and without grad, cast
    once to the autocast dtype (autocast caches the cast of a whole weight only)."""
    if _rows is None or torch.is_grad_enabled():
        return layer.weight[:, start:stop]
    dtype = _autocast_dtype(layer.weight)
    key = (id(layer), start, stop, dtype)
    cast = _rows.get(key)
    if cast is None:
        cast = _rows[key] = layer.weight.detach()[:, start:stop].to(dtype)
    return cast


class _OneHotLinear(torch.autograd.Function):
    """z (N, S, K) one-hot with classes ``cols`` (N, S) offset by the latent's first
    column, the layer's z columns w (O, S*K) -> (N, O) = flatten(z) @ w.T by lookup
    (``rows`` is w transposed, from ``_rows_of``).

    The weight's gradient is scattered to the S looked-up columns of each row; z's
    gradient (the straight-through path of a sampled latent) is the dense
    ``grad @ w``, computed only when z needs one."""

    @staticmethod
    def forward(ctx, z, w, rows, cols):
        ctx.save_for_backward(cols, w)
        ctx.z_dtype = z.dtype
        device = z.device.type
        # z's gradient is a matmul: in the autocast dtype where the forward ran in one
        ctx.mm_dtype = (
            torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else w.dtype
        )
        return F.embedding_bag(cols, rows, mode="sum")  # (N, O)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        cols, w = ctx.saved_tensors
        grad_z = grad_w = None
        if ctx.needs_input_grad[0]:
            mm = grad.to(ctx.mm_dtype) @ w.to(ctx.mm_dtype)  # (N, S*K)
            grad_z = mm.view(*cols.shape, -1).to(ctx.z_dtype)  # (N, S, K)
        grad = grad.to(w.dtype)
        if ctx.needs_input_grad[1]:
            n, s = cols.shape
            grad_rows = grad.new_zeros(w.shape[1], w.shape[0])  # (S*K, O)
            if n * s * w.shape[0] <= _EXPANDED_GRAD:
                expanded = grad.unsqueeze(1).expand(n, s, -1).reshape(n * s, -1)
                grad_rows.index_add_(0, cols.flatten(), expanded)
            else:  # one latent at a time: no (N*S, O) copy of the gradient, and rows
                # in blocks that stay in cache across the latents
                step = max(1, _GRAD_BLOCK // w.shape[0])
                for lo in range(0, n, step):
                    block, block_cols = grad[lo : lo + step], cols[lo : lo + step]
                    for i in range(s):
                        grad_rows.index_add_(0, block_cols[:, i], block)
            grad_w = grad_rows.t()
        return grad_z, grad_w, None, None


def _looks_up(z: torch.Tensor, classes: torch.Tensor | None) -> bool:
    """Whether a one-hot z (..., S, K) is looked up rather than multiplied: inside
    ``onehot_lookup`` from ``LOOKUP_ROWS`` rows, and at any batch without grad where its
    classes are known (with grad, a small batch's two matmuls cost less than the
    lookup's scattered weight gradient)."""
    if _rows is None:
        return False
    if z.shape[:-2].numel() >= LOOKUP_ROWS:
        return True
    return classes is not None and not torch.is_grad_enabled()


def onehot_linear(
    layer: nn.Linear, z: torch.Tensor, start: int, classes: torch.Tensor | None = None
) -> torch.Tensor:
    """z (..., S, K) one-hot (values; any gradient is straight-through) through the
    columns ``start:start + S*K`` of ``layer``'s weight -> (..., O), equal to
    ``flatten(z) @ weight[:, start:start + S*K].T`` (no bias). ``classes`` (..., S) are
    z's classes where known (see ``_looks_up``)."""
    s, k = z.shape[-2:]
    stop = start + s * k
    if not _looks_up(z, classes):
        return F.linear(z.flatten(-2), weight_columns(layer, start, stop))
    lead = z.shape[:-2]
    if classes is None:
        # the class of each one-hot latent as round(z @ (0..K-1)), ~10x faster than argmax
        # over the last dimension on a CPU (a straight-through 1 is 1 within float eps)
        arange = torch.arange(k, dtype=z.dtype, device=z.device)
        classes = (z.reshape(-1, s, k) @ arange).round_().long()
    cols = classes.reshape(-1, s) + _offsets(s, k, z.device)
    rows = _rows_of(layer, start, stop)
    if torch.is_grad_enabled() and (z.requires_grad or layer.weight.requires_grad):
        w = layer.weight[:, start:stop]
        out = _OneHotLinear.apply(z.reshape(-1, s, k), w, rows, cols)
    else:
        out = F.embedding_bag(cols, rows, mode="sum")
    return out if len(lead) == 1 else out.reshape(*lead, rows.shape[1])


def state_linear(layer: nn.Linear, x: torch.Tensor | State) -> torch.Tensor:
    """``layer(x)``; for a ``State`` (h (..., D), one-hot z (..., S, K)),
    ``layer(x.feat())``, with the z columns looked up where ``_looks_up`` says so."""
    if not isinstance(x, State):
        return layer(x)
    if not _looks_up(x.z, x.classes):  # one matmul: no slices of the weight
        return layer(torch.cat([x.h, x.z.flatten(-2).to(x.h.dtype)], -1))
    d = x.h.shape[-1]
    out = F.linear(x.h, weight_columns(layer, 0, d), layer.bias)
    return out + onehot_linear(layer, x.z, d, x.classes)


class _GatherGrads(torch.autograd.Function):
    """The weight (and bias) gradient of a ``StepLinear``: reached after every step."""

    @staticmethod
    def forward(ctx, linear: StepLinear, weight: torch.Tensor, bias: torch.Tensor | None):
        ctx.linear = linear
        return weight.new_zeros(())  # the token every step takes as an input

    @staticmethod
    def backward(ctx, _):
        lin = ctx.linear
        ctx.linear = None  # the layer holds this node (its token): a cycle gc cannot see
        steps = sorted(lin.grads)  # steps whose output reached the loss
        if not steps:
            return None, None, None
        grad = torch.cat([lin.grads[i] for i in steps])  # (steps * B, O)
        x = torch.cat([lin.inputs[i] for i in steps])  # (steps * B, I)
        lin.grads.clear()
        lin.inputs.clear()
        grad_w = (grad.t() @ x.to(grad.dtype)).to(lin.weight.dtype)
        grad_b = grad.sum(0).to(lin.weight.dtype) if lin.bias is not None else None
        return None, grad_w, grad_b


class _Step(torch.autograd.Function):
    """One step's ``add + x @ w.T (+ b)`` of a ``StepLinear``; its backward stores the
    output's gradient for the weight's and computes only x's (and add's)."""

    @staticmethod
    def forward(ctx, x, add, token, linear: StepLinear, cols):
        ctx.linear, ctx.index, ctx.x_shape = linear, len(linear.inputs), x.shape
        ctx.x_dtype, ctx.add_dtype = x.dtype, add.dtype if add is not None else None
        x = x.reshape(x.shape[0], -1)
        linear.inputs.append(x)
        return linear.apply(x, add, cols)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        lin = ctx.linear
        ctx.linear = None  # as in _GatherGrads: the layer's inputs lead back to this node
        lin.grads[ctx.index] = grad
        grad_x = grad_add = None
        if ctx.needs_input_grad[0]:
            grad_x = _as(_as(grad, lin.w.dtype) @ lin.w, ctx.x_dtype).view(ctx.x_shape)
        if ctx.needs_input_grad[1]:
            grad_add = _as(grad, ctx.add_dtype)
        return grad_x, grad_add, lin.zero, None, None


def _as(x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    return x if x.dtype == dtype else x.to(dtype)


class StepLinear:
    """A linear layer (``weight`` (O, I), optional ``bias``) applied at every step of a
    loop, in ``dtype``: its weight is cast once, and its gradient is one matmul over all
    steps' inputs and output gradients, instead of one outer product a step.

    ``weight`` may be a slice of a parameter (the gradient flows back through it once).
    Under ``torch.no_grad`` it is a plain matmul."""

    def __init__(
        self,
        weight: torch.Tensor,
        bias: torch.Tensor | None = None,
        dtype: torch.dtype | None = None,
    ):
        self.weight, self.bias = weight, bias
        dtype = dtype or weight.dtype
        self.w = weight.detach().to(dtype)
        self.b = None if bias is None else bias.detach().to(dtype)
        self.rows: torch.Tensor | None = None  # w transposed, for one-hot inputs
        self.inputs: list[torch.Tensor] = []
        self.grads: dict[int, torch.Tensor] = {}
        needs = weight.requires_grad or (bias is not None and bias.requires_grad)
        if torch.is_grad_enabled() and needs:
            self.token = _GatherGrads.apply(self, weight, bias)
            self.zero = weight.new_zeros(())
        else:
            self.token = None

    def apply(
        self, x: torch.Tensor, add: torch.Tensor | None, cols: torch.Tensor | None = None
    ) -> torch.Tensor:
        if self.b is not None:
            add = self.b if add is None else add + self.b
        if cols is not None:  # x is one-hot: the rows of its ones, summed
            if self.rows is None:
                self.rows = self.w.t().contiguous()
            out = F.embedding_bag(cols, self.rows, mode="sum")
            return out if add is None else out + _as(add, out.dtype)
        x = _as(x.reshape(x.shape[0], -1), self.w.dtype)
        if add is None:
            return x @ self.w.t()
        return torch.addmm(_as(add, self.w.dtype), x, self.w.t())

    def __call__(
        self, x: torch.Tensor, add: torch.Tensor | None = None, cols: torch.Tensor | None = None
    ) -> torch.Tensor:
        """x (N, I) (or (N, ...), flattened to I), add (N, O) or None -> (N, O)
        ``add + x @ weight.T (+ bias)``. Where x is a one-hot (or a sum of them), ``cols``
        (N, L) are the columns of its ones: the product is then a lookup (x's gradient is
        the same matmul)."""
        if self.token is None:
            return self.apply(x, add, cols)
        return _Step.apply(x, add, self.token, self, cols)


def dense(inp: int, out: int) -> nn.Sequential:
    """Linear -> LayerNorm -> SiLU."""
    return nn.Sequential(nn.Linear(inp, out, bias=False), nn.LayerNorm(out, eps=1e-3), nn.SiLU())


class MLP(nn.Module):
    """``layers`` dense blocks then a linear output (zero-initialised if ``zero_out``)."""

    def __init__(self, inp: int, out: int, units: int, layers: int, zero_out: bool = False):
        super().__init__()
        blocks = [dense(inp if i == 0 else units, units) for i in range(layers)]
        self.body = nn.Sequential(*blocks)
        init_weights(self)
        self.out = nn.Linear(units if layers else inp, out)
        if zero_out:
            zero_init(self.out)
        else:
            init_weights(self.out)

    def forward(self, x: torch.Tensor | State) -> torch.Tensor:
        """(..., inp) inputs, or a ``State`` whose features are the inputs -> (..., out)."""
        if not len(self.body):
            return state_linear(self.out, x)
        linear, norm, act = self.body[0]  # dense()
        x = act(norm(state_linear(linear, x)))
        for i in range(1, len(self.body)):  # no Sequential slice built per call
            x = self.body[i](x)
        return self.out(x)


def stages(image: int) -> int:
    """Number of stride-2 stages from ``image`` pixels down to 4x4."""
    n = int(round(math.log2(image / MIN_RES)))
    if image < 2 * MIN_RES or MIN_RES * 2**n != image:
        raise UserError(f"model.image must be a power of two >= 8 (16, 32, 64, 128), got {image}")
    return n


class Encoder(nn.Module):
    """(N, C, H, W) uint8 masks -> (N, E) embedding; depth doubles at each stride-2 conv."""

    def __init__(self, channels: int, image: int, depth: int):
        super().__init__()
        layers: list[nn.Module] = []
        inp, out = channels, depth
        for _ in range(stages(image)):
            layers += [nn.Conv2d(inp, out, 4, 2, 1, bias=False), ChannelNorm(out), nn.SiLU()]
            inp, out = out, out * 2
        self.net = nn.Sequential(*layers)
        self.out_dim = inp * MIN_RES * MIN_RES
        init_weights(self)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        # (N, C, H, W) in [-0.5, 0.5], in the dtype the first conv runs in (autocast's)
        x = obs.to(_autocast_dtype(self.net[0].weight)).div_(255.0).sub_(0.5)
        return self.net(x).flatten(1)  # (N, E)


class Decoder(nn.Module):
    """(N, F) model features -> (N, C, H, W) per-pixel Bernoulli logits of the masks."""

    def __init__(self, feat: int, channels: int, image: int, depth: int):
        super().__init__()
        n = stages(image)
        self.top = depth * 2 ** (n - 1)
        self.inp = nn.Linear(feat, self.top * MIN_RES * MIN_RES)
        layers: list[nn.Module] = []
        ch = self.top
        for _ in range(n - 1):
            layers += [
                nn.ConvTranspose2d(ch, ch // 2, 4, 2, 1, bias=False),
                ChannelNorm(ch // 2),
                nn.SiLU(),
            ]
            ch //= 2
        layers.append(nn.ConvTranspose2d(ch, channels, 4, 2, 1))
        self.net = nn.Sequential(*layers)
        init_weights(self)

    def forward(self, x: torch.Tensor | State) -> torch.Tensor:
        """(N, F) features, or (N,) model states -> (N, C, H, W) logits."""
        x = state_linear(self.inp, x).view(-1, self.top, MIN_RES, MIN_RES)
        return self.net(x.contiguous(memory_format=torch.channels_last))  # (N, C, H, W) logits


def bce_sum(
    logits: torch.Tensor, target: torch.Tensor, pos_weight: torch.Tensor | None = None
) -> torch.Tensor:
    """(N, C, H, W) logits, uint8 0/255 targets -> (N,) summed per-pixel BCE.

    ``pos_weight`` (C, 1, 1) scales the loss of occupied pixels per channel (1: the exact
    likelihood)."""
    logits = logits.float()
    y = torch.empty_like(logits)  # same memory layout as the logits: a fast elementwise op
    y.copy_(target > 127)
    loss = F.binary_cross_entropy_with_logits(logits, y, reduction="none", pos_weight=pos_weight)
    return loss.sum((1, 2, 3))
