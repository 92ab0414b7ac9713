"""The update's fast paths equal the plain layers they replace."""

import gc
import weakref

import pytest
import torch
from torch import nn
from torch.nn import functional as F

from callwm.config import ModelConfig
from callwm.dreamer.behavior import Behavior
from callwm.dreamer.dists import sample_classes, sample_unimix, unimix_probs
from callwm.dreamer.nets import StepLinear, onehot_lookup
from callwm.dreamer.protocol import State
from callwm.dreamer.sizes import SIZES
from callwm.dreamer.world_model import WorldModel

C, A = 7, 15


def _loop(layer: nn.Linear, x0: torch.Tensor, adds: torch.Tensor, step: bool) -> list:
    """A recurrence x <- tanh(add_t + W x (+ b)) over the rows of ``adds``."""
    lin = StepLinear(layer.weight[:, 2:], layer.bias) if step else None
    x, out = x0, []
    for add in adds:
        y = lin(x, add) if step else add + nn.functional.linear(x, layer.weight[:, 2:], layer.bias)
        x = torch.tanh(y)
        out.append(x)
    return out


def test_step_linear_equals_the_layer_forward_and_backward():
    torch.manual_seed(0)
    layer = nn.Linear(10, 8)  # the loop uses its weight's columns 2:10
    x0 = torch.randn(3, 8, requires_grad=True)
    adds = torch.randn(6, 3, 8, requires_grad=True)
    grad = torch.randn(6, 3, 8)
    results = []
    for step in (False, True):
        layer.zero_grad()
        x0.grad = adds.grad = None
        out = _loop(layer, x0, adds, step)
        torch.stack(out[:-1]).backward(grad[:-1])  # the last step reaches no loss
        out = torch.stack(out)
        results.append((out, layer.weight.grad, layer.bias.grad, x0.grad, adds.grad))
    for plain, step in zip(*results, strict=True):
        torch.testing.assert_close(step, plain, rtol=1e-5, atol=1e-6)
    assert results[1][1][:, :2].abs().sum() == 0  # the columns it does not use
    assert results[1][1][:, 2:].abs().sum() > 0


def test_step_linear_without_grad_is_a_plain_matmul():
    layer = nn.Linear(4, 5)
    x = torch.randn(2, 4)
    with torch.no_grad():
        lin = StepLinear(layer.weight, layer.bias)
        out = lin(x)
    assert lin.token is None and not lin.inputs
    torch.testing.assert_close(out, layer(x).detach())


def test_step_linear_looks_up_a_one_hot_as_its_matmul():
    torch.manual_seed(1)
    layer = nn.Linear(12, 5)  # a one-hot of 3 latents x 4 classes
    classes = torch.randint(0, 4, (6, 3))
    cols = classes + torch.arange(0, 12, 4)
    grad = torch.randn(6, 5)
    results = []
    for lookup in (False, True):
        layer.zero_grad()
        z = F.one_hot(classes, 4).float().requires_grad_()
        lin = StepLinear(layer.weight, layer.bias)
        out = lin(z, None, cols if lookup else None)
        out.backward(grad)
        results.append((out, z.grad, layer.weight.grad, layer.bias.grad))
    for plain, looked_up in zip(*results, strict=True):
        torch.testing.assert_close(looked_up, plain, rtol=1e-5, atol=1e-6)


def _batch(b, t, seed=0, first=()):
    g = torch.Generator().manual_seed(seed)
    is_first = torch.zeros(b, t, dtype=torch.bool)
    for i, j in first:
        is_first[i, j] = True
    return {
        "image": (torch.rand(b, t, C, 16, 16, generator=g) < 0.3).to(torch.uint8) * 255,
        "action": torch.randint(0, A, (b, t), generator=g),
        "reward": torch.randn(b, t, generator=g),
        "is_first": is_first,
        "is_terminal": torch.zeros(b, t, dtype=torch.bool),
    }


