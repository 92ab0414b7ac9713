"""Each model group's learner in its own process (``train.group_actors``).

With ``model.groups`` of several groups, the updates of one group do not depend on any
other's, so they can run side by side: each group's agent learns in a Ray actor of its
own (one CPU, ``model.threads`` where set; one GPU each where the Ray cluster has a GPU
for every group, as the paper trains each agent on its own GPU). The run's process keeps
everything else as it is: the rollout acts with its copy of each group's agent, the
replays stay in it and it samples every batch with the group's own generator, so a run
with group actors makes the same batches and, on the same threads, the same updates as
one without (a test checks the curves are the same).

Each env step, the updates every group owes go to the actors together (in chunks of at
most ``CHUNK`` batches) and the step waits for all of them: the groups' updates overlap
in time while the rollout keeps acting with weights no older than the last step's. The
acting weights come back after every chunk; the whole agent (optimisers, generator)
before a validation, a checkpoint and the end, through the agent's own ``save`` and
``load`` (so any registered agent works). An agent that draws its acting and its
learning noise from one ``torch.Generator`` (``generator``, as DreamerV3's ``Trainer``
does) keeps that one stream: its state goes with each call and comes back.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from callwm.config import Config
from callwm.dreamer.protocol import AgentProtocol
from callwm.errors import UserError
from callwm.marl.ray_session import START_TIMEOUT, ray_session
from callwm.marl.runtime import make_trainer

CHUNK = 16  # batches per call: bounds what one call ships (a batch of quick: ~1 MB)


def agent_bytes(agent: AgentProtocol) -> bytes:
    """Everything ``agent`` needs to go on, as its ``save`` writes it."""
    with tempfile.TemporaryDirectory() as d:
        return Path(agent.save(Path(d) / "agent.pt")).read_bytes()


def load_agent_bytes(agent: AgentProtocol, data: bytes) -> None:
    """Restore ``agent_bytes`` into ``agent``."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "agent.pt"
        path.write_bytes(data)
        agent.load(path)


def noise_of(agent: AgentProtocol) -> torch.Tensor | None:
    """The state of ``agent``'s one noise generator, if it has one."""
    generator = getattr(agent, "generator", None)
    return generator.get_state() if isinstance(generator, torch.Generator) else None


def set_noise(agent: AgentProtocol, state: torch.Tensor | None) -> None:
    if state is not None:
        agent.generator.set_state(state)


class GroupActor:
    """One group's agent, learning; runs as a Ray actor."""

    def __init__(self, cfg: Config, seed: int, state: bytes):
        self.agent = make_trainer(cfg, seed)
        load_agent_bytes(self.agent, state)

    def update(self, batches: list[dict[str, Any]], behavior: list[bool], noise):
        """One update per batch, drawing from the ``noise`` state (None: the actor's own);
        (each update's metrics, the acting weights, updates, the noise state after)."""
        set_noise(self.agent, noise)
        metrics = []
        for batch, flag in zip(batches, behavior, strict=True):
            batch = {k: v.copy() for k, v in batch.items()}  # Ray's arrays are read-only
            metrics.append(self.agent.update(batch, behavior=flag))
        return metrics, self.agent.weights(), self.agent.updates, noise_of(self.agent)

    def state(self) -> bytes:
        return agent_bytes(self.agent)

    def pid(self) -> int:
        return os.getpid()


class GroupActors:
    """The Ray actors of a run's groups, started on the first update from the run
    process's agents as they are then (a resumed run's, restored); a context that owns
    the Ray session (``address``: a cluster to join, else a local Ray)."""

    def __init__(self, cfg: Config, address: str | None = None):
        self.cfg, self.address = cfg, address
        self.ray: Any = None
        self.actors: list[Any] = []
        self.pids: list[int] = []  # the actors' processes, once started
        self._session = None

    def __enter__(self) -> GroupActors:
        self._session = ray_session(self.address, max(len(self.cfg.model.groups), 1))
        self.ray = self._session.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        for actor in self.actors:
            self.ray.kill(actor)
        self.actors = []
        self._session.__exit__(*exc)

    def _start(self, groups) -> None:
        ray, n = self.ray, len(groups)
        gpus = 1 if ray.cluster_resources().get("GPU", 0) >= n else 0
        cpus = max(self.cfg.model.threads, 1)
        remote = ray.remote(GroupActor).options(num_cpus=cpus, num_gpus=gpus)
        self.actors = [
            remote.remote(g.group.cfg, g.group.agent_seed(self.cfg.seed), agent_bytes(g.trainer))
            for g in groups
        ]
        try:
            self.pids = ray.get([a.pid.remote() for a in self.actors], timeout=START_TIMEOUT)
        except ray.exceptions.GetTimeoutError:
            each = f"{cpus} CPU" + (", 1 GPU" if gpus else "")
            raise UserError(
                f"Ray placed no {n} group actors ({each} each) within {START_TIMEOUT:.0f} s; "
                "does the cluster have them?"
            ) from None

    def update(self, groups, owed: list[list[bool]], sample) -> list[list[dict[str, float]]]:
        """Run each group's ``owed`` updates (one ``behavior`` flag each) on its actor,
        the groups side by side, on batches ``sample(group)`` draws here; the run's agents
        take the acting weights after. Returns each group's updates' metrics."""
        if not self.actors:
            self._start(groups)
        out: list[list[dict[str, float]]] = [[] for _ in groups]
        done = [0] * len(groups)
        while any(d < len(f) for d, f in zip(done, owed, strict=True)):
            calls = {}
            for i, (g, flags) in enumerate(zip(groups, owed, strict=True)):
                flags = flags[done[i] : done[i] + CHUNK]
                if flags:
                    batches = [sample(g) for _ in flags]
                    noise = noise_of(g.trainer)
                    calls[i] = self.actors[i].update.remote(batches, flags, noise)
                    done[i] += len(flags)
            for i, (metrics, weights, updates, noise) in zip(
                calls, self.ray.get(list(calls.values())), strict=True
            ):
                agent = groups[i].trainer
                agent.load_weights(weights)
                agent.updates = updates
                set_noise(agent, noise)
                out[i] += metrics
        return out

    def pull(self, groups) -> None:
        """Each actor's whole agent into the run's copy (before it is saved or validated)."""
        if self.actors:
            states = self.ray.get([a.state.remote() for a in self.actors])
            for g, state in zip(groups, states, strict=True):
                noise = noise_of(g.trainer)  # acting here may have drawn from it since
                load_agent_bytes(g.trainer, state)
                set_noise(g.trainer, noise)
