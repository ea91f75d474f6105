"""Benchmarks: named cases with fixed seeds, warm-up excluded, repeats, medians; results with the machine.

``sandbox bench [NAME ...] [--quick] [--json] [--out DIR]`` (``--list`` names the cases).

validation     errors against exact solutions: free fall; a disc bouncing on a vibrating plate
               against the exact event-driven impact sequence; the resting overlap of a settled
               column; the kinetic energy of an elastic gas of discs without gravity.
pareto         the intruder velocity of the shipped heavy and light scenes over dt x iterations x
               contact slop x broadphase: wall time against error (bias and spread against a
               converged reference averaged over seeds), with the Pareto front.
time-to-answer wall time until the heavy scene's velocity is known to ±10 % (95 % CI): the
               sandbox's settings, a first-attempt pymunk script, and Box2D v3 (pyb2d3).
overhead       the sandbox's step loop (drive, tracker, guards) against bare ``space.step``.
scaling        µs per disc-step and memory per disc from 100 to 5000 discs.

Every case returns a JSON-able dict; tolerances are stated in the results (``tolerance`` and
``passed``) so the tests can check them.
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np

from ...core.drive import STANDARD_GRAVITY as G
from ...core.outputs import clean_for_json, write_csv, write_json

CASES: dict[str, Callable[[bool, Path], dict]] = {}
DEFAULT_OUT = Path("benchmarks/results")


def case(name: str):
    def register(fn):
        CASES[name] = fn
        return fn

    return register


def machine() -> dict:
    import numpy
    import pymunk

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "pymunk": pymunk.version, "numpy": numpy.__version__, "date": time.strftime("%Y-%m-%d")}


def median_time(fn, repeats: int, warmup: int = 1) -> tuple[float, list[float]]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times


# ============================================================================ validation
def _free_fall(quick: bool) -> dict:
    from ...core.scene import load_scene
    from ...core.world import World

    rows = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        scene = load_scene("smoke", {"solver.frame": "lab", "solver.dt_s": dt, "shaking.gamma": 0.5})
        world = World(scene, settle=False)
        world.intruder.position = (0.03, 0.095 + world.box_offset_m())
        world.intruder.velocity = (0.0, 0.0)
        y0 = world.intruder.position.y
        world.step(int(round(0.04 / dt)))
        t = world.time_s
        error = world.intruder.position.y - (y0 - 0.5 * G * t * t)
        rows.append({"dt_s": dt, "t_s": t, "error_m": error, "expected_error_m": 0.5 * G * t * dt})
    order = math.log(abs(rows[0]["error_m"]) / abs(rows[2]["error_m"])) / math.log(4)
    worst = max(abs(r["error_m"] / r["expected_error_m"] - 1) for r in rows)
    return {"rows": rows, "order": order, "error_vs_theory": worst,
            "tolerance": {"order": [0.95, 1.05], "error_vs_theory": 1e-6},
            "passed": 0.95 <= order <= 1.05 and worst < 1e-6,
            "note": "pymunk integrates positions with the previous step's velocity: y = y0 − ½gt² + ½g·t·dt"}


def exact_bounces(amplitude: float, omega: float, restitution: float, radius: float, t0: float, impacts: int,
                  g: float = G) -> list[tuple[float, float, float]]:
    """Event-driven impact sequence of a disc on a plate at y = A cos ωt: (time, v before, v after).

    Flights are exact parabolas, impacts are bracketed roots, each impact reverses the relative
    velocity times e. A disc that comes to rest on the plate (e = 0) rides it until the plate's
    deceleration exceeds g again, then takes off.
    """
    from scipy.optimize import brentq

    def plate(t):
        return amplitude * math.cos(omega * t)

    def plate_v(t):
        return -amplitude * omega * math.sin(omega * t)

    def next_takeoff(t):
        while -amplitude * omega**2 * math.cos(omega * t) > -g:
            t += 1e-6
        return t

    t = next_takeoff(t0)
    y, v = plate(t) + radius, plate_v(t)
    out = []
    step = 2e-4
    while len(out) < impacts:
        start = t

        def gap(tt):
            return y + v * (tt - start) - 0.5 * g * (tt - start) ** 2 - radius - plate(tt)

        a = start + 1e-7
        while gap(a + step) > 0:
            a += step
            if a - start > 10:
                return out
        hit = brentq(gap, a, a + step, xtol=1e-14)
        v_in = v - g * (hit - start)
        v_out = plate_v(hit) + restitution * (plate_v(hit) - v_in)
        out.append((hit, v_in, v_out))
        if v_out - plate_v(hit) < 1e-9:  # at rest on the plate: ride it to the next take-off
            t = next_takeoff(hit)
            y, v = plate(t) + radius, plate_v(t)
        else:
            t, y, v = hit, plate(hit) + radius, v_out
    return out


def simulated_bounces(amplitude: float, omega: float, restitution: float, radius: float, t0: float, dt: float,
                      duration: float) -> list[tuple[float, float, float]]:
    """The same disc and plate in pymunk with the sandbox's contact settings (lab frame, kinematic plate)."""
    import pymunk

    from ...core.scene import Solver
    from ...core.world import configure_space

    space, _ = configure_space(Solver(dt_s=dt, broadphase="tree"), radius, 2)
    space.gravity = (0.0, -G)
    plate = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    plate.position = (0.0, amplitude * math.cos(omega * t0))
    thickness = 4 * radius
    surface = pymunk.Segment(plate, (-0.2, -thickness / 2), (0.2, -thickness / 2), thickness / 2)
    surface.elasticity, surface.friction = 1.0, 0.0
    disc = pymunk.Body(1.0, pymunk.moment_for_circle(1.0, 0, radius))
    disc.position = (0.0, plate.position.y + radius)
    disc.velocity = (0.0, -amplitude * omega * math.sin(omega * t0))
    shape = pymunk.Circle(disc, radius)
    shape.elasticity, shape.friction = restitution, 0.0  # pymunk multiplies the two elasticities
    space.add(plate, surface, disc, shape)
    impacts = []
    n0 = int(round(t0 / dt))
    steps = int(round(duration / dt))
    previous = disc.velocity.y
    flight = 0  # consecutive steps in free fall (dv = −g dt)
    for n in range(n0, n0 + steps):
        y_now, y_next = amplitude * math.cos(omega * n * dt), amplitude * math.cos(omega * (n + 1) * dt)
        plate.position = (0.0, y_now)
        plate.velocity = (0.0, (y_next - y_now) / dt)
        space.step(dt)
        v = disc.velocity.y
        if abs(v - previous + G * dt) < 1e-6 * G * dt + 1e-12:
            flight += 1
        else:
            if flight >= 3:  # a velocity jump after a flight: an impact, at the step it happened
                impacts.append(((n + 1) * dt, previous, v))
            flight = 0
        previous = v
    return impacts


