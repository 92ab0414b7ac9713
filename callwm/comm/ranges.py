"""Communication range policies: how far each agent listens.

A range belongs to the learner, not to one agent's life: the policy keeps one range per
agent *slot* (``comm.range_scope: slot``, the default) or one range for the whole
population (``population``, the homogeneous case), and keeps it across episodes and
respawns. The rollout feeds it one training step of prediction errors at a time
(``observe``) and sends each live agent its slot's range.

- ``none`` hears no one, ``all`` everyone, ``fixed`` everyone within ``fixed_range``.
- ``call``, the paper's prediction-accuracy-driven sharing: every ``eval_every`` steps
  the range of a slot whose mean prediction error over those steps exceeds c widens by
  ``range_step`` (5 m), up to ``range_max``.
- ``call`` with ``narrow_below`` set (beyond the paper): a slot whose mean error is below
  it narrows by ``range_step``, down to ``range_init``, to save bandwidth.

Every policy is registered under its name in ``callwm.registry.RANGE_POLICIES``, which
``comm.policy`` is checked against: adding one is a class and its registration
(``docs/extending.md``). Every policy's state is a JSON-safe dict (``state_dict`` /
``load_state_dict``), saved in each checkpoint and beside the final model. The error's unit (and so c's) is that of the
measure fed to ``observe`` (``callwm.comm.error``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from callwm.config import CommConfig
from callwm.errors import UserError
from callwm.registry import RANGE_POLICIES


@dataclass(frozen=True)
class Decision:
    """One decision of an adapting policy, per range it keeps (one per slot, or one for
    the population): the mean error of the window it was decided on (NaN: no error
    observed, the range kept), and the range before and after."""

    errors: list[float]
    before: list[float]
    after: list[float]
    first_slot: int = 0  # the run's slot of the first range (a Ray worker's offset)

    def record(self, step: int) -> dict[str, Any]:
        """The JSON line of this decision, taken at the run's env step ``step``."""
        nan_free = [None if np.isnan(e) else e for e in self.errors]
        return {"step": step, "first_slot": self.first_slot, "errors": nan_free,
                "before": self.before, "after": self.after}  # fmt: skip


class RangePolicy:
    """A static range for every slot; subclasses that adapt override ``observe``.
    ``decision`` is the decision the latest ``observe`` took (None: it took none)."""

    name: ClassVar[str]
    decision: Decision | None = None

    def __init__(self, cfg: CommConfig, slots: int) -> None:
        self.cfg, self.slots = cfg, slots
        self.keys = 1 if cfg.range_scope == "population" else slots  # ranges kept
        self._ranges = np.full(self.keys, self.reach(cfg), np.float64)

    @classmethod
    def reach(cls, cfg: CommConfig) -> float:
        """The farthest any agent can ever listen: who must keep a world-model state."""
        raise NotImplementedError

    def ranges(self) -> np.ndarray:
        """(slots,) the current range of every slot, metres."""
        return np.broadcast_to(self._ranges, (self.slots,)).copy()

    def observe(self, errors: np.ndarray) -> None:
        """One training step of prediction errors (slots,), NaN where a slot has none."""

    def state_dict(self) -> dict[str, Any]:
        return {"policy": self.name, "ranges": self._ranges.tolist()}

    # the arrays a saved state holds besides "policy", and their element type
    ARRAYS: ClassVar[dict[str, type]] = {"ranges": float}

    @staticmethod
    def check_state(state: Any) -> None:
        """Raise ``UserError`` saying what is wrong unless ``state`` has the shape of a
        saved ``state_dict`` of the policy it names."""
        if not isinstance(state, dict):
            raise UserError(f"it holds {type(state).__name__}, not a range policy's state")
        name = state.get("policy")
        if not isinstance(name, str) or name not in RANGE_POLICIES:
            raise UserError(f"'policy' is {name!r}, not one of {', '.join(RANGE_POLICIES)}")
        for key, kind in RANGE_POLICIES[name].ARRAYS.items():
            value = state.get(key)
            if not isinstance(value, list) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value
            ):
                what = "missing" if key not in state else f"{value!r:.40}"
                raise UserError(f"'{key}' is {what}, not a list of {kind.__name__}s")
        if name == "call" and not isinstance(state.get("step"), int):
            raise UserError(f"'step' is {state.get('step')!r:.40}, not an int")

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.check_state(state)
        ranges = np.asarray(state["ranges"], np.float64)
        if state["policy"] != self.name or ranges.shape != self._ranges.shape:
            raise UserError(
                f"saved ranges are of policy '{state['policy']}' with {ranges.size} ranges; "
                f"the config makes '{self.name}' with {self._ranges.size} "
                "(comm.policy, comm.range_scope, sim.agents)"
            )
        self._ranges = ranges


