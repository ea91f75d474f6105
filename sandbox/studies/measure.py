"""Seeds until the answer is known to a stated precision, on every core or a Dask cluster: :func:`measure`.

``sandbox measure`` and ``sandbox.measure`` both call :func:`measure`. It runs the scene at seeds
``scene.seed``, ``scene.seed + 1``, ... in parallel and pools one velocity per seed into a seed mean
with its 95 % Student-t interval, until that interval answers the question.

**Which velocity a seed gives.** ``velocity_mm_s`` (the run's fitted slope over its in-bed strobe
samples); for a run too short for a fit (the intruder crossed the bed in a few cycles, so the
fitted velocity is null) its ``transit_velocity_mm_s`` (first to last strobe). A seed whose run
did not finish cleanly (a guard tripped, or it could not start) or gave neither ends the
measurement: leaving it out would bias the mean towards the seeds that behaved, so
:func:`measure` raises :class:`~sandbox.core.errors.NumericalError` with the answer over the seeds
before it (``stop_reason`` ``seed_failed``; ``sandbox measure`` prints it and exits 3). A worker
that died (rather than the seed's run) also ends it, but is not recorded, so a resumed
measurement runs that seed again.

**The stop rule**, decided after each seed *in seed order*: the answer over the first ``k`` seeds
is evaluated only once all ``k`` have finished, whichever finished first. With ``h`` the 95 %
half-width of the mean of ``k`` seed velocities (``t(0.975, k − 1) · sd / √k``):

* ``precision``: ``k ≥ MIN_SEEDS`` and ``h ≤ precision · |mean|``: the answer, ``rise`` or ``sink``;
* ``still``: ``k ≥ MIN_SEEDS``, the interval contains zero and ``h ≤ precision · F``, where ``F``
  is the model's velocity scale at this drive (``model_F_mm_s``: the speed it gives a density
  difference ρi/ρm − 1 = 1; 12 mm/s for the paper's drive). The mean is indistinguishable from zero
  and, in size, known to be below ``precision · F``: a relative precision cannot be reached for a
  mean that is zero, and ``F`` is the speed the question is about;
* ``max_seeds``: ``k = max_seeds`` without either; the direction is the interval's (``still`` when it
  contains zero) and ``reached`` is false.

**Deterministic**: the seeds pooled are always the first ``k`` in seed order and every seed's run is
deterministic, so the answer (the seeds used, every velocity, the mean and its interval) is the same
for any number of workers, locally or on Dask, and when resumed from ``out``. With ``N`` workers up
to ``N`` seeds run at once, ahead of the first unfinished one; when the rule stops, no new seed is
started and the ones running are cancelled (local workers are terminated; on Dask the futures are
cancelled, and a task a worker has already begun finishes there and is dropped). Seeds beyond the
stop that had already finished are recorded in ``out`` (they are good runs) but not pooled.

**Resumable** with ``out``: the sweep's files (``results.csv`` with one line per finished seed, the
same format and task ids as ``sandbox sweep SCENE --ratios <the scene's ratio>``; ``summaries/``;
``trajectories/``) plus ``measure.json``, the answer. Calling it again reads the recorded seeds back
instead of running them.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import numbers
import os
import signal
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import wait as wait_for
from pathlib import Path
from typing import Any

from scipy import stats

from ..core import budget
from ..core.errors import InputError, NumericalError, invalid
from ..core.outputs import clean_for_json, output_dir, write_json
from ..core.progress import Progress
from ..core.scene import Scene, load_scene
from ..core.summary import RunSummary

MIN_SEEDS = 3  # fewest seeds before the rule may stop on precision or still (a t-interval of 2 seeds is a fluke)
DEFAULT_MAX_SEEDS = 100  # the heavy scene's ±10 % takes some 60 (its velocity scatters ±40 % seed to seed)


# ----------------------------------------------------------------------------- pooling and the rule
def pooled(values: list[float]) -> tuple[float | None, float | None]:
    """Mean and 95 % Student-t half-width (None with fewer than two values) of the seed velocities."""
    n = len(values)
    if n == 0:
        return None, None
    mean = math.fsum(values) / n
    if n < 2:
        return mean, None
    sd = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1))
    return mean, float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)


def relative(mean: float | None, half: float | None) -> float | None:
    """Half-width over |mean| (inf for a zero mean), None without an interval."""
    if mean is None or half is None:
        return None
    return half / abs(mean) if mean else math.inf


def interval_direction(mean: float | None, half: float | None) -> str:
    """rise / sink when the interval excludes zero, else still."""
    if mean is None or half is None:
        return "still"
    if mean - half > 0:
        return "rise"
    if mean + half < 0:
        return "sink"
    return "still"


def format_interval(mean: float, half: float) -> str:
    """``+7.3 ± 3.0``: the half-width to two significant digits, the mean to the same decimal place."""
    places = max(0, 1 - math.floor(math.log10(half))) if half > 0 and math.isfinite(half) else 2
    return f"{mean:+.{places}f} ± {half:.{places}f}"


def decide(values: list[float], precision: float, still_below_mm_s: float, max_seeds: int,
           min_seeds: int = MIN_SEEDS) -> str | None:
    """The stop rule after the first ``len(values)`` seeds: ``precision``, ``still``, ``max_seeds`` or None (go on)."""
    k = len(values)
    mean, half = pooled(values)
    if k >= min_seeds and half is not None:
        if half <= precision * abs(mean):
            return "precision"
        if mean - half <= 0 <= mean + half and half <= still_below_mm_s:
            return "still"
    return "max_seeds" if k >= max_seeds else None


# ----------------------------------------------------------------------------- executors
def _worker_main(conn) -> None:
    """A local worker: run (key, function, argument) jobs from the pipe until it closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it terminates us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a cancelled seed just ends (not the CLI's handler: a traceback)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        key, fn, arg = job
        try:
            reply = (key, True, fn(arg))
        except Exception as exc:  # reported, the worker lives on
            reply = (key, False, f"{exc.__class__.__name__}: {exc}")
        try:
            conn.send(reply)
        except (OSError, ValueError):
            return


class LocalWorkers:
    """``workers`` persistent local processes, one job each at a time; :meth:`cancel` terminates the busy ones.

    (A :class:`concurrent.futures.ProcessPoolExecutor` cannot stop a job that has started.)
    """

    def __init__(self, workers: int):
        self.workers = workers
        self.name = f"local x{workers}"
        self._context = multiprocessing.get_context()  # the platform's default, as the sweep's pool
        self._idle: list[tuple[Any, Any]] = []  # (process, connection)
        self._busy: dict[Any, tuple[Any, Any, Any]] = {}  # key -> (process, connection, job)
        self._started = 0

    @property
    def capacity(self) -> int:
        return self.workers

    @property
    def running(self) -> int:
        return len(self._busy)

    def _worker(self):
        if self._idle:
            return self._idle.pop()
        parent, child = self._context.Pipe()
        process = self._context.Process(target=_worker_main, args=(child,), daemon=True,
                                        name=f"sandbox-measure-{self._started}")
        process.start()
        child.close()
        self._started += 1
        return process, parent

    def submit(self, key, fn: Callable, arg) -> None:
        process, conn = self._worker()
        conn.send((key, fn, arg))
        self._busy[key] = (process, conn, (fn, arg))

    def wait(self) -> list[tuple[Any, bool, Any]]:
        """Block until at least one job is done: [(key, ok, result or error text)]."""
        if not self._busy:
            return []
        by_conn = {conn: key for key, (_, conn, _) in self._busy.items()}
        by_sentinel = {process.sentinel: key for key, (process, _, _) in self._busy.items()}
        ready = wait_for(list(by_conn) + list(by_sentinel))
        done, keys = [], set()
        for item in ready:
            key = by_conn.get(item, by_sentinel.get(item))
            if key in keys:
                continue
            process, conn, _ = self._busy[key]
            try:
                if not conn.poll():
                    raise EOFError
                got_key, ok, result = conn.recv()
            except (EOFError, OSError):  # the worker died without answering (killed, out of memory)
                process.join(timeout=5)
                conn.close()
                del self._busy[key]
                keys.add(key)
                done.append((key, False, f"worker died (exit code {process.exitcode})"))
                continue
            del self._busy[key]
            keys.add(key)
            self._idle.append((process, conn))
            done.append((got_key, ok, result))
        return done

    def cancel(self) -> int:
        """Terminate the workers still running a job; how many were cancelled."""
        cancelled = len(self._busy)
        for process, _conn, _ in self._busy.values():
            process.terminate()
        for process, conn, _ in self._busy.values():
            process.join(timeout=10)
            if process.is_alive():  # pragma: no cover - SIGTERM ignored
                process.kill()
                process.join()
            conn.close()
        self._busy.clear()
        return cancelled

    def close(self) -> None:
        self.cancel()
        for _process, conn in self._idle:
            try:
                conn.send(None)
            except (OSError, ValueError):
                pass
            conn.close()
        for process, _ in self._idle:
            process.join(timeout=10)
            if process.is_alive():  # pragma: no cover
                process.terminate()
                process.join()
        self._idle.clear()


class DaskWorkers:
    """The same interface on a Dask scheduler: as many jobs in flight as the cluster has worker threads."""

    def __init__(self, client, own: bool, name: str):
        self.client = client
        self.own = own
        self.name = name
        self._token = uuid.uuid4().hex[:8]  # keys unique to this call: a cancelled task of an earlier one may still run
        self._futures: dict[Any, Any] = {}

    @property
    def capacity(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    @property
    def running(self) -> int:
        return len(self._futures)

    def submit(self, key, fn: Callable, arg) -> None:
        self._futures[key] = self.client.submit(fn, arg, key=f"sandbox-measure-{self._token}-{key}", pure=False)

    def wait(self) -> list[tuple[Any, bool, Any]]:
        from distributed import wait as dask_wait

        if not self._futures:
            return []
        dask_wait(list(self._futures.values()), return_when="FIRST_COMPLETED")
        done = []
        for key, future in list(self._futures.items()):
            if future.done():
                del self._futures[key]
                try:
                    done.append((key, True, future.result()))
                except Exception as exc:  # the worker itself failed or died
                    done.append((key, False, f"worker failed: {exc.__class__.__name__}: {exc}"))
        return done

    def cancel(self) -> int:
        cancelled = len(self._futures)
        if self._futures:
            self.client.cancel(list(self._futures.values()))
        self._futures.clear()
        return cancelled

    def close(self) -> None:
        self.cancel()
        if self.own:
            self.client.close()


# ----------------------------------------------------------------------------- the loop
@dataclass(frozen=True)
class SeedResult:
    """What one seed gave the pool: its velocity (mm/s) and where it came from, or why it gave none."""

    seed: int
    velocity_mm_s: float | None
    source: str | None  # "fit" (velocity_mm_s) or "transit" (transit_velocity_mm_s)
    error: str | None = None
    status: str = "ok"
    summary: Any = None  # the run's RunSummary (sandbox) or dict (the benchmark's peers)


def seed_value(seed: int, velocity: float | None, transit: float | None, status: str = "ok",
               error: str | None = None, summary: Any = None) -> SeedResult:
    """The pooled velocity of one run: the fitted one, else the transit one; an unclean run gives none."""
    if status != "ok":
        return SeedResult(seed, None, None, error or status, status, summary)
    if velocity is not None and math.isfinite(velocity):
        return SeedResult(seed, float(velocity), "fit", None, status, summary)
    if transit is not None and math.isfinite(transit):
        return SeedResult(seed, float(transit), "transit", None, status, summary)
    return SeedResult(seed, None, None, "no velocity: fewer than two strobe samples", "failed", summary)


def pool_seeds(executor, *, first_seed: int, precision: float, max_seeds: int, still_below_mm_s: float,
               job: Callable[[int], tuple[Callable, Any]], finish: Callable[[int, bool, Any], SeedResult],
               known: dict[int, SeedResult] | None = None, progress: Progress | None = None,
               min_seeds: int = MIN_SEEDS) -> dict:
    """Run seeds ``first_seed, first_seed + 1, ...`` on ``executor`` until :func:`decide` stops, in seed order.

    ``job(seed)`` gives the (function, argument) a worker runs; ``finish(seed, ok, result)`` turns
    what came back into a :class:`SeedResult` (and records it); ``known`` are seeds already done.
    Returns the pooled results and bookkeeping; the executor is left with nothing running.
    """
    results: dict[int, SeedResult] = dict(known or {})
    start = time.perf_counter()
    values: list[float] = []
    used: list[SeedResult] = []
    history: list[dict] = []
    stop: str | None = None
    failure: SeedResult | None = None
    ran_now = 0
    next_index = 0
    cancelled = 0
    try:
        while True:
            while len(used) < max_seeds and first_seed + len(used) in results:  # the prefix, in seed order
                result = results[first_seed + len(used)]
                if result.velocity_mm_s is None:
                    failure, stop = result, "seed_failed"
                    break
                used.append(result)
                values.append(result.velocity_mm_s)
                mean, half = pooled(values)
                history.append({"seeds": len(values), "velocity_mm_s": mean, "ci95_mm_s": half,
                                "rel_ci95": relative(mean, half), "wall_time_s": time.perf_counter() - start})
                stop = decide(values, precision, still_below_mm_s, max_seeds, min_seeds)
                if stop:
                    break
            if not stop:
                capacity = executor.capacity
                while executor.running < capacity and next_index < max_seeds:
                    seed = first_seed + next_index
                    next_index += 1
                    if seed not in results:
                        executor.submit(seed, *job(seed))
            if progress is not None:
                _draw(progress, history, 0 if stop else executor.running, precision, max_seeds, min_seeds,
                      stop is not None)
            if stop:
                break
            for seed, ok, raw in executor.wait():
                results[seed] = finish(seed, ok, raw)
                ran_now += 1
    finally:
        cancelled = executor.cancel()
    wall = time.perf_counter() - start
    pooled_seeds = {r.seed for r in used}
    extra = sorted(s for s in results if s >= first_seed + len(used) and s not in pooled_seeds
                   and (failure is None or s != failure.seed))
    return {"stop": stop, "used": used, "values": values, "history": history, "failure": failure,
            "wall_time_s": wall, "ran_now": ran_now, "cancelled": cancelled, "unpooled_seeds": extra}


def _draw(bar: Progress, history: list[dict], running: int, precision: float, max_seeds: int, min_seeds: int,
          final: bool) -> None:
    k = len(history)
    if not history or history[-1]["ci95_mm_s"] is None:
        projected = min_seeds
        note = f"{k} seed{'' if k == 1 else 's'}"
    else:
        h = history[-1]
        rel = h["rel_ci95"]
        # seeds needed if the spread holds: the half-width shrinks as 1/√k
        projected = k if rel is None or rel <= precision else k * (rel / precision) ** 2
        share = f"±{100 * rel:.0f} %" if rel is not None and math.isfinite(rel) else "±inf %"
        note = f"{k} seeds: {format_interval(h['velocity_mm_s'], h['ci95_mm_s'])} mm/s ({share}, target ±{100 * precision:g} %)"
    if running:
        note += f", {running} running"
    bar.total = max(1e-12, min(max_seeds, max(projected, k + (0 if final else 1))))
    bar.update(k, note, force=True)


# ----------------------------------------------------------------------------- the answer
@dataclass(frozen=True)
class Measurement:
    """The answer of :func:`measure`: the seed mean with its interval, the rule that stopped, the model beside it.

    ``runs`` (context, not in :meth:`to_dict`): the pooled seeds' :class:`RunSummary` objects in seed order.
    """

    scene: str
    scene_hash: str
    density_ratio: float
    gamma: float
    precision: float
    velocity_mm_s: float | None  # the mean over the pooled seeds
    ci95_mm_s: float | None  # its 95 % Student-t half-width
    rel_ci95: float | None  # ci95_mm_s / |velocity_mm_s|
    direction: str  # rise / sink when the interval excludes zero, else still
    stop_reason: str  # precision, still, max_seeds, seed_failed
    reached: bool  # the interval is within ±precision × |mean|
    still_below_mm_s: float  # precision × model F: the "still" rule's half-width
    seeds_used: int
    seeds: list[int]
    velocities_mm_s: list[float]
    velocity_sources: list[str]  # per seed: "fit" (velocity_mm_s) or "transit" (transit_velocity_mm_s)
    max_seeds: int
    min_seeds: int
    wall_time_s: float
    executor: str
    seeds_run_now: int
    seeds_recorded: int  # read back from out
    seeds_cancelled: int
    unpooled_seeds: list[int]  # finished beyond the stop: recorded, not pooled
    model_velocity_mm_s: float
    model_integrated_velocity_mm_s: float
    model_F_mm_s: float
    model_nu0_per_s: float
    history: list[dict]  # after each seed in order: seeds, velocity_mm_s, ci95_mm_s, rel_ci95, wall_time_s
    error: str | None = None  # the seed that ended the measurement, and why
    runs: tuple = field(default=(), compare=False, repr=False)

    def to_dict(self) -> dict[str, Any]:
        out = {name: getattr(self, name) for name in self.__dataclass_fields__ if name != "runs"}
        if out["error"] is None:
            del out["error"]
        return clean_for_json(out)


def _check_args(precision, max_seeds, workers, dask) -> None:
    if isinstance(precision, bool) or not isinstance(precision, numbers.Real) or not (
            math.isfinite(precision) and precision > 0):
        raise invalid("precision", precision, "a finite number > 0 (the target half-width over |mean|, 0.1: ±10 %)")
    if isinstance(max_seeds, bool) or not isinstance(max_seeds, numbers.Integral) or max_seeds < MIN_SEEDS:
        raise invalid("max_seeds", max_seeds, f"an integer >= {MIN_SEEDS}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1):
        raise invalid("workers", workers, "an integer >= 1")
    if workers is not None and dask is not None:
        raise InputError("workers and dask: give one of them, not both (dask runs on the scheduler's workers)",
                         field="dask", value=dask, detail="give workers or a Dask scheduler, not both")


def measure(scene: Scene | str | Path, *, precision: float = 0.1, workers: int | None = None, dask=None,
            max_seeds: int = DEFAULT_MAX_SEEDS, out: str | Path | None = None, progress: bool = False,
            allow_long: bool = False) -> Measurement:
    """The scene's mean velocity over seeds to ±``precision`` (95 %), seeds run in parallel; a :class:`Measurement`.

    Seeds ``scene.seed``, ``scene.seed + 1``, ... run on ``workers`` local processes (default: one
    per core) or on ``dask`` (a scheduler address such as ``"tcp://host:8786"`` or a
    ``distributed.Client``), until the 95 % interval of the seed mean is within ±``precision`` ×
    |mean| (``reached``), shows the mean indistinguishable from zero (``still``: the interval holds
    zero and is narrower than ±``precision`` × the model's F), or ``max_seeds`` seeds; each seed
    gives its ``velocity_mm_s``, or its ``transit_velocity_mm_s`` when it has no fitted one. The
    answer is the same for any number of workers and on Dask (the rule is decided in seed order;
    see :mod:`sandbox.studies.measure`). ``out``: a directory for ``results.csv`` (the sweep's
    format), ``summaries/``, ``trajectories/`` and ``measure.json``; calling again with the same
    arguments reads the recorded seeds back instead of rerunning them. ``progress``: a bar on
    stderr (terminal only) with the seeds done, the current interval and the target.

    Bad arguments raise :class:`InputError` before anything runs or is written. A seed whose run
    tripped a guard (or failed, or gave no velocity) ends the measurement with
    :class:`NumericalError`; its ``measurement`` attribute is the answer over the seeds before it.
    """
    from ..core.model import predict
    from .sweep import SweepLock, plan

    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    _check_args(precision, max_seeds, workers, dask)
    precision, max_seeds = float(precision), int(max_seeds)
    ratio = scene.intruder.density_ratio
    prediction = predict(scene.shaking.gamma, scene.model.nu0_per_s, ratio, scene.shaking.frequency_hz)
    still_below = precision * abs(prediction.F_mm_s)
    tasks = {}

    def task_of(seed: int):
        if seed not in tasks:
            tasks[seed] = plan(scene, [ratio], [seed], {})[0]
        return tasks[seed]

    task_of(scene.seed)  # validates the scene's rebuild before anything runs
    # bounded work: one seed's run, and max_seeds of them over the workers, must finish within the limit
    parallel = 1 if dask is not None else int(workers or os.cpu_count() or 1)
    budget.check_many([(budget.run_work(scene), max_seeds)], parallel, allow_long, count_field="max_seeds",
                      count_value=max_seeds)
    with contextlib.ExitStack() as stack:
        if out is not None:
            out = Path(out)
            if out.exists() and not out.is_dir():
                raise InputError(f"out = {str(out)!r}: exists and is not a directory", field="out",
                                 value=str(out), detail="exists and is not a directory")
            stack.enter_context(output_dir(out))  # an unwritable out is one line; a failed start leaves no folder
            stack.callback(SweepLock(out).acquire().release)  # one measurement or sweep per folder at a time
        return _measure_into(scene, out, task_of, precision, max_seeds, still_below, prediction, workers, dask,
                             progress)


def _measure_into(scene, out, task_of, precision, max_seeds, still_below, prediction, workers, dask,
                  progress) -> Measurement:
    """:func:`measure` once its work is checked and ``out`` (if any) is made and locked."""
    from .sweep import ResultsFile, _dask_client, _record, _recorded_summary, _summary_of, run_task

    known: dict[int, SeedResult] = {}
    results = None
    if out is not None:
        results = ResultsFile(out / "results.csv")
        recorded = {row["task_id"]: row for row in results.load()}
        for k in range(max_seeds):
            task = task_of(scene.seed + k)
            if task.task_id in recorded:
                summary = _recorded_summary(out, task, recorded[task.task_id])
                known[scene.seed + k] = _seed_of_summary(scene.seed + k, summary)
    if dask is not None:
        client = _dask_client(dask)  # an unreachable scheduler is refused before any file is written
        executor = DaskWorkers(client, own=isinstance(dask, str),
                               name=f"dask {dask}" if isinstance(dask, str)
                               else f"dask {getattr(getattr(dask, 'scheduler', None), 'address', dask)}")
    else:
        from ..core import experiment  # noqa: F401 - imported once here, so forked workers start with it loaded

        executor = LocalWorkers(int(workers or os.cpu_count() or 1))
    def finish(seed: int, ok: bool, raw) -> SeedResult:
        task = task_of(seed)
        if not ok:  # the worker, not the seed, failed: not recorded, so a resumed measurement runs it again
            return SeedResult(seed, None, None, f"worker failed: {raw}", "failed")
        summary = _summary_of(task, raw)
        if out is not None:
            _record(out, results, task, raw, summary)
        return _seed_of_summary(seed, summary)

    bar = Progress(MIN_SEEDS, f"measure {scene.name}", enabled=progress)
    try:
        pool = pool_seeds(executor, first_seed=scene.seed, precision=precision, max_seeds=max_seeds,
                          still_below_mm_s=still_below, job=lambda seed: (run_task, task_of(seed).payload()),
                          finish=finish, known=known, progress=bar)
    finally:
        bar.close()
        executor.close()
    measurement = _measurement(scene, prediction, precision, max_seeds, still_below, pool, executor.name,
                               recorded=sum(1 for r in pool["used"] if r.seed in known))
    if out is not None:
        write_json(out / "measure.json", measurement.to_dict())
    if pool["failure"] is not None:
        error = NumericalError(f"seed {pool['failure'].seed}: {pool['failure'].error}")
        error.measurement = measurement
        raise error
    return measurement


def _seed_of_summary(seed: int, summary: RunSummary) -> SeedResult:
    return seed_value(seed, summary.velocity_mm_s, summary.transit_velocity_mm_s, summary.status or "failed",
                      summary.error, summary)


def _measurement(scene: Scene, prediction, precision: float, max_seeds: int, still_below: float, pool: dict,
                 executor: str, recorded: int) -> Measurement:
    values = pool["values"]
    mean, half = pooled(values)
    rel = relative(mean, half)
    failure = pool["failure"]
    return Measurement(
        scene=scene.name, scene_hash=scene.content_hash, density_ratio=scene.intruder.density_ratio,
        gamma=scene.shaking.gamma, precision=precision, velocity_mm_s=mean, ci95_mm_s=half, rel_ci95=rel,
        direction=interval_direction(mean, half), stop_reason=pool["stop"] or "max_seeds",
        reached=rel is not None and rel <= precision, still_below_mm_s=still_below,
        seeds_used=len(values), seeds=[r.seed for r in pool["used"]], velocities_mm_s=list(values),
        velocity_sources=[r.source for r in pool["used"]], max_seeds=max_seeds, min_seeds=MIN_SEEDS,
        wall_time_s=pool["wall_time_s"], executor=executor, seeds_run_now=pool["ran_now"], seeds_recorded=recorded,
        seeds_cancelled=pool["cancelled"], unpooled_seeds=pool["unpooled_seeds"],
        model_velocity_mm_s=prediction.velocity_mm_s, model_integrated_velocity_mm_s=prediction.integrated_velocity_mm_s,
        model_F_mm_s=prediction.F_mm_s, model_nu0_per_s=scene.model.nu0_per_s, history=pool["history"],
        error=None if failure is None else f"seed {failure.seed}: {failure.error}",
        runs=tuple(r.summary for r in pool["used"]))
