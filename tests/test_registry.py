"""The plug-in registries: a name is registered once, an unknown one is a one-line error
listing the registered names, and a plug-in registered from user code is what a config
naming it gets."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from callwm.comm.ranges import RangePolicy
from callwm.config import load_config
from callwm.errors import ConfigError
from callwm.layout import RunDir
from callwm.registry import AGENTS, MAP_GENERATORS, RANGE_POLICIES, Registry


def test_a_name_is_registered_once():
    registry = Registry("widget", "sim.widget", "register_widget")
    registry.register("a", 1)
    with pytest.raises(ValueError, match="widget 'a' is already registered"):
        registry.register("a", 2)
    assert registry["a"] == 1 and list(registry) == ["a"]
    with pytest.raises(ValueError, match="range policy 'call' is already registered"):
        RANGE_POLICIES.register("call", RangePolicy)  # a built-in name too


@pytest.mark.parametrize(
    "registry, builtins",
    [
        (AGENTS, ["dreamerv3"]),
        (RANGE_POLICIES, ["none", "all", "fixed", "call"]),
        (MAP_GENERATORS, ["four_lane", "two_lane", "crossroad"]),
    ],
)
def test_an_unknown_name_is_one_line_listing_the_names(registry, builtins):
    assert list(registry)[: len(builtins)] == builtins
    with pytest.raises(ConfigError) as info:
        registry["nosuch"]
    message = str(info.value)
    assert "\n" not in message and f"{registry.key}='nosuch'" in message
    assert all(repr(name) in message for name in builtins)
    assert message.endswith(f"{registry.adds} adds one")


@pytest.mark.parametrize(
    "key, name, kind",
    [
        ("comm.policy", "wide", "range policy"),
        ("model.agent", "nope", "agent"),
        ("setting", "x", "setting"),
    ],
)
def test_config_validation_refuses_an_unregistered_plugin(key, name, kind):
    with pytest.raises(ConfigError) as info:
        load_config("smoke", overrides=[f"{key}={name}"])
    assert str(info.value).startswith(f"unknown {kind} {key}='{name}'; registered: '")


def test_validating_a_config_imports_no_torch():
    """model.agent is checked without building (or importing) the agent's model."""
    code = "import sys; from callwm.config import load_config; load_config('smoke'); "
    code += "print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


class HalvingRange(RangePolicy):
    """Starts at range_max and halves at every observed step."""

    name = "halving"

    @classmethod
    def reach(cls, cfg):
        return cfg.range_max

    def observe(self, errors):
        self._ranges = self._ranges / 2


@pytest.fixture
def halving():
    RANGE_POLICIES.register(HalvingRange.name, HalvingRange)
    yield
    del RANGE_POLICIES[HalvingRange.name]


@pytest.mark.slow
def test_a_range_policy_registered_in_user_code_is_validated_and_trained_with(tmp_path, halving):
    cfg = load_config("smoke", overrides=["setting=lsi", "comm.policy=halving"])
    from callwm.marl.train import train

    run = RunDir(train(cfg, out=tmp_path / "run"))
    saved = json.loads(run.ranges.read_text())
    assert saved["policy"] == "halving"
    # smoke observes errors from step 21 to 60: 40 halvings of range_max
    assert np.allclose(saved["ranges"], cfg.comm.range_max / 2**40)


class Sentinel:
    """Stands for an agent: what its factory was given."""

    def __init__(self, cfg, seed, world_model=None):
        self.cfg, self.seed, self.world_model = cfg, seed, world_model


@pytest.fixture
def sentinel_agents():
    AGENTS.register("sentinel", Sentinel)
    AGENTS.register("fixed_model", lambda cfg, seed: Sentinel(cfg, seed))
    yield
    del AGENTS["sentinel"], AGENTS["fixed_model"]


def test_an_agent_registered_in_user_code_is_built_by_make_trainer(sentinel_agents):
    from callwm.marl.runtime import make_trainer

    cfg = load_config("smoke", overrides=["model.agent=sentinel"])
    agent = make_trainer(cfg, seed=7)
    assert isinstance(agent, Sentinel) and agent.seed == 7 and agent.world_model is None
    assert make_trainer(cfg, seed=7, world_model=dict).world_model is dict
    other = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, agent="fixed_model"))
    with pytest.raises(TypeError, match="agent 'fixed_model' takes no world_model"):
        make_trainer(other, seed=0, world_model=dict)
