"""A second agent behind the seam, not DreamerV3: a tiny linear world model (pooled
pixels -> a few categorical latents, a tanh recurrence, a linear decoder) and a linear
softmax policy, run end to end through ``train`` and ``evaluate`` by ``model.agent``, and
as one agent group beside DreamerV3 (``model.groups``)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn
from torch.nn import functional as F

from callwm.bev.frame import CHANNELS
from callwm.config import with_overrides
from callwm.dreamer.protocol import AgentProtocol, Latent, State, WorldModelProtocol
from callwm.errors import UserError
from callwm.marl.evaluate import evaluate, trained_agents
from callwm.marl.train import train
from callwm.registry import AGENTS
from callwm.sim.dynamics import ACTIONS

POOL = 4  # the tiny model sees the BEV pooled to 4 x 4 pixels per channel


class TinyWorldModel(nn.Module):
    def __init__(self, channels: int, image: int, actions: int):
        super().__init__()
        self.channels, self.image, self.actions = channels, image, actions
        self.latent = Latent(stoch=4, classes=4, deter=8)
        s, k, d = self.latent.stoch, self.latent.classes, self.latent.deter
        self.enc = nn.Linear(channels * POOL * POOL, s * k)
        self.prior = nn.Linear(d, s * k)
        self.rec = nn.Linear(d + s * k + actions, d)
        self.dec = nn.Linear(d + s * k, channels * POOL * POOL)

    @property
    def device(self) -> torch.device:
        return self.enc.weight.device

    def _logp(self, logits: torch.Tensor) -> torch.Tensor:
        return logits.view(-1, self.latent.stoch, self.latent.classes).log_softmax(-1)

    def _one_hot(self, idx: torch.Tensor) -> torch.Tensor:
        return F.one_hot(idx.long(), self.latent.classes).float()

    def initial(self, batch: int) -> State:
        z = self._one_hot(torch.zeros(batch, self.latent.stoch))
        return State(torch.zeros(batch, self.latent.deter), z)

    def posterior_logp(self, obs: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        pooled = F.adaptive_avg_pool2d(obs.float() / 255.0, POOL).flatten(1)
        return self._logp(self.enc(pooled))

    def prior_logp(self, h: torch.Tensor) -> torch.Tensor:
        return self._logp(self.prior(h))

    def recurrent(self, h: torch.Tensor, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        a = F.one_hot(action.long(), self.actions).float()
        return torch.tanh(self.rec(torch.cat([h, self._one_hot(z).flatten(1), a], -1)))

    def step(self, obs, prev_state, prev_action, is_first, sample=True, generator=None):
        keep = (~is_first.bool()).float()[:, None]
        h = self.recurrent(prev_state.h * keep, prev_state.z_indices, prev_action)
        return State(h, self._one_hot(self.posterior_logp(obs, h).argmax(-1)))

    def decode(self, z: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        if not z.is_floating_point():
            z = self._one_hot(z)
        lead = h.shape[:-1]
        small = self.dec(torch.cat([h, z.flatten(-2)], -1))
        small = small.reshape(-1, self.channels, POOL, POOL)
        up = F.interpolate(small, size=(self.image, self.image), mode="nearest")
        return up.reshape(*lead, self.channels, self.image, self.image)

    def _filter(self, obs, prev_action, is_first) -> tuple[list[State], list[torch.Tensor]]:
        state, states, one_step = self.initial(obs.shape[0]), [], []
        for t in range(obs.shape[1]):
            keep = (~is_first[:, t].bool()).float()[:, None]
            h = self.recurrent(state.h * keep, state.z_indices, prev_action[:, t])
            prior = self._one_hot(self.prior_logp(h).argmax(-1))
            one_step.append(torch.sigmoid(self.decode(prior, h)))
            state = State(h, self._one_hot(self.posterior_logp(obs[:, t], h).argmax(-1)))
            states.append(state)
        return states, one_step

    def open_loop(self, obs, prev_action, is_first, future_action, sample=False, generator=None):
        states, _ = self._filter(obs, prev_action, is_first)
        context = state = states[-1]
        hs, zs = [], []
        for k in range(future_action.shape[1]):
            h = self.recurrent(state.h, state.z_indices, future_action[:, k])
            state = State(h, self._one_hot(self.prior_logp(h).argmax(-1)))
            hs.append(state.h)
            zs.append(state.z)
        h, z = torch.stack(hs, 1), torch.stack(zs, 1)
        return {
            "image": torch.sigmoid(self.decode(z, h)),
            "z": z.argmax(-1),
            "h": h,
            "context_z": context.z_indices,
            "context_h": context.h,
        }

    def filter_frames(self, obs, prev_action, is_first):
        states, one_step = self._filter(obs, prev_action, is_first)
        return {
            "z": torch.stack([s.z_indices for s in states], 1),
            "one_step": torch.stack(one_step, 1),
        }


class TinyAgent:
    """Learns only to reconstruct what it sees (one Adam step per update); acts by a
    linear softmax over its latent state."""

    def __init__(self, cfg, seed: int):
        torch.manual_seed(seed)
        self.wm = TinyWorldModel(len(CHANNELS), cfg.model.image, len(ACTIONS))
        d, s, k = self.wm.latent.deter, self.wm.latent.stoch, self.wm.latent.classes
        self.policy = nn.Linear(d + s * k, len(ACTIONS))
        self.opt = torch.optim.Adam([*self.wm.parameters(), *self.policy.parameters()], 1e-3)
        self.device, self.updates = torch.device("cpu"), 0
        self.generator = torch.Generator().manual_seed(seed)

    def policy_step(self, obs, state, prev_action, is_first, sample=True):
        obs, prev = torch.as_tensor(obs), torch.as_tensor(prev_action)
        first = torch.as_tensor(is_first)
        with torch.no_grad():
            if state is None:
                state = self.wm.initial(obs.shape[0])
            state = self.wm.step(obs, state, prev, first)
            logits = self.policy(state.feat())
            if sample:
                action = torch.multinomial(logits.softmax(-1), 1, generator=self.generator)[:, 0]
            else:
                action = logits.argmax(-1)
        return action, state

    def update(self, batch, behavior=True):
        image = torch.as_tensor(batch["image"])  # (B, T, C, H, W)
        frames = image.flatten(0, 1)
        h = torch.zeros(frames.shape[0], self.wm.latent.deter)
        z = self.wm._one_hot(self.wm.posterior_logp(frames, h).argmax(-1))
        loss = F.binary_cross_entropy_with_logits(self.wm.decode(z, h), frames.float() / 255.0)
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self.updates += 1
        return {"tiny/recon": float(loss.detach())}

    def weights(self):
        return {"wm": self.wm.state_dict(), "policy": self.policy.state_dict()}

    def load_weights(self, weights):
        self.wm.load_state_dict(weights["wm"])
        self.policy.load_state_dict(weights["policy"])

    def save(self, path):
        torch.save({**self.weights(), "updates": self.updates}, path)
        return Path(path)

    def load(self, path):
        if not Path(path).is_file():
            raise UserError(f"checkpoint '{path}' not found")
        saved = torch.load(path, weights_only=True)
        self.load_weights(saved)
        self.updates = saved["updates"]


@pytest.fixture
def tiny_agent():
    AGENTS.register("tiny", TinyAgent)
    yield
    del AGENTS["tiny"]


def test_the_tiny_agent_satisfies_both_protocols(smoke_cfg):
    agent = TinyAgent(smoke_cfg, seed=0)
    assert isinstance(agent, AgentProtocol) and isinstance(agent.wm, WorldModelProtocol)


@pytest.mark.slow
@pytest.mark.parametrize("setting", ["local", "lsi"])
def test_a_second_agent_trains_and_evaluates_through_the_seam(
    smoke_cfg, tmp_path, tiny_agent, setting
):
    model = dataclasses.replace(smoke_cfg.model, agent="tiny")
    cfg = dataclasses.replace(smoke_cfg, setting=setting, model=model)
    run = train(cfg, out=tmp_path / "run")
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["updates"] > 0 and np.isfinite(summary["tiny/recon"])
    metrics = json.loads((evaluate(run) / "metrics.json").read_text())
    assert 0 <= metrics["success_rate"] <= 100 and 0 <= metrics["latent_accuracy@5"] <= 100
    if setting == "lsi":  # its messages carry the tiny latent: 4 indices and h of 8
        assert metrics["bandwidth_mb"] > 0


def test_a_group_of_the_second_agent_trains_beside_dreamerv3(smoke_cfg, tmp_path, tiny_agent):
    cfg = with_overrides(smoke_cfg, ["model.groups=[{agents: 1}, {agents: 1, agent: tiny}]"])
    run = train(cfg, out=tmp_path / "run")
    summary = json.loads((run / "train_summary.json").read_text())
    assert np.isfinite(summary["g0/wm/loss"]) and np.isfinite(summary["g1/tiny/recon"])
    dreamer, tiny = trained_agents(run, cfg)
    assert isinstance(tiny, TinyAgent) and not isinstance(dreamer, TinyAgent)
    assert dreamer.updates > 0 and tiny.updates > 0


def test_an_unregistered_agent_is_a_one_line_error(smoke_cfg, tmp_path):
    cfg = dataclasses.replace(smoke_cfg, model=dataclasses.replace(smoke_cfg.model, agent="nope"))
    with pytest.raises(
        UserError, match="unknown agent model.agent='nope'; registered: 'dreamerv3'"
    ):
        train(cfg, out=tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_an_agent_without_a_data_parallel_update_refuses_learners(smoke_cfg, tmp_path, tiny_agent):
    cfg = with_overrides(smoke_cfg, ["model.agent=tiny", "train.learners=2"])
    with pytest.raises(UserError, match="'tiny' has no data-parallel update"):
        train(cfg, out=tmp_path / "run")
    assert not (tmp_path / "run").exists()
