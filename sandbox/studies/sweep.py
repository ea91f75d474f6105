"""Density sweeps over seeds: one task per (overrides, seed) run, in memory or resumable on disk, local or on Dask.

:func:`sweep` is the one entry (``sandbox.sweep`` and ``sandbox sweep`` both call it); it returns one
:class:`~sandbox.core.summary.RunSummary` per run, in task order (varied values, then ratios, then seeds).

* Every task is validated before anything runs (a bad varied value raises, nothing is written).
* Without ``out`` nothing touches the disk. With ``out``, each finished run is appended to
  ``out/results.csv`` as one line written with a single ``write`` on an append-only file and
  ``fsync`` (its trajectory and full summary go to ``out/trajectories/`` and ``out/summaries/``
  first): a sweep killed at any point loses at most the runs still in flight, and a torn last
  line is dropped on the next start. Calling it again with the same arguments skips every task
  already recorded (a failed run is recorded with its reason, too). At the end it writes
  ``out/fit.json`` (the line fit and per-ratio means) and ``out/comparison.png``.
* Executors: a local process pool (one worker per core by default) or an existing Dask
  distributed scheduler (an address such as ``tcp://host:8786``, or a ``distributed.Client``);
  both run :func:`run_task`, so the same seeds give the same numbers.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import numbers
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from ..core.errors import InputError, NumericalError, invalid
from ..core.outputs import clean_for_json, write_csv, write_json
from ..core.progress import Progress
from ..core.scene import Scene, load_scene, scene_from_dict
from ..core.summary import RESULTS_COLUMNS, RunSummary, Trajectory

COLUMNS = ["task_id", "scene", "base_scene_hash", "scene_hash", "seed", "density_ratio", "overrides", "group",
           "status", "error"] + list(RESULTS_COLUMNS)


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


def _rebuild(scene: Scene) -> tuple[dict, dict]:
    """The table and overrides that rebuild ``scene``: its own when they still do, else its resolved fields."""
    try:
        again = scene_from_dict(scene.table, source=scene.source, name=scene.name, overrides=scene.overrides)
        if again.content_hash == scene.content_hash:
            return scene.table, dict(scene.overrides)
    except InputError:
        pass
    raw = scene.to_dict()  # e.g. a scene changed with dataclasses.replace after loading
    raw["description"] = scene.description
    raw["shaking"].pop("amplitude_m")
    return raw, {}


def plan(scene: Scene, ratios: Sequence[float], seeds: Sequence[int], vary: Mapping[str, Sequence]) -> list[Task]:
    """All tasks of a sweep, each validated now (raises :class:`InputError` before anything runs)."""
    raw, overrides = _rebuild(scene)
    keys = list(vary)
    tasks = []
    for combo in itertools.product(*(vary[k] for k in keys)):
        varied = dict(zip(keys, combo))
        group = json.dumps(varied, sort_keys=True)
        for ratio in ratios:
            for seed in seeds:
                over = {**overrides, **varied, "intruder.density_ratio": ratio, "seed": seed}
                scene_from_dict(raw, source=scene.source, name=scene.name, overrides=over)  # validate now
                key = json.dumps({"scene": scene.content_hash, "overrides": over}, sort_keys=True)
                task_id = hashlib.sha256(key.encode()).hexdigest()[:16]
                tasks.append(Task(task_id, scene.name, scene.source, raw, scene.content_hash, over, group))
    return tasks


def run_task(payload: dict) -> dict:
    """Run one task (in a worker): its results row, its full summary (None if it never started), its trajectory."""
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
    summary = None
    if experiment is not None:
        summary = clean_for_json(experiment.summary())
        row.update({k: summary.get(k) for k in RESULTS_COLUMNS})
        if row["status"] == "failed":
            summary.update(status="failed", error=row["error"])
        trajectory = experiment.tracker.rows()
    else:
        trajectory = []
    row.update(scene_hash=scene.content_hash, seed=scene.seed, density_ratio=scene.intruder.density_ratio)
    return {"row": row, "summary": summary, "trajectory": trajectory}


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
                             "allowed: a results.csv with the current columns, or a new output directory")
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


def _dask_client(dask):
    """A client for ``dask``: a scheduler address (connected here) or a ``distributed.Client`` (used as it is)."""
    if not isinstance(dask, str):
        if hasattr(dask, "submit"):
            return dask
        raise invalid("dask", dask, "a scheduler address such as 'tcp://host:8786', or a distributed.Client")
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - dask is a dependency
        raise InputError("dask: needs the distributed package (pip install 'dask[distributed]')", field="dask",
                         value=dask, detail="needs the distributed package: pip install 'dask[distributed]'") from None
    try:
        return Client(dask, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"dask = {dask!r}: cannot reach a Dask scheduler there ({exc})", field="dask",
                         value=dask, detail=f"cannot reach a Dask scheduler there ({exc})") from None


def _execute_dask(tasks: list[Task], client, own: bool) -> Iterator[tuple[Task, dict]]:
    """On a Dask scheduler's workers; the client is closed at the end if this sweep opened it (``own``)."""
    from distributed import as_completed as dask_completed

    try:
        futures = {client.submit(run_task, task.payload(), key=f"sandbox-run-{task.task_id}", pure=False): task
                   for task in tasks}
        for future in dask_completed(futures):
            yield futures[future], _result_or_failure(future)
    finally:
        if own:
            client.close()


