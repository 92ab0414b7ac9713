import numpy as np
from scenes import world

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.bev.observer import BevObserver
from callwm.bev.rgb import PALETTE, to_rgb


def test_each_channel_gets_its_paper_colour():
    n = len(CHANNELS) + 1  # one row per channel and one for the unobserved vehicles
    r = np.zeros((len(CHANNELS), n, n), np.uint8)
    for i, name in enumerate(CHANNELS):
        r[CHANNEL_INDEX[name], i, :] = 255  # one row per channel
    speed_row = CHANNEL_INDEX["ego_speed"]  # a gauge: not painted, the road shows
    r[CHANNEL_INDEX["drivable"], :, :] = 255  # road under everything
    unobserved = np.zeros((n, n), np.uint8)
    unobserved[n - 1, :] = 255
    rgb = to_rgb(r, unobserved)
    assert rgb.shape == (n, n, 3) and rgb.dtype == np.uint8
    expect = {
        "ego": (255, 0, 0),  # red
        "seen": (0, 220, 0),  # green
        "shared": (255, 255, 0),  # yellow
        "intentions": (255, 255, 0),  # yellow
        "ego_route": (0, 90, 255),  # blue
        "markings": PALETTE["markings"],
        "drivable": PALETTE["drivable"],
    }
    for name, colour in expect.items():
        assert tuple(rgb[CHANNEL_INDEX[name], 0]) == colour, name
    assert tuple(rgb[speed_row, 0]) == PALETTE["drivable"]
    assert tuple(rgb[n - 1, 0]) == (128, 128, 128)  # unobserved: gray
    assert tuple(to_rgb(np.zeros_like(r))[0, 0]) == (0, 0, 0)


def test_vehicles_cover_road_and_waypoints_in_a_batch():
    state = world([[50.0, 0.0], [58.0, 0.0]], agents=(0, 1))
    b = BevObserver(BevFrame(), "full").batch(state)
    rgb = to_rgb(b.rasters)  # (A, S, S, 3)
    assert rgb.shape == (2, 128, 128, 3)
    ego, seen = b.rasters[0, CHANNEL_INDEX["ego"]] > 0, b.rasters[0, CHANNEL_INDEX["seen"]] > 0
    assert (rgb[0][ego] == (255, 0, 0)).all()  # the ego's box hides its route start
    assert (rgb[0][seen] == (0, 220, 0)).all()
    route = (b.rasters[0, CHANNEL_INDEX["ego_route"]] > 0) & ~ego & ~seen
    assert route.any() and (rgb[0][route] == (0, 90, 255)).all()
