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

That is the ``corridor`` model (``sim.reward.ttc``). The ``motion`` model also sees cars
beside the agent and lane changes: in the agent's frame j moves at the relative velocity

    u_ij = (v_j cos(yaw_j - yaw_i) - v_i,  v_j sin(yaw_j - yaw_i))

and TTC_i is the first time t >= 0 at which (ahead_ij, lateral_ij) + t u_ij lies inside
|ahead| < (l_i + l_j) / 2, |lateral| < (w_i + w_j) / 2 (both boxes taken as aligned with
the agent), over the j not wholly behind the agent (ahead_ij > -(l_i + l_j) / 2: the car
behind answers for a rear-end). For a vehicle ahead in the corridor on a parallel heading
it is the corridor's TTC; a car alongside in the next lane counts only while one of the
two drifts towards the other. *Closing* then means that some j is on such a course.
"""

from __future__ import annotations

import numpy as np

from callwm.sim.pairs import AgentView, agent_view


def time_to_collision(
    pos_a: np.ndarray, yaw_a: np.ndarray, speed_a: np.ndarray, size_a: np.ndarray,
    pos: np.ndarray, yaw: np.ndarray, speed: np.ndarray, size: np.ndarray,
    self_index: np.ndarray, ttc_max: float, model: str = "corridor",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Agents (A,) against all vehicles (N,); ``self_index`` (A,) is each agent's own row in
    the N vehicles (excluded). Returns (TTC (A,), closing (A,) bool, leader gap (A,), inf
    without a leader)."""
    view = agent_view(pos_a, yaw_a, pos)
    return ttc_in_view(view, yaw_a, speed_a, size_a, yaw, speed, size, self_index, ttc_max, model)


def ttc_in_view(
    view: AgentView, yaw_a: np.ndarray, speed_a: np.ndarray, size_a: np.ndarray,
    yaw: np.ndarray, speed: np.ndarray, size: np.ndarray, self_index: np.ndarray,
    ttc_max: float, model: str = "corridor",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """``time_to_collision`` from the agents' ``view`` of the vehicles: the corridor test
    runs on every pair, the rest only on the pairs in a corridor; ``model`` ``motion``
    takes TTC and closing from ``motion_ttc`` (the leader gap stays the corridor's)."""
    a = len(self_index)
    corridor = (view.ahead > 0) & (
        np.abs(view.lateral) < (size_a[:, None, 1] + size[None, :, 1]) / 2
    )
    corridor[np.arange(a), self_index] = False
    i, j = np.nonzero(corridor)
    gap = view.ahead[i, j] - (size_a[i, 0] + size[j, 0]) / 2
    leader_gap = np.full(a, np.inf)
    np.minimum.at(leader_gap, i, gap)
    if model == "motion":
        ttc, closes = motion_ttc(view, yaw_a, speed_a, size_a, yaw, speed, size, self_index)
        return np.minimum(ttc, ttc_max), closes, leader_gap
    closing = speed_a[i] - speed[j] * np.cos(yaw[j] - yaw_a[i])
    t = np.divide(np.maximum(gap, 0.0), closing, out=np.full(len(i), np.inf), where=closing > 0)
    t[gap <= 0] = 0.0
    ttc = np.full(a, np.inf)
    np.minimum.at(ttc, i, t)
    closes = np.zeros(a, bool)
    closes[i[(closing > 0) | (gap <= 0)]] = True
    return np.minimum(ttc, ttc_max), closes, leader_gap


def motion_ttc(
    view: AgentView, yaw_a: np.ndarray, speed_a: np.ndarray, size_a: np.ndarray,
    yaw: np.ndarray, speed: np.ndarray, size: np.ndarray, self_index: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The ``motion`` model: (A,) TTC, inf when no vehicle is on a collision course, and
    (A,) bool whether one is."""
    half_l = (size_a[:, None, 0] + size[None, :, 0]) / 2  # (A, N)
    half_w = (size_a[:, None, 1] + size[None, :, 1]) / 2
    dyaw = yaw[None, :] - yaw_a[:, None]
    enter_x, leave_x = _slab(view.ahead, speed * np.cos(dyaw) - speed_a[:, None], half_l)
    enter_y, leave_y = _slab(view.lateral, speed * np.sin(dyaw), half_w)
    enter = np.maximum(enter_x, enter_y)
    leave = np.minimum(leave_x, leave_y)
    course = (enter < leave) & (leave > 0) & (view.ahead > -half_l)
    course[np.arange(len(self_index)), self_index] = False
    t = np.where(course, np.maximum(enter, 0.0), np.inf)
    return t.min(axis=1, initial=np.inf), course.any(axis=1)


def _slab(p: np.ndarray, u: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times at which p + t u enters and leaves (-half, half): (-inf, inf) when it stays
    inside, (inf, -inf) when it stays outside."""
    still = u == 0
    safe = np.where(still, 1.0, u)
    t1, t2 = (-half - p) / safe, (half - p) / safe
    inside = np.abs(p) < half
    enter = np.where(still, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    leave = np.where(still, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    return enter, leave
