"""Time-to-collision of each agent with the vehicles ahead of it.

For agent i (centre p_i, heading unit vector f_i, left unit vector n_i, speed v_i, box
length l_i, width w_i) and another vehicle j, in the agent's frame:

    ahead_ij   = (p_j - p_i) . f_i                         (longitudinal distance)
    lateral_ij = (p_j - p_i) . n_i
    gap_ij     = ahead_ij - (l_i + l_j) / 2                (bumper to bumper)
    closing_ij = v_i - v_j cos(yaw_j - yaw_i)              (speed along f_i we gain on j)

j is in i's path corridor when ahead_ij > 0 and |lateral_ij| < (w_i + w_j) / 2. Then

    TTC_i = min over j in the corridor with closing_ij > 0 of  max(gap_ij, 0) / closing_ij

capped at ``ttc_max`` (also the value when no vehicle closes in). A vehicle already
overlapping the corridor ahead with gap <= 0 gives TTC 0. The corridor's leader (smallest
gap) also feeds the velocity reward.
"""

from __future__ import annotations

import numpy as np


def time_to_collision(
    pos_a: np.ndarray, yaw_a: np.ndarray, speed_a: np.ndarray, size_a: np.ndarray,
    pos: np.ndarray, yaw: np.ndarray, speed: np.ndarray, size: np.ndarray,
    self_index: np.ndarray, ttc_max: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Agents (A,) against all vehicles (N,); ``self_index`` (A,) is each agent's own row in
    the N vehicles (excluded). Returns (TTC (A,), leader gap (A,), inf without a leader)."""
    c, s = np.cos(yaw_a)[:, None], np.sin(yaw_a)[:, None]
    d = pos[None, :, :] - pos_a[:, None, :]  # (A, N, 2)
    ahead = c * d[..., 0] + s * d[..., 1]  # (A, N)
    lateral = -s * d[..., 0] + c * d[..., 1]
    gap = ahead - (size_a[:, None, 0] + size[None, :, 0]) / 2
    corridor = (ahead > 0) & (np.abs(lateral) < (size_a[:, None, 1] + size[None, :, 1]) / 2)
    corridor[np.arange(len(self_index)), self_index] = False
    closing = speed_a[:, None] - speed[None, :] * np.cos(yaw[None, :] - yaw_a[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(corridor & (closing > 0), np.maximum(gap, 0.0) / closing, np.inf)
    t = np.where(corridor & (gap <= 0), 0.0, t)
    ttc = np.minimum(t.min(axis=1, initial=np.inf), ttc_max)
    leader_gap = np.where(corridor, gap, np.inf).min(axis=1, initial=np.inf)
    return ttc, leader_gap
