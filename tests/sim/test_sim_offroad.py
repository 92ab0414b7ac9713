import numpy as np

from callwm.config import SimConfig
from callwm.sim.world import World


def test_points_outside_the_raster_are_off_road_and_inside_it_read_their_cell():
    d = World(SimConfig()).drivable
    rng = np.random.default_rng(0)
    size = np.array(d.mask.shape[::-1]) * d.res
    pts = rng.uniform(d.origin - 50, d.origin + size + 50, (20000, 2))
    ij = np.floor((pts - d.origin) / d.res + 0.5).astype(np.int64)
    h, w = d.mask.shape
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    expected = np.zeros(len(pts), bool)
    expected[inside] = d.mask[ij[inside, 1], ij[inside, 0]] > 0
    assert (~inside).any() and expected.any()
    assert np.array_equal(d.contains(pts), expected)
