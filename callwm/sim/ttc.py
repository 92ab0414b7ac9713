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
overlapping the corridor ahead with gap <= 0 gives TTC 0. Agent i is *closing* in on
some vehicle when the minimum runs over at least one j (closing_ij > 0 or gap_ij <= 0):
its TTC is then defined, however far above the cap. The corridor's leader (smallest gap)
also feeds the velocity reward.
"""

from __future__ import annotations

import numpy as np

from callwm.sim.pairs import AgentView, agent_view


def time_to_collision(
    pos_a: np.ndarray, yaw_a: np.ndarray, speed_a: np.ndarray, size_a: np.ndarray,
    pos: np.ndarray, yaw: np.ndarray, speed: np.ndarray, size: np.ndarray,
    self_index: np.ndarray, ttc_max: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Agents (A,) against all vehicles (N,); ``self_index`` (A,) is each agent's own row in
    the N vehicles (excluded). Returns (TTC (A,), closing (A,) bool, leader gap (A,), inf
    without a leader)."""
    view = agent_view(pos_a, yaw_a, pos)
    return ttc_in_view(view, yaw_a, speed_a, size_a, yaw, speed, size, self_index, ttc_max)


def ttc_in_view(
    view: AgentView, yaw_a: np.ndarray, speed_a: np.ndarray, size_a: np.ndarray,
    yaw: np.ndarray, speed: np.ndarray, size: np.ndarray, self_index: np.ndarray,
    ttc_max: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """``time_to_collision`` from the agents' ``view`` of the vehicles: the corridor test
    runs on every pair, the rest only on the pairs in a corridor."""
    a = len(self_index)
    corridor = (view.ahead > 0) & (
        np.abs(view.lateral) < (size_a[:, None, 1] + size[None, :, 1]) / 2
    )
    corridor[np.arange(a), self_index] = False
    i, j = np.nonzero(corridor)
    gap = view.ahead[i, j] - (size_a[i, 0] + size[j, 0]) / 2
    closing = speed_a[i] - speed[j] * np.cos(yaw[j] - yaw_a[i])
    t = np.divide(np.maximum(gap, 0.0), closing, out=np.full(len(i), np.inf), where=closing > 0)
    t[gap <= 0] = 0.0
    ttc, leader_gap = np.full(a, np.inf), np.full(a, np.inf)
    np.minimum.at(ttc, i, t)
    np.minimum.at(leader_gap, i, gap)
    closes = np.zeros(a, bool)
    closes[i[(closing > 0) | (gap <= 0)]] = True
    return np.minimum(ttc, ttc_max), closes, leader_gap
