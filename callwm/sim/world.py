"""The multi-agent traffic world: SUMO background traffic plus bicycle-model agents.

Each 0.1 s step: agents apply their actions (bicycle model), are placed into SUMO with
``moveToXY`` (so background traffic sees and reacts to them), SUMO steps, then the world
reads the background poses, checks collisions (agents against every vehicle, exact box
overlap), time-to-collision, the intentions of the background vehicles near agents,
off-road, waypoint events and episode ends, computes rewards, lets finished agents leave
and new agents join (new ids) at free points of the task section.

Collisions, TTC and the intention range share one ``pairs.AgentView`` (every vehicle in
every agent's frame); only the pairs a cheap bound lets through get the exact box test,
only the pairs in an agent's corridor the TTC arithmetic. With ~10 agents and ~150
vehicles a numpy call costs about the same whatever its size, so the step is written to
make few of them (and no arrays with a last axis of 2 in the hot paths: numpy is slow there).

Ids: agents are numbered 0, 1, 2, ... in the order they join a run; background vehicles
from ``BACKGROUND_ID0`` up. SUMO ids are the same numbers as strings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import count

import numpy as np

from callwm.config import SimConfig
from callwm.errors import UserError
from callwm.sim import dynamics, maps, polyline
from callwm.sim.agents import Fleet
from callwm.sim.collision import agents_hit, boxes_overlap
from callwm.sim.network import read_network
from callwm.sim.offroad import DrivableMask
from callwm.sim.pairs import agent_view
from callwm.sim.reward import TERMS, reward_terms
from callwm.sim.routes import Route, plan_route
from callwm.sim.session import SumoSession
from callwm.sim.traffic import SIZE, Background, Traffic
from callwm.sim.ttc import ttc_in_view
from callwm.sim.world_state import WorldState

BACKGROUND_ID0 = 1 << 31
SLOT = 8.0  # m of lane per agent start slot (a 5 m car and a 3 m gap)
FREE_AHEAD, FREE_BEHIND = 3.0, 10.0  # m of free lane a joining agent needs
JOIN_RETRY = 5  # steps to wait after finding no free start point
COHORT_ROUNDS = 100  # rounds of start-point draws for a fixed cohort (sim.respawn false)
START_WAIT = 600  # steps of traffic an episode's start waits at most for a free start point


@dataclass
class StepResult:
    """Per agent that acted this step (rows in the order of ``ids``)."""

    ids: np.ndarray  # (A,)
    reward: np.ndarray  # (A,)
    terminated: np.ndarray  # (A,) bool: collision, off road or arrived
    ends: list[str | None]  # "collision", "offroad", "destination" or None
    info: list[dict] = field(default_factory=list)


class World:
    def __init__(self, cfg: SimConfig):
        self.cfg = cfg
        self.map = maps.resolve(cfg.map)
        self.net = read_network(self.map.net_path, self.map.name)
        self.road = self.net.geometry()
        self.drivable = DrivableMask(self.road)
        self.car = dynamics.Bicycle(max_speed=cfg.agent_max_speed)
        self._starts = self._start_region()
        self._cand = _candidates(self.net, self._starts)
        self.session: SumoSession | None = None

    # ------------------------------------------------------------ set-up

    def _start_region(self) -> list[tuple[str, float, float]]:
        """(lane, s_min, s_max) where agents may start, after checking capacity."""
        cfg, sec = self.cfg, self.map.section
        if sec is not None:
            lanes = self.net.edges[sec.edge]
            length = min(self.net.lanes[ln].shape_length for ln in lanes)
            if sec.start + cfg.section_length > length - 10.0:
                raise UserError(
                    f"sim.section_length={cfg.section_length:g} m does not fit map '{self.map.name}' "
                    f"(at most {length - 10.0 - sec.start:g} m)"
                )
            region = [(ln, sec.start, sec.start + cfg.section_length / 2) for ln in lanes]
            slots = len(lanes) * int(cfg.section_length / 2 // SLOT)
            where = f"the {cfg.section_length:g} m task section of '{self.map.name}'"
        else:
            region = [
                (ln, 0.0, max(self.net.lanes[ln].shape_length - 5.0, 0.0))
                for lanes in self.net.edges.values()
                for ln in lanes
            ]
            slots = int(sum(b - a for _, a, b in region) // SLOT)
            where = f"map '{self.map.name}'"
        region = [(ln, a, b) for ln, a, b in region if b - a >= 1.0] or region
        if cfg.agents > slots:
            raise UserError(
                f"sim.agents={cfg.agents} is more than {where} holds ({slots} start slots of {SLOT:g} m); "
                "lower sim.agents or lengthen sim.section_length"
            )
        return region

    def reset(self, seed: int) -> WorldState:
        self.close()
        cfg = self.cfg
        self.rng = np.random.default_rng(seed)
        self.session = SumoSession(self.map.net_path, seed, cfg.dt, cfg.backend)
        self.session.api.vehicletype.copy("DEFAULT_VEHTYPE", "agent")
        self._move = self.session.compiled("moveToXY")
        self._agent_ids = count()
        self.traffic = Traffic(
            self.session, self.net, self.rng, count(BACKGROUND_ID0), cfg.vehicles,
            cfg.connected_rate, cfg.waypoints, cfg.waypoint_spacing, cfg.dt,
        )  # fmt: skip
        self.fleet = Fleet(cfg.waypoint_spacing, cfg.waypoint_radius, cfg.waypoints, self.car)
        self.steps = 0
        self._next_join = 0
        self.teleports = 0
        self.collisions = 0
        self.traffic.populate()
        for _ in range(cfg.warmup_steps):
            self._sumo_step()
        self.bg = self.traffic.read()
        self._place_agents()
        self.bg_intentions = self.traffic.intentions()  # all: agents have not joined yet
        self._snapshot()
        return self.state

    def _place_agents(self) -> None:
        """The episode starts with its agents where there is room: at least one (all of a
        fixed cohort, sim.respawn false, which looks harder). While not one start point is
        free the traffic runs on, up to START_WAIT steps (``start_wait``: how many it
        took); a road still full then is a ``UserError`` naming it and its density."""
        cfg = self.cfg
        for self.start_wait in range(START_WAIT + 1):
            for _ in range(10 if cfg.respawn else COHORT_ROUNDS):
                self._next_join = 0
                self._join()
                if len(self.fleet) == cfg.agents:
                    return
            if self.fleet or self.start_wait == START_WAIT:
                break
            self._sumo_step()
            self.bg = self.traffic.read()
        if self.fleet and cfg.respawn:
            return
        self.close()
        found = f"only {len(self.fleet)} of sim.agents={cfg.agents}"
        if not self.fleet:
            found = f"no agent in {START_WAIT * cfg.dt:g} s of traffic (sim.agents={cfg.agents})"
        raise UserError(
            f"{found} found a free start point on map '{self.map.name}' at "
            f"sim.vehicles={cfg.vehicles}; lower sim.agents or sim.vehicles"
        )

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None

    @property
    def agent_ids(self) -> np.ndarray:
        """(A,) ids of the live agents, the order ``step`` takes actions in. (``state``
        also holds the agents that left in the last step.)"""
        return self.fleet.ids.copy()

    # ------------------------------------------------------------ stepping

    def _sumo_step(self) -> None:
        self.session.step()
        self.traffic.after_step()
        self.teleports += self.session.simulation.getStartingTeleportNumber()

    def _sync(self) -> None:
        """Place every agent in SUMO at our pose (SUMO positions are front bumpers)."""
        f = self.fleet
        half = SIZE[0] / 2
        fx = (f.x + np.cos(f.yaw) * half).tolist()
        fy = (f.y + np.sin(f.yaw) * half).tolist()
        angle = (90.0 - np.degrees(f.yaw)).tolist()
        move = self._move
        for vid, x, y, a in zip(map(str, f.ids.tolist()), fx, fy, angle, strict=True):
            move(vid, "", -1, x, y, a, 2)

    def step(self, actions: np.ndarray, join: bool = True) -> StepResult:
        """``actions`` (A,) action-table indices for the live agents (``agent_ids`` order).

        The new ``state`` holds the agents that acted, those whose episode just ended
        included (at their final pose; they are gone from SUMO and from the next state),
        and the agents that joined (``join``)."""
        cfg, f = self.cfg, self.fleet
        actions = np.asarray(actions, np.int64).reshape(len(f))
        prev_accel = f.accel
        a = dynamics.ACTIONS[actions]  # (A, 2)
        f.drive(a[:, 0], a[:, 1], cfg.dt)
        self._sync()
        self._sumo_step()
        self.steps += 1
        bg = self.bg = self.traffic.read()
        ev = f.track()
        collided, ttc, closing, leader_gap, near = self._contacts(bg)
        self.bg_intentions = self.traffic.intentions(np.flatnonzero(near))
        offroad = ~self.drivable.contains(f.pos)
        terms = reward_terms(
            cfg.reward, cfg.dt, ttc=ttc, accel=a[:, 0], prev_accel=prev_accel, speed=f.v,
            leader_gap=leader_gap, heading_error=ev.heading_error, progress=ev.progress,
            route_distance=ev.route_distance, collided=collided, offroad=offroad,
        )  # fmt: skip
        reward = sum(terms.values())
        done = collided | offroad | ev.arrived
        ends = [
            "collision" if c else "offroad" if o else "destination" if d else None
            for c, o, d in zip(
                collided.tolist(), offroad.tolist(), ev.arrived.tolist(), strict=True
            )
        ]
        self.collisions += int(collided.sum())
        due = f.due_waypoints(cfg.dt * cfg.reward.target_speed)
        info = _infos(f, terms, ttc, closing, collided, offroad, ev.reached, ev.missed, due, ends)
        result = StepResult(f.ids.copy(), reward, done, ends, info)
        gone = None
        if done.any():
            wp, valid = f.planned_waypoints()
            gone = (f.ids[done], f.pos[done], f.yaw[done], f.v[done], wp[done], valid[done])
            self._leave(done)
        if join:
            self._join()
        self._snapshot(gone)
        return result

    def start_infos(self, ids: list[int]) -> list[dict]:
        """The step infos' fields for live agents ``ids`` where they start (at reset or
        on joining): no reward or waypoint yet, their TTC and contacts as they stand."""
        f = self.fleet
        rows = np.flatnonzero(np.isin(f.ids, ids))
        if not len(rows):
            return []
        collided, ttc, closing, _, _ = self._contacts(self.bg)
        offroad = ~self.drivable.contains(f.pos)
        zero, none = np.zeros(len(f), np.int64), [None] * len(f)
        terms = dict.fromkeys(TERMS, zero.astype(np.float64))
        infos = _infos(f, terms, ttc, closing, collided, offroad, zero, zero, zero, none)
        return [infos[r] for r in rows.tolist()]

    def _contacts(self, bg: Background) -> tuple[np.ndarray, ...]:
        """From one view of every vehicle from every agent: (A,) collided, (A,) TTC, closing
        and leader gap, and (N,) bool: the background vehicles within
        ``sim.intention_range`` of an agent."""
        f, n = self.fleet, len(self.fleet)
        pos_a, yaw_a = f.pos, f.yaw
        yaw = np.concatenate([yaw_a, bg.yaw])  # (A + N,)
        size = _sizes(len(yaw))
        own = np.arange(n)
        view = agent_view(pos_a, yaw_a, np.concatenate([pos_a, bg.pos]))
        collided = agents_hit(view, size[:n], yaw, size, own)
        ttc, closing, leader_gap = ttc_in_view(
            view, yaw_a, f.v, size[:n], yaw, np.concatenate([f.v, bg.speed]), size, own,
            self.cfg.reward.ttc_max, self.cfg.reward.ttc,
        )  # fmt: skip
        near = np.zeros(len(bg.ids), bool)
        if n:
            near = view.dist2[:, n:].min(axis=0) <= self.cfg.intention_range**2
        return collided, ttc, closing, leader_gap, near

    # ------------------------------------------------------------ agents in and out

    def _leave(self, done: np.ndarray) -> None:
        for vid in self.fleet.ids[done].tolist():
            self.session.vehicle.remove(str(vid))
        self.fleet.remove(~done)

    def _join(self, tries: int = 16) -> None:
        """Fill the fleet up to ``sim.agents`` at free start points; when none of ``tries``
        random candidates is free (or gives a route of at least half the asked length: a
        lane walk can end early at a dead end), joining pauses for JOIN_RETRY steps."""
        cfg, c = self.cfg, self._cand
        while len(self.fleet) < cfg.agents and self.steps >= self._next_join:
            k = self.rng.integers(len(c.lane), size=tries)
            route = None
            for j in k[self._free(c.pos[k], c.yaw[k])][:4].tolist():
                s = float(c.s[j])
                length = cfg.section_length
                if self.map.section is not None:
                    length = self.map.section.start + cfg.section_length - s
                changes = 0  # a fixed path keeps its start lane
                if cfg.ego_path == "random":
                    changes = int(self.rng.integers(cfg.lane_changes + 1))
                lane = self._starts[c.lane[j]][0]
                cand = plan_route(
                    self.net, self.rng, lane, s, length, changes, cfg.lane_change_length
                )
                if cand.length >= length / 2:
                    route = cand
                    break
            if route is None:
                self._next_join = self.steps + JOIN_RETRY
                return
            self._insert(route)

    def _free(self, pos: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(K,) bool: a car placed at (K, 2) ``pos`` has FREE_AHEAD / FREE_BEHIND metres of
        free lane before / after it (traffic from behind has room to brake)."""
        all_pos = np.concatenate([self.fleet.pos, self.bg.pos])
        if len(all_pos) == 0:
            return np.ones(len(pos), bool)
        all_yaw = np.concatenate([self.fleet.yaw, self.bg.yaw])
        size = np.broadcast_to(np.array(SIZE), (len(all_pos), 2))
        big = np.broadcast_to(
            np.array([SIZE[0] + FREE_AHEAD + FREE_BEHIND, SIZE[1] + 1.0]), (len(pos), 2)
        )
        shift = (FREE_AHEAD - FREE_BEHIND) / 2
        centre = pos + shift * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        return ~boxes_overlap(centre, yaw, big, all_pos, all_yaw, size).any(axis=1)

    def _insert(self, route: Route) -> None:
        vid = next(self._agent_ids)
        sid = str(vid)
        v = self.session.vehicle
        self.session.route.add(f"agent{vid}", list(route.edges))
        v.add(sid, f"agent{vid}", typeID="agent", departSpeed=f"{self.cfg.agent_speed}")
        v.setSpeedMode(sid, 0)
        v.setLaneChangeMode(sid, 0)
        self.fleet.add(vid, route, self.cfg.agent_speed)
        f = self.fleet
        x, y, yaw = f.x[-1], f.y[-1], f.yaw[-1]
        v.moveToXY(
            sid,
            "",
            -1,
            x + np.cos(yaw) * SIZE[0] / 2,
            y + np.sin(yaw) * SIZE[0] / 2,
            90.0 - np.degrees(yaw),
            2,
        )

    # ------------------------------------------------------------ snapshot

    def _snapshot(self, gone: tuple[np.ndarray, ...] | None = None) -> None:
        """``self.state``: agents (live, then ``gone``: those that just left), then background."""
        f, bg = self.fleet, self.bg
        agents = (f.ids, f.pos, f.yaw, f.v, *f.planned_waypoints())
        if gone is not None:
            agents = tuple(np.concatenate([p, g]) for p, g in zip(agents, gone, strict=True))
        ids, pos, yaw, v, wp_a, valid_a = agents
        bg_wp, bg_valid = self.bg_intentions
        a = len(ids)
        n = a + len(bg.ids)
        self.state = WorldState(
            step=self.steps,
            time=self.steps * self.cfg.dt,
            ids=np.concatenate([ids, bg.ids]),
            pos=np.concatenate([pos, bg.pos]),
            yaw=np.concatenate([yaw, bg.yaw]),
            speed=np.concatenate([v, bg.speed]),
            size=_sizes(n),
            is_agent=np.arange(n) < a,
            is_connected=np.concatenate([np.ones(a, bool), bg.connected]),
            waypoints=np.concatenate([wp_a, bg_wp]),
            waypoints_valid=np.concatenate([valid_a, bg_valid]),
            road=self.road,
        )


