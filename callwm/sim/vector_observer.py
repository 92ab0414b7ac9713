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
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]

        def ego(v: np.ndarray) -> np.ndarray:  # (A, M, 2) world vectors -> agent frame
            return np.stack(
                [c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1
            )

        wp = ego(state.waypoints[rows, :WAYPOINTS] - p[:, None, :])
        wp = np.where(state.waypoints_valid[rows, :WAYPOINTS, None], wp, 0.0)
        vel = state.speed[:, None] * np.stack([np.cos(state.yaw), np.sin(state.yaw)], axis=-1)
        d = state.pos[None, :, :] - p[:, None, :]  # (A, N, 2)
        dist = np.linalg.norm(d, axis=-1)
        dist[np.arange(a), rows] = np.inf
        k = min(NEIGHBOURS, state.n - 1)
        near = np.argsort(dist, axis=1)[:, :k]  # (A, k)
        take = np.arange(a)[:, None]
        rel = np.concatenate([ego(d[take, near]), ego(vel[near] - vel[rows][:, None, :])], axis=-1)
        neigh = np.zeros((a, NEIGHBOURS, 4))
        neigh[:, :k] = rel
        obs = np.concatenate(
            [state.speed[rows, None], wp.reshape(a, -1), neigh.reshape(a, -1)], axis=1
        )
        obs = obs.astype(np.float32)
        return {int(vid): obs[i] for i, vid in enumerate(state.ids[rows])}
