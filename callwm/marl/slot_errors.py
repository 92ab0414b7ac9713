"""Each agent slot's prediction error, the signal of the range policy (``comm.error``).

Every acting step the rollout feeds ``SlotErrors`` its live slots' posteriors and
observations and hands the errors to its range policy (``callwm.comm.ranges``; paper,
"Prediction-Accuracy-Driven Information Sharing"). The measures are those of
``callwm.comm.error``:

- ``kl``, ``latent``, ``bev`` (``prediction_errors``): the world model's one-step
  prediction of the agent's latent state (the prior from h_t) against the posterior given
  what it then saw. The intention term of ``latent`` is zero: an agent's planned
  waypoints are fixed between replans, so its own prediction of them is exact.
- ``paper`` (``PredictionWindow``): Algorithm 1's error over the last K steps
  (``comm.error_window``). The window keeps each slot's last K + 1 steps (h and the
  posterior's mode, the action that led to the step, the observation); each step it rolls
  the state of K steps back forward open loop under the actions the agent then took
  (``recurrent``, then the prior's mode), decodes the predicted states, and compares the
  prior's class probabilities with the posterior modes observed and the decoded
  ego-route channel (the agent's intention, its planned waypoints as its BEV draws them,
  moving with the agent) with the one observed.

A first step (``is_first``) has no error; under ``paper`` a slot's window restarts there
and after a step without a world-model step (the random prefill), and its error is NaN
until K steps follow. The window is not checkpointed: a resumed run refills it in K steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from callwm.bev.frame import CHANNEL_INDEX
from callwm.comm.error import bev_error, kl_error, latent_error, paper_error
from callwm.config import CommConfig
from callwm.dreamer.protocol import State, WorldModelProtocol

ROUTE = CHANNEL_INDEX["ego_route"]  # the channel of the intention term


@torch.inference_mode()
def prediction_errors(
    wm: WorldModelProtocol, state: State, obs: np.ndarray, measure: str
) -> np.ndarray:
    """(A,) one-step prediction errors of posterior ``state`` (A,) given obs (A, C, H, W)."""
    prior = wm.prior_logp(state.h)  # (A, S, K)
    if measure == "bev":
        mode = torch.nn.functional.one_hot(prior.argmax(-1), prior.shape[-1]).to(state.h.dtype)
        pred = torch.sigmoid(wm.decode(mode, state.h).float()) * 255.0
        return bev_error(pred.cpu().numpy(), obs)
    post = wm.posterior_logp(torch.as_tensor(obs, device=state.h.device), state.h)
    post, prior = post.float().cpu().numpy(), prior.float().cpu().numpy()
    if measure == "kl":
        return kl_error(post, prior)
    z = post.argmax(-1)  # (A, S) the posterior's mode
    none = np.zeros((len(z), 1, 2))
    return latent_error(np.exp(prior), z, none, none, np.zeros((len(z), 1), bool))


@dataclass(frozen=True)
class OpenLoop:
    """The open-loop predictions of the slots whose window holds K steps, and what the
    agents observed at those steps: m slots, K steps."""

    full: np.ndarray  # (n,) bool: which of the rows fed have a window of K steps
    z_prob: np.ndarray  # (m, K, S, C) the prior's class probabilities
    z_true: np.ndarray  # (m, K, S) the posterior's mode observed
    image: np.ndarray  # (m, K, C, H, W) the predicted states decoded, mask probabilities
    observed: np.ndarray  # (m, K, C, H, W) uint8 0/255: the observations


class PredictionWindow:
    """Each slot's last K + 1 steps and the open-loop prediction over the last K of them."""

    def __init__(self, slots: int, steps: int, weight: float):
        self.slots, self.steps, self.weight = slots, steps, weight
        self.count = np.zeros(slots, np.int64)  # steps held, up to K + 1
        self.h = self.z = self.action = self.obs = None  # (A, K + 1, ...) once fed

    def clear(self) -> None:
        """Every window restarts (a gap in the steps fed)."""
        self.count[:] = 0

    @torch.inference_mode()
    def push(
        self,
        wm: WorldModelProtocol,
        rows: np.ndarray,
        state: State,
        obs: np.ndarray,
        prev_action: np.ndarray,
        is_first: np.ndarray,
    ) -> None:
        """Add one step of slots ``rows`` (n,): their posteriors ``state`` (n,), obs (n, C,
        H, W) uint8, prev_action (n,) the actions that led to obs, is_first (n,)."""
        dev = wm.device
        seen = torch.as_tensor(obs, device=dev)
        new = (
            state.h.float(),
            wm.posterior_logp(seen, state.h).argmax(-1),
            torch.as_tensor(prev_action, device=dev),
            seen,
        )
        if self.h is None:
            k = self.steps + 1
            self.h, self.z, self.action, self.obs = (
                torch.zeros((self.slots, k, *x.shape[1:]), dtype=x.dtype, device=dev) for x in new
            )
        at = torch.as_tensor(rows, device=dev)
        for buf, x in zip((self.h, self.z, self.action, self.obs), new, strict=True):
            buf[at] = torch.cat([buf[at, 1:], x[:, None]], 1)
        held = np.minimum(self.count[rows] + 1, self.steps + 1)
        self.count[rows] = np.where(is_first, 1, held)

    @torch.inference_mode()
    def open_loop(self, wm: WorldModelProtocol, rows: np.ndarray) -> OpenLoop:
        """Roll each of slots ``rows`` whose window holds K + 1 steps forward from its
        oldest posterior (h and the posterior's mode) under the actions it then took."""
        full = self.count[rows] > self.steps
        at = torch.as_tensor(rows[full], device=wm.device)
        h, z = self.h[at, 0], self.z[at, 0]
        probs, hs, zs = [], [], []
        for k in range(1, self.steps + 1):
            h = wm.recurrent(h, z, self.action[at, k])
            logp = wm.prior_logp(h)
            z = logp.argmax(-1)
            probs.append(logp.float().exp())
            hs.append(h)
            zs.append(z)
        image = torch.sigmoid(wm.decode(torch.stack(zs, 1), torch.stack(hs, 1)).float())
        return OpenLoop(
            full=full,
            z_prob=torch.stack(probs, 1).cpu().numpy(),
            z_true=self.z[at, 1:].cpu().numpy(),
            image=image.cpu().numpy(),
            observed=self.obs[at, 1:].cpu().numpy(),
        )

    def errors(self, wm: WorldModelProtocol, rows: np.ndarray) -> np.ndarray:
        """(n,) the paper's error of each of slots ``rows`` since the last ``push`` (NaN:
        its window holds fewer than K + 1 steps)."""
        out = np.full(len(rows), np.nan)
        if not (self.count[rows] > self.steps).any():
            return out
        seen = self.open_loop(wm, rows)
        route_true = seen.observed[:, :, ROUTE] / 255.0
        out[seen.full] = paper_error(
            seen.z_prob, seen.z_true, seen.image[:, :, ROUTE], route_true, self.weight
        )
        return out


