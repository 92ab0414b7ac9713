"""Road networks by name: built-in generators, CARLA's towns, imported OpenDRIVE maps, a cache.

CARLA's Town01, Town03 and Town04 ship with the package as gzip-compressed OpenDRIVE files
(``callwm/sim/data/maps``, MIT, licence text beside them) and resolve by name like the
generated roads. A town on its own has no task section (agents walk random lanes anywhere
in it); a built-in task (``CARLA_TASKS``: ``town04``) is a town with the section found on
its highway (``callwm.sim.highway``), the background traffic still over the whole town. The cache lives in ``$CALLWM_CACHE/maps`` (default ``~/.cache/callwm/maps``):
``builtin/NAME-HASH.net.xml`` for generated roads and CARLA's towns, and
``imported/NAME.net.xml`` (with ``NAME.json``: source file and hash) for imports. The hash
covers the input (plain XML or xodr bytes), the netconvert options and SUMO's version, so a
change in any rebuilds.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import re
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from callwm.errors import UserError
from callwm.io import atomic_write_json
from callwm.log import get_logger
from callwm.registry import MAP_GENERATORS
from callwm.sim.netgen import Section
from callwm.sim.sumo_tools import sumo_binary, sumo_home

log = get_logger(__name__)

_PLAIN_OPTIONS = ["--no-turnarounds", "true", "--offset.disable-normalization", "true"]
_XODR_OPTIONS = ["--no-turnarounds", "true", "--opendrive.internal-shapes", "true"]
_CARLA = resources.files("callwm.sim") / "data" / "maps"
CARLA_TOWNS = ("Town01", "Town03", "Town04")
# built-in tasks on CARLA's towns: name -> (town, car lanes of the highway the agents drive)
CARLA_TASKS: dict[str, tuple[str, int]] = {"town04": ("Town04", 4)}
TASK_SECTION = 150.0  # m: a task's section is centred on its edge for this length (the paper's)


@dataclass(frozen=True)
class MapInfo:
    name: str
    net_path: Path
    section: Section | None  # the agents' task section, None for imported maps
    source: str  # "builtin", "carla" or the imported file


def cache_root() -> Path:
    base = os.environ.get("CALLWM_CACHE") or Path.home() / ".cache" / "callwm"
    return Path(base) / "maps"


def _sumo_version() -> str:
    import sumo

    return getattr(sumo, "__version__", "unknown")


def _digest(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(hashlib.sha256(p).digest())
    return h.hexdigest()[:16]


def _netconvert(args: list[str], out: Path, what: str) -> None:
    """Run netconvert into a temporary file, then move it to ``out`` atomically."""
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".net.xml")
    os.close(fd)
    env = dict(os.environ, SUMO_HOME=str(sumo_home()))
    cmd = [str(sumo_binary("netconvert")), *args, "--no-warnings", "true", "-o", tmp]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
        if proc.returncode != 0:
            lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
            reason = lines[-1] if lines else f"exit code {proc.returncode}"
            raise UserError(f"netconvert could not convert {what}: {reason}")
        os.replace(tmp, out)
    finally:
        Path(tmp).unlink(missing_ok=True)


def builtin(name: str) -> MapInfo:
    """Generate (or reuse from the cache) a built-in road network."""
    plain = MAP_GENERATORS[name]()
    key = _digest(
        plain.nodes.encode(),
        plain.edges.encode(),
        " ".join(_PLAIN_OPTIONS).encode(),
        _sumo_version().encode(),
    )
    out = cache_root() / "builtin" / f"{name}-{key}.net.xml"
    if not out.is_file():
        with tempfile.TemporaryDirectory() as tmp:
            nod, edg = Path(tmp) / "net.nod.xml", Path(tmp) / "net.edg.xml"
            nod.write_text(plain.nodes)
            edg.write_text(plain.edges)
            _netconvert(
                ["--node-files", str(nod), "--edge-files", str(edg), *_PLAIN_OPTIONS], out, name
            )
        log.debug("built %s -> %s", name, out)
    return MapInfo(name=name, net_path=out, section=plain.section, source="builtin")


def _check_xodr(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise UserError(f"cannot read OpenDRIVE file '{path}': {exc.strerror}") from None
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise UserError(
            f"'{path}' is not valid XML ({exc}); expected an OpenDRIVE .xodr map"
        ) from None
    if root.tag != "OpenDRIVE" or root.find("road") is None:
        raise UserError(
            f"'{path}' is not an OpenDRIVE map (no <OpenDRIVE> root with <road> elements)"
        )
    return data


def _convert_xodr(data: bytes, out: Path, what: str) -> None:
    """netconvert OpenDRIVE bytes into ``out``; an error here if nothing drivable comes out."""
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "map.xodr"
        src.write_bytes(data)
        _netconvert(["--opendrive-files", str(src), *_XODR_OPTIONS], out, what)
    from callwm.sim.network import read_network

    read_network(out)


def carla_xodr_gz(name: str) -> bytes:
    """The gzip-compressed OpenDRIVE file of one of CARLA's towns, as shipped."""
    return (_CARLA / f"{name}.xodr.gz").read_bytes()


