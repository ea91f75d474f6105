"""The command line's own manners (issue 12): one error prefix, --version, a viewer that needs a display says so."""

import os
import subprocess
import sys
import time

import sandbox as sb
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


def test_the_text_summary_never_states_a_direction_against_the_velocity_it_shows():
    # a flying vacuum bed seen at alternating heights: the intruder reached the surface, its in-bed fit is noise
    import json

    from sandbox.cli import human_summary

    summary = json.loads(sb.run(sb.load_scene("smoke", {"duration_s": 0.5})).to_json())
    summary.update(direction="rise", stop_reason="reached_surface", velocity_mm_s=-26.69, velocity_ci95_mm_s=513.7,
                   samples_used=6, transit_velocity_mm_s=11.0)
    first = human_summary(summary).splitlines()[0]
    assert "RISES: +11.0 mm/s from first to last strobe" in first and "too noisy" in first
    assert "RISES: v = -26.69" not in first
    summary.update(velocity_mm_s=12.0, velocity_ci95_mm_s=2.0, velocity_bottom_mm_s=11.0, velocity_middle_mm_s=12.0,
                   velocity_top_mm_s=13.0, transit_line_r2=0.99)
    text = human_summary(summary)
    assert "RISES: v = +12.00 ± 2.00 mm/s" in text and "+11.0 / +12.0 / +13.0 mm/s" in text and "R² = 0.99" in text


def test_a_run_outside_the_validated_mass_envelope_says_so():
    # heavier intruders than the stress map validates (1000 bead masses) run: the summary and the text say where
    import json

    from sandbox.cli import human_summary

    summary = json.loads(sb.run(sb.load_scene("smoke", {"duration_s": 0.3, "intruder.density_ratio": 200})).to_json())
    assert summary["intruder_bead_mass_ratio"] > 1000
    assert "OUTSIDE THE VALIDATED ENVELOPE" in human_summary(summary)
    summary["intruder_bead_mass_ratio"] = 40.0
    assert "OUTSIDE" not in human_summary(summary)
