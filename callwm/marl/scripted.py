"""A scripted driver that knows the other vehicles only through its BEV.

It follows its own route (its pose and planned path are its own knowledge) and knows
the other vehicles only from the vehicle channels of the BEV its information setting
draws: ``seen`` (its own sensor) and ``shared`` (known through sharing). So driven in
``local``, ``oracle`` and ``full`` it measures what the information of each setting is
worth without any learning (``callwm bench information``).

Every step, for every agent:

1. **Route.** Each action of the table is held for one step and followed by straight
   driving at that speed for ``LOOKAHEAD`` steps; its cost is the summed squared
   distance to the route, plus the shortfall from ``CRUISE`` m/s. Where the route runs
   straight on, steering is gentle (``GENTLE_STEER``): lane changes are not swerves.
2. **What is ahead.** The vehicle pixels within ``PATH_HALF_WIDTH`` of the route ahead
   are in the agent's path; the nearest one's distance along the route is the gap. The
   agent brakes when the gap is shorter than its stopping distance plus ``MARGIN``,
   holds its speed under a ``HEADWAY``, and otherwise takes the cheapest route action.
3. **Gap check.** Where the route ahead changes lane (its lateral offset within
   ``CHANGE_AHEAD`` m passes ``CHANGE_OFFSET``), the target lane must be free beside the
   agent (to ``GAP_AHEAD`` m ahead of its centre) and behind it for ``MIN_BEHIND`` m, and
   the nearest vehicle behind in it must not close in within ``CHANGE_TTC`` s (its
   closing speed from how its gap changed over the last ``CLOSING_STEPS`` BEVs; until
   those are known, nothing within ``GAP_BEHIND`` m). If it is not, the agent keeps to
   the lane it changes from (``LANE_WIDTH`` short of the target, taking back a change
   begun) until the target lane clears, braking for what is ahead in it: it drops back
   behind a car beside it (braking down to ``SLOT_SPEED``) and holds its speed while one
   from behind passes.

A car behind or beside the agent in the target lane is outside a forward field of view:
only a setting that shows it (sharing, or the full observation) lets the gap check see
it, and only a BEV window reaching far enough behind the ego can hold it.
"""

from __future__ import annotations

import numpy as np

from callwm.bev.frame import CHANNEL_INDEX, BevFrame
from callwm.bev.observer import make_observer
from callwm.config import Config
from callwm.marl.metrics import MetricsRecorder
from callwm.sim import dynamics
from callwm.sim.agents import Fleet
from callwm.sim.dynamics import ACTIONS
from callwm.sim.env import agent_name, make_env

LOOKAHEAD = 10  # steps of the route cost
CRUISE = 12.0  # m/s
GENTLE_STEER = 0.2  # rad: the sharpest steering on a straight road (lane changes)
TURN = np.deg2rad(15.0)  # a route turning more than this within ROUTE_AHEAD m allows any
ROUTE_AHEAD = 40.0  # m of route the path and gap checks look along
PATH_HALF_WIDTH = 1.4  # m: a vehicle pixel this close to the route ahead is in the path
EGO_HALF_LENGTH = 2.5  # m from the agent's centre to its front bumper
BRAKE = 2.0  # m/s^2, the table's deceleration
MARGIN = 3.0  # m kept beyond the stopping distance
HEADWAY = 1.5  # s: under this time gap (plus MARGIN) the agent does not speed up
CHANGE_AHEAD = 20.0  # m ahead in which a lane change of the route is prepared
CHANGE_OFFSET = 1.0  # m of lateral route offset that marks a lane change
LANE_HALF_WIDTH = 1.6  # m either side of the target lane's line
LANE_WIDTH = 3.5  # m between lane centres (the built-in roads' and Town04's)
GAP_AHEAD = 6.0  # m ahead of the agent's centre the target lane must be free
GAP_BEHIND = 15.0  # m behind its rear a car in the target lane blocks, speed unknown
MIN_BEHIND = 3.0  # m behind its rear a car in the target lane blocks at any speed
CHANGE_TTC = 3.0  # s: a car behind closing in sooner than this blocks
CLOSING_STEPS = 5  # BEV frames over which a car behind's closing speed is measured
DT = 0.1  # s per step
SLOT_SPEED = 3.0  # m/s: above it an agent blocked by a car beside drops back behind it
VEHICLE_CHANNELS = (CHANNEL_INDEX["seen"], CHANNEL_INDEX["shared"])
# (Q, 2) the agent's own lane ahead in its ego frame: the path while a change is blocked
_LANE_AHEAD = np.stack([np.arange(0.0, ROUTE_AHEAD, 0.5), np.zeros(int(ROUTE_AHEAD / 0.5))], -1)


