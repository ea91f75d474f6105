"""The command line's own manners (issue 12): one error prefix, --version, a viewer that needs a display says so."""

import os
import subprocess
import sys
import time

from sandbox import __version__
from sandbox.cli import main


def test_usage_errors_are_prefixed_once(capsys):
    assert main(["run"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sandbox run: error: the following arguments are required: scene") and err.count("error") == 1
    assert main(["model"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sandbox model: error: --ratio is required") and err.count("sandbox") == 1


def test_version():
    done = subprocess.run([sys.executable, "-m", "sandbox", "--version"], capture_output=True, text=True, timeout=30)
    assert done.returncode == 0 and done.stdout.strip() == f"sandbox {__version__}"


def test_view_without_a_display_ends_at_once_with_a_clear_message():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "sandbox", "view", "smoke"], capture_output=True, text=True,
                          timeout=30, env=env)
    assert done.returncode == 2 and time.perf_counter() - start < 15
    lines = [line for line in done.stderr.strip().splitlines() if line.startswith("sandbox")]
    assert len(lines) == 1 and "cannot open a window" in lines[0] and "Traceback" not in done.stderr


def test_view_with_a_driver_that_draws_nowhere_needs_frames():
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    done = subprocess.run([sys.executable, "-m", "sandbox", "view", "smoke"], capture_output=True, text=True,
                          timeout=30, env=env)
    assert done.returncode == 2 and "give --frames N" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    done = subprocess.run([sys.executable, "-m", "sandbox", "view", "smoke", "--frames", "2", "--size", "320x240"],
                          capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == 0, done.stderr
