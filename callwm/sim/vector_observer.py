"""A small vector observation (the default observer; the BEV observers replace it).

Per agent, in its own frame (x forward, y left), float32:
``[speed, next 3 waypoints (x, y) ..., then for the K nearest vehicles (dx, dy, dvx, dvy)]``
with missing neighbours or waypoints as zeros, K = 4: shape (1 + 6 + 4 K,).
"""

from __future__ import annotations

import gymnasium
import numpy as np

from callwm.sim.world_state import WorldState

WAYPOINTS = 3
NEIGHBOURS = 4


class VectorObserver:
    def __init__(self) -> None:
        n = 1 + 2 * WAYPOINTS + 4 * NEIGHBOURS
        self._space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)

    def observation_space(self) -> gymnasium.spaces.Space:
        return self._space

    def reset(self, state: WorldState) -> None:
        pass

    def observe(self, state: WorldState) -> dict[int, np.ndarray]:
        rows = state.agent_rows
        a = len(rows)
        if a == 0:
            return {}
        p, yaw = state.pos[rows], state.yaw[rows]  # (A, 2), (A,)
        d = state.pos[None, :, :] - p[:, None, :]  # (A, N, 2)
        dist = (d * d).sum(-1)
        dist[np.arange(a), rows] = np.inf
        k = min(NEIGHBOURS, state.n - 1)
        near = np.argpartition(dist, k - 1, axis=1)[:, :k] if k > 0 else np.zeros((a, 0), int)
        order = np.argsort(np.take_along_axis(dist, near, axis=1), axis=1)
        near = np.take_along_axis(near, order, axis=1)  # (A, k) nearest first
        vel = state.speed[:, None] * np.stack([np.cos(state.yaw), np.sin(state.yaw)], axis=-1)
        take = np.arange(a)[:, None]
        wp = np.where(
            state.waypoints_valid[rows, :WAYPOINTS, None],
            state.waypoints[rows, :WAYPOINTS] - p[:, None, :], 0.0
        )  # fmt: skip
        v = np.concatenate([wp, d[take, near], vel[near] - vel[rows][:, None, :]], axis=1)
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        v = np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)
        neigh = np.zeros((a, NEIGHBOURS, 4))
        neigh[:, :k, :2] = v[:, WAYPOINTS : WAYPOINTS + k]
        neigh[:, :k, 2:] = v[:, WAYPOINTS + k :]
        wp = v[:, :WAYPOINTS]
        obs = np.concatenate(
            [state.speed[rows, None], wp.reshape(a, -1), neigh.reshape(a, -1)], axis=1
        )
        obs = obs.astype(np.float32)
        return {int(vid): obs[i] for i, vid in enumerate(state.ids[rows])}
