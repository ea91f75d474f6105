"""Density sweeps over seeds: one task per (overrides, seed) run, resumable, local or on Dask.

``sandbox sweep SCENE --ratios 0.2,0.5,2,3,5 --seeds 4 [--vary path=v1,v2] --out DIR``

* Every task is validated before anything runs (a bad ``--vary`` value exits 2, nothing written).
* Each finished run is appended to ``DIR/results.csv`` as one line written with a single
  ``write`` on an append-only file and ``fsync``: a sweep killed at any point loses at most the
  runs still in flight, and a torn last line is dropped on the next start. Rerunning the same
  command skips every task already recorded (a failed run is recorded with its reason, too).
* Executors: a local process pool (one worker per core by default) or an existing Dask
  distributed scheduler (``--dask tcp://host:port``); both run :func:`run_task`, so the same seeds
  give the same numbers.
* At the end: ``DIR/fit.json`` (the line fit and per-ratio means) and ``DIR/comparison.png``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from scipy import stats

from ..core.errors import InputError, NumericalError
from ..core.outputs import clean_for_json, write_csv, write_json
from ..core.progress import Progress
from ..core.scene import Scene, parse_override, scene_from_dict

SUMMARY_COLUMNS = [
    "velocity_mm_s", "velocity_se_mm_s", "velocity_ci95_mm_s", "direction", "model_velocity_mm_s",
    "model_integrated_velocity_mm_s", "gamma", "frequency_hz", "stop_reason", "samples_used", "sim_time_s",
    "wall_time_s", "realtime_factor", "steps", "beads", "escaped", "max_overlap_ratio", "packing_fraction",
    "bulk_density_kg_m3", "trajectory_sha256",
]
COLUMNS = ["task_id", "scene", "base_scene_hash", "scene_hash", "seed", "density_ratio", "overrides", "group",
           "status", "error"] + SUMMARY_COLUMNS


@dataclass(frozen=True)
class Task:
    """One run: the base scene's raw table plus overrides (density ratio, seed and varied fields)."""

    task_id: str
    scene_name: str
    scene_source: str
    scene_raw: dict
    base_scene_hash: str
    overrides: dict
    group: str  # the varied fields only, as JSON: runs that share a line in the fit

    def payload(self) -> dict:
        """What a worker needs: plain data, so a remote Dask worker needs no scene file."""
        return {"task_id": self.task_id, "scene_name": self.scene_name, "scene_source": self.scene_source,
                "scene_raw": self.scene_raw, "overrides": self.overrides}


def parse_list(option: str, text: str) -> list:
    values = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            raise InputError(f"{option} {text}: empty item; give comma-separated values, e.g. 0.2,0.5,2")
        values.append(parse_override(f"v={item}")[1])
    return values


def parse_vary(items: list[str]) -> dict[str, list]:
    vary: dict[str, list] = {}
    for item in items:
        if "=" not in item:
            raise InputError(f"--vary {item}: expected dotted.path=v1,v2,..., e.g. --vary shaking.gamma=3,4.7")
        key, _, values = item.partition("=")
        vary[key.strip()] = parse_list(f"--vary {key.strip()}=", values)
    return vary


def plan(base: Scene, raw: dict, ratios: list[float], seeds: int, vary: dict[str, list],
         overrides: dict[str, Any]) -> list[Task]:
    """All tasks of a sweep, each validated now (raises InputError before anything runs)."""
    if seeds < 1:
        raise InputError(f"--seeds {seeds}: allowed: an integer >= 1")
    if not ratios:
        raise InputError("--ratios: give at least one density ratio")
    keys = list(vary)
    tasks = []
    for combo in itertools.product(*(vary[k] for k in keys)):
        varied = dict(zip(keys, combo))
        group = json.dumps(varied, sort_keys=True)
        for ratio in ratios:
            for k in range(seeds):
                over = {**overrides, **varied, "intruder.density_ratio": ratio, "seed": base.seed + k}
                scene_from_dict(raw, source=base.source, name=base.name, overrides=over)  # validate now
                key = json.dumps({"scene": base.content_hash, "overrides": over}, sort_keys=True)
                task_id = hashlib.sha256(key.encode()).hexdigest()[:16]
                tasks.append(Task(task_id, base.name, base.source, raw, base.content_hash, over, group))
    return tasks


