"""Rollouts on Ray: N workers, each one SUMO world (libsumo is one simulation per process)
and a copy of the policy; the learner (``callwm.marl.learner.Learner``) runs in the driver,
in the one training loop (``callwm.marl.loop``), whose source of env steps is ``OnRay``.

The driver keeps one ``collect`` call in flight per worker: the moment a worker's chunk of
env steps arrives it is sent for the next one, and the driver learns from the arrived
chunk while all workers collect. A chunk is replayed into the learner step by step, in the
order the worker recorded it, and each step is counted as the in-process loop counts it,
so the train ratio, the prefill and the log and checkpoint steps keep their meaning;
``train.steps`` counts env steps summed over the workers. Worker w's agent slot s writes
replay stream ``w * agents + s``. World-model and actor weights go to every worker each
``train.broadcast_every`` updates.

A worker that dies (process killed, node lost) loses only the chunk it was collecting:
the driver starts a new worker in its place with the latest weights and a fresh episode,
whose first steps are ``is_first``, so no replayed sequence crosses the restart; the
experience already in the replay is untouched. Restarts are counted in ``dist/restarts``.

Each worker's rollout keeps the communication ranges of its own slots; every chunk
brings their state back, so a checkpoint holds every worker's ranges, a restarted worker
and a resumed run start from them, and worker 0's are saved beside the final model.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from callwm.comm.ranges import RangePolicy
from callwm.config import Config, with_overrides
from callwm.dreamer.protocol import AgentProtocol
from callwm.errors import UserError
from callwm.log import get_logger
from callwm.marl.checkpoints import State, saved_value
from callwm.marl.curriculum import Curriculum
from callwm.marl.learner import Learner
from callwm.marl.learners import Ranks
from callwm.marl.loop import run
from callwm.marl.ray_session import START_TIMEOUT, ray_session
from callwm.marl.rollout import StepLog, Transitions
from callwm.marl.runtime import build_runtime, make_trainers

log = get_logger(__name__)

FAILURES = 3  # a worker slot that dies this many times running without a chunk: give up


@dataclass
class Chunk:
    """k env steps of one worker."""

    transitions: list[list[Transitions]]  # (k,) per env step, its batches in the order made
    logs: list[StepLog]  # (k,)
    version: int  # learner updates behind the weights the chunk was collected with
    seconds: float  # spent collecting
    ranges: dict[str, Any]  # the worker's range policy state at the chunk's end
    link: dict[str, Any] | None  # its V2V link's run clock and sequence numbers (None: no link)

    def steps(self) -> Iterator[tuple[list[Transitions], StepLog]]:
        """Per env step: its transition batches and its log."""
        return zip(self.transitions, self.logs, strict=True)


class RolloutWorker:
    """One SUMO world and a copy of the policy; runs as a Ray actor."""

    def __init__(
        self,
        cfg: Config,
        seed: int,
        ranges: dict[str, Any] | None = None,
        link: dict[str, Any] | None = None,
    ):
        self.rt = build_runtime(cfg, seed=seed)
        if ranges is not None:
            self.rt.rollout.ranges.load_state_dict(ranges)
        if link is not None:  # the slot's clock goes on where its last worker left it
            self.rt.rollout.load_link_state(link)
        self.made: list[Transitions] = []  # the batches of the env step under way
        self.rt.rollout.on_step(self.made.append)
        self.curriculum = Curriculum(cfg)
        self.version = -1

    def pid(self) -> int:
        return os.getpid()

    def set_weights(self, version: int, weights: dict[str, dict[str, Any]]) -> None:
        self.rt.trainer.load_weights(weights)
        self.version = version

    def weights(self) -> dict[str, dict[str, Any]]:
        return self.rt.trainer.weights()

    def collect(self, k: int, random_steps: int, start: int) -> Chunk:
        """k env steps, the first ``random_steps`` of them with random actions (prefill);
        ``start``: the run's step count at the first (the curriculum stage follows it)."""
        t0 = time.perf_counter()
        transitions, logs = [], []
        for i in range(k):
            self.curriculum.apply(start + i, self.rt.rollout)
            logs.append(self.rt.rollout.step(explore=True, random=i < random_steps))
            transitions.append(self.made.copy())
            self.made.clear()
        ranges = self.rt.rollout.ranges.state_dict()
        link = self.rt.rollout.link_state()
        return Chunk(transitions, logs, self.version, time.perf_counter() - t0, ranges, link)


def _start_error(ray, exc: Exception) -> Exception:
    """A worker that could not start (a bad map, say) is an error, not a death to restart."""
    if isinstance(exc, ray.exceptions.RayActorError) and exc.actor_init_failed:
        cause = getattr(exc.args[0], "cause", None) if exc.args else None  # __init__'s error
        if isinstance(cause, UserError):
            return UserError(str(cause))
        return RuntimeError(f"a rollout worker failed to start: {exc}")
    return exc


