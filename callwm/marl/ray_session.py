"""The Ray a command runs on: the cluster it joins, or a local one it starts and stops.

``callwm.marl.distributed`` (rollout workers) and ``callwm.marl.learners`` (Ray Train's
learners) run inside one ``ray_session``.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator
from typing import Any

from callwm.errors import UserError

START_TIMEOUT = 300.0  # s for a run's actors to be placed and built


def import_ray():
    try:
        import ray
    except ImportError:
        raise UserError(
            "Ray rollout workers (--workers), Ray Train learners and group actors "
            "(train.group_actors) need Ray, which is not installed: pip install -e '.[ray]'"
        ) from None
    return ray


@contextlib.contextmanager
def ray_session(address: str | None, workers: int) -> Iterator[Any]:
    """The ``ray`` module, initialised: the Ray this process already runs, else the cluster
    at ``address``, else a new local one; what is started here is shut down on exit."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    _init(ray, address, workers)
    try:
        yield ray
    finally:
        ray.shutdown()


def _init(ray, address: str | None, workers: int) -> None:
    quiet = {"log_to_driver": False, "configure_logging": False}
    if address is None:
        cpus = max(os.cpu_count() or 1, workers)  # room for every worker, even oversubscribed
        # Ray runs its workers at niceness 15; a run's workers and actors do the work its
        # driver waits for, so they run at the driver's priority (a 2-core machine with
        # another job on it starved them to a tenth of their speed)
        system = {"worker_niceness": 0}
        ray.init(
            address="local",
            num_cpus=cpus,
            include_dashboard=False,
            _system_config=system,
            **quiet,
        )
        return
    _probe(address)
    try:
        ray.init(address=address, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise UserError(f"cannot join the Ray cluster at '{address}': {exc}") from None


def _probe(address: str) -> None:
    """Fail fast on a HOST:PORT nobody listens on (Ray itself retries for minutes)."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return  # "auto" and other forms Ray resolves itself
    try:
        socket.create_connection((host, int(port)), timeout=10).close()
    except OSError as exc:
        raise UserError(f"cannot join the Ray cluster at '{address}': {exc}") from None
