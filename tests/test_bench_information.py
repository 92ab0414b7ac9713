"""callwm bench information: the scripted driver per setting, with 95 % intervals, and
the info preset it chose."""

import json

from callwm.cli import main
from callwm.config import load_config
from callwm.marl import scripted


def test_bench_information_prints_each_setting_with_intervals(capsys):
    args = ["bench", "information", "--preset", "smoke", "--steps", "40", "--json"]
    assert main(["-q", *args, "--seeds", "0,1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["settings"]) == {"local", "oracle", "full"} and out["seeds"] == [0, 1]
    for setting in out["settings"].values():
        assert setting["agent_steps"] == 2 * 40 * 2  # two agents, two seeds
        for key in ("success_rate", "collision_rate", "avg_return"):
            iv = setting[key]
            assert iv["low"] <= iv["mean"] <= iv["high"]
        assert 0.0 <= setting["success_rate"]["mean"] <= 100.0
    gain = out["differences"]["full-local"]["success_rate"]
    assert gain["low"] <= gain["mean"] <= gain["high"]
    assert "/" not in json.dumps({k: v for k, v in out.items() if k != "command"})


def test_bench_information_refuses_bad_input_in_one_line(capsys):
    base = ["bench", "information", "--preset", "smoke", "--steps", "5"]
    for extra, words in ((["--settings", "lsi"], "trained world model"),
                         (["--seeds", "0,x"], "--seeds"), (["--steps", "0"], "--steps")):  # fmt: skip
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0] and "Traceback" not in err[0]


def test_info_preset_shows_what_comes_up_behind():
    cfg = load_config("info")
    assert cfg.eval.steps >= 3200 and len(cfg.seeds) >= 3
    behind = cfg.bev.ego_offset - scripted.EGO_HALF_LENGTH
    ahead = cfg.bev.meters - cfg.bev.ego_offset - scripted.EGO_HALF_LENGTH
    # a car behind in the target lane is in the window before it is MIN_BEHIND m away,
    # with room for the frames that measure how fast it closes in
    assert behind >= scripted.MIN_BEHIND + 10.0
    # and the agent sees as far ahead as it needs to stop from its top speed
    assert ahead >= scripted._stop(cfg.sim.agent_max_speed)
    assert cfg.sim.agent_max_speed < 13.89  # slower than the road's traffic
    assert cfg.sim.lane_changes >= 4 and cfg.bev.fov_deg < 180.0  # nothing behind is seen