def run_task(payload: dict) -> dict:
    """Run one task (in a worker) and return its results row plus its strobe trajectory."""
    from ..core.experiment import Experiment

    scene = scene_from_dict(payload["scene_raw"], source=payload["scene_source"], name=payload["scene_name"],
                            overrides=payload["overrides"])
    row = {"status": "ok", "error": ""}
    experiment = None
    try:
        experiment = Experiment(scene)
        experiment.run()
    except NumericalError as exc:
        row.update(status="numerical_error", error=str(exc))
    except Exception as exc:  # a failed run is recorded with its reason; the sweep goes on
        row.update(status="failed", error=f"{exc.__class__.__name__}: {exc}")
    if experiment is not None:
        summary = clean_for_json(experiment.summary())
        row.update({k: summary.get(k) for k in SUMMARY_COLUMNS})
        trajectory = experiment.tracker.rows()
    else:
        trajectory = []
    row.update(scene_hash=scene.content_hash, seed=scene.seed, density_ratio=scene.intruder.density_ratio)
    return {"row": row, "trajectory": trajectory}


# ----------------------------------------------------------------------------- results file
class ResultsFile:
    """``results.csv``: header once, then one line per finished run, appended atomically."""

    def __init__(self, path: Path):
        self.path = path

    def load(self) -> list[dict]:
        """Rows already recorded. A torn last line (killed mid-write) is dropped from the file."""
        if not self.path.exists():
            return []
        text = self.path.read_text(encoding="utf-8")
        lines = text.splitlines(keepends=True)
        if not lines:
            return []
        header = next(csv.reader([lines[0]]))
        if header != COLUMNS:
            raise InputError(f"{self.path}: written by another version of sandbox (columns differ); "
                             "allowed: a results.csv with the current columns, or a new --out directory")
        rows, good = [], [lines[0]]
        for line in lines[1:]:
            fields = next(csv.reader([line]), [])
            if line.endswith("\n") and len(fields) == len(COLUMNS):
                rows.append(dict(zip(COLUMNS, fields)))
                good.append(line)
        if len(good) != len(lines):
            from ..core.outputs import write_atomic

            write_atomic(self.path, "".join(good))
        return rows

    def append(self, row: dict) -> None:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        if not self.path.exists() or self.path.stat().st_size == 0:
            writer.writerow(COLUMNS)
        writer.writerow(["" if row.get(c) is None else row.get(c) for c in COLUMNS])
        data = buffer.getvalue().encode("utf-8")
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, data)  # one write on an O_APPEND file: the line lands whole or not at all
            os.fsync(fd)
        finally:
            os.close(fd)


# ----------------------------------------------------------------------------- executors
def _execute_local(tasks: list[Task], workers: int) -> Iterator[tuple[Task, dict]]:
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_task, task.payload()): task for task in tasks}
        for future in as_completed(futures):
            yield futures[future], _result_or_failure(future)


def _execute_dask(tasks: list[Task], address: str) -> Iterator[tuple[Task, dict]]:
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:  # pragma: no cover - dask is a dependency
        raise InputError("--dask needs the distributed package: pip install 'dask[distributed]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--dask {address}: cannot reach a Dask scheduler there ({exc})") from None
    try:
        futures = {client.submit(run_task, task.payload(), key=f"sandbox-run-{task.task_id}", pure=False): task
                   for task in tasks}
        for future in dask_completed(futures):
            yield futures[future], _result_or_failure(future)
    finally:
        client.close()


def _result_or_failure(future) -> dict:
    try:
        return future.result()
    except Exception as exc:  # the worker itself died: record it and go on
        return {"row": {"status": "failed", "error": f"worker failed: {exc.__class__.__name__}: {exc}"},
                "trajectory": []}


