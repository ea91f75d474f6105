"""The sandbox's step loop (drive, strobes, tracker, guards) against a bare space.step loop.

Two worlds built from one seed: the bare loop replays the same apparent gravity, so both integrate
bit-for-bit the same physics (checked: ``identical_physics``) and only the sandbox's own work differs.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from .runner import median_time

NAME = "overhead"


def run(quick: bool, out: Path) -> dict:
    """The sandbox's step loop (drive, strobes, tracker, guards) against a bare space.step loop."""
    from ...core.experiment import Experiment
    from ...core.scene import load_scene

    # Vacuum, so that a bare loop can replay the forcing exactly (the gas's force depends on the
    # state; its cost is physics and reported apart as gas_probe_fraction).
    scene = load_scene("smoke" if quick else "reverse_buoyancy_heavy_vacuum",
                       {"tracker.exit_cycles": 10_000_000, "duration_s": 1e6})
    # Two identical worlds from one seed: the bare loop replays the same apparent gravity, so both
    # integrate bit-for-bit the same physics and only the sandbox's own work differs.
    experiment = Experiment(scene)
    bare_world = Experiment(scene).world
    world = experiment.world
    steps = 2000 if quick else 4000  # quick: still ~0.1 s a repeat, so timer noise stays small
    dt = world.dt

    def sandbox_loop():
        experiment.advance_to(world.step_count + steps)

    def bare_loop():
        space, n0 = bare_world.space, bare_world.step_count
        gravities = [(0.0, world.drive.apparent_gravity_at((n + 0.5) * dt)) for n in range(n0, n0 + steps)]
        step = space.step
        start = time.perf_counter()
        for gravity in gravities:
            space.gravity = gravity
            step(dt)
        bare_world.step_count += steps
        return time.perf_counter() - start

    repeats = 5 if quick else 9
    sandbox_times, bare_times = [], []
    for k in range(repeats):  # interleaved, in alternating order, so both see the same machine state
        if k % 2:
            bare_times.append(bare_loop())
            sandbox_times.append(median_time(sandbox_loop, 1, warmup=0)[0])
        else:
            sandbox_times.append(median_time(sandbox_loop, 1, warmup=0)[0])
            bare_times.append(bare_loop())
    ratio = statistics.median(sandbox_times) / statistics.median(bare_times)
    same = world.intruder.position == bare_world.intruder.position
    from ...core.gas import SolidVelocityProbe

    probe = SolidVelocityProbe(world.space, np.append(world.bead_rows, world.intruder_row),
                               np.append(world.bead_radii, scene.intruder.radius_m), world.batch_rows).mean_vertical_velocity
    probe_s = median_time(lambda: [probe() for _ in range(1000)], 3)[0] / 1000
    bare_step = statistics.median(bare_times) / steps
    return {"scene": scene.name, "beads": len(world.beads), "steps_per_repeat": steps, "repeats": repeats,
            "sandbox_ms_per_step": 1e3 * statistics.median(sandbox_times) / steps,
            "bare_ms_per_step": 1e3 * bare_step, "overhead_ratio": ratio, "identical_physics": bool(same),
            "gas_probe_us": 1e6 * probe_s, "gas_probe_fraction": probe_s / bare_step,
            "target": 1.03, "passed": ratio <= 1.03 and bool(same)}


def headline(r: dict) -> str:
    """One line for the terminal."""
    return f"overhead_ratio {r['overhead_ratio']:.3f} (target <= {r['target']})"