def _bouncing_disc(quick: bool) -> dict:
    """Impact times and velocities against the event-driven sequence, for e = 0 (regular) and e = 0.5."""
    f, r = 11.7, 0.005
    omega = 2 * math.pi * f
    t0 = math.pi / omega  # plate at its lowest: the disc rests on it, pressed down
    # e = 0.5 is chaotic past its second impact (a step of error grows into a different sequence)
    cases = {"inelastic": (2.5, 0.0, 8), "restitution_0.5": (3.0, 0.5, 2)}
    rows, worst = [], {}
    for label, (gamma, e, count) in cases.items():
        amplitude = gamma * G / omega**2
        exact = exact_bounces(amplitude, omega, e, r, t0, impacts=count)
        for dt in ((5e-4,) if quick else (1e-3, 5e-4, 2.5e-4)):
            sim = simulated_bounces(amplitude, omega, e, r, t0, dt, duration=exact[-1][0] - t0 + 0.05)
            scale = max(abs(x[1]) for x in exact)
            for k, (ex, sm) in enumerate(zip(exact, sim)):
                rows.append({"case": label, "gamma": gamma, "restitution": e, "dt_s": dt, "impact": k,
                             "t_exact_s": ex[0], "t_sim_s": sm[0], "time_error_steps": (sm[0] - ex[0]) / dt,
                             "v_in_exact_m_s": ex[1], "v_in_sim_m_s": sm[1], "v_out_exact_m_s": ex[2],
                             "v_out_sim_m_s": sm[2], "velocity_error": max(abs(sm[1] - ex[1]), abs(sm[2] - ex[2])) / scale})
            mine = [x for x in rows if x["case"] == label and x["dt_s"] == dt]
            worst[(label, dt)] = (len(mine) == count, max(abs(x["time_error_steps"]) for x in mine),
                                  max(x["velocity_error"] for x in mine))
    at_shipped = [v for (label, dt), v in worst.items() if dt == 5e-4]
    time_err = max(v[1] for v in at_shipped)
    vel_err = max(v[2] for v in at_shipped)
    return {"rows": rows, "time_error_steps": time_err, "velocity_error": vel_err,
            "per_case": {f"{label} dt={dt:g}": {"all_impacts": v[0], "time_error_steps": v[1], "velocity_error": v[2]}
                         for (label, dt), v in worst.items()},
            "tolerance": {"time_error_steps": 3.0, "velocity_error": 0.05},
            "note": "an impact is seen one to two steps late: pymunk makes a contact only once the shapes overlap",
            "passed": all(v[0] for v in at_shipped) and time_err <= 3.0 and vel_err <= 0.05}


