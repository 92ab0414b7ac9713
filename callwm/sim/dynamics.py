"""The agents' kinematic bicycle model and the paper's discrete action table.

State per agent: box centre (x, y) = the centre of gravity, yaw, speed v >= 0. With
steering angle d held over a step, the slip angle b = atan(lr / L * tan d) is constant,
so the centre moves on a circle of curvature k = sin(b) / lr whatever the speed profile:
the step below integrates that arc exactly, for the exact distance covered under constant
acceleration (speed clamped to [0, max_speed]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ACCELERATIONS = (-2.0, 0.0, 2.0)  # m/s^2
STEERINGS = (-0.6, -0.2, 0.0, 0.2, 0.6)  # rad, positive = left
# (15, 2) rows (acceleration, steering); action i = ACCELERATIONS[i // 5], STEERINGS[i % 5]
ACTIONS = np.array([(a, d) for a in ACCELERATIONS for d in STEERINGS], dtype=np.float64)
# (acceleration 0, steering 0): keep lane and speed. An agent given no action takes it, and
# a background vehicle not seen the step before is sent with it as its previous action.
IDLE = 7


@dataclass(frozen=True)
class Bicycle:
    wheelbase: float = 2.9  # m
    rear: float = 1.45  # m from the rear axle to the centre of gravity
    max_speed: float = 15.0  # m/s


def distance(
    v: np.ndarray, accel: np.ndarray, dt: float, vmax: float
) -> tuple[np.ndarray, np.ndarray]:
    """Distance covered in ``dt`` from speed ``v`` at constant ``accel`` with the speed kept
    in [0, vmax]; returns (distance, new speed). All arrays (A,)."""
    v1 = v + accel * dt
    d = (v + v1) / 2 * dt
    stop = v1 < 0  # brakes to a halt within the step
    cap = v1 > vmax  # reaches the speed limit within the step
    if (stop | cap).any():
        a = np.where(accel == 0, 1.0, np.abs(accel))
        d = np.where(stop, v * v / (2 * a), d)
        t1 = np.where(cap, (vmax - v) / a, 0.0)
        d = np.where(cap, (v + vmax) / 2 * t1 + vmax * (dt - t1), d)
    return d, np.minimum(np.maximum(0.0, v1), vmax)  # np.clip, without its overhead


def step(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray,
    accel: np.ndarray, steer: np.ndarray, dt: float, car: Bicycle,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """One step for all agents (every array (A,)); returns new (x, y, yaw, v)."""
    beta = np.arctan(car.rear / car.wheelbase * np.tan(steer))
    kappa = np.sin(beta) / car.rear  # (A,) path curvature, 1/m
    d, v1 = distance(v, accel, dt, car.max_speed)
    theta = yaw + beta  # direction of motion of the centre
    turn = kappa * d
    small = np.abs(turn) < 1e-9
    k = np.where(small, 1.0, kappa)
    c, s, end = np.cos(theta), np.sin(theta), theta + turn
    dx = np.where(small, d * c, (np.sin(end) - s) / k)
    dy = np.where(small, d * s, (c - np.cos(end)) / k)
    return x + dx, y + dy, wrap(yaw + turn), v1


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def steering_of(speed: np.ndarray, yaw_rate: np.ndarray, car: Bicycle) -> np.ndarray:
    """(A,) the steering angle with which the bicycle model turns at ``yaw_rate`` (rad/s)
    at ``speed`` (m/s): the inverse of ``step``'s yaw change (0 for a vehicle at rest)."""
    speed, yaw_rate = np.asarray(speed, np.float64), np.asarray(yaw_rate, np.float64)
    kappa = np.where(speed > 0.1, yaw_rate / np.maximum(speed, 0.1), 0.0)  # 1/m
    beta = np.arcsin(np.clip(kappa * car.rear, -1.0, 1.0))
    return np.arctan(np.tan(beta) * car.wheelbase / car.rear)


def nearest_action(accel: np.ndarray, steer: np.ndarray) -> np.ndarray:
    """(A,) the index of the table action nearest to each (acceleration, steering)."""
    a = np.abs(np.asarray(accel)[:, None] - np.array(ACCELERATIONS)).argmin(axis=1)
    d = np.abs(np.asarray(steer)[:, None] - np.array(STEERINGS)).argmin(axis=1)
    return a * len(STEERINGS) + d
