import numpy as np
import pytest

from callwm.comm.error import bev_error, latent_error
from callwm.comm.ranges import RangePolicy
from callwm.config import CommConfig
from callwm.errors import UserError


def run(cfg, errors):
    policy = RangePolicy(cfg)
    ids = np.arange(100, 100 + errors.shape[1])
    return np.array([policy.observe(ids, e) for e in errors])


def test_call_widens_by_step_when_window_error_exceeds_c():
    cfg = CommConfig(
        policy="call", range_init=5, range_step=5, range_max=20, c=45, window=3, eval_every=4
    )
    # agent 0 errs high throughout, agent 1 low, agent 2 only in the last 3 steps of each block
    steps = 16
    e = np.zeros((steps, 3))
    e[:, 0] = 60
    e[:, 1] = 10
    e[:, 2] = np.where(np.arange(steps) % 4 == 0, 0, 100)  # window mean 100 at each decision
    r = run(cfg, e)
    assert r[:3].tolist() == [[5, 5, 5]] * 3  # no decision before eval_every steps
    assert r[3].tolist() == [10, 5, 10]
    assert r[7].tolist() == [15, 5, 15]
    assert r[15].tolist() == [20, 5, 20]  # capped at r_max
    assert r[:, 1].max() == 5


def test_call_uses_only_the_last_k_steps():
    cfg = CommConfig(policy="call", range_init=5, c=45, window=2, eval_every=5)
    e = np.array([[100], [100], [100], [0], [0]], float)  # high error left the window
    assert run(cfg, e)[-1].tolist() == [5]
    e = np.array([[0], [0], [0], [0], [100]], float)  # mean of last two = 50 > 45
    assert run(cfg, e)[-1].tolist() == [10]


def test_narrowing_is_off_by_default_and_stops_at_range_init():
    e = np.concatenate([np.full((4, 1), 90.0), np.full((12, 1), 1.0)])
    base = dict(policy="call", range_init=5, c=45, window=2, eval_every=2)
    assert run(CommConfig(**base), e)[-1].tolist() == [15]
    r = run(CommConfig(**base, narrow_below=5.0), e)
    assert r[3].tolist() == [15] and r[5].tolist() == [10] and r[-1].tolist() == [5]


@pytest.mark.parametrize("policy,expected", [("none", -np.inf), ("all", np.inf), ("fixed", 30.0)])
def test_static_policies(policy, expected):
    assert RangePolicy(CommConfig(policy=policy, fixed_range=30.0)).reach == expected
    r = run(CommConfig(policy=policy, fixed_range=30.0, eval_every=1, c=0), np.full((3, 2), 99.0))
    assert (r == expected).all()


def test_latent_error_counts_wrong_categories_and_waypoint_cells():
    z_true = np.array([[0, 1, 2]])
    z_pred = np.eye(4)[[[0, 1, 3]]]  # one wrong category -> 2
    w_true = np.array([[[10, 10], [20, 20]]])
    w_pred = np.array([[[13, 14], [99, 99]]])  # 3-4-5 triangle -> 25; second slot invalid
    valid = np.array([[True, False]])
    assert np.isclose(latent_error(z_pred, z_true, w_pred, w_true, valid)[0], np.sqrt(27))


def test_bev_error_is_mean_abs_on_0_255():
    a = np.zeros((2, 7, 8, 8), np.uint8)
    b = a.copy()
    b[1, 0, :4] = 255  # half of one channel
    assert np.allclose(bev_error(a, b), [0, 255 / 2 / 7])


@pytest.mark.parametrize(
    "bad", [dict(window=0), dict(eval_every=0), dict(range_init=70.0), dict(range_step=0.0)]
)
def test_bad_range_settings_are_user_errors(bad):
    with pytest.raises(UserError, match="comm"):
        RangePolicy(CommConfig(**bad))


def test_agents_joining_later_keep_their_own_window_and_clock():
    cfg = CommConfig(policy="call", range_init=5, c=45, window=2, eval_every=2)
    policy = RangePolicy(cfg)
    policy.observe(np.array([1]), np.array([90.0]))
    # agent 2 joins at the second step; agent 1 decides now, agent 2 one step later
    assert policy.observe(np.array([2, 1]), np.array([90.0, 90.0])).tolist() == [5, 10]
    assert policy.observe(np.array([2]), np.array([90.0])).tolist() == [10]
    assert policy.ranges(np.array([1, 2, 3])).tolist() == [10, 10, 5]  # 3: new, at r_init
    policy.reset()
    assert policy.ranges(np.array([1])).tolist() == [5]


def test_call_reach_is_range_max():
    assert RangePolicy(CommConfig(policy="call", range_max=60.0)).reach == 60.0
