import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import CAR, straight_road, world

from callwm.bev.frame import CHANNEL_INDEX, BevFrame
from callwm.bev.observer import BevObserver
from callwm.bev.raster import SPEED_GAUGE_FULL
from callwm.bev.road import RoadCanvas
from callwm.errors import UserError
from callwm.sim.world_state import RoadGeometry, WorldState

SEEN, EGO = CHANNEL_INDEX["seen"], CHANNEL_INDEX["ego"]


def _full(state, size=128):
    return BevObserver(BevFrame(size=size), "full").batch(state).rasters


def _pixels(mask):
    rows, cols = np.nonzero(mask)
    return set(zip(rows.tolist(), cols.tolist(), strict=True))


def _block(r0, r1, c0, c1):
    return {(r, c) for r in range(r0, r1) for c in range(c0, c1)}


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2, np.pi, -np.pi / 2, 0.7])
def test_vehicle_at_known_offset_lands_on_known_pixels(yaw):
    # another car 8 m ahead and 4 m to the left of the ego, parallel to it
    ego = np.array([50.0, 3.0])
    fwd, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    other = ego + 8.0 * fwd + 4.0 * left
    r = _full(world([ego, other], yaw=[yaw, yaw]))[0]
    # centre (u, v) = (64 - 4*4, 80 - 8*4) = (48, 48); 4 m x 2 m = 16 rows x 8 columns
    assert _pixels(r[SEEN]) == _block(40, 56, 44, 52)
    # the ego: centre (64, 80)
    assert _pixels(r[EGO]) == _block(72, 88, 60, 68)


def test_downsampled_frame_places_at_half_resolution():
    r = _full(world([[50.0, 3.0], [58.0, 7.0]]), size=64)[0]
    assert _pixels(r[SEEN]) == _block(20, 28, 22, 26)
    assert _pixels(r[EGO]) == _block(36, 44, 30, 34)


def _rotated(road: RoadGeometry, angle: float) -> RoadGeometry:
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])

    def turn(pts):
        return pts @ rot.T

    polys = tuple(turn(p) for p in road.lane_polygons)
    allpts = np.concatenate(polys)
    return RoadGeometry(
        name="turned",
        lane_polygons=polys,
        lane_centerlines=tuple(turn(p) for p in road.lane_centerlines),
        lane_widths=road.lane_widths,
        markings=tuple(turn(p) for p in road.markings),
        bounds=(*allpts.min(axis=0), *allpts.max(axis=0)),
    )


def _marking_lines_unbroken(markings, centres):
    """Every row has a marking pixel within 2 px of each expected column; lines stay thin."""
    for u in centres:
        c = int(np.floor(u))
        assert markings[:, c - 2 : c + 3].any(axis=1).all(), f"marking near u={u:.1f} broken"
    assert (markings > 0).sum() <= len(centres) * 128 * 2.5  # about 2 px wide


def test_road_is_heading_up_whatever_the_map_orientation():
    road = straight_road()
    ego = np.array([60.3, 0.1])
    base = _full(world([ego], road=road))[0]
    drivable, markings = base[CHANNEL_INDEX["drivable"]], base[CHANNEL_INDEX["markings"]]
    # lanes run up the image: every row is the same
    assert (drivable == drivable[:1]).all() and (markings == markings[:1]).all()
    # road from 1.85 m right of the ego (u = 71.4) to 12.15 m left (u = 15.4)
    cols = np.flatnonzero(drivable[0])
    assert cols.min() in (15, 16) and cols.max() in (70, 71)
    centres = 71.4 - 14 * np.arange(5)  # a marking every 3.5 m
    _marking_lines_unbroken(markings, centres)
    for angle in (np.pi / 2, 2.0, 0.3):
        turned = _rotated(road, angle)
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        r = _full(world([rot @ ego], yaw=[angle], road=turned))[0]
        assert (r[0] == drivable).mean() > 0.99  # equal up to a few edge pixels
        _marking_lines_unbroken(r[1], centres)


def test_ego_route_is_a_polyline_through_the_valid_waypoints():
    state = world([[50.0, 0.0]])  # waypoints 3, 6, ..., 15 m straight ahead
    r = _full(state)[0][CHANNEL_INDEX["ego_route"]]
    rows, cols = np.nonzero(r)
    assert set(cols.tolist()) <= {63, 64, 65}
    assert rows.max() <= 81 and rows.min() >= 19  # ego at row 80, last waypoint 60 px ahead
    assert set(range(21, 80)) <= set(rows.tolist())  # no gaps
    valid = state.waypoints_valid.copy()
    valid[0, 2:] = False  # only the first two waypoints (6 m)
    short = _full(world_with(state, waypoints_valid=valid))[0][CHANNEL_INDEX["ego_route"]]
    assert np.nonzero(short)[0].min() >= 80 - 24 - 2