class NoRange(RangePolicy):
    name = "none"

    @classmethod
    def reach(cls, cfg: CommConfig) -> float:
        return -np.inf


class AllRange(RangePolicy):
    name = "all"

    @classmethod
    def reach(cls, cfg: CommConfig) -> float:
        return np.inf


class FixedRange(RangePolicy):
    name = "fixed"

    @classmethod
    def reach(cls, cfg: CommConfig) -> float:
        return cfg.fixed_range


class CallRange(RangePolicy):
    """Widen by ``range_step`` where the window's mean error exceeds c."""

    name = "call"

    def __init__(self, cfg: CommConfig, slots: int) -> None:
        if cfg.eval_every < 1:
            raise UserError("comm.eval_every must be at least 1")
        if not 0 <= cfg.range_init <= cfg.range_max or cfg.range_step <= 0:
            raise UserError(
                "comm ranges need 0 <= comm.range_init <= comm.range_max and comm.range_step > 0"
            )
        super().__init__(cfg, slots)
        self._ranges[:] = cfg.range_init
        self.step = 0  # training steps observed
        self._sum = np.zeros(self.keys)  # (keys,) errors summed since the last decision
        self._count = np.zeros(self.keys, np.int64)

    @classmethod
    def reach(cls, cfg: CommConfig) -> float:
        return cfg.range_max

    def window_error(self) -> np.ndarray:
        """(keys,) mean error since the last decision, NaN where none was observed."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self._count > 0, self._sum / self._count, np.nan)

    def observe(self, errors: np.ndarray) -> None:
        errors = np.asarray(errors, np.float64).reshape(self.slots)
        seen = np.isfinite(errors)
        if self.keys == 1:
            self._sum += errors[seen].sum()
            self._count += int(seen.sum())
        else:
            self._sum += np.where(seen, errors, 0.0)
            self._count += seen
        self.step += 1
        self.decision = None
        if self.step % self.cfg.eval_every == 0:
            err = self.window_error()
            before, self._ranges = self._ranges, self._decide(self._ranges, err)
            self.decision = Decision(err.tolist(), before.tolist(), self._ranges.tolist())
            self._sum[:], self._count[:] = 0.0, 0

    def _decide(self, r: np.ndarray, err: np.ndarray) -> np.ndarray:
        """New ranges from ranges r and window errors err (keys,); NaN: keep."""
        cfg = self.cfg
        return np.where(err > cfg.c, np.minimum(r + cfg.range_step, cfg.range_max), r)

    def state_dict(self) -> dict[str, Any]:
        return {
            **super().state_dict(),
            "step": self.step,
            "sum": self._sum.tolist(),
            "count": self._count.tolist(),
        }

    ARRAYS: ClassVar[dict[str, type]] = {"ranges": float, "sum": float, "count": int}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        if len(state["sum"]) != self.keys or len(state["count"]) != self.keys:
            raise UserError(f"'sum' and 'count' hold other than {self.keys} values")
        self.step = int(state["step"])
        self._sum = np.asarray(state["sum"], np.float64)
        self._count = np.asarray(state["count"], np.int64)


class NarrowingCallRange(CallRange):
    """``call``, and narrow by ``range_step`` where the window's error is below
    ``narrow_below`` (down to ``range_init``)."""

    def _decide(self, r: np.ndarray, err: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        r = super()._decide(r, err)
        return np.where(err < cfg.narrow_below, np.maximum(r - cfg.range_step, cfg.range_init), r)


def policy_class(cfg: CommConfig) -> type[RangePolicy]:
    if cfg.policy == "call" and cfg.narrow_below is not None:
        return NarrowingCallRange
    return RANGE_POLICIES[cfg.policy]


def make_range_policy(cfg: CommConfig, slots: int) -> RangePolicy:
    """The policy ``comm.policy`` names, for ``slots`` agent slots."""
    return policy_class(cfg)(cfg, slots)
