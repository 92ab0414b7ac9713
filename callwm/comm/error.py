"""Prediction-error measures that drive the CALL range policy.

Each compares what the world model predicted of an agent's latent state with what the
agent then saw (the posterior given its observation), distribution against distribution
or mode against mode, never against a sampled z: a sample differs from any prediction by
chance alone, which would put a floor under the error that no accuracy gets below.

- ``paper_error`` (``comm.error: paper``, the default): Algorithm 1's E = ||X_hat - X||
  over the last K steps (``comm.error_window``). X_hat: the latent states the world model
  predicted open loop from the posterior K steps back under the actions then taken, and
  the intention it predicted (the ego-route channel decoded from those states,
  probabilities); X: the posterior modes then observed and the ego-route channel
  observed (0/1). The latent term counts as in ``latent_error`` at every step, the
  intention term is the squared error summed over the route pixels times
  ``comm.intention_weight`` (``callwm.marl.slot_errors`` keeps each slot's history).
- ``kl_error`` (``kl``): KL(posterior || prior) of one step (the prior from h_t), summed
  over the 32 latents, in nats. 0 when the prediction is exact; it grows with every
  category the observation made more (or less) likely than predicted.
- ``latent_error`` (``latent``): the paper's E = ||X_hat - X|| for one step: X
  concatenates the one-hot posterior mode z (G x C) and the intention w (the waypoints as
  cells of the 128x128 waypoint grid). A wrong category of z adds 2 to the squared norm
  (less for a soft prediction), a waypoint off by d grid cells (d x 0.25 m at the default
  32 m window) adds d^2.
- ``bev_error`` (``bev``): the appendix's pixel error of one step, the mean over pixels
  and channels of |P - G| with masks on a 0-255 scale, in grey levels per pixel.

c is compared with the mean of whichever measure ``comm.error`` names over each decision
window (``callwm.comm.ranges``).
"""

from __future__ import annotations

import numpy as np

# c values ``callwm sweep --param comm.c`` takes without --values, per measure: from 0
# (every window exceeds it: always widen) through the window means of ``quick`` models
# over training (results/2026-12-21-range-error-paper.json: paper's 5th-95th percentile
# of trained slots 18.7-21.8; the KL rises with training, 4 to 13 nats) to above any of
# them (never widen; an untrained model's paper error is 55)
C_SWEEP: dict[str, tuple[float, ...]] = {
    "paper": (0.0, 19.0, 20.0, 21.0, 22.0, 23.0, 60.0),
    "kl": (0.0, 2.0, 4.0, 6.0, 8.0, 12.0, 50.0),
    "latent": (0.0, 2.0, 3.0, 4.0, 5.0, 9.0),
    "bev": (0.0, 5.0, 10.0, 20.0, 40.0, 256.0),
}


def latent_sq(z_pred: np.ndarray, z_true: np.ndarray) -> np.ndarray:
    """z_pred (A, ..., C) class probabilities, z_true (A, ...) the indices observed -> (A,)
    the squared distance of the prediction from the one-hot observation, summed."""
    d2 = (z_pred - np.eye(z_pred.shape[-1])[z_true]) ** 2
    return d2.reshape(len(d2), -1).sum(axis=1)


def latent_error(
    z_pred: np.ndarray,
    z_true: np.ndarray,
    w_pred: np.ndarray,
    w_true: np.ndarray,
    w_valid: np.ndarray,
) -> np.ndarray:
    """z_pred (A, G, C) class probabilities, z_true (A, G) indices, w_pred / w_true
    (A, W, 2) grid cells, w_valid (A, W) where both exist. Returns (A,)."""
    dw2 = (((w_pred - w_true) ** 2).sum(axis=-1) * w_valid).sum(axis=1)
    return np.sqrt(latent_sq(z_pred, z_true) + dw2)


def route_sq(route_pred: np.ndarray, route_true: np.ndarray) -> np.ndarray:
    """route_pred (A, ...) ego-route probabilities, route_true (A, ...) 0/1 -> (A,) the
    squared error summed over the pixels."""
    d2 = (route_pred - route_true) ** 2
    return d2.reshape(len(d2), -1).sum(axis=1)


def paper_error(
    z_pred: np.ndarray,
    z_true: np.ndarray,
    route_pred: np.ndarray,
    route_true: np.ndarray,
    weight: float,
) -> np.ndarray:
    """z_pred (A, K, G, C) class probabilities predicted for each of the last K steps,
    z_true (A, K, G) the posterior modes observed, route_pred (A, K, H, W) the ego-route
    channel predicted (probabilities), route_true (A, K, H, W) observed (0/1), ``weight``
    of the route term. Returns (A,)."""
    return np.sqrt(latent_sq(z_pred, z_true) + weight * route_sq(route_pred, route_true))


def kl_error(post_logp: np.ndarray, prior_logp: np.ndarray) -> np.ndarray:
    """post_logp, prior_logp (A, G, C) log-probabilities -> (A,) KL(post || prior), nats."""
    return (np.exp(post_logp) * (post_logp - prior_logp)).sum(axis=(1, 2))


def bev_error(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """pred, true (A, C, H, W) on 0-255 -> (A,) mean absolute pixel error."""
    diff = np.abs(pred.astype(np.float32) - true.astype(np.float32))
    return diff.reshape(diff.shape[0], -1).mean(axis=1)
