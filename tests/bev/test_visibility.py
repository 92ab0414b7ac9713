import numpy as np
import pytest
from scenes import CAR, TRUCK, moved, world
from shapely.geometry import LineString, Polygon

from callwm.bev.boxes import box_corners, sight_points
from callwm.bev.visibility import Sensor, relayed, visible

EGO = np.array([0])


def test_car_behind_truck_is_hidden_until_the_truck_moves():
    # ego at x=50, a truck 10 m ahead in the same lane, a car 25 m ahead behind it
    state = world([[50.0, 0.0], [60.0, 0.0], [75.0, 0.0]], size=[CAR, TRUCK, CAR])
    assert visible(state, EGO)[0].tolist() == [False, True, False]
    gone = moved(state, 1, [60.0, 7.0])  # the truck changes two lanes to the left
    assert visible(gone, EGO)[0].tolist() == [False, True, True]
    no_occlusion = Sensor(occlusion=False)
    assert visible(state, EGO, no_occlusion)[0].tolist() == [False, True, True]


def test_a_car_peeking_out_from_behind_a_truck_is_seen():
    # the truck's shadow edge (through its near corner 13 m ahead, 1.5 m left) has slope
    # 0.115; the car's left side at 2.2 + 0.95 m, 26 m ahead, is just outside it
    state = world([[50.0, 0.0], [68.0, 0.0], [78.0, 2.2]], size=[CAR, TRUCK, CAR])
    assert visible(state, EGO)[0, 2]
    hidden = moved(state, 2, [78.0, 1.5])
    assert not visible(hidden, EGO)[0, 2]


def test_range_and_field_of_view():
    # ahead in range, ahead beyond 32 m, straight behind, beside at 80 degrees
    state = world([[50.0, 0.0], [70.0, 0.0], [90.0, 3.5], [40.0, 0.0], [51.0, 6.0]])
    assert visible(state, EGO)[0].tolist() == [False, True, False, False, True]
    wide = Sensor(fov=2 * np.pi)
    assert visible(state, EGO, wide)[0].tolist() == [False, True, False, True, True]
    far = Sensor(range=50.0)
    assert visible(state, EGO, far)[0, 2]


def _reference(state, sensor_row, sensor: Sensor):
    """Visibility by brute force with shapely, one sight line at a time."""
    boxes = [Polygon(c) for c in box_corners(state.pos, state.yaw, state.size)]
    pts = sight_points(state.pos, state.yaw, state.size)
    origin = state.pos[sensor_row]
    heading = np.array([np.cos(state.yaw[sensor_row]), np.sin(state.yaw[sensor_row])])
    seen = np.zeros(state.n, bool)
    for t in range(state.n):
        if t == sensor_row:
            continue
        for p in pts[t]:
            d = p - origin
            r = np.hypot(*d)
            if r > sensor.range or d @ heading < r * np.cos(sensor.fov / 2):
                continue
            line = LineString([origin, p])
            if not any(
                line.intersects(boxes[j]) for j in range(state.n) if j not in (t, sensor_row)
            ):
                seen[t] = True
                break
    return seen


def _random_traffic(rng, n=40):
    """Cars and trucks on 4 lanes of 200 m, bumpers at least 1 m apart."""
    lanes = rng.integers(0, 4, n)
    sizes = np.where(rng.random(n)[:, None] < 0.2, TRUCK, CAR)
    xs = np.zeros(n)
    for lane in range(4):  # lay vehicles along each lane with random gaps
        idx = np.flatnonzero(lanes == lane)
        lengths = sizes[idx, 0]
        gaps = rng.uniform(1.0, 12.0, idx.size)
        xs[idx] = np.cumsum(lengths + gaps) - lengths / 2
    pos = np.stack([xs, lanes * 3.5 + rng.uniform(-0.4, 0.4, n)], axis=1)
    yaw = rng.uniform(-0.08, 0.08, n)
    agents = rng.choice(n, 6, replace=False)
    return world(pos, yaw=yaw, size=sizes, agents=agents)


@pytest.mark.parametrize("fov_deg", [150.0, 200.0, 360.0])
def test_all_sensors_at_once_match_a_brute_force_reference(fov_deg):
    rng = np.random.default_rng(7)
    sensor = Sensor(fov=np.deg2rad(fov_deg))
    for _ in range(3):
        state = _random_traffic(rng)
        rows = state.agent_rows
        vis = visible(state, rows, sensor)
        for i, r in enumerate(rows):
            assert np.array_equal(vis[i], _reference(state, r, sensor))
            assert np.array_equal(vis[i], visible(state, np.array([r]), sensor)[0])
        unoccluded = visible(state, rows, Sensor(fov=sensor.fov, occlusion=False))
        assert (unoccluded >= vis).all() and (unoccluded > vis).any()  # occlusion matters


def test_relayed_adds_senders_and_what_they_see():
    links = np.array([[True, False], [False, False]])  # receiver 0 hears sender 0 only
    senders = np.array([3, 4])
    sender_vis = np.zeros((2, 5), bool)
    sender_vis[0, 1] = sender_vis[1, 2] = True
    known = relayed(links, senders, sender_vis)
    assert known.tolist() == [[False, True, False, True, False], [False] * 5]
