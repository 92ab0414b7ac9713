import numpy as np
import pytest

from callwm.config import SimConfig
from callwm.errors import UserError
from callwm.sim import maps, polyline
from callwm.sim.highway import MAX_TURN, lane_turn, straight_section
from callwm.sim.network import read_network
from callwm.sim.world import World


def _turn(net, lane_id):
    return lane_turn(net.lanes[lane_id].shape)


def test_town04_is_town04_with_its_section_on_a_straight_four_lane_edge():
    info = maps.resolve("town04")
    town = maps.resolve("Town04")
    assert info.net_path == town.net_path and info.source == "carla"  # the whole town
    assert ("town04", "carla: Town04's 4-lane highway") in maps.list_maps()
    net = read_network(info.net_path)
    lanes = net.edges[info.section.edge]
    assert len(lanes) == 4 and all(_turn(net, ln) <= MAX_TURN for ln in lanes)
    span = min(net.lanes[ln].shape_length for ln in lanes)
    assert span >= 200.0  # the 150 m section and room around it
    assert np.isclose(info.section.start, (span - 150.0) / 2)
    # no straight four-lane edge is longer
    for ids in net.edges.values():
        if len(ids) == 4 and all(_turn(net, ln) <= MAX_TURN for ln in ids):
            assert min(net.lanes[ln].shape_length for ln in ids) <= span
    assert len(net.edges) > 50  # traffic has the whole town, not the one edge


def test_a_town_without_such_an_edge_is_a_user_error():
    net = read_network(maps.resolve("Town01").net_path, "Town01")
    with pytest.raises(UserError, match="no straight edge with 4 car lanes"):
        straight_section(net, 4, 150.0)


def test_town04_is_a_builtin_name_an_import_cannot_take(carla_maps):
    with pytest.raises(UserError, match="built-in map name"):
        maps.import_xodr(carla_maps / "Town04.xodr", "town04")


def test_town04_agents_start_and_drive_on_the_four_lane_section():
    """A real SUMO run: agents join in the section's first half on its edge, plan to its
    end with lane changes between its lanes, and drive there; the background vehicles
    are spread over the whole town."""
    cfg = SimConfig(map="town04", vehicles=30, agents=4, lane_changes=2, warmup_steps=10)
    w = World(cfg)
    sec = w.map.section
    lanes = w.net.edges[sec.edge]
    try:
        w.reset(1)
        routes = list(w.fleet.routes)
        assert len(routes) == 4
        centres = [w.net.lanes[ln].shape for ln in lanes]
        for r in routes:
            assert r.edges == (sec.edge,) and r.start_lane in lanes
            s0 = _along(centres[0], r.path[0])
            assert sec.start - 1.0 <= s0 <= sec.start + 75.0 + 1.0
            assert np.isclose(_along(centres[0], r.path[-1]), sec.start + 150.0, atol=1.0)
            # every route point lies in one of the section's four lanes
            gap = np.min([_distance(c, r.path) for c in centres], axis=0)
            assert gap.max() < 1.76  # half a 3.5 m lane
        assert any(r.lane_changes for r in routes)
        far = _distance(centres[0], w.bg.pos) > 300.0
        assert far.sum() >= 10  # most of the traffic is elsewhere in the town
        ends = []
        for _ in range(40):
            res = w.step(np.full(len(w.fleet), 7))  # keep going
            ends += res.ends
        assert "offroad" not in ends and "collision" not in ends
        assert w.teleports == 0
    finally:
        w.close()


def _along(line, p):
    """Metres along ``line`` to the point of it nearest ``p``."""
    pts = polyline.resample(line, 0.25)
    return float(polyline.arc_length(pts)[np.argmin(np.linalg.norm(pts - p, axis=1))])


def _distance(line, pts):
    """(P,) distance from each point to the nearest point of ``line``."""
    dense = polyline.resample(line, 0.25)
    return np.linalg.norm(pts[:, None, :] - dense[None, :, :], axis=-1).min(axis=1)
