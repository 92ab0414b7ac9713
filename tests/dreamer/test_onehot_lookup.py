"""The one-hot lookup equals the dense layer it replaces; bf16 updates follow fp32 ones."""

import numpy as np
import pytest
import torch
from torch import nn
from torch.nn import functional as F

from callwm.config import ModelConfig
from callwm.dreamer import nets
from callwm.dreamer.dists import sample_onehot
from callwm.dreamer.nets import onehot_lookup, state_linear
from callwm.dreamer.protocol import State
from callwm.dreamer.trainer import Trainer
from callwm.host import resolve_precision

C, A = 7, 15


# one index_add; one per latent; one per latent and block of 3 rows
@pytest.mark.parametrize(("expanded", "block"), [(1 << 30, 1 << 19), (0, 1 << 19), (0, 3 * 24)])
def test_lookup_equals_the_dense_layer_forward_and_backward(expanded, block, monkeypatch):
    monkeypatch.setattr(nets, "LOOKUP_ROWS", 1)
    monkeypatch.setattr(nets, "_EXPANDED_GRAD", expanded)
    monkeypatch.setattr(nets, "_GRAD_BLOCK", block)
    rows = 40
    torch.manual_seed(0)
    layer = nn.Linear(16 + 8 * 4, 24)
    h = torch.randn(rows, 16, requires_grad=True)
    logits = torch.randn(rows, 8, 4, requires_grad=True)
    grad = torch.randn(rows, 24)
    results = []
    for lookup in (False, True):
        z = sample_onehot(F.log_softmax(logits, -1), torch.Generator().manual_seed(1))
        layer.zero_grad()
        h.grad = logits.grad = None
        if lookup:
            with onehot_lookup():
                out = state_linear(layer, State(h, z))
                assert nets._rows  # the z columns were looked up, not multiplied
        else:
            out = layer(torch.cat([h, z.flatten(-2)], -1))
        out.backward(grad)
        results.append((out, h.grad, logits.grad, layer.weight.grad, layer.bias.grad))
    for dense, looked_up in zip(*results, strict=True):
        torch.testing.assert_close(looked_up, dense, rtol=1e-5, atol=1e-5)
    assert results[1][2].abs().sum() > 0  # the straight-through gradient reaches the logits


def test_an_update_with_lookup_equals_one_without(monkeypatch):
    """The same update with the lookup switched off (every one-hot multiplied)."""
    from callwm.dreamer import trainer as trainer_module

    monkeypatch.setattr(nets, "LOOKUP_ROWS", 1)  # every one-hot of this small batch

    rng = np.random.default_rng(0)
    batch = {
        "image": (rng.random((2, 6, C, 16, 16)) < 0.2).astype(np.uint8) * 255,
        "action": rng.integers(0, A, (2, 6)),
        "reward": rng.normal(size=(2, 6)).astype(np.float32),
        "is_first": np.zeros((2, 6), bool),
        "is_terminal": np.zeros((2, 6), bool),
    }
    cfg = ModelConfig(size="XS", image=16, horizon=4, precision="fp32")
    looked_up = Trainer(cfg, channels=C, actions=A, seed=3)
    m1 = looked_up.update(batch)
    import contextlib

    monkeypatch.setattr(trainer_module, "onehot_lookup", contextlib.nullcontext)
    dense = Trainer(cfg, channels=C, actions=A, seed=3)
    m2 = dense.update(batch)
    for key in ("wm/loss", "ac/actor_loss", "ac/critic_loss"):
        assert m1[key] == pytest.approx(m2[key], rel=1e-5, abs=1e-6)
    # Adam's first step is about lr * sign(grad): where a gradient is ~0, rounding of the
    # same sum in another order may move a weight by up to lr; elsewhere they agree
    p = torch.cat([t.detach().flatten() for t in looked_up.wm.parameters()])
    q = torch.cat([t.detach().flatten() for t in dense.wm.parameters()])
    off = (p - q).abs()
    assert off.max() <= cfg.wm_lr and (off > 1e-6).float().mean() < 1e-4


def test_bf16_updates_follow_fp32_within_a_percent():
    """Losses of five bf16 updates within 1 % of the same five in fp32 (the tolerance the
    ``auto`` choice of bf16 rests on; measured: within 0.2 %)."""
    rng = np.random.default_rng(1)
    batches = [
        {
            "image": (rng.random((2, 8, C, 16, 16)) < 0.2).astype(np.uint8) * 255,
            "action": rng.integers(0, A, (2, 8)),
            "reward": rng.normal(size=(2, 8)).astype(np.float32),
            "is_first": np.zeros((2, 8), bool),
            "is_terminal": np.zeros((2, 8), bool),
        }
        for _ in range(5)
    ]
    losses = {}
    for precision in ("fp32", "bf16"):
        cfg = ModelConfig(size="XS", image=16, horizon=4, precision=precision)
        trainer = Trainer(cfg, channels=C, actions=A, seed=0)
        assert trainer.precision == precision
        losses[precision] = [trainer.update(b)["wm/loss"] for b in batches]
    assert losses["bf16"] != losses["fp32"]  # bf16 did run
    np.testing.assert_allclose(losses["bf16"], losses["fp32"], rtol=0.01)


def test_auto_precision_follows_the_cpu_flags(monkeypatch):
    from callwm import host

    monkeypatch.setattr(host, "cpu_bf16_flags", lambda: ["avx512_bf16"])
    assert resolve_precision("auto", "cpu") == "bf16"
    monkeypatch.setattr(host, "cpu_bf16_flags", lambda: [])
    assert resolve_precision("auto", "cpu") == "fp32"
    assert resolve_precision("bf16", "cpu") == "bf16"  # a setting is kept
    assert resolve_precision("fp32", "cuda") == "fp32"