def world_with(state, **fields):
    return type(state)(**{**state.__dict__, **fields})


def test_intentions_are_drawn_from_each_vehicle_along_its_waypoints():
    # a car 8 m to the left, heading the same way; its waypoints run up column 32
    state = world([[50.0, 0.0], [50.0, 8.0]])
    r = _full(state)[0]
    rows, cols = np.nonzero(r[CHANNEL_INDEX["intentions"]])
    assert set(cols.tolist()) <= {31, 32, 33}
    assert rows.min() <= 21 and rows.max() >= 79
    assert not r[CHANNEL_INDEX["intentions"], :, 60:].any()  # not the ego's own route
    local = BevObserver(BevFrame(), "local").batch(state).rasters[0]
    assert not local[CHANNEL_INDEX["intentions"]].any()


def test_all_agents_render_in_one_call_in_agent_order():
    state = world([[30.0, 0.0], [80.0, 3.5], [120.0, 7.0]], agents=(0, 1, 2), size=[CAR] * 3)
    obs = BevObserver(BevFrame(), "full").observe(state)
    assert list(obs) == [100, 101, 102]
    single = [
        BevObserver(BevFrame(), "full").observe(
            world_with(state, is_agent=np.eye(3, dtype=bool)[i])
        )
        for i in range(3)
    ]
    for i, one in enumerate(single):
        assert np.array_equal(obs[100 + i], one[100 + i])
    # each ego sits at the same place in its own view
    assert all(np.array_equal(obs[100][EGO], o[EGO]) for o in obs.values())


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-3.2, 3.2),  # ego yaw
    st.floats(-10.0, 18.0),  # the other car's offset ahead (m)
    st.floats(-14.0, 14.0),  # and to the left
    st.floats(-3.2, 3.2),  # its heading relative to the ego
    st.sampled_from([64, 128]),
)
def test_boxes_cover_the_pixels_whose_centres_they_contain(yaw, fwd, left, rel, size):
    f = BevFrame(size=size)
    ego = np.array([60.0, 5.0])
    other = f.ego_to_world(np.array([[fwd, left]]), ego, np.array(yaw))[0]
    state = world([ego, other], yaw=[yaw, yaw + rel], size=[CAR, (4.6, 1.9)])
    drawn = _full(state, size=size)[0][SEEN] > 0
    # every pixel centre in the other car's frame (forward, left), in pixels
    r, c = np.mgrid[0:size, 0:size]
    centres = f.ego_to_world(f.pixel_to_ego(np.stack([c + 0.5, r + 0.5], -1)), ego, np.array(yaw))
    d = centres - other
    along = (d[..., 0] * np.cos(yaw + rel) + d[..., 1] * np.sin(yaw + rel)) * f.ppm
    across = (-d[..., 0] * np.sin(yaw + rel) + d[..., 1] * np.cos(yaw + rel)) * f.ppm
    half_l, half_w = 2.3 * f.ppm, 0.95 * f.ppm
    margin = 0.6  # px: centres closer than this to the outline may go either way
    inside = (np.abs(along) < half_l - margin) & (np.abs(across) < half_w - margin)
    outside = (np.abs(along) > half_l + margin) | (np.abs(across) > half_w + margin)
    assert drawn[inside].all() and not drawn[outside].any()


def test_a_map_too_large_to_rasterise_is_a_user_error():
    huge = straight_road(length=20_000.0)
    wide = RoadGeometry(**{**huge.__dict__, "bounds": (0.0, 0.0, 20_000.0, 20_000.0)})
    with pytest.raises(UserError, match="too large to rasterise"):
        RoadCanvas(wide, 4.0)


def test_no_agents_no_observations():
    state = world([[50.0, 0.0], [60.0, 0.0]], agents=())
    for setting in ("local", "oracle", "full"):
        assert BevObserver(BevFrame(), setting).observe(state) == {}


@pytest.mark.parametrize("speed", [0.0, 0.2, 2.0, 7.5, 15.0, 20.0])
def test_speed_gauge_fills_the_share_of_its_channel_that_the_speed_is_of_the_top_speed(speed):
    state = world([[50.0, 0.0]])
    state = WorldState(**{**state.__dict__, "speed": np.array([speed])})
    gauge = _full(state)[0][CHANNEL_INDEX["ego_speed"]] > 0  # 128 x 128
    share = min(speed / SPEED_GAUGE_FULL, 1.0)
    assert gauge.sum() == round(share * gauge.size)
    assert gauge.reshape(-1)[gauge.size - gauge.sum() :].all()  # from the bottom row up
    if speed == 0.2:  # one step of full acceleration from rest: dozens of pixels
        assert gauge.sum() > 200
