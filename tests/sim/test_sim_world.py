import numpy as np
import pytest

from callwm.config import SimConfig
from callwm.errors import UserError
from callwm.sim.dynamics import ACTIONS
from callwm.sim.session import SumoSession
from callwm.sim.traffic import SIZE
from callwm.sim.world import BACKGROUND_ID0, World


def follow(world):
    """A simple route follower over the discrete actions (for tests only), for the live
    agents (the state also holds the agents that left this step)."""
    state = world.state
    rows = np.flatnonzero(np.isin(state.ids, world.agent_ids))
    target = state.waypoints[rows, 1]  # the second waypoint, about 6 m ahead
    d = target - state.pos[rows]
    err = (np.arctan2(d[:, 1], d[:, 0]) - state.yaw[rows] + np.pi) % (2 * np.pi) - np.pi
    speed = state.speed[rows]
    accel = np.where(speed < 5.0, 2.0, np.where(speed > 7.0, -2.0, 0.0))
    steer = np.clip(1.5 * err, -0.6, 0.6)
    cost = np.abs(ACTIONS[None, :, 0] - accel[:, None]) + 10 * np.abs(
        ACTIONS[None, :, 1] - steer[:, None]
    )
    return cost.argmin(axis=1)


def test_200_steps_no_teleports_and_sumo_sees_agents_where_we_put_them():
    cfg = SimConfig(vehicles=50, agents=4)
    w = World(cfg)
    rng = np.random.default_rng(1)
    try:
        w.reset(3)
        checked = 0
        for _ in range(200):
            w.step(rng.integers(15, size=len(w.fleet)))
            f = w.fleet
            for i, vid in enumerate(f.ids.tolist()):
                if f.age[i] == 0:  # joined this step: SUMO places it on the next step
                    continue
                front = np.array(w.session.vehicle.getPosition(str(vid)))
                centre = front - SIZE[0] / 2 * np.array([np.cos(f.yaw[i]), np.sin(f.yaw[i])])
                assert np.allclose(centre, f.pos[i], atol=1e-6)
                angle = w.session.vehicle.getAngle(str(vid))
                assert np.isclose(
                    (90 - angle - np.degrees(f.yaw[i]) + 180) % 360 - 180, 0, atol=1e-6
                )
                checked += 1
            assert (~w.state.is_agent).sum() >= 40  # background kept at density
        assert w.teleports == 0
        assert checked > 300
    finally:
        w.close()


def test_agents_that_end_leave_and_new_ones_join_under_new_ids():
    w = World(SimConfig(vehicles=30, agents=3))
    rng = np.random.default_rng(0)
    try:
        w.reset(0)
        ended, seen = set(), set(w.fleet.ids.tolist())
        for _ in range(150):
            res = w.step(rng.integers(15, size=len(w.fleet)))
            assert not (set(res.ids.tolist()) & ended)  # an ended agent never acts again
            for vid, end in zip(res.ids.tolist(), res.ends, strict=True):
                if end is not None:
                    ended.add(vid)
                    assert vid in w.state.ids  # final pose still in this step's state
            live = set(w.fleet.ids.tolist())
            assert not (live & ended)
            seen |= live
        assert ended and len(seen) > 3
        assert sorted(seen) == list(range(len(seen)))  # join order, never reused
    finally:
        w.close()


def run_ids_and_poses(seed, steps=60):
    w = World(SimConfig(vehicles=40, agents=3))
    rng = np.random.default_rng(5)
    out = []
    try:
        w.reset(seed)
        for _ in range(steps):
            w.step(rng.integers(15, size=len(w.fleet)))
            out.append((w.state.ids.copy(), w.state.pos.copy(), w.state.waypoints.copy()))
    finally:
        w.close()
    return out


def test_same_seed_same_trajectories_other_seed_differs():
    a, b, c = run_ids_and_poses(11), run_ids_and_poses(11), run_ids_and_poses(12)
    for (ia, pa, wa), (ib, pb, wb) in zip(a, b, strict=True):
        assert np.array_equal(ia, ib) and np.array_equal(pa, pb) and np.array_equal(wa, wb)
    assert any(
        p.shape != q.shape or not np.array_equal(p, q)
        for (_, p, _), (_, q, _) in zip(a, c, strict=True)
    )