def test_observe_equals_the_posterior_step_by_step():
    """The batched loop (StepLinear, lookups, log-probs after the loop) against
    ``obs_step`` a step at a time: the same samples, states and gradients (fp32)."""
    torch.manual_seed(0)
    wm = WorldModel(SIZES["XS"], C, 16, A)
    data = _batch(3, 6, first=[(1, 3), (2, 0)])
    embed, act, first = wm.embed(data["image"]), wm.rssm.one_hot(data["action"]), data["is_first"]
    results = []
    for batched in (True, False):
        wm.zero_grad()
        gen = torch.Generator().manual_seed(7)
        if batched:
            post, post_lp, prior_lp = wm.rssm.observe(embed, act, first, None, True, gen)
        else:
            state, hs, zs, cs, lps = wm.rssm.initial(3), [], [], [], []
            for i in range(6):
                state, lp = wm.rssm.obs_step(state, act[:, i], embed[:, i], first[:, i], True, gen)
                hs.append(state.h), zs.append(state.z), cs.append(state.classes), lps.append(lp)
            post = State(torch.stack(hs, 1), torch.stack(zs, 1), torch.stack(cs, 1))
            post_lp, prior_lp = torch.stack(lps, 1), wm.rssm.prior_logp(post.h)
        # a loss through h, the straight-through z and both log-probs
        w = torch.linspace(-1, 1, 32 * 32).view(32, 32)
        loss = post.h.square().sum() + (post.z * w).sum() + (post_lp.exp() * prior_lp).sum()
        loss.backward(retain_graph=True)
        grads = [p.grad.clone() for p in wm.rssm.parameters()]
        results.append((post.h, post.z, post.classes, post_lp, prior_lp, *grads))
    assert torch.equal(results[0][2], results[1][2])  # the same samples
    for batched, stepped in zip(*results, strict=True):
        torch.testing.assert_close(batched, stepped, rtol=1e-4, atol=1e-5)
    assert results[0][-2].abs().sum() > 0  # gradients reached the RSSM


def test_imagination_batches_the_actor_without_changing_it():
    """Imagination without grad and the actor's log-probs batched afterwards: the
    log-probs and the actor's gradient equal the actor run at each step (fp32)."""
    torch.manual_seed(0)
    cfg = ModelConfig(size="XS", image=16, horizon=4)
    wm = WorldModel(SIZES["XS"], C, 16, A, cfg=cfg)
    beh = Behavior(wm, units=SIZES["XS"].units, layers=SIZES["XS"].layers, cfg=cfg)
    data = _batch(2, 5)
    post, _, _ = wm.rssm.observe(
        wm.embed(data["image"]), wm.rssm.one_hot(data["action"]), data["is_first"]
    )
    post = post.detach()
    start = State(post.h.flatten(0, 1), post.z.flatten(0, 1), post.classes.flatten(0, 1))
    with onehot_lookup():
        traj, action, logp = beh.imagine(wm, start, torch.Generator().manual_seed(3))
    assert traj.h.shape == (5, 10, SIZES["XS"].deter) and action.shape == (4, 10, A)
    assert torch.equal(traj.z.argmax(-1), traj.classes)  # one-hots of their classes
    assert torch.equal(traj.classes[0], start.classes)
    (logp * action).sum().backward()
    batched = [p.grad.clone() for p in beh.actor.parameters()]
    beh.actor.zero_grad()
    stepped = torch.stack([beh.actor(traj.index(i)) for i in range(4)])  # dense, at each step
    torch.testing.assert_close(logp, stepped, rtol=1e-5, atol=1e-6)
    (stepped * action).sum().backward()
    for b, s in zip(batched, beh.actor.parameters(), strict=True):
        torch.testing.assert_close(b, s.grad, rtol=1e-4, atol=1e-6)
    assert all(p.grad is None for p in wm.parameters())  # the world model stays frozen


def test_sample_unimix_draws_what_sample_classes_of_unimix_probs_draws():
    logits = torch.randn(500, 32, 32)
    probs, _ = unimix_probs(logits, 0.01, log=False)
    a, ia = sample_classes(probs, torch.Generator().manual_seed(4))
    b, ib = sample_unimix(logits, 0.01, torch.Generator().manual_seed(4))
    assert (ia == ib).float().mean() > 0.999  # the same uniforms (rounding may flip a tie)
    assert torch.equal(b, F.one_hot(ib, 32).float())
    freq = sample_unimix(torch.tensor([2.0, 0.0, -2.0]).expand(20000, 3), 0.1)[0].mean(0)
    torch.testing.assert_close(freq, unimix_probs(torch.tensor([2.0, 0.0, -2.0]), 0.1)[0],
                               atol=0.02, rtol=0)  # fmt: skip