def _result_or_failure(future) -> dict:
    try:
        return future.result()
    except Exception as exc:  # the worker itself died: record it and go on
        return {"row": {"status": "failed", "error": f"worker failed: {exc.__class__.__name__}: {exc}"},
                "summary": None, "trajectory": []}


# ----------------------------------------------------------------------------- the sweep
def _seed_list(scene: Scene, seeds) -> list[int]:
    if isinstance(seeds, bool):
        raise invalid("seeds", seeds, "a number of seeds >= 1, or a list of seeds (integers >= 0)")
    if isinstance(seeds, numbers.Integral):
        if seeds < 1:
            raise invalid("seeds", seeds, "a number of seeds >= 1, or a list of seeds (integers >= 0)")
        return [scene.seed + k for k in range(int(seeds))]
    try:
        values = list(seeds)
    except TypeError:
        raise invalid("seeds", seeds, "a number of seeds >= 1, or a list of seeds (integers >= 0)") from None
    if not values or any(isinstance(s, bool) or not isinstance(s, numbers.Integral) or s < 0 for s in values):
        raise invalid("seeds", seeds, "a number of seeds >= 1, or a list of seeds (integers >= 0)")
    return [int(s) for s in values]


def _ratio_list(ratios) -> list[float]:
    try:
        values = list(ratios)
    except TypeError:
        raise invalid("ratios", ratios, "a list of density ratios, finite numbers > 0") from None
    if not values:
        raise invalid("ratios", values, "at least one density ratio")
    for ratio in values:
        if isinstance(ratio, bool) or not isinstance(ratio, numbers.Real) or not (0 < ratio < math.inf):
            raise InputError(f"ratios: {ratio!r}: allowed: finite numbers > 0", field="ratios", value=ratio,
                             allowed="finite numbers > 0", detail=f"{ratio!r}: allowed: finite numbers > 0")
    return [float(ratio) for ratio in values]


def _vary_table(vary) -> dict[str, list]:
    if vary is None:
        return {}
    if not isinstance(vary, Mapping):
        raise invalid("vary", vary, "a mapping of dotted fields to lists of values, e.g. {'shaking.gamma': [3, 4.7]}")
    table = {}
    for key, values in vary.items():
        values = [values] if isinstance(values, (str, int, float)) else list(values)
        if not values:
            raise invalid(f"vary[{key!r}]", values, "at least one value")
        table[str(key)] = values
    return table


