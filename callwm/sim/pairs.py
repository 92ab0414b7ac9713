"""Every agent against every vehicle, seen from the agent: the pairwise arrays that
collisions (``collision.agents_hit``), time-to-collision (``ttc.ttc_in_view``) and the
intention range all read, computed once per step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AgentView:
    """Agents i (A) and vehicles j (N); offsets are p_j - p_i."""

    cos: np.ndarray  # (A,) cos of each agent's yaw
    sin: np.ndarray  # (A,)
    dx: np.ndarray  # (A, N) world-frame offset
    dy: np.ndarray  # (A, N)
    ahead: np.ndarray  # (A, N) the offset along the agent's heading
    lateral: np.ndarray  # (A, N) the offset to the agent's left

    @property
    def dist2(self) -> np.ndarray:
        """(A, N) squared centre distance."""
        return self.dx * self.dx + self.dy * self.dy


def agent_view(pos_a: np.ndarray, yaw_a: np.ndarray, pos: np.ndarray) -> AgentView:
    """Agents at (A, 2) ``pos_a`` heading ``yaw_a`` (A,) against vehicles at (N, 2) ``pos``."""
    c, s = np.cos(yaw_a), np.sin(yaw_a)
    dx = pos[:, 0] - pos_a[:, 0, None]
    dy = pos[:, 1] - pos_a[:, 1, None]
    cc, ss = c[:, None], s[:, None]
    return AgentView(c, s, dx, dy, dx * cc + dy * ss, dy * cc - dx * ss)
