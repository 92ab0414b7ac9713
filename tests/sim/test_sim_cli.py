import json
import os
import subprocess
import sys

import cv2


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "callwm.cli", *args],
        capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL, env=dict(os.environ),
    )  # fmt: skip


def one_line_error(proc, *words):
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    for w in words:
        assert w in lines[0]


def test_maps_import_list_show(tmp_path, carla_maps):
    proc = cli("maps", "import", str(carla_maps / "Town01.xodr"), "--name", "t1")
    assert proc.returncode == 0, proc.stderr
    assert "in junctions" in proc.stdout
    listed = cli("maps", "list").stdout.split()
    assert {"four_lane", "two_lane", "crossroad", "Town01", "Town03", "Town04", "t1"} <= set(listed)
    out = tmp_path / "t1.png"
    assert cli("maps", "show", "t1", "--out", str(out)).returncode == 0
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 500 and img.std() > 10


def test_maps_bad_input(tmp_path):
    one_line_error(cli("maps", "show", "nowhere", "--out", str(tmp_path / "x.png")), "unknown map")
    assert not (tmp_path / "x.png").exists()
    junk = tmp_path / "junk.xodr"
    junk.write_bytes(b"\x00\x01 not xml")
    one_line_error(cli("maps", "import", str(junk)), "not valid XML")
    one_line_error(cli("maps", "import", str(tmp_path / "none.xodr")), "cannot read")


def test_bench_sim_prints_one_json_object():
    proc = cli("bench", "-q", "sim", "--vehicles", "20", "--agents", "2", "--steps", "30", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for key in (
        "env_steps_per_s",
        "agent_steps_per_s",
        "sumo_only_steps_per_s",
        "vehicles",
        "agents",
        "collisions",
        "teleports",
    ):
        assert key in out
    assert out["vehicles"] == 20 and out["agents"] == 2 and out["teleports"] == 0
    assert out["env_steps_per_s"] > 0 and out["sumo_only_steps_per_s"] > 0


def test_bench_sim_bad_map_is_one_line():
    one_line_error(
        cli("bench", "sim", "--map", "atlantis", "--steps", "5", "--json"), "unknown map"
    )


def test_bench_sim_too_many_agents_is_one_line():
    proc = cli("bench", "sim", "--map", "two_lane", "--agents", "20", "--steps", "5", "--json")
    one_line_error(proc, "sim.agents=20 is more than")


def test_corrupt_cached_map_is_one_line(carla_maps):
    assert (
        cli("maps", "import", str(carla_maps / "Town01.xodr"), "--name", "broken").returncode == 0
    )
    from callwm.sim.maps import cache_root

    net = cache_root() / "imported" / "broken.net.xml"
    net.write_text(net.read_text()[:5000])  # cut off mid-file
    one_line_error(cli("bench", "sim", "--map", "broken", "--steps", "5", "--json"), "broken")