# ----------------------------------------------------------------------------- the sweep
def run_sweep(tasks: list[Task], out: Path, workers: int | None = None, dask_address: str | None = None,
              progress: bool = True) -> dict:
    """Run what is not yet in ``out/results.csv``, then write fit.json and comparison.png."""
    out.mkdir(parents=True, exist_ok=True)
    results = ResultsFile(out / "results.csv")
    done = {row["task_id"] for row in results.load()}
    todo = [task for task in tasks if task.task_id not in done]
    bar = Progress(len(todo), "sweep", enabled=progress)
    start = time.perf_counter()
    if todo:
        if dask_address:
            stream = _execute_dask(todo, dask_address)
        else:
            stream = _execute_local(todo, workers or os.cpu_count() or 1)
        for finished, (task, result) in enumerate(stream, start=1):
            if result["trajectory"]:
                write_csv(out / "trajectories" / f"{task.task_id}.csv",
                          ["cycle", "time_s", "intruder_x_m", "intruder_y_m", "surface_y_m", "base_y_m",
                           "in_window"], result["trajectory"])
            row = {**result["row"], "task_id": task.task_id, "scene": task.scene_name,
                   "base_scene_hash": task.base_scene_hash, "overrides": json.dumps(task.overrides, sort_keys=True),
                   "group": task.group}
            row.setdefault("seed", task.overrides["seed"])
            row.setdefault("density_ratio", task.overrides["intruder.density_ratio"])
            results.append(row)
            bar.update(finished, f"{finished}/{len(todo)} runs", force=finished == len(todo))
    bar.close()
    wall = time.perf_counter() - start
    rows = [row for row in results.load() if row["task_id"] in {t.task_id for t in tasks}]
    gamma = _scene_gamma(tasks[0])
    fit = aggregate(rows, gamma)
    fit["sweep"] = {"runs": len(rows), "ran_now": len(todo), "wall_time_s": wall,
                    "executor": f"dask {dask_address}" if dask_address else f"local x{workers or os.cpu_count()}"}
    write_json(out / "fit.json", clean_for_json(fit))
    from ..show.plots import comparison_plot

    comparison_plot(rows, fit, out / "comparison.png", trajectories_dir=out / "trajectories")
    return fit


def _scene_gamma(task: Task) -> float:
    scene = scene_from_dict(task.scene_raw, source=task.scene_source, name=task.scene_name, overrides=task.overrides)
    return scene.shaking.gamma


def _float(value) -> float | None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def per_ratio_means(rows: list[dict]) -> list[dict]:
    """Mean velocity per density ratio over seeds, with a Student-t 95 % CI (n − 1 dof)."""
    by_ratio: dict[float, list[dict]] = {}
    for row in rows:
        by_ratio.setdefault(float(row["density_ratio"]), []).append(row)
    out = []
    for ratio in sorted(by_ratio):
        group = by_ratio[ratio]
        v = np.array([x for x in (_float(r["velocity_mm_s"]) for r in group if r["status"] == "ok") if x is not None])
        entry = {"density_ratio": ratio, "runs": len(group), "runs_with_velocity": int(v.size),
                 "failed": sum(r["status"] != "ok" for r in group)}
        if v.size:
            entry["mean_velocity_mm_s"] = float(v.mean())
            if v.size > 1:
                se = float(v.std(ddof=1) / math.sqrt(v.size))
                entry["se_mm_s"] = se
                entry["ci95_mm_s"] = float(stats.t.ppf(0.975, v.size - 1)) * se
            else:  # one seed: fall back on the run's own interval
                entry["se_mm_s"] = _float(group[0]["velocity_se_mm_s"])
                entry["ci95_mm_s"] = _float(group[0]["velocity_ci95_mm_s"])
            entry["model_velocity_mm_s"] = _float(group[0]["model_velocity_mm_s"])
        out.append(entry)
    return out


def aggregate(rows: list[dict], gamma: float) -> dict:
    """fit.json: per group of varied fields, the per-ratio means and the line fit."""
    from ..core.model import fit_line

    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(row["group"], []).append(row)
    results = []
    for group_key in sorted(groups):
        means = per_ratio_means(groups[group_key])
        entry: dict[str, Any] = {"vary": json.loads(group_key), "per_ratio": means}
        group_gamma = _group_gamma(groups[group_key], gamma)
        points = [(float(r["density_ratio"]), _float(r["velocity_mm_s"])) for r in groups[group_key]
                  if r["status"] == "ok" and _float(r["velocity_mm_s"]) is not None]
        if len({ratio for ratio, _ in points}) >= 2:
            # Unweighted over the individual runs: with a handful of seeds per ratio, per-ratio
            # standard errors are themselves too noisy to be trusted as weights.
            fit = fit_line([p[0] for p in points], [p[1] for p in points], gamma=group_gamma)
            entry.update(fit.to_dict())
        else:
            entry["note"] = "a line needs mean velocities at two density ratios or more"
        results.append(entry)
    top = dict(results[0]) if results else {}
    top.pop("vary", None)
    top["groups"] = results
    return top


def _group_gamma(rows: list[dict], default: float) -> float:
    for row in rows:
        value = _float(row.get("gamma"))
        if value is not None:
            return value
    return default
