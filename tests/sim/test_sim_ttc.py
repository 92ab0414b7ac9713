import numpy as np

from callwm.sim.ttc import time_to_collision

SIZE = np.array([[5.0, 2.0]])


def ttc_of(agent, others, ttc_max=10.0, model="corridor"):
    """agent/others: (x, y, yaw, speed); the agent is row 0 of the vehicles."""
    rows = np.array([agent, *others], dtype=float)
    size = np.repeat(SIZE, len(rows), axis=0)
    return time_to_collision(
        rows[:1, :2], rows[:1, 2], rows[:1, 3], size[:1],
        rows[:, :2], rows[:, 2], rows[:, 3], size, np.array([0]), ttc_max, model,
    )  # fmt: skip


def test_leader_closing_in():
    # 20 m centre to centre = 15 m gap, closing at 10 - 4 = 6 m/s
    ttc, closing, gap = ttc_of((0, 0, 0, 10), [(20, 0, 0, 4)])
    assert np.isclose(ttc[0], 15 / 6) and np.isclose(gap[0], 15) and closing[0]


def test_faster_leader_behind_and_beside_are_safe():
    ttc, closing, _ = ttc_of((0, 0, 0, 10), [(20, 0, 0, 12), (-20, 0, 0, 30), (10, 3.5, 0, 0)])
    assert ttc[0] == 10.0 and not closing[0]
    ttc, closing, _ = ttc_of((0, 0, 0, 10), [(20, 0, 0, 10)])  # same speed: no closing in
    assert ttc[0] == 10.0 and not closing[0]


def test_nearest_threat_wins_and_oncoming_adds_speed():
    # oncoming car 40 m ahead at 5 m/s: gap 35 m, closing 15 m/s
    ttc, _, _ = ttc_of((0, 0, 0, 10), [(40, 0.5, np.pi, 5), (60, 0, 0, 0)])
    assert np.isclose(ttc[0], 35 / 15)


def test_heading_matters_and_cap_applies():
    # agent faces north; a stopped car 30 m east is not in its corridor
    ttc, closing, gap = ttc_of((0, 0, np.pi / 2, 10), [(30, 0, 0, 0)])
    assert ttc[0] == 10.0 and np.isinf(gap[0]) and not closing[0]
    ttc, _, _ = ttc_of((0, 0, np.pi / 2, 10), [(0, 30, 0, 0)])
    assert np.isclose(ttc[0], 2.5)
    # closing in, 195 s away: capped, but still a step in which a vehicle closes in
    ttc, closing, _ = ttc_of((0, 0, 0, 1), [(200, 0, 0, 0)], ttc_max=5.0)
    assert ttc[0] == 5.0 and closing[0]


def test_overlap_is_zero():
    ttc, closing, _ = ttc_of((0, 0, 0, 0), [(3, 0, 0, 0)])
    assert ttc[0] == 0.0 and closing[0]


def test_motion_model_is_the_corridor_model_for_parallel_traffic_ahead():
    cars = [(20, 0, 0, 4), (40, 0.5, np.pi, 5), (-20, 0, 0, 30), (10, 3.5, 0, 10)]
    for car in cars:
        assert ttc_of((0, 0, 0, 10), [car]) == ttc_of((0, 0, 0, 10), [car], model="motion")


def test_motion_model_sees_a_car_beside_drifting_in():
    # a car one lane (3.2 m) to the left, 1 m ahead, heading 5 degrees into the agent's
    # lane at the agent's forward speed: only the lateral gap closes
    theta, v = np.radians(5), 12.0
    beside = (1.0, 3.2, -theta, v)
    agent = (0, 0, 0, v * np.cos(theta))
    ttc, closing, gap = ttc_of(agent, [beside], model="motion")
    assert np.isclose(ttc[0], (3.2 - 2.0) / (v * np.sin(theta))) and closing[0]
    assert np.isinf(gap[0])  # the leader (velocity term) stays the corridor's
    ttc, closing, _ = ttc_of(agent, [beside])  # the corridor model: not in the path ahead
    assert ttc[0] == 10.0 and not closing[0]
    # driving abreast on parallel headings is no threat in either model
    ttc, closing, _ = ttc_of(agent, [(1.0, 3.2, 0, v)], model="motion")
    assert ttc[0] == 10.0 and not closing[0]


def test_motion_model_leaves_a_car_wholly_behind_to_its_driver():
    theta, v = np.radians(5), 12.0
    agent = (0, 0, 0, v * np.cos(theta))
    behind = ttc_of(agent, [(-6.0, 3.2, -theta, v)], model="motion")  # 6 m > 5 m: behind
    assert behind[0][0] == 10.0 and not behind[1][0]
    overlapping = ttc_of(agent, [(-3.0, 3.2, -theta, v)], model="motion")  # beside, behind
    assert overlapping[0][0] < 3.0 and overlapping[1][0]
