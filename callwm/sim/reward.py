"""The paper's reward: a weighted sum of safety, comfort, time, velocity, orientation and
target terms (appendix "Experiments Details"), plus one-off collision / off-road penalties.

Raw terms, all per agent (A,), each 0 at best:

- safety      = -clip(1 - TTC / ttc_threshold, 0, 1)
- comfort     = -(|a| / 2 + |a - a_prev| / 4) / 2          (acceleration and jerk, each
  divided by its largest value under the action table)
- time        = -1 every step until the agent's episode ends
- velocity    = -clip((v - speed_limit) / speed_limit, 0, 1) while the leader's gap is
  below ``close_leader_distance``, else 0
- orientation = -|heading error to the route| / pi
- target      = progress along the route this step / (target_speed * dt)
                - min(distance from the route / route_tolerance, 1)

The reward is sum_k w_k * term_k - collision * [collided] - offroad * [off road]; every
weighted term is returned so runs can plot them.
"""

from __future__ import annotations

import numpy as np

from callwm.config import RewardConfig

TERMS = ("safety", "comfort", "time", "velocity", "orientation", "target", "collision", "offroad")


def reward_terms(
    cfg: RewardConfig, dt: float, *,
    ttc: np.ndarray, accel: np.ndarray, prev_accel: np.ndarray, speed: np.ndarray,
    leader_gap: np.ndarray, heading_error: np.ndarray, progress: np.ndarray,
    route_distance: np.ndarray, collided: np.ndarray, offroad: np.ndarray,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Weighted terms, each (A,); their sum over keys is the reward."""
    close = leader_gap < cfg.close_leader_distance
    speeding = _unit((speed - cfg.speed_limit) / cfg.speed_limit)
    raw = {
        "safety": -_unit(1.0 - ttc / cfg.ttc_threshold),
        "comfort": -(np.abs(accel) / 2.0 + np.abs(accel - prev_accel) / 4.0) / 2.0,
        "time": -np.ones_like(speed),
        "velocity": -np.where(close, speeding, 0.0),
        "orientation": -np.abs(heading_error) / np.pi,
        "target": progress / (cfg.target_speed * dt)
        - np.minimum(route_distance / cfg.route_tolerance, 1.0),
    }
    out = {k: getattr(cfg, k) * v for k, v in raw.items()}
    out["collision"] = -cfg.collision * collided.astype(np.float64)
    out["offroad"] = -cfg.offroad * offroad.astype(np.float64)
    return out


def _unit(x: np.ndarray) -> np.ndarray:
    """``np.clip(x, 0, 1)`` without its Python overhead (the same values, signed zeros too)."""
    return np.minimum(np.maximum(0.0, x), 1.0)
