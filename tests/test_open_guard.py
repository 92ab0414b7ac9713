import os
import subprocess
import sys
from pathlib import Path

from open_guard import sitecustomize as open_guard

REPO = Path(__file__).resolve().parents[1]
CODE = """
import sys
for p in sys.argv[1:]:
    try:
        open(p).close()
    except OSError:
        pass
with open(sys.argv[-1], "w") as f:
    f.write("x")
"""


def test_a_process_the_tests_start_reports_what_it_opens_outside(tmp_path):
    log = tmp_path / "opens.log"
    outside = "/callwm-outside-the-repository/map.xodr"  # reported even though it is missing
    inside = [str(REPO / "pyproject.toml"), open_guard.__file__, os.devnull]
    env = dict(os.environ, **{open_guard.LOG_ENV: str(log)})
    scratch = tmp_path / "scratch.txt"
    proc = subprocess.run(
        [sys.executable, "-c", CODE, outside, *inside, str(scratch)], env=env, timeout=60
    )
    assert proc.returncode == 0 and scratch.read_text() == "x"
    lines = [line.split("\t") for line in log.read_text().splitlines()]
    assert [(mode, path) for _, mode, path in lines] == [("read", outside)]


def test_writing_into_the_python_installation_is_reported(tmp_path):
    log = tmp_path / "opens.log"
    target = os.path.join(sys.base_prefix, "callwm-guard-probe-that-never-exists", "x")
    env = dict(os.environ, **{open_guard.LOG_ENV: str(log)})
    code = "import sys\ntry:\n    open(sys.argv[1], 'w')\nexcept OSError:\n    pass\n"
    subprocess.run([sys.executable, "-c", code, target], env=env, timeout=60, check=True)
    assert log.read_text().split("\t")[1:] == ["write", target + "\n"]