def test_background_intentions_follow_the_lane_ahead():
    w = World(SimConfig(vehicles=60, agents=1))
    try:
        s = w.reset(0)
        for _ in range(30):
            s = w.step(follow(w)) and w.state
        bg = ~s.is_agent
        wp, valid = s.waypoints[bg], s.waypoints_valid[bg]
        # intentions are kept for vehicles within sim.intention_range of an agent
        dist = np.linalg.norm(s.pos[bg][:, None] - s.pos[s.agent_rows][None], axis=-1).min(axis=1)
        assert not valid[dist > w.cfg.intention_range + 20].any()
        assert valid[dist < w.cfg.intention_range - 20, 0].all()
        assert (dist > w.cfg.intention_range + 20).any() and (dist < 50).any()
        heading = np.stack([np.cos(s.yaw[bg]), np.sin(s.yaw[bg])], axis=-1)
        ahead = ((wp - s.pos[bg][:, None, :]) * heading[:, None, :]).sum(-1)
        assert (ahead[valid] > 0).all()
        steps = np.linalg.norm(np.diff(wp, axis=1), axis=-1)
        both = valid[:, 1:] & valid[:, :-1]
        assert np.allclose(steps[both], 3.0, atol=0.26)  # chain points are 0.25 m apart
        # vehicles that are not changing lane keep their waypoints on a lane centre
        centres = np.array([-12.25, -8.75, -5.25, -1.75])
        on_centre = np.abs(s.pos[bg][:, 1:2] - centres[None, :]).min(axis=1) < 1e-6
        steady = on_centre[:, None] & valid
        assert np.abs(wp[..., 1][steady][:, None] - centres[None, :]).min(axis=1).max() < 1e-6
    finally:
        w.close()


@pytest.mark.parametrize("town, seed", [("Town01", 2), ("Town03", 0), ("Town03", 1), ("Town04", 0)])
def test_carla_town_drives_an_agent_for_100_steps(town, seed):
    w = World(SimConfig(map=town, vehicles=40, agents=1, section_length=120.0))
    try:
        w.reset(seed)
        first = int(w.fleet.ids[0])
        ends, reached = [], 0
        for _ in range(100):
            res = w.step(follow(w))
            for vid, end, info in zip(res.ids.tolist(), res.ends, res.info, strict=True):
                if vid == first:
                    reached += info["waypoints_reached"]
                    ends.append(end)
        assert "offroad" not in ends and "collision" not in ends
        # 100 steps at ~5 m/s along 3 m waypoints, unless the route was shorter
        assert reached >= 10 or (ends[-1] == "destination" and reached >= 5)
        assert w.teleports == 0
    finally:
        w.close()


def test_too_many_agents_for_the_section_is_a_user_error():
    with pytest.raises(UserError, match="sim.agents=20 is more than"):
        World(SimConfig(map="two_lane", agents=20))


def test_sumo_failing_to_start_is_a_user_error(tmp_path):
    bad = tmp_path / "broken.net.xml"
    bad.write_text("<net><edge id='x'>")
    with pytest.raises(UserError, match="SUMO failed to start"):
        SumoSession(bad, 0, 0.1, "libsumo")


def test_junction_lanes_make_junctions_drivable():
    """Overlapping junction lanes must add up, not cancel out (even-odd filling)."""
    w = World(SimConfig(map="Town03", agents=1))
    internal = [lane for lane in w.net.lanes.values() if lane.internal]
    mids = np.array([lane.shape[len(lane.shape) // 2] for lane in internal])
    assert w.drivable.contains(mids).all()


def test_a_decided_lane_change_bends_the_intention_into_the_target_lane():
    w = World(SimConfig(vehicles=120, agents=1, intention_range=1e4))
    try:
        w.reset(0)
        found = 0
        for _ in range(150):
            w.step(np.full(len(w.agent_ids), 7))
            s = w.state
            for r in np.flatnonzero(~s.is_agent):
                vid = str(int(s.ids[r]))
                signals = w.session.vehicle.getSignals(vid)
                lat = w.session.vehicle.getLateralLanePosition(vid)
                side = 1 if signals & 2 else -1 if signals & 1 else 0
                lane = w.session.vehicle.getLaneIndex(vid)
                if (
                    side == 0
                    or abs(lat) > 0.2
                    or not 0 <= lane + side <= 3
                    or not s.waypoints_valid[r, -1]
                ):
                    continue
                # four_lane runs east: lane i's centre is at y = -12.25 + 3.5 i, left is north
                centre = -12.25 + 3.5 * lane
                shift = (s.waypoints[r, :, 1] - centre) * side  # towards the target lane
                assert shift[0] >= -0.3 and shift[-1] > 1.5
                assert (np.diff(shift) >= -1e-9).all()
                found += 1
        assert found > 0
    finally:
        w.close()


def test_background_rows_are_the_vehicles_sumo_lists_in_its_order():
    """The world tracks departures and arrivals instead of listing SUMO's vehicles."""
    w = World(SimConfig(vehicles=60, agents=3))
    rng = np.random.default_rng(2)
    try:
        w.reset(4)
        for _ in range(120):
            w.step(rng.integers(15, size=len(w.fleet)))
            listed = [int(v) for v in w.session.vehicle.getIDList() if int(v) >= BACKGROUND_ID0]
            assert w.state.ids[~w.state.is_agent].tolist() == listed
    finally:
        w.close()
