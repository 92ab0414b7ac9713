"""The learning vehicles: bicycle-model state, routes, progress and waypoint events.

Arrays hold one row per live agent. An agent's planned waypoints are the points of its
route every ``spacing`` metres; waypoint j counts as reached when the agent's centre comes
within ``radius`` of it, and as missed once the agent's progress along the route is past it
by more than ``radius`` without having reached it. The agent arrives when every waypoint
has been reached or missed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from callwm.sim import dynamics
from callwm.sim.routes import Route

WINDOW = np.arange(-4, 40)  # route points searched around the last progress point


@dataclass
class Events:
    reached: np.ndarray  # (A,) waypoints reached this step
    missed: np.ndarray  # (A,) waypoints passed without reaching them
    progress: np.ndarray  # (A,) metres gained along the route this step
    route_distance: np.ndarray  # (A,) distance to the route's centre line
    heading_error: np.ndarray  # (A,) yaw minus the route's direction there
    arrived: np.ndarray  # (A,) bool


class Fleet:
    def __init__(self, spacing: float, radius: float, horizon: int, car: dynamics.Bicycle):
        self.spacing, self.radius, self.horizon, self.car = spacing, radius, horizon, car
        self.ids = np.zeros(0, np.int64)
        self.x = self.y = self.yaw = self.v = self.accel = np.zeros(0)
        self.idx = np.zeros(0, np.int64)  # (A,) route point of the current progress
        self.next_wp = np.zeros(0, np.int64)  # (A,) next waypoint not yet reached or missed
        self.reached = self.missed = self.age = np.zeros(0, np.int64)
        self.routes: list[Route] = []
        self._pack()

    def __len__(self) -> int:
        return len(self.routes)

    @property
    def pos(self) -> np.ndarray:
        return np.array([self.x, self.y]).T  # (A, 2)

    def add(self, vid: int, route: Route, speed: float) -> None:
        p, h = route.path[0], route.heading[0]
        self.ids = np.append(self.ids, vid)
        self.x, self.y = np.append(self.x, p[0]), np.append(self.y, p[1])
        self.yaw, self.v = np.append(self.yaw, h), np.append(self.v, speed)
        self.accel = np.append(self.accel, 0.0)
        for name in ("idx", "reached", "missed", "age"):
            setattr(self, name, np.append(getattr(self, name), 0))
        self.next_wp = np.append(self.next_wp, 1)
        self.routes.append(route)
        self._pack()

    def remove(self, keep: np.ndarray) -> None:
        """Keep only rows where ``keep`` (A,) is True."""
        for name in (
            "ids",
            "x",
            "y",
            "yaw",
            "v",
            "accel",
            "idx",
            "next_wp",
            "reached",
            "missed",
            "age",
        ):
            setattr(self, name, getattr(self, name)[keep])
        self.routes = [r for r, k in zip(self.routes, keep, strict=True) if k]
        self._pack()

    def _pack(self) -> None:
        """Padded route arrays for vectorised lookups: (A, Qmax) x and y, (A, Qmax) heading,
        (A, Jmax, 2) waypoints."""
        q = max((len(r.path) for r in self.routes), default=1)
        self.path_x, self.path_y = np.zeros((len(self), q)), np.zeros((len(self), q))
        self.path_heading = np.zeros((len(self), q))
        self.path_len = np.array([len(r.path) for r in self.routes], np.int64)
        self.step_len = np.array([r.step for r in self.routes])
        self._end = (self.path_len - 1) * self.step_len  # (A,) route length
        self._rows = np.arange(len(self))
        n_wp = [max(int(r.length // self.spacing), 1) for r in self.routes]
        self.n_wp = np.array(n_wp, np.int64)  # waypoints 1..n_wp; the last one is the end
        j = max(n_wp, default=1) + self.horizon + 1
        self.wps = np.zeros((len(self), j, 2))
        for i, r in enumerate(self.routes):
            self.path_x[i, : len(r.path)], self.path_y[i, : len(r.path)] = r.path.T
            self.path_x[i, len(r.path) :], self.path_y[i, len(r.path) :] = r.path[-1]
            self.path_heading[i, : len(r.path)] = r.heading
            self.path_heading[i, len(r.path) :] = r.heading[-1]
            s = np.minimum(np.arange(j) * self.spacing, r.length)
            s[n_wp[i] :] = r.length
            k = np.minimum(np.round(s / r.step).astype(np.int64), len(r.path) - 1)
            self.wps[i] = r.path[k]

    def drive(self, accel: np.ndarray, steer: np.ndarray, dt: float) -> None:
        """Advance every agent one step with its chosen (A,) acceleration and steering."""
        self.x, self.y, self.yaw, self.v = dynamics.step(
            self.x, self.y, self.yaw, self.v, accel, steer, dt, self.car
        )
        self.accel = accel
        self.age = self.age + 1

    def track(self) -> Events:
        """Update progress and waypoint counts after ``drive``."""
        a, rows, pos = len(self), self._rows, self.pos
        cand = np.minimum(np.maximum(self.idx[:, None] + WINDOW, 0), self.path_len[:, None] - 1)
        dx = self.path_x[rows[:, None], cand] - self.x[:, None]  # (A, K)
        dy = self.path_y[rows[:, None], cand] - self.y[:, None]
        d2 = dx * dx + dy * dy
        k = d2.argmin(axis=1)
        best = cand[rows, k]
        progress = (best - self.idx) * self.step_len
        self.idx = best
        route_distance = np.sqrt(d2[rows, k])
        heading_error = dynamics.wrap(self.yaw - self.path_heading[rows, best])
        # metres along the route; past its end, how far beyond the end point the agent is
        # (so that an agent that drove past its destination beside it misses the last
        # waypoint and arrives, instead of driving on until the time limit)
        end = best == self.path_len - 1
        beyond = -(dx[rows, k] * np.cos(self.path_heading[rows, best]))
        beyond -= dy[rows, k] * np.sin(self.path_heading[rows, best])
        s_now = best * self.step_len + np.where(end, np.maximum(beyond, 0.0), 0.0)
        reached = np.zeros(a, np.int64)
        missed = np.zeros(a, np.int64)
        last = self.wps.shape[1] - 1
        while True:  # usually one pass: a 0.1 s step rarely goes by two waypoints
            pending = self.next_wp <= self.n_wp
            d = self.wps[rows, np.minimum(self.next_wp, last)] - pos
            near = pending & (np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) < self.radius)
            s_wp = np.where(self.next_wp >= self.n_wp, self._end, self.next_wp * self.spacing)
            gone = pending & ~near & (s_now > s_wp + self.radius)
            reached += near
            missed += gone
            step = near | gone
            if not step.any():
                break
            self.next_wp = self.next_wp + step
        self.reached = self.reached + reached
        self.missed = self.missed + missed
        arrived = self.next_wp > self.n_wp
        return Events(reached, missed, progress, route_distance, heading_error, arrived)

    def due_waypoints(self, pace: float) -> np.ndarray:
        """(A,) waypoints an agent should have come to by now: those it reached or missed,
        or, if more, those a car covering ``pace`` metres per step since it joined would
        have passed (at most all of them). An episode cut by the time limit is scored
        against these, so that a good driver is not charged for the rest of a route it had
        no time to drive, while a slow or idle one still is."""
        paced = (self.age * pace // self.spacing).astype(np.int64)
        return np.minimum(self.n_wp, np.maximum(self.reached + self.missed, paced))

    def planned_waypoints(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, W, 2) the next W waypoints of each agent and (A, W) their validity."""
        j = self.next_wp[:, None] + np.arange(self.horizon)[None, :]  # (A, W)
        valid = j <= self.n_wp[:, None]
        j = np.minimum(j, self.wps.shape[1] - 1)
        return self.wps[np.arange(len(self))[:, None], j], valid
