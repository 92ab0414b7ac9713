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

Each step ``read`` gives every background vehicle's pose; ``intentions`` then reads the
lane state of the vehicles asked for (the world asks for those near an agent) and turns it
into waypoints, from lane chains cached per (lane, route, route index).
"""

from __future__ import annotations

from bisect import insort
from collections.abc import Iterator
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


class Traffic:
    def __init__(
        self, session: SumoSession, net: Network, rng: np.random.Generator, ids: count,
        vehicles: int, connected_rate: float, waypoints: int, spacing: float, dt: float,
        read: bool = True,
    ) -> None:  # fmt: skip
        self.s, self.net, self.rng, self._ids = session, net, rng, ids
        self.target = vehicles
        self._reads = 0
        self._recent = LANE_CHANGE_TIME / dt  # reads
        self._lane_of: dict[str, str] = {}  # vid -> its lane at the last intention read
        self._changed_at: dict[str, int] = {}  # vid -> the read it last changed lane at
        # libsumo: plain getters, one call per vehicle and variable, cost nothing inside
        # SUMO's step and beat subscriptions (and context subscriptions) several times
        # over; traci: subscriptions, as every getter would be a socket round trip.
        # read=False: SUMO alone, nothing tracked or read (the benchmark floor).
        self._subscribe = read and session.backend == "traci"
        self._track = read and session.backend == "libsumo"
        self._present: list[str] = []  # libsumo: background vehicles in the network, by id
        names = (
            "getPosition", "getAngle", "getSpeed", "getLaneID", "getLanePosition",
            "getRouteIndex", "getSignals", "getLateralLanePosition",
        )  # fmt: skip
        self._getters = tuple(session.compiled(name) for name in names)  # the order of VARS
        self._res: dict | None = None  # traci's subscription results of the last read
        self.connected_rate = connected_rate
        self.offsets = spacing * np.arange(1, waypoints + 1)  # (W,)
        self.all_edges = sorted(net.edges)
        fed = {net.lanes[n].edge for outs in net.links.values() for n in outs}
        self.sources = [e for e in self.all_edges if e not in fed] or self.all_edges
        self._routes: dict[tuple[str, str], str | None] = {}
        self._route_edges: dict[str, tuple[str, ...]] = {}
        self._connected: dict[str, bool] = {}
        self._number: dict[str, int] = {}  # SUMO id -> our id
        self._route_of: dict[str, str] = {}
        # lane chains, one per (lane, route, route index) met: columns of _chain_table
        # (lane index, first point in _chain_buf, point count); _chain_buf (P, 4) holds the
        # points' x, y and left normals (one cache line per point looked up), rebuilt from
        # _chain_pts when a chain was added
        self._chains: dict[tuple[str, str, int], int] = {}
        self._chain_table = np.zeros((3, 0), np.int64)
        self._chain_pts: list[np.ndarray] = []
        self._chain_buf = np.zeros((0, 4))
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
        self._number[vid] = int(vid)
        self._route_of[vid] = rid

    def populate(self) -> None:
        """Spread the configured count over the network."""
        for _ in range(self.target):
            self._add(self.all_edges, "random_free")

    def after_step(self) -> None:
        """Note (traci: subscribe to) the vehicles that entered; replace those that left.

        ``_present`` is kept in SUMO's ``getIDList`` order (by id string), so the rows are
        those of ``getIDList`` without building and filtering that list every step."""
        if self._subscribe or self._track:
            for vid in self.s.simulation.getDepartedIDList():
                if vid in self._connected:
                    if self._subscribe:
                        self.s.vehicle.subscribe(vid, VARS)
                    else:
                        insort(self._present, vid)
        for vid in self.s.simulation.getArrivedIDList():
            if self._connected.pop(vid, None) is not None:
                if self._track:
                    self._present.remove(vid)
                del self._number[vid]
                del self._route_of[vid]
                self._lane_of.pop(vid, None)
                self._changed_at.pop(vid, None)
                self._add(self.sources, "base")

    # ------------------------------------------------------------ reading

    def _values(self, k: int, vids: list[str]) -> Iterator:
        """Variable ``VARS[k]`` of each of ``vids``, lazily: libsumo's getters (one call
        each), or traci's subscription results of the last ``read``."""
        if self._res is None:
            return map(self._getters[k], vids)
        return map(itemgetter(VARS[k]), map(self._res.__getitem__, vids))

    def read(self) -> Background:
        """The background vehicles now (their intentions: ``intentions``)."""
        if self.s.backend == "libsumo":
            vids = self._vids = self._present.copy()
        else:
            self._res = self.s.vehicle.getAllSubscriptionResults()
            vids = self._vids = [v for v in self._res if v in self._connected]
        n = len(vids)
        front = np.fromiter(chain.from_iterable(self._values(0, vids)), np.float64, 2 * n)
        yaw = np.radians(90.0 - np.fromiter(self._values(1, vids), np.float64, n))
        self._speed = speed = np.fromiter(self._values(2, vids), np.float64, n)
        half = SIZE[0] / 2
        pos = front.reshape(n, 2) - np.array([np.cos(yaw) * half, np.sin(yaw) * half]).T
        ids = np.fromiter(map(self._number.__getitem__, vids), np.int64, n)
        connected = np.fromiter(map(self._connected.__getitem__, vids), bool, n)
        return Background(ids, pos, yaw, speed, connected)

    def intentions(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(N, W, 2) waypoints and (N, W) validity of the vehicles of the last ``read``,
        computed for ``rows`` (all when None); the others' waypoints are invalid."""
        n, w = len(self._vids), len(self.offsets)
        wps, valid = np.zeros((n, w, 2)), np.zeros((n, w), bool)
        if rows is None:
            rows = np.arange(n)
        r = len(rows)
        if r == 0:
            return wps, valid
        sub = list(map(self._vids.__getitem__, rows.tolist()))
        lanes = list(self._values(3, sub))
        lane_pos = np.fromiter(self._values(4, sub), np.float64, r)
        route = map(self._route_of.__getitem__, sub)
        keys = list(zip(lanes, route, self._values(5, sub), strict=True))
        cid = list(map(self._chains.get, keys))
        if None in cid:
            cid = [self._chain(k) if c is None else c for c, k in zip(cid, keys, strict=True)]
            self._chain_buf = np.concatenate(self._chain_pts)
        signals = np.fromiter(self._values(6, sub), np.int64, r)
        lat = np.fromiter(self._values(7, sub), np.float64, r)
        self._reads += 1
        wps[rows], valid[rows] = self._intentions(
            self._chain_table[:, cid], self._speed[rows], lane_pos, lat, signals,
            self._finishing(sub, lanes),
        )  # fmt: skip
        return wps, valid

    def _finishing(self, vids: list[str], lanes: list[str]) -> np.ndarray:
        """(R,) bool: did each vehicle move to a neighbouring lane within the last
        LANE_CHANGE_TIME? (A lane is only noted while the vehicle's intention is read.)"""
        if list(map(self._lane_of.get, vids)) != lanes:
            for vid, lane in zip(vids, lanes, strict=True):
                last = self._lane_of.get(vid)
                if last != lane:
                    a, b = self.net.lanes.get(lane), last and self.net.lanes.get(last)
                    beside = bool(a and b and not a.internal and a.edge == b.edge)
                    self._lane_of[vid] = lane
                    self._changed_at[vid] = self._reads if beside else -(1 << 40)
        since = np.fromiter(map(self._changed_at.__getitem__, vids), np.int64, len(vids))
        return self._reads - since <= self._recent

    def _chain(self, key: tuple[str, str, int]) -> int:
        """The column of ``key``'s lane chain in ``_chain_table``, built on first use."""
        col = self._chains.get(key)
        if col is None:
            lane, pts = self._build_chain(*key)
            col = self._chains[key] = self._chain_table.shape[1]
            start = sum(map(len, self._chain_pts))
            self._chain_table = np.append(self._chain_table, [[lane], [start], [len(pts)]], axis=1)
            self._chain_pts.append(pts)
        return col

    def _intentions(
        self, chains: np.ndarray, speed: np.ndarray, lane_pos: np.ndarray,
        lat: np.ndarray, signals: np.ndarray, finishing: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """(R, W, 2) waypoints and (R, W) validity from each vehicle's lane chain
        (``chains``: (3, R) columns of ``_chain_table``)."""
        lane_i, start, length = chains[0], chains[1], chains[2]
        # lateral target: the neighbour's centre while a blinker is on, unless the vehicle
        # is finishing a change (it moved to this lane lately and is still more than
        # CENTRED off its centre, on the side it came from): then its own lane's centre
        left = ((signals & BLINKER_LEFT) > 0) & ~(finishing & (lat < -CENTRED))
        right = ((signals & BLINKER_RIGHT) > 0) & ~(finishing & (lat > CENTRED))
        target = np.where(left, self._left[lane_i], 0.0) - np.where(right, self._right[lane_i], 0.0)
        share = np.minimum(np.maximum(np.abs(target - lat) / 3.5, 0.2), 1.0)
        dist = np.maximum(speed * LANE_CHANGE_TIME * share, 3.0)
        s = lane_pos * self._scale[lane_i]  # (R,) metres along the chain
        along = s[:, None] + self.offsets  # (R, W)
        i = np.minimum(np.rint(along * (1 / CHAIN_STEP)).astype(np.int64), length[:, None] - 1)
        pt = self._chain_buf[start[:, None] + i]  # (R, W, 4) nearest chain point (< 1/2 step)
        x, y, nx, ny = pt[..., 0], pt[..., 1], pt[..., 2], pt[..., 3]
        blend = np.minimum(self.offsets / dist[:, None], 1.0)
        d = lat[:, None] + (target - lat)[:, None] * blend  # (R, W)
        valid = along <= (length[:, None] - 1) * CHAIN_STEP
        return np.array([x + nx * d, y + ny * d]).transpose(1, 2, 0), valid

    def _build_chain(self, lane_id: str, route_id: str, route_index: int) -> tuple[int, np.ndarray]:
        """The lane chain ahead of a lane on a route: (lane index, (P, 4) points every
        CHAIN_STEP: x, y and the unit left normal)."""
        net = self.net
        if lane_id not in net.lanes:  # a lane too short to keep: no intention there
            return 0, np.zeros((1, 4))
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
        return self._lane_index.get(lane_id, 0), np.concatenate([dense, polyline.normals(dense)], 1)
