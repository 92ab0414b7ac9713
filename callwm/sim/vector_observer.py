"""A small vector observation (the default observer; the BEV observers replace it).

Per agent, in its own frame (x forward, y left), float32:
``[speed, next 3 waypoints (x, y) ..., then for the K nearest vehicles (dx, dy, dvx, dvy)]``
with missing neighbours or waypoints as zeros, K = 4: shape (1 + 6 + 4 K,). Every entry is
clipped to [-LIMIT, LIMIT] (metres or m/s), the bounds of the observation space: a
neighbour farther than that is reported at the limit.
"""

from __future__ import annotations

import gymnasium
import numpy as np

from callwm.sim.world_state import WorldState

WAYPOINTS = 3
NEIGHBOURS = 4
LIMIT = 100.0


class VectorObserver:
    def __init__(self) -> None:
        n = 1 + 2 * WAYPOINTS + 4 * NEIGHBOURS
        self._space = gymnasium.spaces.Box(-LIMIT, LIMIT, shape=(n,), dtype=np.float32)

    def observation_space(self) -> gymnasium.spaces.Space:
        return self._space

    def reset(self, state: WorldState) -> None:
        pass

    def observe(self, state: WorldState) -> dict[int, np.ndarray]:
        rows = state.agent_rows
        a = len(rows)
        if a == 0:
            return {}
        p = state.pos[rows]  # (A, 2)
        dx = state.pos[:, 0] - p[:, :1]  # (A, N); x and y apart: numpy is slow on a last axis of 2
        dy = state.pos[:, 1] - p[:, 1:]
        dist = dx * dx + dy * dy
        take = np.arange(a)
        dist[take, rows] = np.inf
        k = min(NEIGHBOURS, state.n - 1)
        near = np.zeros((a, k), np.int64)  # nearest first (equal distances: lowest row first)
        for j in range(k):
            near[:, j] = dist.argmin(axis=1)
            dist[take, near[:, j]] = np.inf
        who = np.concatenate([rows[:, None], near], axis=1)  # (A, 1 + k): self, neighbours
        yaw, speed = state.yaw[who], state.speed[who]
        vel = speed[..., None] * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)  # (A, 1 + k, 2)
        wp = np.where(
            state.waypoints_valid[rows, :WAYPOINTS, None],
            state.waypoints[rows, :WAYPOINTS] - p[:, None, :], 0.0
        )  # fmt: skip
        v = np.concatenate([wp, state.pos[near] - p[:, None, :], vel[:, 1:] - vel[:, :1]], axis=1)
        c, s = np.cos(yaw[:, :1]), np.sin(yaw[:, :1])
        x = c * v[..., 0] + s * v[..., 1]  # (A, W + 2 k) in the agent's frame
        y = -s * v[..., 0] + c * v[..., 1]
        obs = np.zeros((a, self._space.shape[0]), np.float32)
        obs[:, 0] = speed[:, 0]
        obs[:, 1 : 1 + 2 * WAYPOINTS : 2] = x[:, :WAYPOINTS]
        obs[:, 2 : 2 + 2 * WAYPOINTS : 2] = y[:, :WAYPOINTS]
        neigh = np.reshape(obs[:, 1 + 2 * WAYPOINTS :], (a, NEIGHBOURS, 4), copy=False)[:, :k]
        neigh[..., 0], neigh[..., 1] = (
            x[:, WAYPOINTS : WAYPOINTS + k],
            y[:, WAYPOINTS : WAYPOINTS + k],
        )
        neigh[..., 2], neigh[..., 3] = x[:, WAYPOINTS + k :], y[:, WAYPOINTS + k :]
        np.clip(obs, -LIMIT, LIMIT, out=obs)
        return dict(zip(state.ids[rows].tolist(), obs, strict=True))