def _sizes(n: int) -> np.ndarray:
    """(n, 2): every vehicle's box."""
    out = np.empty((n, 2))
    out[:] = SIZE
    return out


def _infos(
    f: Fleet, terms: dict[str, np.ndarray], ttc, closing, collided, offroad, reached, missed,
    due, ends,
) -> list:  # fmt: skip
    """Per agent: its id, weighted reward terms, TTC (and whether some vehicle closes in),
    speed, flags and waypoint counts."""
    names = tuple(terms)
    return [
        {
            "vehicle_id": vid,
            "reward_terms": dict(zip(names, row, strict=True)),
            "ttc": t,
            "closing": cl,
            "speed": v,
            "collision": c,
            "offroad": o,
            "waypoints_reached": r,
            "waypoints_missed": m,
            "waypoints_total": total,
            "waypoints_due": d,
            "success_rate": rate,
            "end": end,
        }
        for vid, row, t, cl, v, c, o, r, m, total, d, rate, end in zip(
            f.ids.tolist(),
            zip(*(x.tolist() for x in terms.values()), strict=True),
            ttc.tolist(),
            closing.tolist(),
            f.v.tolist(),
            collided.tolist(),
            offroad.tolist(),
            reached.tolist(),
            missed.tolist(),
            f.n_wp.tolist(),
            due.tolist(),
            (f.reached / f.n_wp).tolist(),
            ends,
            strict=True,
        )  # fmt: skip
    ]


@dataclass(frozen=True)
class _Candidates:
    """Start points every metre of the start region."""

    lane: np.ndarray  # (K,) index into the start region
    s: np.ndarray  # (K,) metres along the lane
    pos: np.ndarray  # (K, 2)
    yaw: np.ndarray  # (K,)


def _candidates(net, starts: list[tuple[str, float, float]]) -> _Candidates:
    lane, ss, pos, yaw = [], [], [], []
    for i, (ln, lo, hi) in enumerate(starts):
        shape = net.lanes[ln].shape
        s = np.arange(lo, max(hi, lo + 1e-3), 1.0)
        p = polyline.interpolate(shape, s)
        ahead = polyline.interpolate(shape, s + 0.5)
        behind = polyline.interpolate(shape, s - 0.5)
        d = ahead - behind
        lane.append(np.full(len(s), i))
        ss.append(s)
        pos.append(p)
        yaw.append(np.arctan2(d[:, 1], d[:, 0]))
    return _Candidates(
        np.concatenate(lane), np.concatenate(ss), np.concatenate(pos), np.concatenate(yaw)
    )
