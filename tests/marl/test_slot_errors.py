"""The rollout side of the paper's error: each slot's window of K steps, rolled open loop
by a tiny scripted world model whose predictions are known, and the ranges it drives."""

import numpy as np
import torch

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS
from callwm.comm.ranges import make_range_policy
from callwm.config import CommConfig
from callwm.dreamer.protocol import State
from callwm.marl.slot_errors import SlotErrors

CLASSES = 4  # one latent of 4 classes; h is the one-hot class it predicts next
ROUTE = CHANNEL_INDEX["ego_route"]


class Counter:
    """Predicts z_{t+1} = (z_t + action) mod 4; the observation's channel 0 holds the
    class seen, and the route channel is all on for an even class, all off for an odd."""

    device = torch.device("cpu")

    def posterior_logp(self, obs, h):
        return torch.log(torch.eye(CLASSES)[obs[:, 0, 0, 0].long()])[:, None]  # (B, 1, 4)

    def prior_logp(self, h):
        return torch.log(h)[:, None]

    def recurrent(self, h, z, action):
        return torch.eye(CLASSES)[(z[:, 0] + action) % CLASSES]

    def decode(self, z, h):
        even = (z[..., 0] % 2 == 0).float()  # (..., )
        logits = torch.full((*z.shape[:-1], len(CHANNELS), 2, 2), -30.0)
        logits[..., ROUTE, :, :] = (60.0 * even - 30.0)[..., None, None]
        return logits


def frames(classes):
    """(n, C, 2, 2) uint8 observations of the classes seen."""
    obs = np.zeros((len(classes), len(CHANNELS), 2, 2), np.uint8)
    obs[:, 0] = np.array(classes)[:, None, None]
    obs[:, ROUTE] = np.where(np.array(classes) % 2 == 0, 255, 0)[:, None, None]
    return obs


def drive(errors, seen, is_first_at=()):
    """Feed ``seen`` (T, 2) classes of two slots under action 1 -> (T, 2) errors."""
    out = []
    for t, classes in enumerate(seen):
        first = np.array([t == 0 or (t, s) in is_first_at for s in range(2)])
        state = State(torch.zeros(2, CLASSES), torch.zeros(2, 1, CLASSES))
        action = np.ones(2, np.int64)
        out.append(errors(Counter(), state, frames(classes), action, first, np.ones(2, bool)))
    return np.array(out)


def paper(k=2, weight=0.5):
    return SlotErrors(CommConfig(error="paper", error_window=k, intention_weight=weight), 2)


def test_the_window_compares_k_open_loop_predictions_with_what_was_seen():
    # slot 0 moves as predicted (0, 1, 2, ...); slot 1 stays at class 0
    seen = [(t % CLASSES, 0) for t in range(6)]
    e = drive(paper(), seen)
    assert np.isnan(e[:2]).all()  # no window of K = 2 steps before the third step
    assert np.allclose(e[2:, 0], 0.0, atol=1e-6)
    # from class 0 it predicted 1 then 2 and saw 0, 0: two wrong classes (2 each) and,
    # at the first step, an odd class's empty route against a full one (4 pixels),
    # weighted 0.5: sqrt(4 + 0.5 * 4)
    assert np.allclose(e[2:, 1], np.sqrt(6.0))


def test_a_slots_window_restarts_at_its_first_step():
    seen = [(t % CLASSES, 0) for t in range(7)]
    e = drive(paper(), seen, is_first_at={(3, 1)})
    assert np.isfinite(e[2, 1]) and np.isnan(e[3:5, 1]).all() and np.isfinite(e[5, 1])
    assert np.isfinite(e[3:, 0]).all()  # the other slot goes on


def test_two_slots_with_different_errors_get_different_ranges():
    seen = [(t % CLASSES, 0) for t in range(12)]
    e = drive(paper(), seen)
    policy = make_range_policy(CommConfig(policy="call", c=1.0, eval_every=4), 2)
    for row in e:
        policy.observe(row)
    r = policy.ranges()
    assert r[0] == 5.0 and r[1] == 20.0  # three decisions: only the slot that errs widens


def test_a_skipped_step_restarts_every_window():
    errors = paper()
    e = drive(errors, [(t % CLASSES, 0) for t in range(3)])
    assert np.isfinite(e[2]).all()
    errors.skip()  # a step without a world-model step (the random prefill)
    state = State(torch.zeros(2, CLASSES), torch.zeros(2, 1, CLASSES))
    no_first = np.zeros(2, bool)
    live = np.ones(2, bool)
    after = errors(Counter(), state, frames([3, 0]), np.ones(2, np.int64), no_first, live)
    assert np.isnan(after).all()