class SlotErrors:
    """Every slot's prediction error under ``comm.error``, one acting step at a time."""

    def __init__(self, comm: CommConfig, slots: int):
        self.measure = comm.error
        self.window = (
            PredictionWindow(slots, comm.error_window, comm.intention_weight)
            if comm.error == "paper"
            else None
        )

    def skip(self) -> None:
        """A step without a world-model step (the random prefill): the windows restart."""
        if self.window is not None:
            self.window.clear()

    def __call__(
        self,
        wm: WorldModelProtocol,
        state: State,
        obs: np.ndarray,
        prev_action: np.ndarray,
        is_first: np.ndarray,
        live: np.ndarray,
    ) -> np.ndarray:
        """(A,) each slot's error (NaN: not live, a first step or no window yet) from the
        posteriors ``state`` (A,) of obs (A, C, H, W), prev_action (A,) the actions that
        led to them, is_first (A,) and live (A,) bool."""
        errors = np.full(len(live), np.nan)
        rows = np.flatnonzero(live)
        if len(rows):
            st = state.index(rows)
            if self.window is None:
                errors[rows] = prediction_errors(wm, st, obs[rows], self.measure)
            else:
                self.window.push(wm, rows, st, obs[rows], prev_action[rows], is_first[rows])
                errors[rows] = self.window.errors(wm, rows)
        errors[is_first] = np.nan  # nothing was predicted for a first step
        return errors
