"""Plug-ins by name: the agents, range policies and map generators a config names.

A ``Registry`` holds the plug-ins of one kind under their names: ``register`` adds one
(a name is registered once), ``registry[name]`` looks one up, and an unknown name is a
one-line ``ConfigError`` that lists the registered names and says how to add one.
Iterating gives the names, the built-ins first, then the others in the order they were
registered.

The built-in plug-ins live in the layers above (``callwm.marl``, ``callwm.comm``,
``callwm.sim``), so a registry names each as ``"module:attribute"`` and imports it the
first time it is looked up: ``callwm.config`` checks a config's names (``model.agent``,
``comm.policy``) without importing those layers, or torch. The information settings are
a registry too, in ``callwm.settings``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from callwm.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True)
class _Builtin:
    target: str  # "module:attribute"

    def load(self) -> Any:
        module, attribute = self.target.split(":")
        return getattr(importlib.import_module(module), attribute)


class Registry(Generic[T]):
    """The plug-ins of one ``kind``, named by the config key ``key``; ``builtins`` maps
    the names of the shipped ones to where they are defined (``"module:attribute"``)."""

    def __init__(
        self, kind: str, key: str, adds: str, builtins: dict[str, str] | None = None
    ) -> None:
        self.kind = kind  # what one plug-in is called in messages: "range policy"
        self.key = key  # the config key that names one: "comm.policy"
        self.adds = adds  # how user code adds one, for the error message
        self._entries: dict[str, T | _Builtin] = {
            name: _Builtin(target) for name, target in (builtins or {}).items()
        }

    def register(self, name: str, item: T) -> T:
        """Add ``item`` under ``name``; a name already registered is refused."""
        if name in self._entries:
            raise ValueError(f"{self.kind} '{name}' is already registered")
        self._entries[name] = item
        return item

    def check(self, name: str) -> None:
        """Raise the one-line ``ConfigError`` for a ``name`` not registered."""
        if name not in self._entries:
            raise ConfigError(
                f"unknown {self.kind} {self.key}={name!r}; registered: {self.listing()}; "
                f"{self.adds} adds one"
            )

    def __getitem__(self, name: str) -> T:
        self.check(name)
        entry = self._entries[name]
        if isinstance(entry, _Builtin):
            entry = self._entries[name] = entry.load()
        return entry

    def __delitem__(self, name: str) -> None:
        """Take a registration back (a test's own plug-in)."""
        del self._entries[name]

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def values(self) -> list[T]:
        return [self[name] for name in self]

    def listing(self) -> str:
        """The registered names, quoted, for messages: 'a', 'b'."""
        return ", ".join(repr(name) for name in self._entries)


# model.agent -> a factory (config, seed[, world_model]) -> a fresh agent
AGENTS: Registry[Callable[..., Any]] = Registry(
    "agent",
    "model.agent",
    "callwm.registry.AGENTS.register",
    {"dreamerv3": "callwm.marl.runtime:dreamerv3"},
)
# comm.policy -> its callwm.comm.ranges.RangePolicy subclass
RANGE_POLICIES: Registry[type] = Registry(
    "range policy",
    "comm.policy",
    "callwm.registry.RANGE_POLICIES.register",
    {
        "none": "callwm.comm.ranges:NoRange",
        "all": "callwm.comm.ranges:AllRange",
        "fixed": "callwm.comm.ranges:FixedRange",
        "call": "callwm.comm.ranges:CallRange",
    },
)
# a generated road's name (sim.map) -> () -> its callwm.sim.netgen.PlainNet
MAP_GENERATORS: Registry[Callable[[], Any]] = Registry(
    "map generator",
    "sim.map",
    "callwm.registry.MAP_GENERATORS.register",
    {name: f"callwm.sim.netgen:{name}" for name in ("four_lane", "two_lane", "crossroad")},
)
