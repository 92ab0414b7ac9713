"""The update's fast paths equal the plain layers they replace."""

import torch
from torch import nn

from callwm.dreamer.nets import StepLinear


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
