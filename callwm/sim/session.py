"""One SUMO simulation, through libsumo (in-process) or traci (a ``sumo`` subprocess).

Libsumo is several times faster but holds one simulation per process; ``backend="auto"``
takes libsumo unless this process already runs a libsumo simulation, and then traci (with
a ``RuntimeWarning``), so that two envs can live side by side (PettingZoo's seed test builds
two at once). Both expose the same domain API (``vehicle``, ``simulation``, ``route``).
"""

from __future__ import annotations

import contextlib
import io
import itertools
import os
import subprocess
import warnings
import weakref
from pathlib import Path
from typing import Literal

from callwm.errors import UserError
from callwm.sim.sumo_tools import sumo_binary, sumo_home

Backend = Literal["auto", "libsumo", "traci"]

_libsumo_busy = False
_labels = itertools.count()
_checked: set[tuple[str, int, int]] = set()


def sumo_command(net_path: Path, seed: int, dt: float) -> list[str]:
    """SUMO's options: no teleports, no SUMO collision handling (``sim`` detects collisions
    itself, exactly, for agents), lane changes that take 3 s of lateral motion."""
    return [
        str(sumo_binary("sumo")),
        "--net-file", str(net_path),
        "--step-length", f"{dt}",
        "--seed", str(seed),
        "--time-to-teleport", "-1",
        "--collision.action", "none",
        "--lanechange.duration", "3",
        "--no-step-log", "true",
        "--no-warnings", "true",
        "--duration-log.disable", "true",
    ]  # fmt: skip


def check_network(net_path: Path) -> None:
    """Load the network once in a ``sumo`` subprocess: SUMO can crash the whole process
    on a corrupt network (libsumo too), so a bad file becomes a one-line error here."""
    path = Path(net_path)
    try:
        st = path.stat()
    except OSError as exc:
        raise UserError(f"SUMO failed to start: network '{path}': {exc.strerror}") from None
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key in _checked:
        return
    cmd = [str(sumo_binary("sumo")), "--net-file", str(path), "--end", "0", "--no-step-log", "true"]
    env = dict(os.environ, SUMO_HOME=str(sumo_home()))
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    if proc.returncode != 0:
        errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("Error")]
        why = errors[0] if errors else f"sumo exited with code {proc.returncode}"
        if proc.returncode < 0:
            why = f"sumo crashed (signal {-proc.returncode}) loading it; is the file complete?"
        raise UserError(f"SUMO failed to start on '{path}': {why}")
    _checked.add(key)


def _start_traci(cmd: list[str]):
    """A ``sumo`` subprocess and a traci connection to it. (``traci.start`` sleeps a whole
    second between connection tries and prints to stdout; this polls every 20 ms, quietly.)"""
    import traci
    from sumolib.miscutils import getFreeSocketPort

    port = getFreeSocketPort()
    proc = subprocess.Popen([*cmd, "--remote-port", str(port)], stdout=subprocess.DEVNULL)
    with contextlib.redirect_stdout(io.StringIO()):  # traci prints each failed try
        return traci.connect(port, 500, "localhost", proc, 0.02, label=f"callwm-{next(_labels)}")


class SumoSession:
    def __init__(self, net_path: Path, seed: int, dt: float, backend: Backend = "auto"):
        global _libsumo_busy
        if backend == "auto":
            backend = "traci" if _libsumo_busy else "libsumo"
            if _libsumo_busy:
                warnings.warn(
                    "libsumo already runs a simulation in this process, so this one runs on "
                    "traci (a sumo subprocess, several times slower); for full speed run one "
                    "env per process (SuperSuit num_cpus >= copies, SB3 SubprocVecEnv)",
                    RuntimeWarning,
                    stacklevel=2,
                )
        if backend == "libsumo" and _libsumo_busy:
            raise UserError(
                "libsumo already runs a simulation in this process; use sim.backend=traci"
            )
        check_network(net_path)
        cmd = sumo_command(net_path, seed, dt)
        self.backend = backend
        try:
            if backend == "libsumo":
                import libsumo

                libsumo.start(cmd)
                _libsumo_busy = True
                self.api = libsumo
            else:
                self.api = _start_traci(cmd)
        except Exception as exc:  # libsumo and traci raise their own types
            raise UserError(
                f"SUMO failed to start on '{net_path}': {str(exc).strip() or type(exc).__name__}"
            ) from None
        self.vehicle = self.api.vehicle
        self.simulation = self.api.simulation
        self.route = self.api.route
        self.closed = False
        # a session never closed ends with its process (or its last reference) quietly: a
        # traci one left open makes sumo print a socket error when the process exits
        self._finalizer = weakref.finalize(self, _close_quietly, self.api, backend)

    def compiled(self, name: str):
        """``vehicle.<name>``: libsumo's compiled function without its Python wrapper (half
        the cost per call), or traci's method."""
        compiled = getattr(self.api, "_libsumo", None)
        return getattr(compiled, f"vehicle_{name}", None) or getattr(self.vehicle, name)

    def step(self) -> None:
        self.api.simulationStep()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._finalizer.detach()
        _close(self.api, self.backend)


def _close(api, backend: Backend) -> None:
    global _libsumo_busy
    try:
        api.close()
    finally:
        if backend == "libsumo":
            _libsumo_busy = False


def _close_quietly(api, backend: Backend) -> None:
    with contextlib.suppress(Exception):  # at exit sumo may be gone already
        _close(api, backend)
