import dataclasses

import numpy as np
from scenes import straight_road

from callwm.bev.frame import BevFrame
from callwm.bev.road import DASH_M, GAP_M, MARKING_BIT, RoadCanvas, dashes
from callwm.sim import polyline


def test_dashes_are_fixed_to_the_line_and_cover_a_third_of_it():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 20.0]])  # 30 m with a corner
    pieces = dashes(line)
    assert len(pieces) == int(np.ceil(30.0 / (DASH_M + GAP_M)))
    lengths = [polyline.arc_length(p)[-1] for p in pieces]
    assert np.allclose(lengths, DASH_M)
    assert np.allclose(pieces[0][0], [0.0, 0.0]) and np.allclose(pieces[1][0], [9.0, 0.0])
    assert np.allclose(pieces[1][-1], [10.0, 2.0])  # the dash turns the corner with the line


def test_broken_lines_show_the_ego_move_on_a_bare_road():
    road = straight_road()
    broken = dataclasses.replace(road, dashed=(False, True, True, True, False))
    frame = BevFrame(size=32, meters=16.0, ego_offset=6.0)
    yaw = np.zeros(2)
    pos = np.array([[60.0, 0.0], [60.8, 0.0]])  # one step at 8 m/s
    for geometry, moves in ((road, False), (broken, True)):
        crops = RoadCanvas(geometry, frame.ppm).crop(frame, pos, yaw) & MARKING_BIT
        assert (crops[0] != crops[1]).any() == moves