def sweep(scene: Scene | str | Path, *, ratios: Sequence[float], seeds: int | Sequence[int] = 4,
          vary: Mapping[str, Sequence] | None = None, workers: int | None = None, dask=None,
          out: str | Path | None = None, progress: bool = False) -> list[RunSummary]:
    """Run ``scene`` at each density ratio ρi/ρm for each seed (crossed with ``vary``); one summary per run.

    ``scene``: a :class:`~sandbox.core.scene.Scene`, a shipped scene's name or a TOML path.
    ``ratios``: density ratios ρi/ρm (finite, > 0). ``seeds``: how many (``scene.seed``,
    ``scene.seed + 1``, ...; default 4) or a list of seeds. ``vary``: other fields crossed with the
    ratios, e.g. ``{"shaking.gamma": [3, 4.7, 6]}``. ``workers``: local processes (default: one per
    core), or ``dask``: a scheduler address (``"tcp://host:8786"``) or a ``distributed.Client``, not
    both. ``out``: a directory for ``results.csv``, ``summaries/``, ``trajectories/``, ``fit.json``
    and ``comparison.png``, resumable (runs already recorded there are read back, not run again);
    without it nothing is written. ``progress``: a progress bar on stderr (only on a terminal).

    Returns the runs in task order (varied values, then ratios, then seeds), each with its
    ``trajectory`` and the ``overrides`` that made it. A run a guard stopped has ``status``
    ``numerical_error``, one that could not start ``failed``; the sweep goes on either way.
    Bad arguments raise :class:`~sandbox.core.errors.InputError` before anything runs.
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    ratio_list = _ratio_list(ratios)
    seed_list = _seed_list(scene, seeds)
    table = _vary_table(vary)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise invalid("workers", workers, "an integer >= 1")
    if workers is not None and dask is not None:
        raise InputError("workers and dask: give one of them, not both (dask runs on the scheduler's workers)",
                         field="dask", value=dask, detail="give workers or a Dask scheduler, not both")
    tasks = plan(scene, ratio_list, seed_list, table)
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise InputError(f"out = {str(out)!r}: exists and is not a directory", field="out", value=str(out),
                             detail="exists and is not a directory")
        results = ResultsFile(out / "results.csv")
        done = {row["task_id"]: row for row in results.load()}
    else:
        results, done = None, {}
    todo = list({task.task_id: task for task in tasks if task.task_id not in done}.values())
    client = _dask_client(dask) if dask is not None and todo else None  # unreachable: refused before any file
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    summaries: dict[str, RunSummary] = {}
    bar = Progress(len(todo), "sweep", enabled=progress)
    start = time.perf_counter()
    if todo:
        if client is not None:
            stream = _execute_dask(todo, client, own=isinstance(dask, str))
        else:
            stream = _execute_local(todo, workers or os.cpu_count() or 1)
        for finished, (task, result) in enumerate(stream, start=1):
            summaries[task.task_id] = _summary_of(task, result)
            if out is not None:
                _record(out, results, task, result, summaries[task.task_id])
            bar.update(finished, f"{finished}/{len(todo)} runs", force=finished == len(todo))
    bar.close()
    wall = time.perf_counter() - start
    if out is not None:
        for task in tasks:
            if task.task_id not in summaries:
                summaries[task.task_id] = _recorded_summary(out, task, done[task.task_id])
        ids = {t.task_id for t in tasks}
        rows = [row for row in results.load() if row["task_id"] in ids]
        fit = aggregate(rows, _scene_gamma(tasks[0]))
        fit["sweep"] = {"runs": len(rows), "ran_now": len(todo), "wall_time_s": wall,
                        "executor": _executor_name(workers, dask)}
        write_json(out / "fit.json", clean_for_json(fit))
        from ..show.plots import comparison_plot

        comparison_plot(rows, fit, out / "comparison.png", trajectories_dir=out / "trajectories")
    return [summaries[task.task_id] for task in tasks]


def _executor_name(workers: int | None, dask) -> str:
    if dask is None:
        return f"local x{workers or os.cpu_count()}"
    return f"dask {dask}" if isinstance(dask, str) else f"dask {getattr(dask.scheduler, 'address', dask)}"


def _summary_of(task: Task, result: dict) -> RunSummary:
    """The in-memory summary of a finished task (a failed one keeps what is known: scene, seed, ratio, error)."""
    data = result.get("summary") or {"scene": task.scene_name, "seed": task.overrides["seed"],
                                     "density_ratio": task.overrides["intruder.density_ratio"], **result["row"]}
    trajectory = Trajectory.from_rows(result["trajectory"]) if result["trajectory"] else None
    return RunSummary.from_dict(data, trajectory=trajectory, overrides=dict(task.overrides))


def _record(out: Path, results: ResultsFile, task: Task, result: dict, summary: RunSummary) -> None:
    """Trajectory and full summary first, then the results line that marks the task done."""
    if result["trajectory"]:
        write_csv(out / "trajectories" / f"{task.task_id}.csv", list(Trajectory.COLUMNS), result["trajectory"])
    write_json(out / "summaries" / f"{task.task_id}.json", clean_for_json(summary.to_dict()))
    row = {**result["row"], "task_id": task.task_id, "scene": task.scene_name,
           "base_scene_hash": task.base_scene_hash, "overrides": json.dumps(task.overrides, sort_keys=True),
           "group": task.group}
    row.setdefault("seed", task.overrides["seed"])
    row.setdefault("density_ratio", task.overrides["intruder.density_ratio"])
    results.append(row)


_FIELD_TYPES = {f.name: str(f.type) for f in dataclasses.fields(RunSummary)}


def _typed(name: str, text: str):
    """A results.csv cell back as the summary field's type ("" is None)."""
    if text == "":
        return None
    kind = _FIELD_TYPES.get(name, "str")
    if kind.startswith("int"):
        return int(text)
    if kind.startswith("float"):
        return float(text)
    return text


def _recorded_summary(out: Path, task: Task, row: dict) -> RunSummary:
    """A task recorded by an earlier call: its summary file, or (sweeps recorded before those) its results line."""
    path = out / "summaries" / f"{task.task_id}.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        data = {name: _typed(name, row[name]) for name in ("scene", "scene_hash", "seed", "density_ratio", "status",
                                                           "error", *RESULTS_COLUMNS)}
    trajectory = None
    trajectory_path = out / "trajectories" / f"{task.task_id}.csv"
    if trajectory_path.exists():
        with open(trajectory_path, newline="", encoding="utf-8") as handle:
            trajectory = Trajectory.from_rows(list(csv.reader(handle))[1:])
    return RunSummary.from_dict(data, trajectory=trajectory, overrides=dict(task.overrides))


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
