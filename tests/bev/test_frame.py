import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from callwm.bev.frame import BevFrame

coords = st.floats(-50, 50, allow_nan=False)


def test_ego_sits_12m_above_bottom_centre():
    f = BevFrame()
    uv = f.world_to_pixel(np.array([[10.0, 5.0]]), np.array([10.0, 5.0]), np.array(1.0))
    assert np.allclose(uv, [[64.0, 128 - 48.0]])


def test_heading_up_and_left_is_left():
    f = BevFrame()
    yaw = np.array(np.pi / 2)  # ego faces north
    ahead = f.world_to_pixel(np.array([[0.0, 4.0]]), np.zeros(2), yaw)[0]
    left = f.world_to_pixel(np.array([[-4.0, 0.0]]), np.zeros(2), yaw)[0]  # west = ego's left
    assert np.allclose(ahead, [64, 80 - 16])
    assert np.allclose(left, [64 - 16, 80])


@given(coords, coords, coords, coords, st.floats(-7, 7))
def test_round_trip(px, py, ex, ey, yaw):
    f = BevFrame(size=64)
    pts = np.array([[px, py]])
    pos, yaw = np.array([ex, ey]), np.array(yaw)
    back = f.ego_to_world(f.pixel_to_ego(f.world_to_pixel(pts, pos, yaw)), pos, yaw)
    assert np.allclose(back, pts, atol=1e-6)
