"""Background traffic: SUMO-driven vehicles kept at a set count, and their intentions.

Vehicles are spread over the network at the start (random free positions on random
routes) and every one that leaves is replaced by a new one (new id) entering at a source
edge (an edge nothing leads into; any edge on networks without one). SUMO's car-following
and lane-change models drive them; teleports are off.

A background vehicle's intention is its next W waypoints along its lane and route: points
``spacing`` apart ahead of its front bumper on the lane chain it will follow (current
lane, junction lane, next lanes of its route). A lane change it has decided on (SUMO sets
the blinker) bends the waypoints into the target lane; one under way continues from the
current lateral offset.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain, count
from operator import itemgetter

import numpy as np
from traci import constants as tc

from callwm.sim import polyline
from callwm.sim.network import Network
from callwm.sim.session import SumoSession

VARS = (
    tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_LANE_ID, tc.VAR_LANEPOSITION,
    tc.VAR_ROUTE_INDEX, tc.VAR_SIGNALS, tc.VAR_LANEPOSITION_LAT,
)  # fmt: skip
SIZE = (5.0, 1.8)  # m, SUMO's default passenger car (length, width)
CHAIN_STEP = 0.25  # m between points of a cached lane chain
LANE_CHANGE_TIME = 3.0  # s, as --lanechange.duration in session.py
BLINKER_RIGHT, BLINKER_LEFT = 1, 2  # bits of SUMO's vehicle signal state
CENTRED = 0.3  # m: a vehicle this close to its lane's centre has finished a lane change


@dataclass(frozen=True)
class Background:
    """Arrays for the background vehicles present, one row each."""

    ids: np.ndarray  # (N,) int64
    pos: np.ndarray  # (N, 2) box centre
    yaw: np.ndarray  # (N,)
    speed: np.ndarray  # (N,)
    connected: np.ndarray  # (N,) bool
    waypoints: np.ndarray  # (N, W, 2)
    waypoints_valid: np.ndarray  # (N, W)


class Traffic:
    def __init__(
        self, session: SumoSession, net: Network, rng: np.random.Generator, ids: count,
        vehicles: int, connected_rate: float, waypoints: int, spacing: float, dt: float,
        subscribe: bool = True,
    ) -> None:  # fmt: skip
        self.s, self.net, self.rng, self._ids = session, net, rng, ids
        self.target = vehicles
        self._reads = 0
        self._recent = LANE_CHANGE_TIME / dt  # reads
        self._lanes: dict[str, tuple[str, int]] = {}  # vid -> (lane, read of its last change)
        # libsumo: plain getters, one call per vehicle and variable, cost nothing inside
        # SUMO's step and beat subscriptions several times over; traci: subscriptions, as
        # every getter would be a socket round trip. False: SUMO alone (benchmark floor).
        self.subscribe = subscribe and session.backend == "traci"
        names = (
            "getPosition", "getAngle", "getSpeed", "getLaneID", "getLanePosition",
            "getRouteIndex", "getSignals", "getLateralLanePosition",
        )  # fmt: skip
        self._getters = tuple(_getter(session, name) for name in names)  # the order of VARS
        self.connected_rate = connected_rate
        self.offsets = spacing * np.arange(1, waypoints + 1)  # (W,)
        self.all_edges = sorted(net.edges)
        fed = {net.lanes[n].edge for outs in net.links.values() for n in outs}
        self.sources = [e for e in self.all_edges if e not in fed] or self.all_edges
        self._routes: dict[tuple[str, str], str | None] = {}
        self._route_edges: dict[str, tuple[str, ...]] = {}
        self._connected: dict[str, bool] = {}
        self._route_of: dict[str, str] = {}
        self._chains: dict[tuple, tuple[int, int, int]] = {}
        self._pts: list[np.ndarray] = []
        self._nrm: list[np.ndarray] = []
        self._buf_pts = np.zeros((0, 2))
        self._buf_nrm = np.zeros((0, 2))
        self._buf_len = 0
        lane_ids = list(net.lanes)
        self._lane_index = {lid: i for i, lid in enumerate(lane_ids)}
        self._scale = np.array([net.lanes[i].scale for i in lane_ids])
        # (L,) lateral offset to the left / right neighbour's centre, 0 if there is none
        self._left = np.zeros(len(lane_ids))
        self._right = np.zeros(len(lane_ids))
        for i, lid in enumerate(lane_ids):
            for side, arr in ((1, self._left), (-1, self._right)):
                n = net.neighbour(lid, side)
                if n:
                    arr[i] = (net.lanes[lid].width + net.lanes[n].width) / 2

    # ------------------------------------------------------------ spawning

    def _route(self, origin: str) -> str | None:
        """A SUMO route id from ``origin`` to a random reachable edge (cached per pair)."""
        for _ in range(20):
            dest = self.all_edges[self.rng.integers(len(self.all_edges))]
            key = (origin, dest)
            if key not in self._routes:
                edges = tuple(self.s.simulation.findRoute(origin, dest).edges)
                rid = None
                if edges:
                    rid = f"bg{len(self._routes)}"
                    self.s.route.add(rid, list(edges))
                    self._route_edges[rid] = edges
                self._routes[key] = rid
            if self._routes[key] is not None:
                return self._routes[key]
        return None

    def _add(self, origins: list[str], depart_pos: str) -> None:
        origin = origins[self.rng.integers(len(origins))]
        rid = self._route(origin)
        if rid is None:
            return
        vid = str(next(self._ids))
        self.s.vehicle.add(vid, rid, departLane="random", departPos=depart_pos, departSpeed="max")
        self._connected[vid] = bool(self.rng.random() < self.connected_rate)
        self._route_of[vid] = rid

    def populate(self) -> None:
        """Spread the configured count over the network."""
        for _ in range(self.target):
            self._add(self.all_edges, "random_free")

    def after_step(self) -> None:
        """Subscribe to vehicles that entered; replace those that left."""
        if self.subscribe:
            for vid in self.s.simulation.getDepartedIDList():
                if vid in self._connected:
                    self.s.vehicle.subscribe(vid, VARS)
        for vid in self.s.simulation.getArrivedIDList():
            if self._connected.pop(vid, None) is not None:
                del self._route_of[vid]
                self._lanes.pop(vid, None)
                self._add(self.sources, "base")

    # ------------------------------------------------------------ reading

    def _present(self) -> list[str]:
        if self.s.backend == "libsumo":
            return [v for v in self.s.vehicle.getIDList() if v in self._connected]
        self._res = self.s.vehicle.getAllSubscriptionResults()
        return [v for v in self._res if v in self._connected]

    def _columns(self, vids: list[str], first: int, last: int) -> list:
        """Values of VARS[first:last] for ``vids``: one sequence per variable."""
        if self.s.backend == "libsumo":
            return [list(map(g, vids)) for g in self._getters[first:last]]
        get = itemgetter(*VARS[first:last])
        return list(zip(*(get(self._res[v]) for v in vids), strict=True)) or [()] * (last - first)

    def read(self, near: np.ndarray | None = None, radius: float = np.inf) -> Background:
        """The background vehicles now. Intentions are computed for the vehicles within
        ``radius`` of one of the (K, 2) ``near`` points (all when ``near`` is None); the
        others' waypoints are marked invalid."""
        vids = self._present()
        n, w = len(vids), len(self.offsets)
        front, angle, speed = self._columns(vids, 0, 3)
        ids = np.array(vids, dtype=np.int64).reshape(n)
        yaw = np.radians(90.0 - np.array(angle, dtype=np.float64).reshape(n))
        speed = np.array(speed, dtype=np.float64).reshape(n)
        heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        front = np.fromiter(chain.from_iterable(front), np.float64, 2 * n).reshape(n, 2)
        pos = front - heading * SIZE[0] / 2
        connected = np.array([self._connected[v] for v in vids], dtype=bool).reshape(n)
        if near is None:
            rows = np.arange(n)
        elif len(near) == 0 or n == 0:
            rows = np.zeros(0, np.int64)
        else:
            d2 = ((pos[:, None, :] - near[None, :, :]) ** 2).sum(-1).min(axis=1)  # (N,)
            rows = np.flatnonzero(d2 <= radius**2)
        wps, valid = np.zeros((n, w, 2)), np.zeros((n, w), bool)
        if len(rows):
            sub = [vids[i] for i in rows.tolist()]
            lane, lane_pos, r_index, signals, lat = self._columns(sub, 3, 8)
            keys = zip(lane, (self._route_of[v] for v in sub), r_index, strict=True)
            chains = np.array([self._chains.get(k) or self._new_chain(k) for k in keys])  # (R, 3)
            self._reads += 1
            finishing = np.array(
                [self._changed_lately(v, ln) for v, ln in zip(sub, lane, strict=True)]
            )
            wps[rows], valid[rows] = self._intentions(
                chains, speed[rows], np.array(lane_pos), np.array(lat),
                np.array(signals, np.int64), finishing,
            )  # fmt: skip
        return Background(ids, pos, yaw, speed, connected, wps, valid)

    def _changed_lately(self, vid: str, lane: str) -> bool:
        """Did the vehicle move to a neighbouring lane within the last LANE_CHANGE_TIME?"""
        last = self._lanes.get(vid)
        if last is None or last[0] != lane:
            a, b = self.net.lanes.get(lane), last and self.net.lanes.get(last[0])
            beside = bool(a and b and not a.internal and a.edge == b.edge)
            self._lanes[vid] = (lane, self._reads if beside else -(1 << 40))
        return self._reads - self._lanes[vid][1] <= self._recent

    def _new_chain(self, key: tuple[str, str, int]) -> tuple[int, int, int]:
        self._chains[key] = self._build_chain(*key)
        return self._chains[key]

    def _intentions(
        self, chains: np.ndarray, speed: np.ndarray, lane_pos: np.ndarray,
        lat: np.ndarray, signals: np.ndarray, finishing: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """(N, W, 2) waypoints and (N, W) validity from each vehicle's cached lane chain."""
        lane_i, start, length = chains.T
        if self._buf_len != len(self._pts):
            self._buf_pts, self._buf_nrm = np.concatenate(self._pts), np.concatenate(self._nrm)
            self._buf_len = len(self._pts)
        # lateral target: the neighbour's centre while a blinker is on, unless the vehicle
        # is finishing a change (it moved to this lane lately and is still more than
        # CENTRED off its centre, on the side it came from): then its own lane's centre
        left = ((signals & BLINKER_LEFT) > 0) & ~(finishing & (lat < -CENTRED))
        right = ((signals & BLINKER_RIGHT) > 0) & ~(finishing & (lat > CENTRED))
        target = np.where(left, self._left[lane_i], 0.0) - np.where(right, self._right[lane_i], 0.0)
        dist = np.maximum(
            speed * LANE_CHANGE_TIME * np.clip(np.abs(target - lat) / 3.5, 0.2, 1.0), 3.0
        )
        s = lane_pos * self._scale[lane_i]  # (N,) metres along the chain
        along = s[:, None] + self.offsets[None, :]  # (N, W)
        i = np.minimum(np.rint(along * (1 / CHAIN_STEP)).astype(np.int64), length[:, None] - 1)
        g = start[:, None] + i  # nearest chain point, within CHAIN_STEP / 2
        blend = np.minimum(self.offsets[None, :] / dist[:, None], 1.0)
        d = lat[:, None] + (target - lat)[:, None] * blend  # (N, W)
        valid = along <= (length[:, None] - 1) * CHAIN_STEP
        return self._buf_pts[g] + self._buf_nrm[g] * d[..., None], valid

    def _build_chain(self, lane_id: str, route_id: str, route_index: int) -> tuple[int, int, int]:
        """Cache the lane chain ahead of a lane on a route: (lane index, start, length)."""
        net = self.net
        start = sum(len(p) for p in self._pts)
        if lane_id not in net.lanes:  # a lane too short to keep: no intention there
            self._pts.append(np.zeros((1, 2)))
            self._nrm.append(np.zeros((1, 2)))
            return 0, start, 1
        upcoming = list(self._route_edges.get(route_id, ())[route_index + 1 :])
        lane = net.lanes[lane_id]
        need = lane.shape_length + self.offsets[-1] + 2 * CHAIN_STEP
        shapes, total, cur = [lane.shape], lane.shape_length, lane_id
        while total < need:
            nexts = net.next_lanes(cur, upcoming[0]) if upcoming else []
            nexts = nexts or net.next_lanes(cur)
            if not nexts:
                break
            cur = nexts[0]
            nxt = net.lanes[cur]
            if not nxt.internal and upcoming and nxt.edge == upcoming[0]:
                upcoming.pop(0)
            shapes.append(nxt.shape)
            total += nxt.shape_length
        pts = np.concatenate(shapes)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6])
        pts = pts[keep]
        cum = polyline.arc_length(pts)
        dense = polyline.interpolate(pts, np.arange(0.0, cum[-1] + CHAIN_STEP, CHAIN_STEP))
        if len(dense) < 2:
            dense = np.concatenate([dense, dense])
        self._pts.append(dense)
        self._nrm.append(polyline.normals(dense))
        return self._lane_index.get(lane_id, 0), start, len(dense)


def _getter(session: SumoSession, name: str):
    """libsumo's compiled getter without its Python wrapper (half the cost per call),
    or the wrapper where the compiled module does not have it."""
    compiled = getattr(session.api, "_libsumo", None)
    return getattr(compiled, f"vehicle_{name}", None) or getattr(session.vehicle, name)