class ScriptedDriver:
    """The scripted actions of a fleet, from its agents' BEVs in ``frame``."""

    def __init__(self, frame: BevFrame):
        self.frame = frame
        size = frame.size
        rows, cols = np.mgrid[0:size, 0:size]
        # (S, S, 2) every pixel centre in the ego frame (forward, left), metres
        self._pixels = frame.pixel_to_ego(np.stack([cols + 0.5, rows + 0.5], axis=-1))
        self._behind: dict[int, list[float]] = {}  # agent id -> its latest gaps behind

    def vehicles(self, bev: np.ndarray) -> np.ndarray:
        """(P, 2) ego-frame points of the vehicle pixels of one BEV (C, S, S)."""
        occupied = (bev[list(VEHICLE_CHANNELS)] > 0).any(axis=0)
        return self._pixels[occupied]

    def act(self, fleet: Fleet, bevs: list[np.ndarray]) -> np.ndarray:
        """(A,) the action of every agent of ``fleet``; ``bevs``: their BEVs, in its order."""
        cost = _route_costs(fleet)  # (A, K)
        out = np.zeros(len(fleet), np.int64)
        for vid in set(self._behind) - set(fleet.ids.tolist()):  # agents that left
            del self._behind[vid]
        for i, bev in enumerate(bevs):
            route = self._route_ahead(fleet, i)  # (Q, 2) ego frame
            points = self.vehicles(bev)
            v = float(fleet.v[i])
            target = _change_target(route)
            blocked = None if target is None else self._blocker(int(fleet.ids[i]), target, points)
            gap = _gap_ahead(_LANE_AHEAD if blocked else route, points)
            if blocked:  # keep the lane, at a speed the gap ahead in it allows
                accel = -BRAKE if gap <= _stop(v) else 0.0
                if blocked == "beside" and v > SLOT_SPEED:
                    accel = -BRAKE  # drop back behind it
                out[i] = _keep_lane(fleet, i, accel, target, self.frame)
                continue
            if gap <= _stop(v):  # brake
                cost[i, ACTIONS[:, 0] > -BRAKE] = np.inf
            elif gap <= _stop(v) + HEADWAY * v:  # no faster
                cost[i, ACTIONS[:, 0] > 0] = np.inf
            out[i] = int(np.argmin(cost[i]))
        return out

    def _blocker(self, vid: int, target: float, points: np.ndarray) -> str | None:
        """What takes the lane agent ``vid`` changes to (at lateral offset ``target``):
        "beside" (a vehicle from its rear to ``GAP_AHEAD`` m ahead of its centre), "behind"
        (one within ``MIN_BEHIND`` m, or closing in within ``CHANGE_TTC`` s: its speed from
        the gap's change over the last ``CLOSING_STEPS`` frames, within ``GAP_BEHIND`` m
        while unknown), or None when the lane is free."""
        beside, gap = _target_gaps(points, target)
        history = self._behind.setdefault(vid, [])
        history.append(gap)
        del history[:-CLOSING_STEPS]
        if beside:
            return "beside"
        if gap < MIN_BEHIND:
            return "behind"
        if not np.isfinite(gap):
            return None
        if len(history) < CLOSING_STEPS or not np.isfinite(history[0]):
            return "behind" if gap < GAP_BEHIND else None
        closing = (history[0] - gap) / (DT * (CLOSING_STEPS - 1))  # m/s
        return "behind" if closing > 0 and gap / closing < CHANGE_TTC else None

    def _route_ahead(self, fleet: Fleet, i: int) -> np.ndarray:
        """(Q, 2) the route of agent ``i`` from its progress point ``ROUTE_AHEAD`` m on,
        in its ego frame."""
        n = int(ROUTE_AHEAD / fleet.step_len[i])
        j = np.minimum(fleet.idx[i] + np.arange(n), fleet.path_len[i] - 1)
        pts = np.stack([fleet.path_x[i, j], fleet.path_y[i, j]], axis=-1)
        return self.frame.world_to_ego(pts, fleet.pos[i], np.asarray(fleet.yaw[i]))


