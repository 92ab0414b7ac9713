"""With perfect decoding, latent fusion must reproduce the BEV package's oracle view."""

import numpy as np
import pytest

from callwm.bev.frame import CHANNEL_INDEX, BevFrame
from callwm.bev.observer import make_observer
from callwm.bev.raster import Rasteriser
from callwm.bev.road import RoadCanvas
from callwm.bev.visibility import Sensor, visible
from callwm.comm.link import V2VLink
from callwm.comm.message import LatentFormat
from callwm.config import load_config

SHARED, INTENT, EGO, SEEN = (CHANNEL_INDEX[c] for c in ("shared", "intentions", "ego", "seen"))
FMT = LatentFormat(deter=8, max_waypoints=10)


def traffic(state_factory, road, seed, t=0):
    rng = np.random.default_rng(seed)
    n = 40
    x = np.sort(rng.uniform(20, 260, n))
    lane = rng.integers(0, 3, n) * 3.5
    s = state_factory(np.column_stack([x + t, lane]), agents=(5, 15, 25, 35), step=t, waypoints=10)
    return s.__class__(**{**s.__dict__, "road": road})


def oracle_layers(state, frame):
    """Each vehicle's true local view of vehicles (itself and what it sees), (N, S, S)."""
    raster = Rasteriser(frame, RoadCanvas(state.road, frame.ppm))
    rows = np.arange(state.n)
    none = np.zeros((state.n, state.n), bool)
    views = raster.render(state, rows, visible(state, rows, Sensor()), none, none)
    return np.maximum(views[:, EGO], views[:, SEEN])


def run(state_factory, road, drop, steps=6, seed=0):
    cfg = load_config(
        "smoke", overrides=["setting=oracle", "comm.policy=fixed", "comm.fixed_range=20"]
    )
    frame = BevFrame(size=cfg.bev.size, meters=cfg.bev.meters, ego_offset=cfg.bev.ego_offset)
    oracle = make_observer(cfg)
    local = make_observer(load_config("smoke", overrides=["setting=local"]))
    cfg.comm.drop_prob = drop
    cfg.comm.h_wire = "full"  # each message's latent names its sender: no h to roll
    link = V2VLink(cfg.comm, frame, FMT, np.random.default_rng(seed), True)
    hits = truth = drawn = 0
    for t in range(steps):
        s = traffic(state_factory, road, seed, t)
        layers = oracle_layers(s, frame)
        rows = np.flatnonzero(s.is_connected)
        z = np.zeros((len(rows), FMT.groups), np.int64)
        z[:, 0], z[:, 1] = np.divmod(rows, 32)  # the "latent" names the row: perfect decoding
        link.send(s, rows, z, np.zeros((len(rows), FMT.deter), np.float32), np.full(4, 20.0))
        fused = link.deliver(
            s, local.batch(s).rasters, lambda z, h, v=layers: v[z[:, 0] * 32 + z[:, 1]]
        )
        want = oracle.batch(s).rasters[:, SHARED] > 0
        got = fused[:, SHARED] > 0
        hits, truth, drawn = hits + (got & want).sum(), truth + want.sum(), drawn + got.sum()
    return hits / truth, hits / drawn


def test_perfect_decoding_reproduces_the_oracle_shared_channel(state_factory, road):
    recall, precision = run(state_factory, road, drop=0.0)
    assert recall > 0.9 and precision > 0.9


@pytest.mark.parametrize("seed", [0, 1])
def test_thirty_percent_loss_loses_part_of_the_shared_picture(state_factory, road, seed):
    full, _ = run(state_factory, road, drop=0.0, seed=seed)
    recall, precision = run(state_factory, road, drop=0.3, seed=seed)
    assert precision > 0.9  # what arrives is still right
    assert 0.4 * full < recall < full  # and most of it arrives
