import numpy as np

from callwm.config import RewardConfig
from callwm.sim.reward import TERMS, reward_terms


def terms(**kw):
    base = dict(
        ttc=np.array([10.0]), accel=np.array([0.0]), prev_accel=np.array([0.0]),
        speed=np.array([5.0]), leader_gap=np.array([np.inf]), heading_error=np.array([0.0]),
        progress=np.array([0.8]), route_distance=np.array([0.0]),
        collided=np.array([False]), offroad=np.array([False]),
    )  # fmt: skip
    base.update({k: np.array([v]) for k, v in kw.items()})
    return {k: float(v[0]) for k, v in reward_terms(RewardConfig(), 0.1, **base).items()}


def test_every_term_is_reported_and_the_ideal_step_only_pays_time():
    t = terms()
    assert set(t) == set(TERMS)
    cfg = RewardConfig()
    assert np.isclose(t["target"], cfg.target) and np.isclose(t["time"], -cfg.time)
    assert all(
        t[k] == 0 for k in ("safety", "comfort", "velocity", "orientation", "collision", "offroad")
    )


def test_each_term_responds_to_its_cause():
    cfg = RewardConfig()
    assert np.isclose(terms(ttc=1.5)["safety"], -0.5 * cfg.safety)  # threshold 3 s
    assert np.isclose(terms(accel=2.0, prev_accel=-2.0)["comfort"], -cfg.comfort)
    # speeding only counts while the leader is too close
    assert terms(speed=7.5)["velocity"] == 0
    assert np.isclose(terms(speed=7.5, leader_gap=5.0)["velocity"], -0.5 * cfg.velocity)
    assert np.isclose(terms(heading_error=np.pi / 2)["orientation"], -0.5 * cfg.orientation)
    assert np.isclose(terms(progress=0.0, route_distance=1.0)["target"], -0.5 * cfg.target)
    assert terms(collided=True)["collision"] == -cfg.collision
    assert terms(offroad=True)["offroad"] == -cfg.offroad
