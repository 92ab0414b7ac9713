import numpy as np
import pytest

from callwm.sim import dynamics
from callwm.sim.dynamics import ACTIONS, Bicycle


def one(v):
    return np.array([float(v)])


def test_action_table_is_the_papers():
    assert ACTIONS.shape == (15, 2)
    assert sorted(set(ACTIONS[:, 0])) == [-2.0, 0.0, 2.0]
    assert sorted(set(ACTIONS[:, 1])) == [-0.6, -0.2, 0.0, 0.2, 0.6]


@pytest.mark.parametrize("steer", [0.6, 0.2, -0.2, -0.6])
def test_constant_steering_follows_the_closed_form_circle(steer):
    car = Bicycle(max_speed=30.0)
    v, dt, n = 7.0, 0.1, 37
    beta = np.arctan(car.rear / car.wheelbase * np.tan(steer))
    radius = car.rear / np.sin(beta)  # signed: positive turns left
    yaw0 = 0.3
    theta0 = yaw0 + beta
    centre = np.array([2.0, -1.0]) + radius * np.array([-np.sin(theta0), np.cos(theta0)])
    x, y, yaw, speed = one(2.0), one(-1.0), one(yaw0), one(v)
    for _ in range(n):
        x, y, yaw, speed = dynamics.step(x, y, yaw, speed, one(0.0), one(steer), dt, car)
    omega = v / radius
    t = n * dt
    expect = centre + radius * np.array([np.sin(theta0 + omega * t), -np.cos(theta0 + omega * t)])
    assert np.allclose([x[0], y[0]], expect, atol=1e-9)
    assert np.isclose(dynamics.wrap(yaw[0] - (yaw0 + omega * t)), 0.0, atol=1e-9)
    assert speed[0] == v


def test_straight_constant_acceleration_and_clamps():
    car = Bicycle(max_speed=10.0)
    x, y, yaw, v = one(0.0), one(0.0), one(0.0), one(1.0)
    for _ in range(20):  # 2 s at 2 m/s^2: s = v t + a t^2 / 2 = 6 m
        x, y, yaw, v = dynamics.step(x, y, yaw, v, one(2.0), one(0.0), 0.1, car)
    assert np.isclose(x[0], 6.0) and np.isclose(v[0], 5.0) and y[0] == 0.0
    # braking from 5 m/s at -2 m/s^2 stops after 2.5 s and 6.25 m, never reverses
    for _ in range(40):
        x, y, yaw, v = dynamics.step(x, y, yaw, v, one(-2.0), one(0.0), 0.1, car)
    assert np.isclose(x[0], 12.25) and v[0] == 0.0
    # accelerating at the cap: 9.9 -> 10 m/s within the step covers 0.05 * 0.995 + 0.95 m
    d, v1 = dynamics.distance(one(9.9), one(2.0), 0.1, 10.0)
    assert np.isclose(v1[0], 10.0) and np.isclose(d[0], (9.9 + 10.0) / 2 * 0.05 + 10.0 * 0.05)


def test_matches_a_fine_numerical_integration_while_accelerating():
    car = Bicycle(max_speed=30.0)
    x, y, yaw, v = one(0.0), one(0.0), one(0.0), one(3.0)
    for _ in range(10):
        x, y, yaw, v = dynamics.step(x, y, yaw, v, one(2.0), one(0.2), 0.1, car)
    # reference: Euler on the ODE with 10,000 substeps
    beta = np.arctan(car.rear / car.wheelbase * np.tan(0.2))
    px, py, ps, pv, h = 0.0, 0.0, 0.0, 3.0, 1e-4
    for _ in range(10000):
        px += pv * np.cos(ps + beta) * h
        py += pv * np.sin(ps + beta) * h
        ps += pv / car.rear * np.sin(beta) * h
        pv += 2.0 * h
    assert np.allclose([x[0], y[0], yaw[0], v[0]], [px, py, ps, pv], atol=2e-3)
