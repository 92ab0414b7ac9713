import re
import subprocess
import sys
from pathlib import Path

import pytest

from callwm.cli import COMMANDS, main
from callwm.config import preset_names

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "callwm.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )


def test_unknown_config_key_is_one_line_exit_2():
    proc = run_cli("train", "--set", "nosuch.key=1")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "nosuch.key" in lines[0]
    assert "Traceback" not in proc.stderr


def test_usage_errors_are_one_line(capsys):
    assert main(["nosuchcommand"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid choice" in err[0]


def test_every_command_has_help(capsys):
    for name in COMMANDS:
        with pytest.raises(SystemExit) as info:
            main([name, "--help"])
        assert info.value.code == 0
        assert name in capsys.readouterr().out


def test_help_names_every_preset(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps the help text
    assert f"named preset ({', '.join(preset_names())})" in out
    assert "drive" in preset_names()


def test_doctor_passes_here(tmp_path):
    proc = run_cli("doctor", "--run-root", str(tmp_path / "runs"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for word in ("torch", "libsumo", "netconvert", "run directory"):
        assert word in proc.stdout
    assert "FAIL" not in proc.stdout


def test_doctor_fails_on_unwritable_run_root(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    proc = run_cli("doctor", "--run-root", str(blocker / "runs"))
    assert proc.returncode == 1
    assert "FAIL" in proc.stdout


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", text, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_readme_opens_with_two_commands_that_ci_runs():
    commands = _readme_commands()
    assert len(commands) == 2
    ci = (ROOT / ".ci" / "run").read_text()
    # command 2 = venv && activate && install && test: CI runs its install and test steps
    steps = [s.strip() for s in commands[1].split("&&")]
    install, test = steps[-2], steps[-1]
    ci_lines = [line.strip() for line in ci.splitlines()]
    assert install in ci_lines
    assert test in ci_lines


def test_verbosity_flags_work_before_and_after_the_command():
    from callwm.cli import _log_level, build_parser
    from callwm.errors import UserError

    parse = build_parser().parse_args
    assert _log_level(parse(["doctor"])) == 0
    assert _log_level(parse(["-q", "doctor"])) == -1
    assert _log_level(parse(["doctor", "-q"])) == -1
    assert _log_level(parse(["-v", "doctor", "-v"])) == 2
    with pytest.raises(UserError, match="-q and -v"):
        _log_level(parse(["-q", "doctor", "-v"]))
    # a bench target's own arguments may come first
    assert _log_level(parse(["bench", "model", "--params", "-q"])) == -1
    assert _log_level(parse(["bench", "-q", "model", "--params"])) == -1
    assert _log_level(parse(["bench", "model", "-v", "--params"])) == 1


def test_version_is_the_installed_package_version():
    from importlib.metadata import version

    import callwm

    proc = run_cli("--version")
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"callwm {callwm.__version__}" == f"callwm {version('callwm')}"


def test_a_reader_that_leaves_early_gets_no_traceback():
    # `callwm maps list | head -0`: stdout's reader is gone before callwm writes
    proc = subprocess.Popen(
        [sys.executable, "-m", "callwm.cli", "maps", "list"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
    )
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141 and "Traceback" not in err and "BrokenPipe" not in err
