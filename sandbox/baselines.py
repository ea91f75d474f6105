"""Peers for the time-to-answer benchmark: the same bed in a first-attempt pymunk script and in Box2D v3.

Both start from the sandbox's own bed (radii and lattice from the seed, the same box and drive),
are tracked by the sandbox's tracker at the same strobe phase, and stop on the same rule: the
velocity known to the asked relative 95 % CI, or the intruder at surface or floor, or the time
limit. Only the engine and its settings differ.

``first_attempt_pymunk``: what a user writes first: pymunk's defaults (bounding-box tree, a
collision slop of 0.1 length units, the 60 Hz bias), gravity set each step, no guards.
``box2d_v3``: Box2D v3.1 through ``pyb2d3`` (the ``bench`` extra) with its soft-step solver,
4 substeps of a 2 ms step, lengths scaled so that its tolerances suit millimetre discs.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .drive import STANDARD_GRAVITY as G
from .scene import Scene
from .tracker import IntruderTracker
from .world import World, column_median


def _track_until(tracker: IntruderTracker, limit_s: float, clock_start: float, sample) -> dict:
    """Drive ``sample()`` (advance one cycle, return t, x, y, surface, base) until the tracker knows."""
    while not tracker.done:
        t, x, y, surface, base = sample()
        tracker.add(len(tracker.times), t, x, y, surface, base)
        if t >= limit_s:
            break
    estimate = tracker.estimate()
    return {"wall_time_s": time.perf_counter() - clock_start,
            "velocity_mm_s": 1e3 * estimate.velocity_m_s if estimate else None,
            "ci95_mm_s": 1e3 * estimate.ci95_m_s if estimate else None,
            "stop_reason": tracker.stop_reason or "time_limit", "sim_time_s": tracker.times[-1] if tracker.times else 0,
            "reached_target": tracker.stop_reason == "precision"}


def first_attempt_pymunk(scene: Scene, target_rel_ci95: float, limit_s: float) -> dict:
    """The sandbox's bed stepped with pymunk's default index and contact settings."""
    from .experiment import Experiment

    start = time.perf_counter()
    naive = scene.with_overrides({"solver.broadphase": "tree", "guards.max_overlap_ratio": 1e9,
                                  "guards.max_speed_factor": 1e9, "guards.max_energy_factor": 1e9,
                                  "tracker.stop_rel_ci95": target_rel_ci95, "duration_s": limit_s})
    world = World(naive, settle=False)
    world.space.collision_slop = 0.1  # pymunk's default, meant for pixels
    world.space.collision_bias = (1 - 0.1) ** 60
    world.settle()
    experiment = Experiment(naive, world=world)
    summary = experiment.run()
    return {"wall_time_s": time.perf_counter() - start, "velocity_mm_s": summary["velocity_mm_s"],
            "ci95_mm_s": summary["velocity_ci95_mm_s"], "stop_reason": summary["stop_reason"],
            "sim_time_s": summary["sim_time_s"], "reached_target": summary["stop_reason"] == "precision",
            "max_overlap_ratio": summary["max_overlap_ratio"], "packing_fraction": summary["packing_fraction"],
            "settings": "pymunk defaults: bounding-box tree, collision_slop 0.1, collision_bias 0.9^60"}


def box2d_v3(scene: Scene, target_rel_ci95: float, limit_s: float, dt: float = 0.002, substeps: int = 4) -> dict:
    """The sandbox's bed in Box2D v3 (container frame: static box, apparent gravity set each step)."""
    try:
        import pyb2d3 as b2
    except ImportError:
        return {"skipped": "Box2D v3 bindings not installed: pip install -e '.[bench]'"}
    start = time.perf_counter()
    template = World(scene, settle=False)  # the same radii and lattice, from the same seed
    positions, _ = template.bead_state()
    ix, iy = template.intruder_position()
    radii = template.bead_radii
    box, beads, intr = scene.box, scene.beads, scene.intruder
    b2.set_length_units_per_meter(4 * beads.radius_m)  # its slop and margins assume ~1-unit objects
    world = b2.World(gravity=(0.0, -G), maximum_linear_speed=100.0, restitution_threshold=0.01)
    walls = world.create_static_body(position=(0.0, 0.0))
    wall_material = b2.surface_material(friction=box.friction, restitution=box.elasticity)
    w, h, t = box.width_m, box.height_m, box.wall_thickness_m
    for cx, cy, hx, hy in ((w / 2, -t / 2, w / 2 + t, t / 2), (-t / 2, h / 2, t / 2, h / 2 + t),
                           (w + t / 2, h / 2, t / 2, h / 2 + t), (w / 2, h + t / 2, w / 2 + t, t / 2)):
        walls.create_polygon_shape(b2.shape_def(material=wall_material), b2.box(hx, hy, center=(cx, cy)))
    bead_def = b2.shape_def(material=b2.surface_material(friction=beads.friction, restitution=beads.elasticity),
                            density=beads.density_kg_m3 * box.depth_m)
    bodies = b2.Bodies()
    for (x, y), r in zip(positions, radii):
        body = world.create_dynamic_body(position=(float(x), float(y)))
        body.create_circle_shape(bead_def, b2.circle(radius=float(r)))
        bodies.append(body)
    intruder = world.create_dynamic_body(position=(ix, iy))
    intruder.create_circle_shape(b2.shape_def(material=b2.surface_material(friction=intr.friction,
                                                                          restitution=intr.elasticity),
                                              density=beads.density_kg_m3 * box.depth_m), b2.circle(radius=intr.radius_m))
    for _ in range(int(round(scene.settle_s / dt))):
        world.step(dt, substeps)
    settled = bodies.get_positions().astype(np.float64)
    surface = column_median(settled[:, 0], settled[:, 1] + radii, w, beads.radius_m, lowest=False)
    phi = float(np.sum(np.pi * radii**2)) / (w * surface - math.pi * intr.radius_m**2)
    mass = intr.density_ratio * beads.density_kg_m3 * phi * math.pi * intr.radius_m**2 * box.depth_m
    data = intruder.mass_data
    data.mass, data.rotational_inertia = mass, 0.5 * mass * intr.radius_m**2
    intruder.mass_data = data

    drive = scene.drive()
    tracker = IntruderTracker(dataclasses.replace(scene.tracker, stop_rel_ci95=target_rel_ci95), intr.radius_m)
    state = {"n": 0, "cycle": 0}
    phase = scene.tracker.strobe_phase_rad / (2 * math.pi)

    def sample():
        next_step = int(round((state["cycle"] + phase) / scene.shaking.frequency_hz / dt))
        while state["n"] < next_step:
            world.gravity = (0.0, drive.apparent_gravity_at((state["n"] + 0.5) * dt))
            world.step(dt, substeps)
            state["n"] += 1
        state["cycle"] += 1
        p = bodies.get_positions().astype(np.float64)
        x, y = intruder.position
        return (state["n"] * dt, float(x), float(y),
                column_median(p[:, 0], p[:, 1] + radii, w, beads.radius_m, lowest=False),
                column_median(p[:, 0], p[:, 1] - radii, w, beads.radius_m, lowest=True))

    result = _track_until(tracker, limit_s, start, sample)
    result.update(settings=f"Box2D v3.1 (pyb2d3): dt {dt * 1e3:g} ms, {substeps} substeps, "
                           f"length units per metre {4 * beads.radius_m:g}", packing_fraction=phi)
    return result