class WorkerPool:
    """``cfg.train.workers`` RolloutWorker actors, each with at most one chunk in flight.

    A checkpoint part: each worker's latest range policy state and link clock, and the
    restarts so far. ``start`` spawns the workers; the run's step it starts from enters
    their seeds, so a resumed run does not replay the traffic of its first part.
    """

    def __init__(self, ray, cfg: Config):
        self.ray = ray
        self.cfg = with_overrides(cfg, ["model.device=cpu"])  # acting is cheap; GPUs learn
        self.n = cfg.train.workers
        self.start_step = 0
        self.actor_class = ray.remote(RolloutWorker).options(num_cpus=1)
        self.spawned = 0  # workers started so far, restarts included: each its own seed
        self.restarts = 0
        self.failures = np.zeros(self.n, np.int64)  # deaths in a row, per worker slot
        self.weights: tuple[int, Any] | None = None  # (version, object ref)
        self.pending: dict[int, tuple[Any, int]] = {}  # worker -> (chunk ref, k)
        # each worker's latest range policy state (None: the policy's initial ranges)
        self.ranges: list[dict[str, Any] | None] = [None] * self.n
        # and its link's clock: a restarted or resumed worker's never runs back
        self.links: list[dict[str, Any] | None] = [None] * self.n
        self.actors: list[Any] = []

    def state_dict(self) -> dict[str, Any]:
        return {"restarts": self.restarts, "ranges": self.ranges, "links": self.links}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        restarts = saved_value(state, "restarts", int)
        ranges, links = saved_value(state, "ranges", list), saved_value(state, "links", list)
        if len(ranges) != self.n or len(links) != self.n:
            raise UserError(f"'ranges' and 'links' hold other than {self.n} workers' states")
        for r in ranges:
            if r is not None:
                RangePolicy.check_state(r)
        self.restarts, self.ranges, self.links = restarts, ranges, links

    def start(self, step: int) -> None:
        """Spawn the workers for the run's step ``step`` on."""
        self.start_step = step
        self.actors = [self._spawn(w) for w in range(self.n)]
        ray = self.ray
        try:
            ray.get([a.pid.remote() for a in self.actors], timeout=START_TIMEOUT)
        except ray.exceptions.GetTimeoutError:
            self.close()
            raise UserError(
                f"Ray placed no {self.n} rollout workers (1 CPU each) within "
                f"{START_TIMEOUT:.0f} s; does the cluster have the CPUs?"
            ) from None
        except Exception as exc:
            self.close()
            raise _start_error(ray, exc) from None

    def _spawn(self, w: int):
        seq = np.random.SeedSequence([self.cfg.seed, self.start_step, self.spawned])
        self.spawned += 1
        seed = int(seq.generate_state(1)[0] >> 1)
        actor = self.actor_class.remote(self.cfg, seed, self.ranges[w], self.links[w])
        if self.weights is not None:
            actor.set_weights.remote(*self.weights)
        return actor

    def broadcast(self, trainer: AgentProtocol) -> None:
        """Send the learner's weights to every worker (queued behind its current chunk)."""
        self.weights = (trainer.updates, self.ray.put(trainer.weights()))
        for actor in self.actors:
            actor.set_weights.remote(*self.weights)

    def submit(self, w: int, k: int, random_steps: int, start: int) -> None:
        self.pending[w] = (self.actors[w].collect.remote(k, max(random_steps, 0), start), k)

    def next(self) -> tuple[int, Chunk | None, int]:
        """The next chunk to arrive as (worker, chunk, k); chunk is None when its worker
        died, and a new one (with the latest weights) already stands in its place."""
        by_ref = {ref: w for w, (ref, _) in self.pending.items()}
        [ready], _ = self.ray.wait(list(by_ref), num_returns=1)
        w = by_ref[ready]
        _, k = self.pending.pop(w)
        try:
            chunk = self.ray.get(ready)
        except self.ray.exceptions.RayActorError as exc:
            err = _start_error(self.ray, exc)
            if err is not exc:
                raise err from None
            self.failures[w] += 1
            if self.failures[w] >= FAILURES:
                raise RuntimeError(f"rollout worker {w} died {FAILURES} times running") from None
            log.warning("rollout worker %d died (%s); starting a new one", w, exc.error_msg)
            self.ray.kill(self.actors[w], no_restart=True)
            self.actors[w] = self._spawn(w)
            self.restarts += 1
            return w, None, k
        self.failures[w] = 0
        self.ranges[w] = chunk.ranges
        self.links[w] = chunk.link
        return w, chunk, k

    def close(self) -> None:
        for actor in self.actors:
            self.ray.kill(actor, no_restart=True)