def _observe_stepwise(rssm, embed, prev_action, is_first, start=None, sample=True, gen=None):
    """``RSSM.observe`` as ``obs_step`` a step at a time: the plain path."""
    state, hs, zs, cs, lps = start or rssm.initial(embed.shape[0]), [], [], [], []
    for i in range(embed.shape[1]):
        state, lp = rssm.obs_step(
            state, prev_action[:, i], embed[:, i], is_first[:, i], sample, gen
        )
        hs.append(state.h), zs.append(state.z), cs.append(state.classes), lps.append(lp)
    post = State(torch.stack(hs, 1), torch.stack(zs, 1), torch.stack(cs, 1))
    return post, torch.stack(lps, 1), rssm.prior_logp(post.h)


def _imagine_stepwise(self, wm, start, generator=None):
    """``Behavior.imagine`` with the actor's graph built at each step: the plain path."""
    state, hs, cs, actions, logps = start.detach(), [start.h], [start.z_indices], [], []
    for _ in range(self.horizon):
        logits = self.actor.net(state)
        logps.append(unimix_probs(logits, self.actor.unimix)[1])
        action, _ = sample_unimix(logits, self.actor.unimix, generator)
        with torch.no_grad():
            state = wm.rssm.imagine_step(state, action, True, generator)
        hs.append(state.h), cs.append(state.classes), actions.append(action)
    classes = torch.stack(cs)
    z = F.one_hot(classes, state.z.shape[-1]).float()
    return State(torch.stack(hs), z, classes), torch.stack(actions), torch.stack(logps)


def test_updates_follow_the_plain_paths(monkeypatch):
    """Three fp32 updates with the fast paths (lookups, the batched posterior loop, the
    batched actor) against the same updates through the plain ones: losses within 1e-4."""
    import contextlib

    from callwm.dreamer import nets as nets_module
    from callwm.dreamer import trainer as trainer_module
    from callwm.dreamer.rssm import RSSM
    from callwm.dreamer.trainer import Trainer

    cfg = ModelConfig(size="XS", image=16, horizon=5, precision="fp32")
    batches = [_batch(2, 8, seed=s, first=[(0, 5)]) for s in range(3)]
    monkeypatch.setattr(nets_module, "LOOKUP_ROWS", 1)  # every one-hot looked up
    fast = Trainer(cfg, channels=C, actions=A, seed=2)
    m_fast = [fast.update(b) for b in batches]
    monkeypatch.setattr(trainer_module, "onehot_lookup", contextlib.nullcontext)
    monkeypatch.setattr(RSSM, "observe", _observe_stepwise)
    monkeypatch.setattr(Behavior, "imagine", _imagine_stepwise)
    plain = Trainer(cfg, channels=C, actions=A, seed=2)
    m_plain = [plain.update(b) for b in batches]
    for f, p in zip(m_fast, m_plain, strict=True):
        for key in ("wm/loss", "wm/kl", "ac/actor_loss", "ac/critic_loss", "ac/return"):
            assert f[key] == pytest.approx(p[key], rel=1e-4, abs=1e-6), key


def test_a_step_linear_is_freed_after_its_backward():
    """Its autograd nodes hold the layer and the layer holds them (its token, its inputs):
    a cycle Python's collector cannot see, freed only because backward breaks it (an
    update leaked ~5 MB before)."""
    weight = torch.randn(3, 3, requires_grad=True)
    layer = StepLinear(weight)
    freed = weakref.ref(layer)
    x = torch.randn(2, 3)
    for _ in range(4):  # a loop of steps, each reading the last one's output
        x = torch.tanh(layer(x))
    x.sum().backward()
    del layer, x
    gc.collect()
    assert freed() is None
    assert weight.grad is not None and weight.grad.abs().sum() > 0
