"""The layout of run directories: the name of every file a run, a checkpoint and an
experiment hold, each spelled once here.

A run directory (``RunDir``) holds its resolved config and versions, what training
writes (weights, curves, summary, range and selection state), its checkpoints
(``CheckpointDir``) and its evaluation on the training road; each other road it is
evaluated on gets a folder of its own (``EvalDir``). An experiment (``ExperimentDir``)
keeps its runs in ``runs/`` beside its report. This module imports nothing of callwm, so
every module can read a run through it (``callwm.config`` reads a run's config).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

STEP_PREFIX = "step-"  # a checkpoint's folder: the prefix, then the step in nine digits
EVAL_PREFIX = "eval-"  # an evaluation on another road: the prefix, then the road's name
GROUP_INFIX = "-group"  # another agent group's file: the name's stem, this, its index


def of_group(file: Path, group: int) -> Path:
    """Agent group ``group``'s copy of a file each group keeps (its weights, its replay:
    ``model.pt``, ``best.pt``, ``trainer.pt``, ``replay.npz``): the file itself for the
    first group (every agent's without ``model.groups``), ``<stem>-group<i><suffix>``
    beside it for the others (``callwm.marl.groups``)."""
    if group == 0:
        return file
    return file.with_name(f"{file.stem}{GROUP_INFIX}{group}{file.suffix}")


@dataclass(frozen=True)
class _Folder:
    path: Path  # a str is taken as a Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))


class EvalDir(_Folder):
    """What one evaluation writes: the run directory itself for the training road, a
    folder of the run (``RunDir.map_eval``) for each other road."""

    @property
    def metrics(self) -> Path:
        return self.path / "metrics.json"

    @property
    def metrics_table(self) -> Path:
        """The metrics as Markdown (``callwm evaluate`` prints it)."""
        return self.path / "metrics.md"

    @property
    def prediction_example(self) -> Path:
        """One multi-step prediction with its context and truth (the report's strips)."""
        return self.path / "prediction_example.npz"


class CheckpointDir(_Folder):
    """One checkpoint: everything training resumes from."""

    @property
    def trainer(self) -> Path:
        """The learner's weights and optimisers."""
        return self.path / "trainer.pt"

    @property
    def replay(self) -> Path:
        return self.path / "replay.npz"

    @property
    def progress(self) -> Path:
        """Step, clocks, generator and range states."""
        return self.path / "progress.json"

    @property
    def staging(self) -> Path:
        """The folder the checkpoint is written into before it takes its name."""
        return self.path.with_name(f".{self.path.name}.tmp")

    def copy_of(self, file: Path) -> Path:
        """Where a file of the run (e.g. ``RunDir.best``) is kept in the checkpoint."""
        return self.path / file.name


class _Made(_Folder):
    """A directory ``callwm.runs.create_run_dir`` makes: what it was made with."""

    @property
    def config(self) -> Path:
        """The resolved config."""
        return self.path / "config.yaml"

    @property
    def versions(self) -> Path:
        """The versions and the host it was made on."""
        return self.path / "versions.json"


class RunDir(EvalDir, _Made):
    """One training run."""

    @property
    def model(self) -> Path:
        """The weights training ended with (or selected): what evaluation loads."""
        return self.path / "model.pt"

    @property
    def best(self) -> Path:
        """The best validated weights so far (``train.validate_every``)."""
        return self.path / "best.pt"

    @property
    def selection(self) -> Path:
        """The validations of model selection."""
        return self.path / "selection.json"

    @property
    def curriculum(self) -> Path:
        """The curriculum stage training is in."""
        return self.path / "curriculum.json"

    @property
    def ranges(self) -> Path:
        """The range policy's state training ended with."""
        return self.path / "ranges.json"

    @property
    def range_decisions(self) -> Path:
        """One JSON record per decision of an adapting range policy: each slot's window
        error and its range before and after (``callwm.comm.ranges.Decision``)."""
        return self.path / "range_decisions.jsonl"

    @property
    def curves(self) -> Path:
        """One JSON record per log interval (the report's learning curves)."""
        return self.path / "curves.jsonl"

    @property
    def summary(self) -> Path:
        """Training's summary: steps, updates, minutes."""
        return self.path / "train_summary.json"

    @property
    def tensorboard(self) -> Path:
        return self.path / "tb"

    @property
    def learn_result(self) -> Path:
        """``callwm bench learn``'s record of the run."""
        return self.path / "learn.json"

    @property
    def learn_figure(self) -> Path:
        return self.path / "learn.png"

    @property
    def checkpoints(self) -> Path:
        """The folder of the checkpoints."""
        return self.path / "checkpoints"

    @property
    def latest(self) -> Path:
        """The file naming the newest complete checkpoint."""
        return self.checkpoints / "latest"

    def checkpoint(self, step: int) -> CheckpointDir:
        return CheckpointDir(self.checkpoints / f"{STEP_PREFIX}{step:09d}")

    def checkpoint_named(self, name: str) -> CheckpointDir:
        """The checkpoint ``latest`` names."""
        return CheckpointDir(self.checkpoints / name)

    def saved_checkpoints(self) -> list[CheckpointDir]:
        """The complete checkpoints on disk, oldest first."""
        found = self.checkpoints.glob(f"{STEP_PREFIX}*")
        return [CheckpointDir(p) for p in sorted(found) if p.is_dir()]

    def map_eval(self, map_name: str) -> EvalDir:
        """Where the evaluation on road ``map_name`` (a name or a file) writes."""
        return EvalDir(self.path / f"{EVAL_PREFIX}{Path(map_name).stem}")

    def map_evals(self) -> list[EvalDir]:
        """The evaluations on other roads, by road name."""
        return [EvalDir(p) for p in sorted(self.path.glob(f"{EVAL_PREFIX}*")) if p.is_dir()]


class ExperimentDir(_Made):
    """An experiment (``callwm compare``, ``sweep``, ``frontier``): its runs and its report."""

    @property
    def report(self) -> Path:
        return self.path / "report.md"

    @property
    def figures(self) -> Path:
        """The folder of the report's figures."""
        return self.path / "figures"

    @property
    def sweep_table(self) -> Path:
        """``callwm sweep``'s rows: each value's metrics over the seeds."""
        return self.path / "sweep.json"

    @property
    def sweep_figure(self) -> Path:
        return self.path / "sweep.png"

    @property
    def frontier_table(self) -> Path:
        """``callwm frontier``'s points (each metric's interval over the seeds) and its
        comparison of call with the fixed-range curve."""
        return self.path / "frontier.json"

    @property
    def frontier_figure(self) -> Path:
        return self.path / "frontier.png"

    @property
    def runs(self) -> Path:
        """The folder of the experiment's run directories."""
        return self.path / "runs"

    def run(self, name: str) -> RunDir:
        """The run directory of one job of the experiment."""
        return RunDir(self.runs / name)
