"""Dask failures mid-run (issue 19 class 2): every worker killed, or the scheduler killed, while a sweep or a
measurement runs on a real loopback cluster. Each command ends within a bounded time, exit 4, one line on
stderr, nothing recorded as failed; the same command on a cluster that works again resumes and completes."""

import contextlib
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from sandbox.studies.tasks import NO_WORKERS_GRACE_S

SMOKE = ["--set", "duration_s=2.0", "--quiet"]


def _free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _start(args, logs, name):
    return subprocess.Popen([sys.executable, "-m", "dask", *args], stdout=open(logs / f"{name}.log", "w"),
                            stderr=subprocess.STDOUT, start_new_session=True)


def _kill(proc):
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _workers(address, logs, name):
    from distributed import Client

    proc = _start(["worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                   "--local-directory", str(logs)], logs, name)
    deadline = time.time() + 60
    while True:
        try:
            with Client(address, timeout="5s") as client:
                client.wait_for_workers(2, timeout=60)
            return proc
        except OSError:
            if time.time() > deadline:
                raise
            time.sleep(0.5)


def _scheduler(logs, name):
    port = _free_port()
    return f"tcp://127.0.0.1:{port}", _start(["scheduler", "--host", "127.0.0.1", "--port", str(port),
                                               "--no-dashboard"], logs, name)


def _rows(out):
    path = out / "results.csv"
    if not path.exists():
        return []
    with open(path, newline="") as handle:
        return [row for row in csv.DictReader(handle) if row.get("status")]


def _sandbox(args):
    return subprocess.Popen([sys.executable, "-m", "sandbox", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _kill_when_recorded(command, out, victim, timeout=120):
    """Kill ``victim`` (a process group) once ``command`` has recorded a run; its exit code, stderr and seconds after."""
    deadline = time.time() + timeout
    while not _rows(out) and command.poll() is None and time.time() < deadline:
        time.sleep(0.1)
    assert command.poll() is None, f"it ended before the kill: {command.communicate()}"
    _kill(victim)
    killed = time.perf_counter()
    try:
        _, stderr = command.communicate(timeout=NO_WORKERS_GRACE_S + 50)
    except subprocess.TimeoutExpired:
        command.send_signal(signal.SIGUSR1)  # the CLI prints every thread's stack: where it is stuck
        time.sleep(2)
        command.kill()
        _, stderr = command.communicate()
        pytest.fail(f"still running {NO_WORKERS_GRACE_S + 50:g} s after its workers or scheduler were killed; "
                    f"its stacks:\n{stderr[-6000:]}")
    return command.returncode, stderr, time.perf_counter() - killed


def test_lost_workers_and_a_lost_scheduler_end_the_command_in_one_line_and_it_resumes(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    measured, swept = tmp_path / "measure", tmp_path / "sweep"
    address, scheduler = _scheduler(logs, "s1")
    procs = [scheduler]
    try:
        workers = _workers(address, logs, "w1")
        procs.append(workers)
        # every worker killed mid-measure: the scheduler waits for workers that never come back
        measure = _sandbox(["measure", "smoke", *SMOKE, "--precision", "0.001", "--max-seeds", "8", "--dask", address,
                            "--out", str(measured)])
        code, stderr, seconds = _kill_when_recorded(measure, measured, workers)
        lines = stderr.strip().splitlines()
        assert code == 4 and len(lines) == 1 and "Traceback" not in stderr, stderr
        assert "has had no workers" in lines[0] and "the same command resumes" in lines[0], lines[0]
        assert NO_WORKERS_GRACE_S - 1 < seconds < NO_WORKERS_GRACE_S + 30
        assert all(row["status"] == "ok" for row in _rows(measured))
        # the scheduler killed mid-sweep: not exit 0 with runs recorded as failed
        procs.append(_workers(address, logs, "w2"))
        sweep = _sandbox(["sweep", "smoke", "--ratios", "0.5,3", "--seeds", "3", *SMOKE, "--dask", address,
                          "--out", str(swept)])
        code, stderr, seconds = _kill_when_recorded(sweep, swept, scheduler)
        lines = stderr.strip().splitlines()
        assert code == 4 and len(lines) == 1 and "Traceback" not in stderr, stderr
        assert "went away mid-run" in lines[0] and "the same command runs the other" in lines[0], lines[0]
        assert seconds < 30
        before = _rows(swept)
        assert 1 <= len(before) < 6 and all(row["status"] == "ok" for row in before)
        assert not (swept / "fit.json").exists()
    finally:
        for proc in procs:
            _kill(proc)
    # a new cluster: both resume, running only what is missing, each run once
    address, scheduler = _scheduler(logs, "s2")
    procs = [scheduler]
    try:
        procs.append(_workers(address, logs, "w3"))
        done = subprocess.run([sys.executable, "-m", "sandbox", "sweep", "smoke", "--ratios", "0.5,3", "--seeds", "3",
                               *SMOKE, "--dask", address, "--out", str(swept)], capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        ids = [row["task_id"] for row in _rows(swept)]
        assert len(ids) == len(set(ids)) == 6 and {row["task_id"] for row in before} <= set(ids)
        assert json.loads((swept / "fit.json").read_text())["sweep"]["ran_now"] == 6 - len(before)
        recorded = {int(row["seed"]) for row in _rows(measured)}
        done = subprocess.run([sys.executable, "-m", "sandbox", "measure", "smoke", *SMOKE, "--precision", "0.001",
                               "--max-seeds", "4", "--dask", address, "--out", str(measured), "--json"],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        answer = json.loads(done.stdout)
        assert answer["seeds_used"] == 4 and answer["seeds_recorded"] == len(recorded & {0, 1, 2, 3})
        assert answer["seeds_run_now"] == 4 - len(recorded & {0, 1, 2, 3})
    finally:
        for proc in procs:
            _kill(proc)