class OnRay:
    """The env steps of ``cfg.train.workers`` Ray rollout workers
    (``callwm.marl.loop.Source``): each chunk is handed on step by step, worker w's slot
    s writing replay stream ``w * agents + s``; ``on_chunk(learner, pool)`` is called
    after each chunk is learned (tests inject faults there)."""

    def __init__(
        self, ray, cfg: Config, on_chunk: Callable[[Learner, WorkerPool], None] | None = None
    ):
        self.cfg, self.on_chunk = cfg, on_chunk
        self.pool = WorkerPool(ray, cfg)
        self.trainers = make_trainers(cfg, cfg.seed)  # one group: config allows no more on Ray
        self.trainer = self.trainers[0]
        self.streams = cfg.train.workers * cfg.sim.agents
        self.label = f"train {cfg.setting} on {self.pool.n} workers"
        self.timings: dict[str, float | None] = {}

    def __enter__(self) -> OnRay:
        return self

    def __exit__(self, *exc) -> None:
        self.pool.close()

    def parts(self) -> dict[str, State]:
        return {"pool": self.pool}

    def start(self, step: int) -> None:
        self.pool.start(step)

    def steps(self, learner: Learner, curriculum: Curriculum) -> Iterator[StepLog]:
        """The driver loop: one chunk in flight per worker, each chunk handed on as it
        arrives while the workers collect the next; the curriculum only follows the
        step here (the workers apply it)."""
        pool, tcfg, trainer = self.pool, self.cfg.train, self.trainer
        agents = self.cfg.sim.agents
        pool.broadcast(trainer)
        issued = learner.step  # env steps handed out: learned, in flight, or lost and re-issued
        first_step, sent_at = learner.step, trainer.updates
        first_updates = trainer.updates
        waited = collecting = learning = 0.0
        agent_steps = 0

        def submit(w: int) -> None:
            nonlocal issued
            k = min(tcfg.chunk, tcfg.steps - issued)
            if k > 0:
                pool.submit(w, k, random_steps=tcfg.prefill - issued, start=issued)
                issued += k

        t0 = time.perf_counter()
        for w in range(pool.n):
            submit(w)
        while pool.pending:
            t = time.perf_counter()
            w, chunk, k = pool.next()
            waited += time.perf_counter() - t
            if chunk is None:
                issued -= k  # lost with its worker: collect those steps again
            submit(w)  # the worker collects its next chunk while the learner learns from this one
            if chunk is None:
                continue
            collecting += chunk.seconds
            learner.window.add("dist/policy_lag", [trainer.updates - chunk.version])
            for batches, step_log in chunk.steps():
                t = time.perf_counter()
                for batch in batches:
                    learner.add(batch, first_stream=w * agents)
                if step_log.decision is not None:  # worker w keeps the run's slots w * agents on
                    step_log.decision = replace(step_log.decision, first_slot=w * agents)
                curriculum.apply(learner.step)
                yield step_log
                learning += time.perf_counter() - t
                agent_steps += step_log.agents
                if trainer.updates - sent_at >= tcfg.broadcast_every:
                    pool.broadcast(trainer)
                    sent_at = trainer.updates
            if self.on_chunk is not None:
                self.on_chunk(learner, pool)
        seconds = time.perf_counter() - t0
        steps, updates = learner.step - first_step, trainer.updates - first_updates
        self.timings = {
            "dist/seconds": seconds,
            "dist/env_steps_per_s": steps / seconds,
            "dist/agent_steps_per_s": agent_steps / seconds,
            "dist/updates_per_s": updates / seconds,
            "dist/worker_step_ms": 1000.0 * collecting / max(steps, 1),  # per env step, per worker
            # the learner's time per update (replay adds, logging and checkpoints included)
            "dist/update_ms": 1000.0 * learning / updates if updates else None,
            "dist/learner_busy": 1.0 - waited / seconds,  # share of the loop not waiting on workers
        }

    def record(self) -> dict[str, float]:
        return {"dist/restarts": self.pool.restarts}

    def ranges(self) -> dict[str, Any] | None:
        return self.pool.ranges[0]

    def summary(self) -> dict[str, Any]:
        return {"workers": self.pool.n, "restarts": self.pool.restarts, **self.timings}


def train_on_ray(
    cfg: Config,
    out: str | Path | None = None,
    resume: str | Path | None = None,
    ckpt: Path | None = None,
    address: str | None = None,
    on_chunk: Callable[[Learner, WorkerPool], None] | None = None,
    ranks: Ranks | None = None,
) -> Path:
    """``callwm.marl.train.train`` with ``cfg.train.workers`` Ray rollout workers
    (``OnRay``, in the one training loop ``callwm.marl.loop``).

    ``address`` joins a running Ray cluster; without it (and without a Ray already
    initialised in this process) a local one starts and is shut down at the end.
    ``on_chunk`` is called after each chunk is learned (tests inject faults there);
    ``ranks``: the data-parallel learners' (``callwm.marl.learners``).
    """
    with ray_session(address, cfg.train.workers) as ray, OnRay(ray, cfg, on_chunk) as source:
        return run(cfg, source, out, resume, ckpt, ranks=ranks)
