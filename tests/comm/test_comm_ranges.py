import json

import numpy as np
import pytest

from callwm.comm.error import bev_error, kl_error, latent_error
from callwm.comm.ranges import CallRange, NarrowingCallRange, make_range_policy
from callwm.config import CommConfig
from callwm.errors import UserError
from callwm.registry import RANGE_POLICIES


def run(cfg, errors, policy=None):
    policy = policy or make_range_policy(cfg, errors.shape[1])
    out = []
    for e in errors:
        policy.observe(e)
        out.append(policy.ranges())
    return np.array(out)


def test_call_widens_by_step_when_the_window_mean_exceeds_c():
    cfg = CommConfig(policy="call", range_init=5, range_step=5, range_max=20, c=45, eval_every=4)
    steps = 16
    e = np.zeros((steps, 3))
    e[:, 0] = 60  # high throughout
    e[:, 1] = 10  # low throughout
    e[:, 2] = np.where(np.arange(steps) % 4 == 0, 0, 100)  # window mean 75
    r = run(cfg, e)
    assert r[:3].tolist() == [[5, 5, 5]] * 3  # no decision before eval_every steps
    assert r[3].tolist() == [10, 5, 10]
    assert r[7].tolist() == [15, 5, 15]
    assert r[15].tolist() == [20, 5, 20]  # capped at r_max
    assert r[:, 1].max() == 5


def test_the_decision_is_the_mean_over_the_whole_window_ignoring_missing_errors():
    cfg = CommConfig(policy="call", range_init=5, c=45, eval_every=4)
    e = np.array([[100], [np.nan], [0], [0]], float)  # mean of the three seen: 33 < 45
    assert run(cfg, e)[-1].tolist() == [5]
    e = np.array([[100], [np.nan], [np.nan], [0]], float)  # mean 50 > 45
    assert run(cfg, e)[-1].tolist() == [10]
    e = np.full((4, 1), np.nan)  # nothing seen: keep
    assert run(cfg, e)[-1].tolist() == [5]


def test_ranges_survive_episode_resets_and_respawns():
    """A scripted error sequence over three episodes of one slot (a NaN at each episode's
    first step, where nothing was predicted) keeps widening: nothing resets the range."""
    cfg = CommConfig(policy="call", range_init=5, range_max=60, c=1.0, eval_every=3)
    episode = np.array([[np.nan], [2.0], [2.0], [2.0], [2.0], [2.0]])
    r = run(cfg, np.concatenate([episode] * 3))
    widened = np.arange(1, 19) // 3  # one widening at every third step
    assert r[:, 0].tolist() == (5 + 5 * widened).tolist()


def test_population_scope_keeps_one_range_from_every_slots_errors():
    cfg = CommConfig(policy="call", range_init=5, c=45, eval_every=2, range_scope="population")
    e = np.array([[100, 0], [np.nan, 0]])  # pooled mean 33 < 45
    assert run(cfg, e)[-1].tolist() == [5, 5]
    e = np.array([[100, 0], [np.nan, 80]])  # pooled mean 60
    assert run(cfg, e)[-1].tolist() == [10, 10]


def test_narrowing_is_off_by_default_and_stops_at_range_init():
    e = np.concatenate([np.full((4, 1), 90.0), np.full((12, 1), 1.0)])
    base = dict(policy="call", range_init=5, c=45, eval_every=2)
    assert isinstance(make_range_policy(CommConfig(**base), 1), CallRange)
    assert run(CommConfig(**base), e)[-1].tolist() == [15]
    cfg = CommConfig(**base, narrow_below=5.0)
    assert isinstance(make_range_policy(cfg, 1), NarrowingCallRange)
    r = run(cfg, e)
    assert r[3].tolist() == [15] and r[5].tolist() == [10] and r[-1].tolist() == [5]


@pytest.mark.parametrize("policy,expected", [("none", -np.inf), ("all", np.inf), ("fixed", 30.0)])
def test_static_policies(policy, expected):
    cfg = CommConfig(policy=policy, fixed_range=30.0, eval_every=1, c=0)
    assert RANGE_POLICIES[policy].reach(cfg) == expected
    assert (run(cfg, np.full((3, 2), 99.0)) == expected).all()


@pytest.mark.parametrize("policy", ["none", "all", "fixed", "call"])
def test_state_round_trips_bit_for_bit_through_json(policy):
    cfg = CommConfig(policy=policy, c=0.3, eval_every=3)
    rng = np.random.default_rng(0)
    a = make_range_policy(cfg, 4)
    run(cfg, rng.random((7, 4)) * 0.6, a)  # mid-window: sums and clock matter
    b = make_range_policy(cfg, 4)
    b.load_state_dict(json.loads(json.dumps(a.state_dict())))
    assert b.state_dict() == a.state_dict()
    more = rng.random((5, 4)) * 0.6
    assert np.array_equal(run(cfg, more, a), run(cfg, more, b))


def test_loading_another_policys_state_is_a_user_error():
    state = make_range_policy(CommConfig(policy="call"), 4).state_dict()
    with pytest.raises(UserError, match="sim.agents"):
        make_range_policy(CommConfig(policy="call"), 3).load_state_dict(state)
    with pytest.raises(UserError, match="comm.policy"):
        make_range_policy(CommConfig(policy="fixed"), 4).load_state_dict(state)


def test_latent_error_counts_wrong_categories_and_waypoint_cells():
    z_true = np.array([[0, 1, 2]])
    z_pred = np.eye(4)[[[0, 1, 3]]]  # one wrong category -> 2
    w_true = np.array([[[10, 10], [20, 20]]])
    w_pred = np.array([[[13, 14], [99, 99]]])  # 3-4-5 triangle -> 25; second slot invalid
    valid = np.array([[True, False]])
    assert np.isclose(latent_error(z_pred, z_true, w_pred, w_true, valid)[0], np.sqrt(27))


def test_kl_error_is_zero_for_an_exact_prediction_and_in_nats():
    p = np.log(np.array([[[0.5, 0.5], [0.9, 0.1]]]))
    assert np.isclose(kl_error(p, p)[0], 0.0)
    q = np.log(np.array([[[1.0, 1e-300], [0.9, 0.1]]]))  # first latent: certain vs 50/50
    assert np.isclose(kl_error(q, p)[0], np.log(2))


def test_bev_error_is_mean_abs_on_0_255():
    a = np.zeros((2, 7, 8, 8), np.uint8)
    b = a.copy()
    b[1, 0, :4] = 255  # half of one channel
    assert np.allclose(bev_error(a, b), [0, 255 / 2 / 7])


@pytest.mark.parametrize("bad", [dict(eval_every=0), dict(range_init=70.0), dict(range_step=0.0)])
def test_bad_range_settings_are_user_errors(bad):
    with pytest.raises(UserError, match="comm"):
        make_range_policy(CommConfig(**bad), 2)


def test_call_reach_is_range_max():
    assert RANGE_POLICIES["call"].reach(CommConfig(policy="call", range_max=60.0)) == 60.0