def _settled_column(quick: bool) -> dict:
    """A single column of discs in a box one diameter wide: overlaps at rest against exact zero."""
    import pymunk

    from ...core.scene import Solver
    from ...core.world import configure_space

    r, n, dt = 0.0025, 20, 5e-4
    space, _ = configure_space(Solver(dt_s=dt, broadphase="tree"), r, n)
    space.gravity = (0.0, -G)
    width = 2 * r * 1.02
    wall = 4 * r
    for a, b in (((-wall, -wall / 2), (width + wall, -wall / 2)), ((-wall / 2, -wall), (-wall / 2, 1.0)),
                 ((width + wall / 2, -wall), (width + wall / 2, 1.0))):
        segment = pymunk.Segment(space.static_body, a, b, wall / 2)
        segment.friction, segment.elasticity = 0.5, 0.5
        space.add(segment)
    bodies = []
    for k in range(n):
        body = pymunk.Body(1e-4, pymunk.moment_for_circle(1e-4, 0, r))
        body.position = (width / 2, r + k * 2.05 * r)
        shape = pymunk.Circle(body, r)
        shape.friction, shape.elasticity = 0.5, 0.5
        space.add(body, shape)
        bodies.append(body)
    for _ in range(int(2.0 / dt)):
        space.step(dt)
    heights = np.array([b.position.y for b in bodies])
    gaps = np.diff(np.concatenate([[-r], heights])) - 2 * r  # centre spacing minus a diameter (floor: radius)
    overlap = -gaps / r
    slop = Solver().slop_ratio
    return {"discs": n, "mean_overlap_ratio": float(overlap.mean()), "max_overlap_ratio": float(overlap.max()),
            "slop_ratio": slop, "column_height_error_m": float(heights[-1] + r - 2 * r * n),
            "tolerance": {"max_overlap_ratio": 0.05}, "passed": float(overlap.max()) < 0.05}


