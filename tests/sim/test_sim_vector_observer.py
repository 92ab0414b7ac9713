import numpy as np

from callwm.sim.vector_observer import VectorObserver
from callwm.sim.world_state import RoadGeometry, WorldState

ROAD = RoadGeometry("r", (), (), np.zeros(0), (), (0.0, 0.0, 1.0, 1.0))


def state(pos, yaw, speed, agents):
    n = len(pos)
    wps = np.zeros((n, 4, 2))
    wps[0] = [[10, 10], [10, 13], [10, 16], [10, 19]]  # agent 0 faces north at (10, 5)
    return WorldState(
        step=0, time=0.0, ids=np.arange(n) + 100, pos=np.array(pos, float), yaw=np.array(yaw, float),
        speed=np.array(speed, float), size=np.tile([5.0, 2.0], (n, 1)), is_agent=np.array(agents),
        is_connected=np.ones(n, bool), waypoints=wps, waypoints_valid=np.ones((n, 4), bool), road=ROAD,
    )  # fmt: skip


def test_vector_observation_is_in_the_agents_frame():
    s = state(
        pos=[[10, 5], [10, 25], [6, 5], [100, 100]],
        yaw=[np.pi / 2, np.pi / 2, 0.0, 0.0],
        speed=[4.0, 1.0, 2.0, 0.0],
        agents=[True, False, False, False],
    )
    ob = VectorObserver()
    out = ob.observe(s)
    assert list(out) == [100]
    o = out[100]
    assert ob.observation_space().contains(o)
    assert o[0] == 4.0
    assert np.allclose(o[1:7], [5, 0, 8, 0, 11, 0])  # waypoints straight ahead
    # nearest: the car 4 m west = 4 m to the agent's left, moving east = to its right
    assert np.allclose(o[7:11], [0, 4, -4, -2])
    # then the car 20 m ahead, 3 m/s slower
    assert np.allclose(o[11:15], [20, 0, -3, 0], atol=1e-9)
    assert np.allclose(o[19:23], 0)  # only three other vehicles: the fourth slot is empty
