"""Wall time to a ±10 % velocity: the sandbox, a first-attempt pymunk script, Box2D v3.

Seeds of the heavy scene in turn, each run stopping at the surface, until the 95 % interval of the
seed mean is within ±10 %; the peers (:mod:`.baselines`) start from the sandbox's own bed.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

NAME = "time-to-answer"


def run(quick: bool, out: Path) -> dict:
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


def headline(r: dict) -> str:
    """One line for the terminal."""
    parts = []
    for key in ("sandbox", "first_attempt_pymunk", "box2d_v3"):
        v = r[key]
        if "skipped" in v:
            parts.append(f"{key}: skipped ({v['skipped']})")
        else:
            ratio = f", x{v['wall_time_over_sandbox']:.2f}" if "wall_time_over_sandbox" in v else ""
            reached = "reached" if v["reached_target"] else "NOT reached"
            velocity = f"{v['velocity_mm_s']:+.2f} mm/s" if v["velocity_mm_s"] is not None else "no velocity"
            levels = ", ".join(f"±{100 * float(level):g} % at {t:.0f} s"
                               for level, t in v["wall_time_to_rel_ci95_s"].items())
            parts.append(f"{key}: {v['wall_time_s']:.1f} s, {v['runs']} runs, {velocity}, {reached}{ratio} "
                         f"({levels})")
    return "; ".join(parts)
