"""The command-line front end."""
import subprocess
import sys

import numpy as np
import pytest

from cobot_calib.cli import COMMANDS


def run(*args):
    return subprocess.run([sys.executable, "-m", "cobot_calib", *args], capture_output=True, text=True)


def test_help_lists_every_command():
    out = run("--help")
    assert out.returncode == 0
    for name in COMMANDS:
        assert name in out.stdout


def test_fk_prints_the_tool_pose():
    out = run("fk", "--robot", "panda", "--q", "0,0,0,0,0,0,0")
    assert out.returncode == 0, out.stderr
    line = next(l for l in out.stdout.splitlines() if l.startswith("position"))
    assert np.allclose([float(v) for v in line.split()[2:]], [0.088, 0.0, 0.926])


@pytest.mark.parametrize("args, message", [
    (("fk", "--robot", "panda", "--q", "0,0"), "expected 7 joint values"),
    (("fk", "--robot", "nope", "--q", "0"), "unknown robot 'nope'"),
    (("fk", "--robot", "panda", "--q", "a,b"), "comma-separated numbers"),
])
def test_fk_bad_input_exits_2_with_a_clear_message(args, message):
    out = run(*args)
    assert out.returncode == 2 and message in out.stderr


def test_robots_exports_every_config(tmp_path):
    out = run("robots", "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    for name in ("panda", "panda_craig", "aubo_i5"):
        assert (tmp_path / name / "model.yaml").exists() and (tmp_path / name / "model.urdf").exists()


def test_a_broken_command_module_reports_itself_without_breaking_the_others(monkeypatch):
    from click.testing import CliRunner

    from cobot_calib import cli
    monkeypatch.setitem(cli.COMMANDS, "ghost", ("cobot_calib.no_such_module:command", "A command whose module is missing."))
    runner = CliRunner()
    out = runner.invoke(cli.cli, ["ghost"])
    assert out.exit_code != 0 and "not available" in out.output
    assert runner.invoke(cli.cli, ["--help"]).exit_code == 0
