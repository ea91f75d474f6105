"""Wall time against velocity error over solver settings; reference: the converged settings over seeds.

The intruder velocity of the shipped heavy and light scenes over dt x iterations x contact slop x
broadphase: the error is the bias of the seed mean against a converged reference plus its standard
error; the Pareto front is the settings no other beats on both wall time and error.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ...core.outputs import write_csv

NAME = "pareto"


def _velocity_runs(scene_name: str, overrides: dict, seeds: list[int], workers: int) -> list[dict]:
    import tomllib

    from ...core.scene import resolve_scene_path
    from ..sweep import run_task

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


def run(quick: bool, out: Path) -> dict:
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


def headline(r: dict) -> str:
    """One line for the terminal."""
    return "; ".join(f"{scene}: {len(rows)} settings on the front" for scene, rows in r["front"].items())
