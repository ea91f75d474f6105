"""The sandbox's step loop (drive, force models, guards, strobes, tracker) against a bare space.step loop.

Two configurations, each two worlds built from one seed, so both integrate bit-for-bit the same physics
(checked: ``identical_physics``) and only the sandbox's own work differs:

``vacuum``
    the shipped heavy scene in vacuum: the bare loop replays the same apparent gravity around
    ``space.step``.
``field``
    the shipped field scene (``reverse_buoyancy_light``: the resolved gas and the front/back walls, as
    ``scenes/*.toml`` ship them): the bare loop applies the same force models by the simplest code there is
    (read the bodies, zero the forces, each model's ``apply_step``, push, ``space.step``), on its own world's
    Space.

The repeats are interleaved in alternating order; each repeat's ratio is its sandbox time over the bare
time next to it, and the case reports their min, median and max (one noisy repeat is told apart from a
regression); ``overhead_ratio`` is the median. Then a control: the bare loop on both worlds, interleaved alike
(``control_ratio_*``): the same code on the same physics, so what it shows is the two worlds' own difference
(where pymunk's bodies and contacts landed in memory), the floor under what ``overhead_ratio`` can resolve;
``overhead_over_control`` is the one over the other: the loop's own share with the worlds' difference taken out.
Last, both loops in turn on the sandbox's own world (``same_world_ratio_*``): no layout difference at all, the
repeats then time consecutive stretches of the bed's motion instead of the same one.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from .runner import median_time

NAME = "overhead"
TARGET = 1.03
NEVER_STOP = {"tracker.exit_cycles": 10_000_000, "duration_s": 1e6}


def configurations(quick: bool) -> dict[str, tuple[str, dict]]:
    """name -> (scene, overrides); quick: the smoke bed (bare, and with the shipped field scene's force models)."""
    from .step_cost import FIELD_SCENE, smoke_with_force_models

    if quick:
        return {"vacuum": ("smoke", {}), "field": ("smoke", smoke_with_force_models())}
    # "bare bed": the vacuum scene without its walls, no force model at all: the step loop's own work against a bare
    # space.step loop, as issue 21 measured it before the shipped vacuum scenes had walls
    return {"vacuum": ("reverse_buoyancy_heavy_vacuum", {}), "field": (FIELD_SCENE, {}),
            "bare bed": ("reverse_buoyancy_heavy_vacuum", {"box.front_back_friction": 0.0})}


def bare_loop(world, steps: int) -> float:
    """``steps`` physics steps of ``world`` by the simplest code that gives its physics; returns the wall time (s).

    The apparent gravity is computed before the clock starts (the strictest baseline); the force models, if any,
    run as the pipeline runs them: read the bodies once, zero one force array, each model's ``apply_step``,
    push once.
    """
    import pymunk.batch

    from ...core.pipeline import BODY_FIELDS, StepState

    space, dt, models = world.space, world.physics_dt, world.force_models
    first = world.step_count * world.substeps
    apparent = world.drive.apparent_gravity_at
    gravities = [apparent((n + 0.5) * dt) for n in range(first, first + steps)]
    step = space.step
    if not models:
        start = time.perf_counter()
        for g in gravities:
            space.gravity = (0.0, g)
            step(dt)
        return time.perf_counter() - start
    state = StepState(world.batch_rows, dt)
    forces = pymunk.batch.Buffer()
    forces.set_float_buf(state.force.reshape(-1))
    bodies = pymunk.batch.Buffer()
    reads = any(model.reads_bodies for model in models)
    start = time.perf_counter()
    for n, g in enumerate(gravities, first):
        if reads:
            bodies.clear()
            pymunk.batch.get_space_bodies(space, BODY_FIELDS, bodies)
            state.bodies = np.frombuffer(bodies.float_buf(), dtype=np.float64).reshape(-1, 4)
        state.force[:] = 0.0
        state.step, state.g_eff, state.gravity = n, g, g
        for model in models:
            model.apply_step(state)
        pymunk.batch.set_space_bodies(space, pymunk.batch.BodyFields.FORCE, forces)
        space.gravity = (0.0, state.gravity)
        step(dt)
    return time.perf_counter() - start


def measure(scene_name: str, overrides: dict, steps: int, repeats: int):
    """One configuration: the sandbox's loop and the bare loop, interleaved ``repeats`` times (after an untimed
    warm-up of each: numba's kernels loaded); returns the figures and the sandbox's world."""
    from ...core.experiment import Experiment
    from ...core.scene import load_scene

    scene = load_scene(scene_name, {**overrides, **NEVER_STOP})
    experiment = Experiment(scene)
    bare_world = Experiment(scene).world
    world = experiment.world
    if world.frame != "container":
        raise ValueError(f"overhead: {scene_name} runs in the {world.frame} frame; the bare loop replays the "
                         "container frame only")
    physics_steps = steps * world.substeps

    def sandbox_loop(count=steps):
        experiment.advance_to(world.step_count + count)

    def bare(count=steps):
        wall = bare_loop(bare_world, count * world.substeps)
        bare_world.step_count += count
        return wall

    sandbox_loop(10), bare(10)
    sandbox_times, bare_times = [], []
    for k in range(repeats):  # interleaved, in alternating order, so both see the same machine state
        if k % 2:
            bare_times.append(bare())
            sandbox_times.append(median_time(sandbox_loop, 1, warmup=0)[0])
        else:
            sandbox_times.append(median_time(sandbox_loop, 1, warmup=0)[0])
            bare_times.append(bare())
    ratios = [s / b for s, b in zip(sandbox_times, bare_times)]
    # the control, after the sandbox's last repeat (its experiment is not stepped again): the bare loop on both
    # worlds, interleaved alike. Same code, same physics: whatever ratio this shows comes from the two worlds
    # themselves (where their bodies and contacts sit in memory), not from the sandbox's loop
    def sandbox_world_bare(count=steps):
        wall = bare_loop(world, count * world.substeps)
        world.step_count += count
        experiment.skip_missed_strobes()  # so its next chunk strobes on schedule
        return wall

    control = []
    for k in range(repeats):
        if k % 2:
            b = bare()
            a = sandbox_world_bare()
        else:
            a = sandbox_world_bare()
            b = bare()
        control.append(a / b)
    same = (world.intruder.position == bare_world.intruder.position and world.halted is None
            and world.step_count == bare_world.step_count)  # after both: the loops integrated the same physics

    # the same world, both loops in turn (alternating order): no difference of memory layout between the two, at
    # the price of consecutive stretches of the bed's motion (averaged over the repeats)
    same_world = []
    for k in range(repeats):
        if k % 2:
            b = sandbox_world_bare()
            a = median_time(sandbox_loop, 1, warmup=0)[0]
        else:
            a = median_time(sandbox_loop, 1, warmup=0)[0]
            b = sandbox_world_bare()
        same_world.append(a / b)
    if experiment.done or world.halted is not None:
        raise RuntimeError(f"overhead: {scene.name} stopped during the case ({experiment.stop_reason}): its chunks "
                           "timed less than they should")
    bare_step = statistics.median(bare_times) / physics_steps
    ratio = statistics.median(ratios)
    return {"scene": scene.name, "overrides": overrides, "force_models": [m.name for m in world.force_models],
            "beads": len(world.beads), "steps_per_repeat": physics_steps, "repeats": repeats,
            "sandbox_ms_per_step": 1e3 * statistics.median(sandbox_times) / physics_steps,
            "bare_ms_per_step": 1e3 * bare_step, "overhead_ratio": ratio, "ratio_min": min(ratios),
            "ratio_median": ratio, "ratio_max": max(ratios), "ratios": ratios, "identical_physics": bool(same),
            "control_ratio_median": statistics.median(control), "control_ratio_min": min(control),
            "control_ratio_max": max(control), "control_ratios": control,
            # the loop's own share, with the two worlds' own difference (the control) taken out
            "overhead_over_control": ratio / statistics.median(control),
            "same_world_ratio_median": statistics.median(same_world), "same_world_ratio_min": min(same_world),
            "same_world_ratio_max": max(same_world), "same_world_ratios": same_world,
            "target": TARGET, "passed": ratio <= TARGET and bool(same)}, world


def run(quick: bool, out: Path) -> dict:
    """The sandbox's step loop (drive, force models, guards, strobes, tracker) against a bare space.step loop."""
    from ...core.gas import SolidVelocityProbe

    # quick: still ~0.1 s a repeat for the bare bed, so timer noise stays small
    steps = {"vacuum": 2000 if quick else 4000, "field": 300 if quick else 4000, "bare bed": 4000}
    repeats = 3 if quick else 9
    results, worlds = {}, {}
    for name, (scene, overrides) in configurations(quick).items():
        results[name], worlds[name] = measure(scene, overrides, steps[name], repeats)
    vacuum, world = results["vacuum"], worlds["vacuum"]
    # the uniform gas's one probe of the solid's velocity, against the vacuum bed's bare step
    probe = SolidVelocityProbe(world.space, np.append(world.bead_rows, world.intruder_row),
                               np.append(world.bead_radii, world.scene.intruder.radius_m),
                               world.batch_rows).mean_vertical_velocity
    probe_s = median_time(lambda: [probe() for _ in range(1000)], 3)[0] / 1000
    vacuum["gas_probe_us"] = 1e6 * probe_s
    vacuum["gas_probe_fraction"] = probe_s / (vacuum["bare_ms_per_step"] / 1e3)
    return {**vacuum, "configurations": results, "passed": all(r["passed"] for r in results.values())}


def headline(r: dict) -> str:
    """One line for the terminal."""
    return "; ".join(f"{name} ({c['scene']}): overhead_ratio {c['overhead_ratio']:.3f} "
                     f"[{c['ratio_min']:.3f}-{c['ratio_max']:.3f} over {c['repeats']} repeats]"
                     f"{'' if c['identical_physics'] else ' PHYSICS DIFFERS'}"
                     f" (control, bare loop on both worlds: {c['control_ratio_median']:.3f}; overhead over it "
                     f"{c['overhead_over_control']:.3f}; both loops on one world {c['same_world_ratio_median']:.3f})"
                     for name, c in r["configurations"].items()) + f" (target <= {r['target']})"
