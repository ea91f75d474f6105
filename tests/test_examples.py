"""The scripts in examples/ run as a researcher would run them, and say what they should."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(name, cwd, *args):
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_the_examples_folder_holds_the_three_scripts_and_the_pytest_file():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == ["custom_scene.py", "plot_trajectory.py", "sweep.py",
                                                             "test_scene_checks.py"]


def test_a_sweep_in_ten_lines(tmp_path):
    out = _run("sweep.py", tmp_path)
    lines = out.strip().splitlines()
    assert len(lines) == 5 and lines[-1].startswith("v = ")
    assert all(": rise (" in line for line in lines[2:4])  # the heavy intruder rises in air
    assert list(tmp_path.iterdir()) == []  # in memory: nothing written


def test_a_scene_built_in_code(tmp_path):
    out = _run("custom_scene.py", tmp_path)
    assert out.startswith("narrow_tap: 80 beads") and "refused: <scene>: beads.count = -3" in out


@pytest.mark.parametrize("target", [None, "plots/run.png"])
def test_a_plot_of_a_trajectory(tmp_path, target):
    if target:
        (tmp_path / "plots").mkdir()
    _run("plot_trajectory.py", tmp_path, *([target] if target else []))
    png = (tmp_path / (target or "trajectory.png")).read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_scene_checks_a_pytest_user_parametrizes(tmp_path):
    """The example as a user runs it, on the smoke scene only (every shipped scene would take minutes)."""
    # -n 0: in this one process (the repository's addopts spread tests over every core; one test needs none)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "0", "-k", "smoke",
                           str(EXAMPLES / "test_scene_checks.py")], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 passed" in proc.stdout and "deselected" in proc.stdout  # one test per shipped scene, smoke's ran