def _stop(v: float) -> float:
    """m the agent needs to stop from ``v`` m/s at ``BRAKE``, plus ``MARGIN``."""
    return v * v / (2 * BRAKE) + MARGIN


def _route_costs(fleet: Fleet) -> np.ndarray:
    """(A, K) each action's route cost (see the module doc)."""
    return _path_costs(fleet, np.arange(len(fleet)), fleet.path_x, fleet.path_y)


def _path_costs(fleet: Fleet, rows: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """(R, K) each action's cost for agents ``rows`` against paths (R, Q) ``px``, ``py``:
    the action held one step, then straight on at that speed for ``LOOKAHEAD`` steps; the
    summed squared distance to the path plus the shortfall from ``CRUISE``."""
    n, k = len(rows), len(ACTIONS)
    x, y, yaw, v = (np.repeat(a[rows], k) for a in (fleet.x, fleet.y, fleet.yaw, fleet.v))
    accel, steer = np.tile(ACTIONS[:, 0], n), np.tile(ACTIONS[:, 1], n)
    px, py = np.repeat(px, k, axis=0), np.repeat(py, k, axis=0)
    cost = np.zeros(n * k)
    for step in range(LOOKAHEAD):
        x, y, yaw, v = dynamics.step(x, y, yaw, v, accel, steer, DT, fleet.car)
        if step == 0:
            steer = np.zeros_like(steer)
        cost += ((px - x[:, None]) ** 2 + (py - y[:, None]) ** 2).min(axis=1)
    cost += np.maximum(CRUISE - v, 0.0)
    cost = cost.reshape(n, k)
    ahead = np.minimum(fleet.idx[rows] + (ROUTE_AHEAD / fleet.step_len[rows]).astype(int),
                       fleet.path_len[rows] - 1)  # fmt: skip
    heading = fleet.path_heading[rows]
    turn = np.abs(
        dynamics.wrap(heading[np.arange(n), ahead] - heading[np.arange(n), fleet.idx[rows]])
    )
    cost[np.ix_(turn <= TURN, np.abs(ACTIONS[:, 1]) > GENTLE_STEER)] = np.inf
    return cost


def _gap_ahead(route: np.ndarray, points: np.ndarray) -> float:
    """m from the agent's front to the nearest vehicle pixel in its path along ``route``
    (ego frame, from the agent's progress point on); inf when the path is free."""
    if not len(points) or len(route) < 2:
        return np.inf
    d = np.linalg.norm(points[:, None, :] - route[None, :, :], axis=-1)  # (P, Q)
    near = d.argmin(axis=1)
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    ahead = (d[np.arange(len(points)), near] < PATH_HALF_WIDTH) & (points[:, 0] > 0)
    if not ahead.any():
        return np.inf
    return float(along[near[ahead]].min() + route[0, 0] - EGO_HALF_LENGTH)


def _change_target(route: np.ndarray) -> float | None:
    """The lateral offset (m, ego frame) of the lane the route changes to within
    ``CHANGE_AHEAD`` m; None when it keeps its lane there."""
    soon = route[(route[:, 0] > 0) & (route[:, 0] < CHANGE_AHEAD)]
    if not len(soon):
        return None
    target = float(soon[np.abs(soon[:, 1]).argmax(), 1])
    return target if abs(target) >= CHANGE_OFFSET else None


def _target_gaps(points: np.ndarray, target: float) -> tuple[bool, float]:
    """Whether a vehicle pixel lies in the target lane beside the agent (from its rear to
    ``GAP_AHEAD`` m ahead), and the gap (m) from its rear to the nearest pixel behind."""
    lane = points[np.abs(points[:, 1] - target) < LANE_HALF_WIDTH, 0]
    beside = bool(((lane > -EGO_HALF_LENGTH) & (lane < GAP_AHEAD)).any())
    behind = lane[lane <= -EGO_HALF_LENGTH]
    return beside, float(-behind.max() - EGO_HALF_LENGTH) if len(behind) else np.inf


def _keep_lane(fleet: Fleet, i: int, accel: float, target: float, frame: BevFrame) -> int:
    """The action with acceleration ``accel`` that keeps agent ``i`` in the lane it
    changes from: the line ``LANE_WIDTH`` short of the route's target offset, parallel to
    its heading (a change begun is taken back)."""
    side = np.sign(target)
    line = np.stack([_LANE_AHEAD[:, 0], np.full(len(_LANE_AHEAD), target - side * LANE_WIDTH)], -1)
    pts = frame.ego_to_world(line, fleet.pos[i], np.asarray(fleet.yaw[i]))
    cost = _path_costs(fleet, np.array([i]), pts[None, :, 0], pts[None, :, 1])[0]
    cost[ACTIONS[:, 0] != accel] = np.inf
    return int(np.argmin(cost))


def drive(cfg: Config, steps: int, seed: int, bar=None) -> MetricsRecorder:
    """``steps`` env steps of the scripted driver on traffic ``seed`` in ``cfg.setting``
    (its BEV observer; a sharing setting listens at ``comm.range_max``), as the testing
    metrics of ``callwm evaluate`` count them: every agent episode, one cut by the time
    limit or by the end of the drive scored on the waypoints due by then."""
    observer = make_observer(cfg)
    observer.listening.set(np.zeros(0, np.int64), np.zeros(0), cfg.comm.range_max)
    driver = ScriptedDriver(observer.frame)
    env = make_env(cfg, observer=observer)
    recorder = MetricsRecorder()
    open_: dict[str, list] = {}  # name -> [return, reached, due, agent-steps]

    def end(name: str, planned: int, hit: bool) -> None:
        ret, reached, _, n = open_.pop(name)
        planned = max(planned, 1)
        recorder.add_episode(ret, min(reached, planned), planned, n, hit)

    try:
        obs, _ = env.reset(seed=seed)
        task = bar.add_task(cfg.setting, total=steps, status="") if bar is not None else None
        for _ in range(steps):
            if not env.agents:
                obs, _ = env.reset()
            fleet = env.world.fleet
            names = [agent_name(int(v)) for v in fleet.ids]
            acts = driver.act(fleet, [obs[n] for n in names])
            actions = dict(zip(names, acts.tolist(), strict=True))
            obs, rewards, term, trunc, infos = env.step(actions)
            acted = [n for n in names if n in rewards]
            for n in acted:
                info, rec = infos[n], open_.setdefault(n, [0.0, 0, 0, 0])
                rec[0] += rewards[n]
                rec[1] += info["waypoints_reached"]
                rec[2] = info["waypoints_due"]
                rec[3] += 1
                if term[n] or trunc[n]:
                    end(n, info["waypoints_total"] if term[n] else rec[2], info["collision"])
            recorder.add_step(
                np.array([infos[n]["ttc"] for n in acted]),
                np.array([infos[n]["closing"] for n in acted]),
                np.array([infos[n]["collision"] for n in acted]),
                0.0,
                np.array([actions[n] for n in acted]),
            )
            if task is not None:
                bar.advance(task)
        for n in list(open_):  # cut by the end of the drive
            end(n, open_[n][2], False)
    finally:
        env.close()
    return recorder
