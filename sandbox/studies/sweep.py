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
  both run :func:`run_task`, so the same seeds give the same numbers. Local workers die with the
  sweep however it ends (:mod:`sandbox.studies.pool`). A Dask address is checked before anything is
  written: malformed, nothing listening, something that does not speak Dask's protocol, or a
  scheduler without workers each end in one line within about 15 s.
* Nothing is counted twice and conditions never mix: duplicate ratios, seeds and varied values run
  once; ``vary`` may not set the fields ``ratios`` and ``seeds`` own; one sweep at a time writes to
  an ``out`` (a lock file, ``.sweep.lock``, with the pid: a second sweep is refused, a lock left by a
  dead process is taken over); and ``out/sweep.json`` records what the directory is a sweep of (the
  scene's condition hash, its overrides, the varied fields), so reusing it for another scene or
  other overrides is refused instead of appending to the same ``results.csv``. Adding ratios, seeds
  or varied values to the same sweep is what a resume does.
* Bounded work: the sweep's runs are estimated before anything starts (:mod:`sandbox.core.budget`)
  and one that cannot finish in a day is refused unless ``allow_long``.
"""

from __future__ import annotations

import contextlib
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
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from ..core import budget
from ..core.errors import InputError, NumericalError, invalid
from ..core.outputs import FILE_MODE, check_writable, clean_for_json, output_dir, write_csv, write_json
from ..core.progress import Progress
from ..core.scene import Scene, load_scene, scene_from_dict
from ..core.summary import RESULTS_COLUMNS, RunSummary, Trajectory
from .pool import local_pool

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


OWNED = {"intruder.density_ratio": "ratios", "seed": "seeds"}  # fields the sweep's own arguments set


def plan(scene: Scene, ratios: Sequence[float], seeds: Sequence[int], vary: Mapping[str, Sequence]) -> list[Task]:
    """All tasks of a sweep, each validated now (raises :class:`InputError` before anything runs).

    The seed changes only how the bed is built, never whether the scene is valid: each (varied values,
    ratio) is validated once, not once per seed (100 000 seeds plan in a second, not in thirty).
    """
    raw, overrides = _rebuild(scene)
    base_hash = scene.content_hash  # a property that hashes every field: once, not twice per task
    keys = list(vary)
    tasks = []
    for combo in itertools.product(*(vary[k] for k in keys)):
        varied = dict(zip(keys, combo))
        group = json.dumps(varied, sort_keys=True)
        for ratio in ratios:
            base = {**overrides, **varied, "intruder.density_ratio": ratio}
            scene_from_dict(raw, source=scene.source, name=scene.name, overrides={**base, "seed": seeds[0]})
            for seed in seeds:
                over = {**base, "seed": seed}
                key = json.dumps({"scene": base_hash, "overrides": over}, sort_keys=True)
                task_id = hashlib.sha256(key.encode()).hexdigest()[:16]
                tasks.append(Task(task_id, scene.name, scene.source, raw, base_hash, over, group))
    return tasks


def estimate(tasks: list[Task]) -> list[tuple[budget.Work, int]]:
    """The work of the tasks: (one run's estimate, how many such runs) per group of varied values."""
    counts: dict[str, int] = {}
    first: dict[str, Task] = {}
    for task in tasks:
        counts[task.group] = counts.get(task.group, 0) + 1
        first.setdefault(task.group, task)
    out = []
    for group, task in first.items():
        scene = scene_from_dict(task.scene_raw, source=task.scene_source, name=task.scene_name,
                                overrides=task.overrides)
        out.append((budget.run_work(scene), counts[group]))
    return out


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
        try:
            text = self.path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(f"{self.path}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start}); "
                             "allowed: a results.csv a sweep wrote, or a new output directory", field="out",
                             value=str(self.path), detail="not UTF-8 text") from None
        except OSError as exc:
            raise InputError(f"{self.path}: cannot read ({exc.strerror})", field="out", value=str(self.path),
                             detail=f"cannot read ({exc.strerror})") from None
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
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, FILE_MODE)
            try:
                written = os.write(fd, data)  # one write on an O_APPEND file: the line lands whole or not at all
                if written != len(data):
                    raise OSError(28, "No space left on device (a short write)")
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None


# ----------------------------------------------------------------------------- executors
def _execute_local(tasks: list[Task], workers: int) -> Iterator[tuple[Task, dict]]:
    with local_pool(workers) as pool:
        futures = {pool.submit(run_task, task.payload()): task for task in tasks}
        for future in as_completed(futures):
            yield futures[future], _result_or_failure(future)


PROBE_TIMEOUT_S = 3.0  # connect, then the scheduler's handshake: a Dask server speaks first
CONNECT_TIMEOUT_S = 6.0
WORKERS_TIMEOUT_S = 5.0


def _dask_error(address: str, why: str) -> InputError:
    return InputError(f"dask = {address!r}: {why}", field="dask", value=address, detail=why)


def probe_dask_address(address: str) -> None:
    """Check that ``address`` is a Dask scheduler before a Client is made (which a wrong port can hang or crash).

    Malformed addresses are refused; for ``tcp://`` a raw connection is opened and the scheduler's
    handshake read: a Dask server writes its handshake first, a length-prefixed frame of a few hundred
    bytes. Nothing listening, nothing said within :data:`PROBE_TIMEOUT_S` (an HTTP server waits for a
    request), or a first frame that is not Dask's (an HTTP reply read as a length is exabytes, which
    is what the Client then tried to allocate) each raise :class:`InputError`.
    """
    import socket
    import struct

    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address)
        if scheme not in ("tcp", "tls", "inproc", "ucx", "ws", "wss"):
            raise ValueError(f"unknown scheme {scheme!r}")
        if scheme not in ("tcp", "tls"):
            return
        host, port = parse_host_port(location)
        if not host or not 0 < port < 65536:
            raise ValueError("needs a host and a port from 1 to 65535")
    except (ValueError, TypeError) as exc:
        raise _dask_error(address, f"not a Dask scheduler address ({exc}); allowed: tcp://HOST:PORT, "
                          "e.g. tcp://10.0.0.5:8786") from None
    if scheme == "tls":
        return  # its handshake needs the certificates the Client is configured with
    try:
        with socket.create_connection((host, port), timeout=PROBE_TIMEOUT_S) as sock:
            sock.settimeout(PROBE_TIMEOUT_S)
            head = b""
            while len(head) < 16:
                chunk = sock.recv(16 - len(head))
                if not chunk:
                    break
                head += chunk
    except TimeoutError:
        raise _dask_error(address, f"something listens there but said nothing within {PROBE_TIMEOUT_S:g} s; "
                          "a Dask scheduler greets at once (is this the scheduler's port, 8786 by default?)") from None
    except OSError as exc:
        raise _dask_error(address, f"cannot reach a Dask scheduler there ({exc.strerror or exc})") from None
    if len(head) < 16:
        raise _dask_error(address, "the connection was closed without a Dask handshake (not a Dask scheduler)")
    total, frames = struct.unpack("<QQ", head)
    if not (16 <= total <= 1 << 26 and 1 <= frames <= 1 << 16):
        shown = head[:8].decode("ascii", "replace").strip()
        raise _dask_error(address, f"something answers there but not in Dask's protocol (it began {shown!r}); "
                          "allowed: the address of a Dask scheduler, e.g. tcp://10.0.0.5:8786")


