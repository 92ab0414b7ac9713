import numpy as np
import pytest
import torch

from callwm.bev.frame import CHANNELS
from callwm.dreamer.sizes import get_size
from callwm.dreamer.world_model import WorldModel
from callwm.sim.world_state import RoadGeometry, WorldState

ROAD = RoadGeometry("test", (), (), np.zeros(0), (), (0.0, 0.0, 0.0, 0.0))


def make_state(pos, yaw=None, agents=(0,), connected=None, step=0, waypoints=4, ids=None):
    """A WorldState with vehicles at ``pos`` (N, 2), each planning straight ahead."""
    pos = np.asarray(pos, float)
    n = len(pos)
    yaw = np.zeros(n) if yaw is None else np.asarray(yaw, float)
    is_agent = np.isin(np.arange(n), agents)
    heading = np.stack([np.cos(yaw), np.sin(yaw)], 1)
    wp = pos[:, None] + heading[:, None] * (3.0 * np.arange(1, waypoints + 1))[None, :, None]
    return WorldState(
        step=step,
        time=step * 0.1,
        ids=np.arange(10, 10 + n) if ids is None else np.asarray(ids),
        pos=pos,
        yaw=yaw,
        speed=np.full(n, 10.0),
        size=np.tile([4.6, 2.0], (n, 1)),
        is_agent=is_agent,
        is_connected=np.ones(n, bool) if connected is None else np.asarray(connected),
        waypoints=wp,
        waypoints_valid=np.ones((n, waypoints), bool),
        road=ROAD,
    )


def straight_road(length=300.0, lanes=3, width=3.5):
    ys = (np.arange(lanes + 1) - 0.5) * width
    lanes_ = tuple(
        np.array([[0, a], [length, a], [length, b], [0, b]])
        for a, b in zip(ys[:-1], ys[1:], strict=True)
    )
    centres = tuple(np.array([[0, y], [length, y]]) for y in np.arange(lanes) * width)
    marks = tuple(np.array([[0, y], [length, y]]) for y in ys)
    return RoadGeometry(
        "straight", lanes_, centres, np.full(lanes, width), marks, (0, ys[0], length, ys[-1])
    )


@pytest.fixture(scope="session")
def road():
    return straight_road()


@pytest.fixture(scope="module")
def world_model():
    torch.manual_seed(0)
    return WorldModel(get_size("XS"), len(CHANNELS), 32, 15).eval()


@pytest.fixture
def state_factory():
    return make_state
