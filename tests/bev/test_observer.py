import numpy as np
import pytest
from scenes import CAR, TRUCK, world
from test_visibility import _random_traffic

from callwm.bev.frame import CHANNEL_INDEX, BevFrame
from callwm.bev.observer import BevObserver, make_observer
from callwm.bev.visibility import Sensor
from callwm.config import load_config
from callwm.errors import UserError

SEEN, SHARED = CHANNEL_INDEX["seen"], CHANNEL_INDEX["shared"]
INTENT = CHANNEL_INDEX["intentions"]


def _hidden_car_scene():
    """Ego, a truck ahead hiding a car, and a connected car in the next lane that sees it."""
    return world([[50.0, 0.0], [60.0, 0.0], [68.0, 0.0], [62.0, 3.5]], size=[CAR, TRUCK, CAR, CAR])


def _vehicles(rasters):
    return (rasters[:, SEEN] > 0) | (rasters[:, SHARED] > 0)


def test_oracle_shares_what_a_connected_neighbour_sees():
    state = _hidden_car_scene()
    local = BevObserver(BevFrame(), "local").batch(state)
    oracle = BevObserver(BevFrame(), "oracle").batch(state)
    assert local.seen[0].tolist() == [False, True, False, True]
    assert oracle.shared[0].tolist() == [False, False, True, False]  # the hidden car
    # it is drawn in the shared channel only, and the neighbour's intention is drawn
    r = oracle.rasters[0]
    assert r[SHARED].any() and not local.rasters[0, SHARED].any()
    assert not (r[SHARED] & r[SEEN]).any()
    assert oracle.intentions[0].tolist() == [False, True, True, True]
    assert r[INTENT].any()


def test_oracle_shares_nothing_beyond_range_or_without_connection():
    state = _hidden_car_scene()
    short = BevObserver(BevFrame(), "oracle", start_range=5.0)
    assert not short.batch(_hidden_car_scene()).shared.any()
    cut = BevObserver(BevFrame(), "oracle")
    cut_state = world(
        state.pos, size=state.size, connected=[True, False, False, False]
    )  # nobody else can send
    assert not cut.batch(cut_state).shared.any()
    per_agent = BevObserver(BevFrame(), "oracle", start_range=5.0)
    per_agent.listening.set(
        np.array([100]), np.array([30.0]), 5.0
    )  # the ego's own range, from a range policy
    assert per_agent.batch(_hidden_car_scene()).shared[0, 2]


def test_full_contains_oracle_contains_local_on_vehicle_channels():
    rng = np.random.default_rng(3)
    for _ in range(3):
        state = _random_traffic(rng, n=60)
        some = (rng.random(state.n) < 0.2) | state.is_agent  # a fifth of the traffic talks
        state = type(state)(**{**state.__dict__, "is_connected": some})
        views = {
            s: BevObserver(BevFrame(), s).batch(state).rasters for s in ("local", "oracle", "full")
        }
        local, oracle, full = (_vehicles(views[s]) for s in ("local", "oracle", "full"))
        assert (oracle >= local).all() and (full >= oracle).all()
        assert (oracle > local).any() and (full > oracle).any()  # each adds something here
        for s in ("local", "oracle"):  # the road and the ego do not depend on the setting
            assert np.array_equal(views[s][:, :4], views["full"][:, :4])


def test_full_nowp_is_full_without_the_intentions():
    state = _random_traffic(np.random.default_rng(5), n=60)
    full = BevObserver(BevFrame(), "full").batch(state)
    nowp = BevObserver(BevFrame(), "full_nowp").batch(state)
    assert np.array_equal(nowp.seen, full.seen) and np.array_equal(nowp.shared, full.shared)
    others = [c for c in range(full.rasters.shape[1]) if c != INTENT]
    assert np.array_equal(nowp.rasters[:, others], full.rasters[:, others])  # shared too
    assert full.rasters[:, INTENT].any() and not nowp.rasters[:, INTENT].any()
    assert not nowp.intentions.any()


def test_fused_channels_come_from_outside():
    state = _hidden_car_scene()

    def fusion(st, rows, rasters, ranges):
        assert rows.tolist() == [0] and rasters.shape == (1, 8, 128, 128)
        assert ranges.tolist() == [7.0]  # each agent receives over its listening range
        rasters[:, SHARED, :, :] = 255  # a decoder that says "vehicles everywhere"
        rasters[:, INTENT, 10:12, :] = 255

    r = BevObserver(BevFrame(), "lsi", start_range=7.0, fusion=fusion).observe(state)[100]
    # shared keeps only what is not seen directly
    assert np.array_equal(r[SHARED] > 0, r[SEEN] == 0)
    assert r[INTENT, 10:12].all() and not r[INTENT, 12:].any()
    with pytest.raises(UserError, match="needs a fusion"):
        BevObserver(BevFrame(), "lss")
    with pytest.raises(UserError, match="unknown setting"):
        BevObserver(BevFrame(), "telepathy")


def test_observer_from_config_fits_its_space():
    cfg = load_config("smoke", overrides=["setting=oracle", "bev.fov_deg=360"])
    obs = make_observer(cfg)
    state = world([[50.0, 0.0], [40.0, 0.0], [60.0, 3.5]], agents=(0, 2))
    out = obs.observe(state)
    assert sorted(out) == [100, 102]
    assert all(obs.observation_space().contains(o) for o in out.values())
    assert out[100].shape == (8, 64, 64)
    assert set(np.unique(out[100]).tolist()) == {0, 255}
    assert obs.batch(state).seen[0, 1]  # 360 degrees: the car behind is seen


def test_recursive_visibility_follows_relays():
    # sensors and radios reach 10 m: ego E hears A, A hears B, only B sees car C
    state = world(
        [[50.0, 0.0], [57.0, 0.0], [66.0, 0.0], [66.0, 9.0]],
        connected=[True, True, True, False],
    )
    near_only = Sensor(range=10.0, fov=2 * np.pi, occlusion=False)
    one = BevObserver(BevFrame(), "oracle", near_only, start_range=10.0).batch(state)
    two = BevObserver(BevFrame(), "oracle", near_only, start_range=10.0, hops=2).batch(state)
    assert one.seen[0].tolist() == [False, True, False, False]
    assert one.shared[0].tolist() == [False, False, True, False]  # what A sees: B
    assert two.shared[0].tolist() == [False, False, True, True]  # and what B sees: C
    assert one.intentions[0].tolist() == [False, True, False, False]
    assert two.intentions[0].tolist() == [False, True, True, False]
    drawn = two.rasters[0, SHARED] & ~one.rasters[0, SHARED]
    rows, cols = np.nonzero(drawn)  # C, 16 m ahead and 9 m left: centre (u, v) = (28, 16)
    assert abs(rows.mean() - 15.5) < 1 and abs(cols.mean() - 27.5) < 1
    with pytest.raises(UserError, match="oracle_hops"):
        BevObserver(BevFrame(), "oracle", hops=0)