def carla_town(name: str) -> MapInfo:
    """One of CARLA's towns shipped with the package, converted once into the cache."""
    data = gzip.decompress(carla_xodr_gz(name))
    key = _digest(data, " ".join(_XODR_OPTIONS).encode(), _sumo_version().encode())
    out = cache_root() / "builtin" / f"{name}-{key}.net.xml"
    if not out.is_file():
        _convert_xodr(data, out, f"CARLA's {name}")
        log.info("converted CARLA's %s -> %s", name, out)
    return MapInfo(name=name, net_path=out, section=None, source="carla")


def carla_task(name: str) -> MapInfo:
    """A built-in task: a CARLA town with its agents' section on the town's highway."""
    from callwm.sim.highway import straight_section
    from callwm.sim.network import read_network

    town, lanes = CARLA_TASKS[name]
    info = carla_town(town)
    section = straight_section(read_network(info.net_path, name), lanes, TASK_SECTION)
    return MapInfo(name=name, net_path=info.net_path, section=section, source="carla")


def import_xodr(file: str | Path, name: str | None = None) -> MapInfo:
    """Convert an OpenDRIVE map with netconvert and store it under ``name`` (default: stem)."""
    path = Path(file)
    data = _check_xodr(path)
    name = name or path.stem
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        raise UserError(
            f"map name '{name}' may use only letters, digits, '_', '.' and '-'; pass --name"
        )
    if name in MAP_GENERATORS or name in CARLA_TOWNS or name in CARLA_TASKS:
        raise UserError(
            f"'{name}' is a built-in map name; pass --name to store the import under another"
        )
    key = _digest(data, " ".join(_XODR_OPTIONS).encode(), _sumo_version().encode())
    folder = cache_root() / "imported"
    out, meta = folder / f"{name}.net.xml", folder / f"{name}.json"
    if not (out.is_file() and meta.is_file() and json.loads(meta.read_text()).get("hash") == key):
        _convert_xodr(data, out, f"'{path}'")
        atomic_write_json(meta, {"name": name, "source": str(path.resolve()), "hash": key})
        log.info("imported %s as map '%s'", path, name)
    return MapInfo(name=name, net_path=out, section=None, source=str(path))


def imported_names() -> list[str]:
    folder = cache_root() / "imported"
    if not folder.is_dir():
        return []
    return sorted(
        p.name[: -len(".json")]
        for p in folder.glob("*.json")
        if (folder / f"{p.name[:-5]}.net.xml").is_file()
    )


def list_maps() -> list[tuple[str, str]]:
    """(name, source) of every map ``resolve`` accepts by name."""
    rows = [(n, "builtin") for n in MAP_GENERATORS]
    rows += [(n, "carla") for n in CARLA_TOWNS]
    rows += [
        (n, f"carla: {town}'s {lanes}-lane highway") for n, (town, lanes) in CARLA_TASKS.items()
    ]
    for n in imported_names():
        meta = json.loads((cache_root() / "imported" / f"{n}.json").read_text())
        rows.append((n, meta.get("source", "?")))
    return rows


def resolve(spec: str) -> MapInfo:
    """A built-in name, a CARLA town, an imported map's name, or a path to an ``.xodr`` file."""
    check(spec)
    if spec in MAP_GENERATORS:
        return builtin(spec)
    if spec in CARLA_TOWNS:
        return carla_town(spec)
    if spec in CARLA_TASKS:
        return carla_task(spec)
    if spec.endswith(".xodr"):
        return import_xodr(spec)
    folder = cache_root() / "imported"
    meta = json.loads((folder / f"{spec}.json").read_text())
    return MapInfo(
        name=spec, net_path=folder / f"{spec}.net.xml", section=None, source=meta["source"]
    )


def check(spec: str) -> None:
    """Raise the one-line error ``resolve`` gives for ``spec``, without building its network."""
    if spec in MAP_GENERATORS or spec in CARLA_TOWNS or spec in CARLA_TASKS:
        return
    if spec.endswith(".xodr"):
        if not Path(spec).is_file():
            raise UserError(f"OpenDRIVE file '{spec}' not found")
        return
    if spec in imported_names():
        return
    known = ", ".join(n for n, _ in list_maps())
    raise UserError(
        f"unknown map '{spec}'; choose one of: {known}, or pass a path to an .xodr file (callwm maps import FILE.xodr)"
    )