def _dask_client(dask):
    """A client for ``dask``: a scheduler address (checked, connected here) or a ``distributed.Client`` (as it is).

    Ends within about 15 s whatever is at the address (see :func:`probe_dask_address`), and refuses a
    scheduler that has no workers (its tasks would wait for ever).
    """
    if not isinstance(dask, str):
        if hasattr(dask, "submit"):
            return dask
        raise invalid("dask", dask, "a scheduler address such as 'tcp://host:8786', or a distributed.Client")
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - dask is a dependency
        raise InputError("dask: needs the distributed package (pip install 'dask[distributed]')", field="dask",
                         value=dask, detail="needs the distributed package: pip install 'dask[distributed]'") from None
    address = dask.strip()
    probe_dask_address(address)
    try:
        client = Client(address, timeout=f"{CONNECT_TIMEOUT_S:g}s")
    except Exception as exc:  # anything the comm layer raises is "not a usable scheduler", said in one line
        raise _dask_error(address, f"cannot connect to a Dask scheduler there ({exc.__class__.__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    try:
        if not client.scheduler_info().get("workers"):
            client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
    except Exception:
        client.close()
        raise _dask_error(address, f"the scheduler has no workers (none joined within {WORKERS_TIMEOUT_S:g} s); "
                          "start some with `dask worker ADDRESS`") from None
    return client


def _dask_threads(client) -> int:
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:
        return 1


def _execute_dask(tasks: list[Task], client, own: bool) -> Iterator[tuple[Task, dict]]:
    """On a Dask scheduler's workers; the client is closed at the end if this sweep opened it (``own``)."""
    from distributed import as_completed as dask_completed

    try:
        futures = {client.submit(run_task, task.payload(), key=f"sandbox-run-{task.task_id}", pure=False): task
                   for task in tasks}
        for future in dask_completed(futures, loop=client.loop):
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
SEEDS_ALLOWED = "a number of seeds >= 1, or a list of seeds (integers >= 0)"


def _seed_count(seeds) -> int:
    """How many seeds ``seeds`` asks for (checked before any list of them is built)."""
    if isinstance(seeds, bool):
        raise invalid("seeds", seeds, SEEDS_ALLOWED)
    if isinstance(seeds, numbers.Integral):
        if seeds < 1:
            raise invalid("seeds", seeds, SEEDS_ALLOWED)
        return int(seeds)
    try:
        return len(seeds)
    except TypeError:
        raise invalid("seeds", seeds, SEEDS_ALLOWED) from None


def _seed_list(scene: Scene, seeds) -> list[int]:
    """The seeds, each once, in the order given."""
    if isinstance(seeds, numbers.Integral) and not isinstance(seeds, bool):
        return [scene.seed + k for k in range(int(seeds))]
    try:
        values = list(seeds)
    except TypeError:
        raise invalid("seeds", seeds, SEEDS_ALLOWED) from None
    if not values or any(isinstance(s, bool) or not isinstance(s, numbers.Integral) or s < 0 for s in values):
        raise invalid("seeds", seeds, SEEDS_ALLOWED)
    return list(dict.fromkeys(int(s) for s in values))


def _ratio_list(ratios) -> list[float]:
    """The density ratios, each once (``0.5, 0.50`` is one ratio: it would count its runs twice), in order."""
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
    return list(dict.fromkeys(float(ratio) for ratio in values))


def _vary_table(vary) -> dict[str, list]:
    """The varied fields and their values, each value once; the fields ``ratios`` and ``seeds`` set are refused."""
    if vary is None:
        return {}
    if not isinstance(vary, Mapping):
        raise invalid("vary", vary, "a mapping of dotted fields to lists of values, e.g. {'shaking.gamma': [3, 4.7]}")
    table = {}
    for key, values in vary.items():
        key = str(key)
        if key in OWNED:
            detail = (f"{key} is what {OWNED[key]} sets; allowed: give its values as {OWNED[key]}, and vary "
                      "other fields")
            raise InputError(f"vary[{key!r}]: {detail}", field=f"vary[{key}]", value=key, detail=detail,
                             allowed=f"a field other than {', '.join(OWNED)}")
        values = [values] if isinstance(values, (str, int, float)) else list(values)
        if not values:
            raise invalid(f"vary[{key!r}]", values, "at least one value")
        unique: dict[str, Any] = {}
        for value in values:  # 3 and 3.0 are one value: the same physics, or the run would be counted twice
            same = (repr(float(value)) if isinstance(value, numbers.Real) and not isinstance(value, bool)
                    else json.dumps(value, sort_keys=True, default=str))
            unique.setdefault(same, value)
        table[key] = list(unique.values())
    return table


def condition_hash(scene: Scene) -> str:
    """SHA-256 (16 hex digits) of the scene's fields except the two a sweep sets (the density ratio and the seed)."""
    fields = scene.to_dict()
    fields.pop("seed")
    fields["intruder"].pop("density_ratio")
    blob = json.dumps(fields, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- one sweep per directory
LOCK_NAME = ".sweep.lock"
MANIFEST_NAME = "sweep.json"


def _process_start(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (Linux), to tell a live pid from a reused one."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as handle:
            return handle.read().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _lock_holder_alive(holder: dict, lock: Path) -> bool:
    import socket

    pid = holder.get("pid")
    if not isinstance(pid, int):
        # written by a process killed between creating and filling it, or being filled right now
        try:
            return time.time() - lock.stat().st_mtime < 10
        except OSError:
            return False
    if holder.get("host") != socket.gethostname():
        return True  # another machine's process: there is no telling, so it is not ours to take
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    started = holder.get("started")
    return started is None or _process_start(pid) in (None, started)


class SweepLock:
    """``out/.sweep.lock``: created exclusively with this process's pid; one taken over when its process is dead."""

    def __init__(self, out: Path):
        self.out = out
        self.path = out / LOCK_NAME
        self.mine: str | None = None

    def acquire(self) -> SweepLock:
        import socket

        me = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": _process_start(os.getpid())})
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, FILE_MODE)
            except FileExistsError:
                try:
                    holder = json.loads(self.path.read_text(encoding="utf-8") or "{}")
                except (OSError, ValueError):
                    holder = {}
                if not isinstance(holder, dict):
                    holder = {}
                if _lock_holder_alive(holder, self.path):
                    who = f"pid {holder['pid']} on {holder.get('host')}" if "pid" in holder else "another process"
                    detail = (f"another sweep ({who}) is writing there; allowed: one sweep per output directory at "
                              f"a time (wait for it, or use another; if no sweep is running, delete {self.path})")
                    raise InputError(f"{self.out}: {detail}", field="out", value=str(self.out), detail=detail) from None
                with contextlib.suppress(FileNotFoundError):
                    self.path.unlink()  # stale: its process is dead
                continue
            try:
                os.write(fd, me.encode())
            except OSError:
                os.close(fd)
                self.path.unlink(missing_ok=True)  # a full disk: leave no empty lock behind
                raise
            os.close(fd)
            self.mine = me
            return self
        raise InputError(f"{self.out}: another sweep took the lock first", field="out", value=str(self.out),
                         detail="another sweep took the lock first")

    def release(self) -> None:
        if self.mine is None:
            return
        with contextlib.suppress(OSError):
            if self.path.read_text(encoding="utf-8") == self.mine:
                self.path.unlink()
        self.mine = None


def _manifest(scene: Scene, vary: Mapping[str, Sequence]) -> dict:
    return {"scene": scene.name, "condition_hash": condition_hash(scene), "overrides": scene.overrides,
            "vary": sorted(vary), "note": "what this directory is a sweep of: the scene's fields except "
            "intruder.density_ratio and seed (condition_hash), the overrides given, the varied fields"}


def _describe(manifest: dict) -> str:
    over = ", ".join(f"{k}={v}" for k, v in manifest.get("overrides", {}).items()) or "no overrides"
    vary = ", ".join(manifest.get("vary", [])) or "nothing"
    return f"{manifest.get('scene')} ({over}; varying {vary}; condition {manifest.get('condition_hash')})"


def _check_manifest(out: Path, scene: Scene, vary: Mapping[str, Sequence], rows: list[dict]) -> dict:
    """Refuse ``out`` when it holds a sweep of something else; returns the manifest to (re)write."""
    mine = _manifest(scene, vary)
    path = out / MANIFEST_NAME
    recorded = None
    if path.exists():
        try:
            recorded = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: unreadable ({exc}); allowed: the sweep.json a sweep wrote, or a new "
                             "output directory", field="out", value=str(out), detail="unreadable sweep.json") from None
    same = (recorded is not None and recorded.get("condition_hash") == mine["condition_hash"]
            and sorted(recorded.get("vary", [])) == mine["vary"])
    if recorded is None and rows:  # a directory from before sweep.json: every row must be of this sweep
        hashes = {row["base_scene_hash"] for row in rows}
        groups = {tuple(sorted(json.loads(row["group"] or "{}"))) for row in rows}
        same = hashes == {scene.content_hash} and groups == {tuple(mine["vary"])}
        recorded = {"scene": ", ".join(sorted({row["scene"] for row in rows})), "overrides": {},
                    "vary": sorted({k for g in groups for k in g}),
                    "condition_hash": "scene hash " + ", ".join(sorted(hashes))}
    if recorded is not None and not same:
        detail = (f"holds a sweep of {_describe(recorded)}, not of {_describe(mine)}; allowed: the same scene, "
                  "overrides and varied fields (more ratios, seeds or values extend it), or a new output directory")
        raise InputError(f"{out}: {detail}", field="out", value=str(out), detail=detail)
    return mine


def sweep(scene: Scene | str | Path, *, ratios: Sequence[float], seeds: int | Sequence[int] = 4,
          vary: Mapping[str, Sequence] | None = None, workers: int | None = None, dask=None,
          out: str | Path | None = None, progress: bool = False, allow_long: bool = False) -> list[RunSummary]:
    """Run ``scene`` at each density ratio ρi/ρm for each seed (crossed with ``vary``); one summary per run.

    ``scene``: a :class:`~sandbox.core.scene.Scene`, a shipped scene's name or a TOML path.
    ``ratios``: density ratios ρi/ρm (finite, > 0). ``seeds``: how many (``scene.seed``,
    ``scene.seed + 1``, ...; default 4) or a list of seeds. ``vary``: other fields crossed with the
    ratios, e.g. ``{"shaking.gamma": [3, 4.7, 6]}`` (not the density ratio or the seed: ``ratios`` and
    ``seeds`` set those). Duplicates run once. ``workers``: local processes (default: one per core),
    or ``dask``: a scheduler address (``"tcp://host:8786"``) or a ``distributed.Client``, not both.
    ``out``: a directory for ``results.csv``, ``summaries/``, ``trajectories/``, ``fit.json``,
    ``comparison.png`` and ``sweep.json`` (what it is a sweep of), resumable (runs already recorded
    there are read back, not run again; a directory holding a sweep of another scene or other
    overrides is refused); one sweep at a time per directory. Without ``out`` nothing is written.
    ``progress``: a progress bar on stderr (only on a terminal). ``allow_long``: run even when the
    estimated work exceeds a day (or the sweep holds more than 10 000 runs).

    Returns the runs in task order (varied values, then ratios, then seeds), each with its
    ``trajectory`` and the ``overrides`` that made it. A run a guard stopped has ``status``
    ``numerical_error``, one that could not start ``failed``; the sweep goes on either way.
    Bad arguments raise :class:`~sandbox.core.errors.InputError` before anything runs.
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    ratio_list = _ratio_list(ratios)
    table = _vary_table(vary)
    counts = {f"vary[{k}]": len(v) for k, v in table.items()}
    counts.update(ratios=len(ratio_list), seeds=_seed_count(seeds))
    budget.check_tasks(counts, {"seeds": seeds, "ratios": ratio_list}, allow_long)
    seed_list = _seed_list(scene, seeds)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise invalid("workers", workers, "an integer >= 1")
    if workers is not None and dask is not None:
        raise InputError("workers and dask: give one of them, not both (dask runs on the scheduler's workers)",
                         field="dask", value=dask, detail="give workers or a Dask scheduler, not both")
    tasks = plan(scene, ratio_list, seed_list, table)
    per_run = estimate(tasks)
    for work, _ in per_run:
        budget.check(work, allow_long)  # one run that cannot finish: refused before a directory or a client
    if out is None:
        return _sweep(scene, tasks, {}, None, None, workers, dask, progress, allow_long, table)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"out = {str(out)!r}: exists and is not a directory", field="out", value=str(out),
                         detail="exists and is not a directory")
    check_writable(out)
    with output_dir(out):
        lock = SweepLock(out).acquire()
        try:
            results = ResultsFile(out / "results.csv")
            rows = results.load()
            manifest = _check_manifest(out, scene, table, rows)
            done = {row["task_id"]: row for row in rows}
            return _sweep(scene, tasks, done, out, results, workers, dask, progress, allow_long, table,
                          manifest=manifest)
        finally:
            lock.release()


def _sweep(scene: Scene, tasks: list[Task], done: dict, out: Path | None, results: ResultsFile | None,
           workers: int | None, dask, progress: bool, allow_long: bool, table: dict,
           manifest: dict | None = None) -> list[RunSummary]:
    """The sweep once its tasks are planned and its directory (if any) is locked: connect, check the budget, run."""
    todo = [task for task in tasks if task.task_id not in done]
    client = _dask_client(dask) if dask is not None and todo else None
    try:
        parallel = _dask_threads(client) if client is not None else (workers or os.cpu_count() or 1)
        budget.check_many(estimate(todo) if todo else [], parallel, allow_long, count_field="seeds",
                          count_value=len({t.overrides["seed"] for t in tasks}))
    except BaseException:
        if client is not None and isinstance(dask, str):
            client.close()
        raise
    if manifest is not None:
        write_json(out / MANIFEST_NAME, manifest)
    summaries: dict[str, RunSummary] = {}
    bar = Progress(len(todo), "sweep", enabled=progress)
    start = time.perf_counter()
    if todo:
        if client is not None:
            stream = _execute_dask(todo, client, own=isinstance(dask, str))
        else:
            stream = _execute_local(todo, workers or os.cpu_count() or 1)
        try:
            for finished, (task, result) in enumerate(stream, start=1):
                summaries[task.task_id] = _summary_of(task, result)
                if out is not None:
                    _record(out, results, task, result, summaries[task.task_id])
                bar.update(finished, f"{finished}/{len(todo)} runs", force=finished == len(todo))
        finally:
            stream.close()  # a generator left mid-way (an error, an interrupt) shuts its executor now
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
