"""Agents' routes: a source point, random lane-change points, a destination (the paper's
appendix: "randomly generate source and destination endpoints, lane changing points").

A route is a lane walk: from the source it follows lane centre lines (through
junction-internal lanes, choosing a random link at each lane end) for the requested
length; at each random change point it blends over ``change_length`` metres into a
neighbouring lane of the same edge. The result is a dense centre line; the agent's planned
waypoints are points on it every ``waypoint_spacing`` metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from callwm.sim import polyline
from callwm.sim.network import Network

STEP = 0.5  # m between points of a route's dense centre line


@dataclass(frozen=True)
class Route:
    path: np.ndarray  # (Q, 2) dense centre line, ``step`` apart, source to destination
    step: float  # m between path points (STEP or a little less)
    heading: np.ndarray  # (Q,) direction of travel along it
    edges: tuple[str, ...]  # normal edges it crosses, in order (for SUMO's copy of the agent)
    start_lane: str
    lane_changes: int

    @property
    def length(self) -> float:
        return (len(self.path) - 1) * self.step


def _geom_len(net: Network, lane_id: str) -> float:
    return net.lanes[lane_id].shape_length


def _lane_points(net: Network, lane_id: str, s0: float, s1: float) -> np.ndarray:
    s = np.arange(s0, s1, STEP)
    return polyline.interpolate(net.lanes[lane_id].shape, s)


def plan_route(
    net: Network, rng: np.random.Generator, start_lane: str, start_s: float,
    length: float, lane_changes: int, change_length: float,
) -> Route:  # fmt: skip
    """Walk ``length`` m from ``start_s`` m along ``start_lane`` with up to ``lane_changes``
    changes at random points (a change that does not fit where it falls is dropped)."""
    todo = np.sort(rng.uniform(0.0, max(length - change_length, 0.0), lane_changes)).tolist()
    pieces: list[np.ndarray] = []
    edges: list[str] = []
    lane, s, done, made = start_lane, start_s, 0.0, 0
    while done < length - 1e-6:
        info = net.lanes[lane]
        if not info.internal and (not edges or edges[-1] != info.edge):
            edges.append(info.edge)
        total = _geom_len(net, lane)
        end = min(total, s + (length - done))
        if todo and s + max(todo[0] - done, 0.0) < end:
            at = s + max(todo.pop(0) - done, 0.0)
            sides = [n for n in (net.neighbour(lane, 1), net.neighbour(lane, -1)) if n]
            if sides and at + change_length <= total - 1.0:
                target = sides[rng.integers(len(sides))]
                ratio = _geom_len(net, target) / total
                pieces.append(_lane_points(net, lane, s, at))
                u = np.arange(0.0, change_length, STEP) / change_length
                a = polyline.interpolate(info.shape, at + u * change_length)
                b = polyline.interpolate(net.lanes[target].shape, (at + u * change_length) * ratio)
                w = (3 * u**2 - 2 * u**3)[:, None]  # smoothstep blend
                pieces.append((1 - w) * a + w * b)
                done += at - s + change_length
                lane, s, made = target, (at + change_length) * ratio, made + 1
            continue
        pieces.append(_lane_points(net, lane, s, end))
        done += end - s
        if end < total:
            pieces.append(polyline.interpolate(info.shape, np.array([end])))
            break
        nexts = net.next_lanes(lane)
        if not nexts:
            pieces.append(info.shape[-1:])
            break
        lane, s = nexts[rng.integers(len(nexts))], 0.0
    pts = np.concatenate([p for p in pieces if len(p)])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6])
    path = polyline.resample(pts[keep], STEP)
    step = float(polyline.arc_length(path)[-1]) / max(len(path) - 1, 1)
    return Route(path, step, polyline.headings(path), tuple(edges), start_lane, made)
