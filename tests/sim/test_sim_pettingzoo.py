"""PettingZoo's own tests through the entry points of ``callwm.sim.traffic_v0``."""

import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
from pettingzoo.test import max_cycles_test, render_test

import callwm.sim.traffic_v0 as traffic_v0
from callwm.config import SimConfig


def test_max_cycles_test_passes_through_parallel_env_and_env():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "libsumo already runs", RuntimeWarning)
        max_cycles_test(traffic_v0)  # the default road as a fixed cohort, 4 steps


def test_max_cycles_sets_the_time_limit_of_a_given_config():
    env = traffic_v0.parallel_env(SimConfig(vehicles=20, agents=2), max_cycles=3)
    try:
        env.reset(seed=0)
        assert env.cfg.max_steps == 3 and env.cfg.respawn
        for _ in range(3):
            _, _, _, trunc, _ = env.step(dict.fromkeys(env.agents, 7))
        assert env.agents == [] and all(trunc.values())
    finally:
        env.close()


def test_render_test_passes_and_human_mode_without_a_display_says_so(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "libsumo already runs", RuntimeWarning)
        warnings.filterwarnings("ignore", "render_mode='human' has no display")
        render_test(traffic_v0.env)
    cfg = SimConfig(vehicles=20, agents=2, respawn=False)
    with pytest.warns(UserWarning, match="render_mode='human' has no display here"):
        env = traffic_v0.parallel_env(cfg, render_mode="human")
    try:
        env.reset(seed=0)
        assert env.render() is None
    finally:
        env.close()
    env = traffic_v0.env(config=cfg, render_mode="rgb_array")
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (300, 600, 3) and frame.dtype == np.uint8 and frame.any()
    finally:
        env.close()


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="needs xvfb-run for a display")
def test_human_mode_shows_the_frames_in_a_window_on_a_display():
    code = (
        "import warnings; warnings.simplefilter('error', UserWarning)\n"
        "import matplotlib.pyplot as plt\n"
        "from callwm.config import SimConfig\n"
        "import callwm.sim.traffic_v0 as t\n"
        "env = t.parallel_env(SimConfig(vehicles=20, agents=2, respawn=False), render_mode='human')\n"
        "env.reset(seed=0)\n"
        "shown = [env.render() for _ in range(3)]\n"
        "w = env._window\n"
        "print(shown == [None] * 3, plt.fignum_exists(w._fig.number), w._image.get_array().shape)\n"
        "env.close()\n"
    )
    proc = subprocess.run(
        ["xvfb-run", "-a", sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "True True (300, 600, 3)"
