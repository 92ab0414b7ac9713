"""Records every file a test opens outside the repository and the machine's own installation.

The tests' conftest installs it in the pytest process, and puts this folder on the
``PYTHONPATH`` of every process the tests start, where Python loads it as ``sitecustomize``:
a ``callwm`` command, a compare worker or a Ray worker is watched as well. Each process
appends what it opened outside the allowed places to the file named by
``CALLWM_TEST_OPEN_LOG``, one ``pid<TAB>mode<TAB>path`` line per file; the conftest fails
the test during which a line appears.

Allowed for reading and writing: the repository, the virtual environment, the temporary
folder and pytest's ``tmp_path`` base, ``/dev``. Allowed for reading only: the Python
installation, site-packages (SUMO's own data is there), ``/proc``, ``/sys``, ``/etc`` and
``/usr`` (the operating system's configuration and shared files), and the files in
``PROBES``, which libraries look for on their own.
"""

from __future__ import annotations

import os
import site
import sys

LOG_ENV = "CALLWM_TEST_OPEN_LOG"
EXTRA_ENV = "CALLWM_TEST_OPEN_ALLOW"  # more read-write roots, os.pathsep-separated
_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_APPEND | os.O_CREAT | os.O_TRUNC
PROBES = ("~/ray_bootstrap_config.yaml",)  # Ray looks for a cluster config at start
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _roots(paths: list[str]) -> tuple[str, ...]:
    out = set()
    for p in paths:
        if p:
            for q in (os.path.abspath(p), os.path.realpath(p)):
                out.add(q.rstrip(os.sep) + os.sep)
    return tuple(sorted(out))


def allowed_roots() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(read-write roots, read-only roots) of this process."""
    temp = [os.environ.get(v) for v in ("TMPDIR", "TEMP", "TMP")] + ["/tmp", "/var/tmp"]
    extra = os.environ.get(EXTRA_ENV, "").split(os.pathsep)
    write = [REPO, sys.prefix, sys.exec_prefix, "/dev", *temp, *extra]
    read = [sys.base_prefix, sys.base_exec_prefix, *site.getsitepackages(), "/proc", "/sys"]
    read += ["/etc", "/usr", site.getusersitepackages()]
    return _roots(write), _roots(read)


def _writes(mode, flags) -> bool:
    if isinstance(mode, str):
        return any(c in mode for c in "wax+")
    return bool(isinstance(flags, int) and flags & _WRITE_FLAGS)


def install(log_path: str) -> None:
    """Watch every ``open`` of this process (builtin, ``io.open_code`` and ``os.open``)."""
    write_roots, read_roots = allowed_roots()
    probes = {os.path.abspath(os.path.expanduser(p)) for p in PROBES}
    seen: set[tuple[str, bool]] = set()

    def inside(path: str, writes: bool) -> bool:
        under = path.rstrip(os.sep) + os.sep  # a root itself: an O_TMPFILE file opens it
        if writes:
            return under.startswith(write_roots)
        return under.startswith(write_roots + read_roots) or path in probes

    def hook(event: str, args: tuple) -> None:
        if event != "open":
            return
        try:
            path = args[0]
            if isinstance(path, int) or path is None:
                return  # an already open descriptor
            path = os.fsdecode(os.fspath(path))
            writes = _writes(args[1], args[2])
            full = os.path.abspath(path)
            if inside(full, writes) or inside(os.path.realpath(full), writes):
                return
            if (full, writes) in seen:
                return
            seen.add((full, writes))
            line = f"{os.getpid()}\t{'write' if writes else 'read'}\t{full}\n"
            fd = os.open(log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                os.write(fd, line.encode("utf-8", "surrogateescape"))
            finally:
                os.close(fd)
        except Exception:  # an audit hook must never break the code it watches
            pass

    sys.addaudithook(hook)


if os.environ.get(LOG_ENV):
    install(os.environ[LOG_ENV])
