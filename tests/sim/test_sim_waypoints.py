import numpy as np

from callwm.sim import polyline
from callwm.sim.agents import Fleet
from callwm.sim.dynamics import Bicycle
from callwm.sim.routes import Route


def straight_route(length=30.0):
    path = polyline.resample(np.array([[0.0, 0.0], [length, 0.0]]), 0.5)
    return Route(path, 0.5, np.zeros(len(path)), ("e",), "e_0", 0)


def fleet_with(route, lateral=0.0, speed=5.0):
    f = Fleet(spacing=3.0, radius=1.0, horizon=4, car=Bicycle())
    f.add(7, route, speed)
    f.y = f.y + lateral
    return f


def drive(f, steps):
    events = []
    for _ in range(steps):
        f.drive(np.zeros(len(f)), np.zeros(len(f)), 0.1)
        events.append(f.track())
    return events


def test_on_route_every_waypoint_is_reached_in_order_then_arrives():
    f = fleet_with(straight_route(30.0))
    wp, valid = f.planned_waypoints()
    assert np.allclose(wp[0], [[3, 0], [6, 0], [9, 0], [12, 0]]) and valid.all()
    events = drive(f, 40)  # 5 m/s for 4 s: 20 m
    reached = np.array([e.reached[0] for e in events])
    # waypoint j (at 3 j m) is reached when the centre comes within 1 m: at 2 m, 5 m, ...
    assert reached.sum() == 6 and f.missed[0] == 0
    first = np.flatnonzero(reached)
    assert np.allclose((first + 1) * 0.5, [2.5, 5.5, 8.5, 11.5, 14.5, 17.5])
    assert not events[-1].arrived[0]
    wp, _ = f.planned_waypoints()
    assert np.allclose(wp[0, 0], [21, 0])
    drive(f, 30)
    assert f.next_wp[0] > f.n_wp[0] and f.reached[0] == f.n_wp[0] == 10


def test_driving_beside_the_route_misses_waypoints():
    f = fleet_with(straight_route(30.0), lateral=1.5)
    events = drive(f, 20)
    assert f.reached[0] == 0 and f.missed[0] >= 2
    assert np.isclose(events[-1].route_distance[0], 1.5, atol=1e-6)
    assert np.isclose(events[-1].progress[0], 0.5, atol=1e-6)


def test_heading_error_against_the_route():
    f = fleet_with(straight_route(30.0))
    f.yaw = f.yaw + 0.3
    e = drive(f, 1)[0]
    assert np.isclose(e.heading_error[0], 0.3)


def test_due_waypoints_follow_the_pace_or_what_was_decided():
    pace = 0.8  # m per step: 8 m/s at 0.1 s
    idle = fleet_with(straight_route(60.0), speed=0.0)
    drive(idle, 30)  # stands still for 30 steps: 24 m of pace, 8 waypoints due
    assert idle.reached[0] == 0 and idle.due_waypoints(pace)[0] == 8
    fast = fleet_with(straight_route(60.0), speed=15.0)
    drive(fast, 10)  # 15 m in 10 steps, ahead of the pace: what it came to counts
    assert fast.reached[0] == 5 and fast.due_waypoints(pace)[0] == 5
    drive(idle, 1000)
    assert idle.due_waypoints(pace)[0] == idle.n_wp[0] == 20  # never more than the route


def test_driving_past_the_end_beside_the_route_misses_the_last_waypoint_and_arrives():
    f = fleet_with(straight_route(30.0), lateral=1.5)
    events = drive(f, 70)  # 35 m at 5 m/s: 5 m past the route's end, 1.5 m beside it
    assert f.reached[0] == 0 and f.missed[0] == f.n_wp[0] == 10
    arrived = np.flatnonzero([e.arrived[0] for e in events])
    # the end waypoint (30 m) is missed once the agent is past it by the 1 m radius
    assert arrived.size and np.isclose((arrived[0] + 1) * 0.5, 31.5)