def _elastic_gas(quick: bool) -> dict:
    """Discs with e = 1, no friction, no gravity: kinetic energy should stay what it was."""
    import pymunk

    from ...core.scene import Solver
    from ...core.world import configure_space

    rng = np.random.default_rng(7)
    r, dt, n = 0.0025, 5e-4, 100 if quick else 300
    size = 0.15
    space, _ = configure_space(Solver(dt_s=dt), r, n)
    space.gravity = (0.0, 0.0)
    wall = 4 * r
    for a, b in (((-wall, -wall / 2), (size + wall, -wall / 2)), ((-wall, size + wall / 2), (size + wall, size + wall / 2)),
                 ((-wall / 2, -wall), (-wall / 2, size + wall)), ((size + wall / 2, -wall), (size + wall / 2, size + wall))):
        segment = pymunk.Segment(space.static_body, a, b, wall / 2)
        segment.friction, segment.elasticity = 0.0, 1.0
        space.add(segment)
    side = int(math.ceil(math.sqrt(n)))
    bodies = []
    for k in range(n):
        body = pymunk.Body(1e-3, pymunk.moment_for_circle(1e-3, 0, r))
        body.position = ((k % side + 0.5) * size / side, (k // side + 0.5) * size / side)
        body.velocity = tuple(rng.normal(0, 0.3, 2))
        shape = pymunk.Circle(body, r)
        shape.friction, shape.elasticity = 0.0, 1.0
        space.add(body, shape)
        bodies.append(body)

    def energy():
        return sum(0.5 * b.mass * b.velocity.length_squared + 0.5 * b.moment * b.angular_velocity**2 for b in bodies)

    e0 = energy()
    drift = []
    steps = int((1.0 if quick else 4.0) / dt)
    for k in range(steps):
        space.step(dt)
        if k % 200 == 199:
            drift.append(energy() / e0 - 1)
    worst = max(abs(d) for d in drift)
    return {"discs": n, "duration_s": steps * dt, "final_energy_drift": drift[-1], "max_energy_drift": worst,
            "tolerance": {"max_energy_drift": 0.05}, "passed": worst < 0.05}


@case("validation")
def validation(quick: bool, out: Path) -> dict:
    """Errors against exact solutions: free fall, bouncing disc, settled column, elastic gas."""
    parts = {"free_fall": _free_fall(quick), "bouncing_disc": _bouncing_disc(quick),
             "settled_column": _settled_column(quick), "elastic_gas": _elastic_gas(quick)}
    return {**parts, "passed": all(p["passed"] for p in parts.values())}


# ============================================================================ overhead
@case("overhead")
def overhead(quick: bool, out: Path) -> dict:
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
    probe = world._velocity_probe.mean_vertical_velocity
    probe_s = median_time(lambda: [probe() for _ in range(1000)], 3)[0] / 1000
    bare_step = statistics.median(bare_times) / steps
    return {"scene": scene.name, "beads": len(world.beads), "steps_per_repeat": steps, "repeats": repeats,
            "sandbox_ms_per_step": 1e3 * statistics.median(sandbox_times) / steps,
            "bare_ms_per_step": 1e3 * bare_step, "overhead_ratio": ratio, "identical_physics": bool(same),
            "gas_probe_us": 1e6 * probe_s, "gas_probe_fraction": probe_s / bare_step,
            "target": 1.03, "passed": ratio <= 1.03 and bool(same)}


# ============================================================================ scaling
_SCALING_PROBE = r"""
import ctypes, json, os, sys, time, tracemalloc
os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})  # one core, no migrations: the timing is the engine's
from sandbox.core.scene import load_scene
from sandbox.core.world import World
count = int(sys.argv[1]); steps = int(sys.argv[2])

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ('arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks', 'uordblks', 'fordblks',
                 'keepcost')]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2

def c_heap():  # bytes malloc has handed out (pymunk's bodies, shapes, contacts and index live here)
    info = libc.mallinfo2()
    return info.uordblks + info.hblkhd

# a bed of constant depth (~10 cm) widening with the count: the same physics per disc at every size,
# so the figure is the engine's scaling, not a deeper bed's
# (1.0033 = the mean of (r/r0)² for radii spread ±10 %; 0.82 the settled packing fraction)
width = max(0.045, count * 3.1416 * 0.0025**2 * 1.0033 / (0.82 * 0.10))
over = {'beads.count': count, 'box.width_m': width, 'box.height_m': 0.3, 'settle_s': 1.0,
        'intruder.radius_m': 0.006, 'tracker.margin_m': 0.005}
scene = load_scene('smoke', over)
World(load_scene('smoke', {'settle_s': 0.01})).step(10)  # warm-up: lazy imports and caches off the count
tracemalloc.start()
heap0 = c_heap()
world = World(scene)
world.step(200)  # contacts and the index are allocated once the bed has settled and shakes
python_bytes = tracemalloc.get_traced_memory()[0]
tracemalloc.stop()
heap1 = c_heap()
start = time.perf_counter(); world.step(steps); wall = time.perf_counter() - start
print(json.dumps({'discs': count + 1, 'us_per_disc_step': 1e6 * wall / steps / (count + 1),
                  'ms_per_step': 1e3 * wall / steps, 'bytes_per_disc': (python_bytes + heap1 - heap0) / (count + 1),
                  'python_bytes_per_disc': python_bytes / (count + 1), 'c_bytes_per_disc': (heap1 - heap0) / (count + 1)}))
"""


@case("scaling")
def scaling(quick: bool, out: Path) -> dict:
    """µs per disc-step and memory per disc, 100 to 5000 discs (a fresh process per size)."""
    counts = [100, 300] if quick else [100, 300, 1000, 3000, 5000]
    rows = []
    for count in counts:
        steps = 300 if quick else max(500, int(2e6 / count))
        samples = []
        for _ in range(1 if quick else 5):  # a fresh process each time: memory measured from a clean heap
            proc = subprocess.run([sys.executable, "-c", _SCALING_PROBE, str(count), str(steps)],
                                  capture_output=True, text=True, check=True)
            samples.append(json.loads(proc.stdout))
        row = {k: statistics.median(s[k] for s in samples) for k in samples[0]}
        rows.append(row)
    # Memory: allocations counted exactly (tracemalloc for Python objects, malloc's own count for
    # pymunk's C structures), not resident pages, which grow in steps and reuse freed memory. A
    # world also has a part that does not grow with the discs (walls hashed into cells, the hash
    # table's minimum size): the straight-line fit over the sizes separates it, and "per disc" is
    # what is left divided by the discs.
    discs = np.array([r["discs"] for r in rows], dtype=float)
    total = np.array([r["bytes_per_disc"] * r["discs"] for r in rows])
    slope, fixed = np.polyfit(discs, total, 1)
    for row, t in zip(rows, total):
        row["allocated_bytes"] = float(t)
        row["bytes_per_disc"] = float((t - fixed) / row["discs"])
    per = [r["us_per_disc_step"] for r in rows]
    spread = max(per) / min(per)
    memory = [r["bytes_per_disc"] for r in rows]
    memory_spread = max(memory) / min(memory) if min(memory) > 0 else float("inf")
    write_csv(out / "scaling.csv", list(rows[0]), [[r[k] for k in rows[0]] for r in rows])
    _plot_scaling(rows, out / "scaling.png")
    return {"rows": rows, "us_per_disc_step_max_over_min": spread, "bytes_per_disc_marginal": float(slope),
            "fixed_bytes": float(fixed), "bytes_per_disc_max_over_min": memory_spread, "target": 1.5,
            "passed": spread <= 1.5 and memory_spread <= 1.5}


def _plot_scaling(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6), dpi=100)
    n = [r["discs"] for r in rows]
    a.plot(n, [r["us_per_disc_step"] for r in rows], "o-")
    a.set_xscale("log"), a.set_xlabel("discs"), a.set_ylabel("µs per disc-step"), a.set_ylim(bottom=0)
    b.plot(n, [r["bytes_per_disc"] / 1024 for r in rows], "o-", label="all")
    b.plot(n, [r["c_bytes_per_disc"] / 1024 for r in rows], "s--", label="pymunk (C)")
    b.legend(fontsize=8)
    b.set_xscale("log"), b.set_xlabel("discs"), b.set_ylabel("KiB per disc"), b.set_ylim(bottom=0)
    fig.suptitle("Scaling (spatial hash, 0.5 ms steps)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# ============================================================================ pareto
def _velocity_runs(scene_name: str, overrides: dict, seeds: list[int], workers: int) -> list[dict]:
    from ...core.scene import resolve_scene_path
    from ..sweep import run_task

    import tomllib

    raw = tomllib.loads(resolve_scene_path(scene_name).read_text())
    payloads = [{"task_id": f"{scene_name}-{seed}", "scene_name": scene_name, "scene_source": scene_name,
                 "scene_raw": raw, "overrides": {**overrides, "seed": seed}} for seed in seeds]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return [r["row"] for r in pool.map(run_task, payloads)]


# dt x iterations x slop on the spatial hash, plus the bounding-box tree at each dt (the broadphase
# changes the cost and, through contact order, only the chaotic details of a run)
PARETO_SETTINGS = (
    [{"solver.dt_s": dt, "solver.iterations": it, "solver.slop_ratio": slop, "solver.broadphase": "hash"}
     for dt in (1 / 1000, 1 / 2000, 1 / 4000) for it in (5, 10, 20) for slop in (0.01, 0.05)]
    + [{"solver.dt_s": dt, "solver.iterations": 10, "solver.slop_ratio": 0.01, "solver.broadphase": "tree"}
       for dt in (1 / 1000, 1 / 2000, 1 / 4000)])
PARETO_REFERENCE = {"solver.dt_s": 1 / 8000, "solver.iterations": 30, "solver.slop_ratio": 0.01,
                    "solver.broadphase": "hash"}


@case("pareto")
def pareto(quick: bool, out: Path) -> dict:
    """Wall time against velocity error over solver settings; reference: the converged settings over seeds."""
    scenes = ["smoke"] if quick else ["reverse_buoyancy_heavy", "reverse_buoyancy_light"]
    settings = ([{"solver.dt_s": dt, "solver.iterations": 10, "solver.slop_ratio": 0.01, "solver.broadphase": "hash"}
                 for dt in (1 / 1000, 1 / 2000)] if quick else PARETO_SETTINGS)
    seeds = [0, 1] if quick else [0, 1, 2]
    fixed = {"duration_s": 1.0 if quick else 10.0, "intruder.start_depth": 0.5}
    workers = os.cpu_count() or 1
    rows = []
    references = {}
    for scene_name in scenes:
        ref_runs = _velocity_runs(scene_name, {**fixed, **PARETO_REFERENCE}, seeds, workers)
        ref_v = [float(r["velocity_mm_s"]) for r in ref_runs if r["velocity_mm_s"] is not None]
        references[scene_name] = {"mean_velocity_mm_s": float(np.mean(ref_v)) if ref_v else None,
                                  "seed_std_mm_s": float(np.std(ref_v, ddof=1)) if len(ref_v) > 1 else None,
                                  "settings": PARETO_REFERENCE, "seeds": seeds}
        for setting in settings:
            runs = _velocity_runs(scene_name, {**fixed, **setting}, seeds, workers)
            v = np.array([float(r["velocity_mm_s"]) for r in runs if r["velocity_mm_s"] is not None])
            wall = float(np.median([r["wall_time_s"] for r in runs]))
            sim = float(np.median([r["sim_time_s"] for r in runs]))
            reference = references[scene_name]["mean_velocity_mm_s"]
            bias = float(v.mean() - reference) if v.size and reference is not None else float("nan")
            spread = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else float("nan")
            rows.append({"scene": scene_name, **{k.split(".")[1]: val for k, val in setting.items()},
                         "wall_s_per_sim_s": wall / sim, "mean_velocity_mm_s": float(v.mean()) if v.size else None,
                         "bias_mm_s": bias, "spread_se_mm_s": spread,
                         "error_mm_s": math.hypot(bias, spread) if math.isfinite(bias) else float("nan"),
                         "max_overlap_ratio": float(max(float(r["max_overlap_ratio"]) for r in runs)),
                         "failed": sum(r["status"] != "ok" for r in runs)})
    front = _pareto_front(rows)
    write_csv(out / "pareto.csv", list(rows[0]), [[r[k] for k in rows[0]] for r in rows])
    _plot_pareto(rows, front, out / "pareto.png")
    return {"references": references, "rows": rows, "front": front, "seeds": seeds,
            "note": "error = √(bias² + se²): bias of the seed-mean against the reference, se its standard error"}


def _pareto_front(rows: list[dict]) -> dict:
    """Per scene, the settings no other setting beats on both wall time and error."""
    front = {}
    for scene in dict.fromkeys(r["scene"] for r in rows):
        mine = [r for r in rows if r["scene"] == scene and math.isfinite(r["error_mm_s"])]
        best = [r for r in mine if not any(o["wall_s_per_sim_s"] <= r["wall_s_per_sim_s"] and o["error_mm_s"] <=
                                           r["error_mm_s"] and o is not r and
                                           (o["wall_s_per_sim_s"], o["error_mm_s"]) != (r["wall_s_per_sim_s"], r["error_mm_s"])
                                           for o in mine)]
        front[scene] = sorted(best, key=lambda r: r["wall_s_per_sim_s"])
    return front


def _plot_pareto(rows, front, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(1, len(scenes), figsize=(6 * len(scenes), 4.5), dpi=100, squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        mine = [r for r in rows if r["scene"] == scene]
        for broadphase, marker in (("hash", "o"), ("tree", "s")):
            pts = [r for r in mine if r["broadphase"] == broadphase]
            ax.scatter([r["wall_s_per_sim_s"] for r in pts], [r["error_mm_s"] for r in pts], marker=marker,
                       c=[math.log2(1 / r["dt_s"]) for r in pts], cmap="viridis", label=broadphase)
        f = front.get(scene, [])
        ax.plot([r["wall_s_per_sim_s"] for r in f], [r["error_mm_s"] for r in f], "k--", lw=1, label="Pareto front")
        for r in f:
            ax.annotate(f"dt=1/{round(1 / r['dt_s'])}, it={r['iterations']}, slop={r['slop_ratio']}",
                        (r["wall_s_per_sim_s"], r["error_mm_s"]), fontsize=6)
        ax.set_xlabel("wall seconds per simulated second")
        ax.set_ylabel("velocity error (mm/s)")
        ax.set_title(scene)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# ============================================================================ time to answer
@case("time-to-answer")
def time_to_answer(quick: bool, out: Path) -> dict:
    """Wall time to a ±10 % velocity: the sandbox, a first-attempt pymunk script, Box2D v3."""
    from .baselines import ENGINES
    from .baselines import time_to_answer as engine_time_to_answer
    from ...core.scene import load_scene

    name = "smoke" if quick else "reverse_buoyancy_heavy"
    target = 0.5 if quick else 0.1
    # The heavy velocity varies ±40 % from seed to seed (the bed's packing decides how freely the
    # intruder climbs), so ±10 % takes some 60 runs: ~600 simulated seconds. The budget leaves room.
    budget = 3.0 if quick else 1500.0
    scene = load_scene(name, {"duration_s": 2.0} if quick else {})
    # Each engine is single-threaded: run them side by side, one per core, never more than the cores.
    workers = max(1, min(len(ENGINES), os.cpu_count() or 1))
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {engine: pool.submit(engine_time_to_answer, engine, scene, target, budget) for engine in ENGINES}
        results = {engine: future.result() for engine, future in futures.items()}
    base, base_reached = results["sandbox"]["wall_time_s"], results["sandbox"]["wall_time_to_rel_ci95_s"]
    for result in results.values():
        if "wall_time_s" in result:
            result["wall_time_over_sandbox"] = result["wall_time_s"] / base
            reached = result["wall_time_to_rel_ci95_s"]
            result["wall_time_to_rel_ci95_over_sandbox"] = {
                level: reached[level] / base_reached[level] for level in reached if level in base_reached}
    _plot_time_to_answer(results, target, out / "time-to-answer.png")
    return {"scene": name, "target_rel_ci95": target, "sim_budget_s": budget, **results,
            "engines_in_parallel": workers,
            "rule": "seeds in turn, each run stopping at surface, floor, the target or its duration, until the "
                    "velocity (one run's own CI, then the Student-t CI of the seed mean) is within the target"}


def _plot_time_to_answer(results: dict, target: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for engine, result in results.items():
        runs = result.get("per_run") or []
        points = [(r["wall_time_s"], r["pooled_rel_ci95"], r["pooled_velocity_mm_s"]) for r in runs
                  if r.get("pooled_rel_ci95") is not None and math.isfinite(r["pooled_rel_ci95"])]
        if not points:
            continue
        wall, rel, velocity = zip(*points)
        line, = a.step(wall, rel, where="post", label=engine.replace("_", " "))
        b.plot(wall, velocity, color=line.get_color(), label=engine.replace("_", " "))
        # where it ended, with its 95 % interval: do the engines' answers overlap?
        b.errorbar([wall[-1]], [velocity[-1]], yerr=[rel[-1] * abs(velocity[-1])], fmt="o", capsize=4,
                   color=line.get_color())
    a.axhline(target, color="k", ls="--", lw=1, label=f"target ±{100 * target:g} %")
    a.set_yscale("log"), a.set_xlabel("wall time (s)"), a.set_ylabel("95 % CI / |mean velocity|")
    a.set_title("precision of the seed mean"), a.legend(fontsize=8), a.grid(alpha=0.3)
    b.set_xlabel("wall time (s)"), b.set_ylabel("mean velocity over seeds (mm/s)")
    b.set_title("the answer each engine converges to (end: ±95 % CI)"), b.legend(fontsize=8), b.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# ============================================================================ render
@case("render")
def render_cost(quick: bool, out: Path) -> dict:
    """Frame draw time with 800+ discs at 1280x720, and an MP4 export against the same run headless."""
    from ...show.render import Renderer  # first: it quiets pygame's banner, which would land in --json output

    import pygame

    from ...core.experiment import Experiment
    from ...core.scene import load_scene
    from ...show.video import render_video

    overrides = {"beads.count": 820, "box.height_m": 0.32}
    scene = load_scene("reverse_buoyancy_heavy", overrides)
    experiment = Experiment(scene)
    surface = pygame.Surface((1280, 720))
    renderer = Renderer(experiment, (1280, 720))
    frames = 60 if quick else 300
    per_frame = max(1, int(round(1 / 30 / experiment.world.dt)))
    draw = []
    for _ in range(frames):  # the simulation runs between frames, as in a real export
        experiment.advance_to(experiment.world.step_count + per_frame)
        start = time.perf_counter()
        renderer.draw(surface)
        draw.append(time.perf_counter() - start)
    draw_ms = 1e3 * np.array(draw[5:])
    duration = 1.0 if quick else 6.0
    fixed = {**overrides, "duration_s": duration, "tracker.exit_cycles": 100_000}
    headless = Experiment(load_scene("reverse_buoyancy_heavy", fixed))
    start = time.perf_counter()
    headless.run()
    headless_s = time.perf_counter() - start
    export = Experiment(load_scene("reverse_buoyancy_heavy", fixed))
    start = time.perf_counter()
    figures = render_video([export], ["heavy"], out / "render_cost.mp4", fps=30, size=(1280, 720), progress=False)
    export_s = time.perf_counter() - start
    (out / "render_cost.mp4").unlink()
    return {"discs": len(experiment.world.beads) + 1, "size": [1280, 720], "frames_timed": int(draw_ms.size),
            "draw_ms_median": float(np.median(draw_ms)), "draw_ms_p90": float(np.percentile(draw_ms, 90)),
            "draw_target_ms": 2.0, "sim_time_s": duration, "headless_wall_s": headless_s, "mp4_export_wall_s": export_s,
            "mp4_frames": figures["frames"], "export_over_headless": export_s / headless_s, "export_target": 1.5,
            "passed": float(np.median(draw_ms)) <= 2.0 and export_s / headless_s <= 1.5}


# ============================================================================ runner
def run_cases(names: list[str], quick: bool, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    results = {"machine": machine(), "quick": quick}
    for name in names:
        start = time.perf_counter()
        result = CASES[name](quick, out)
        result["case_wall_time_s"] = time.perf_counter() - start
        result["machine"] = results["machine"]
        result["quick"] = quick
        write_json(out / f"{name}{'-quick' if quick else ''}.json", clean_for_json(result))
        results[name] = result
    return clean_for_json(results)
