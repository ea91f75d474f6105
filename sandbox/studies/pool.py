"""A local process pool whose workers never outlive the command that started them.

:func:`local_pool` is a :class:`~concurrent.futures.ProcessPoolExecutor` with three guarantees the
plain one lacks, so a sweep or a stress map killed in any way leaves no worker behind:

* each worker asks the kernel to kill it when its parent dies (Linux ``PR_SET_PDEATHSIG``: covers
  SIGKILL, which no handler sees), and watches its parent's pid once a second as well (elsewhere);
* workers ignore SIGINT (a Ctrl-C reaches the whole process group: the parent alone handles it, with
  one line instead of a traceback per worker) and take SIGTERM's default action;
* when the body raises (an interrupt, SIGTERM turned into an exception by the CLI, an error), the
  workers are killed at once instead of being waited for: a plain pool's ``shutdown(wait=True)``
  would let every running task finish first, minutes for a long run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor

_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int) -> None:
    """Worker initializer: no SIGINT, default SIGTERM, and death when ``parent`` dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(1.0)

    threading.Thread(target=watch, name="sandbox-parent-watch", daemon=True).start()


@contextlib.contextmanager
def local_pool(workers: int):
    """A process pool of ``workers`` processes that die with this one (see the module's docstring)."""
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_die_with_parent, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        kill(pool)
        raise
    pool.shutdown(wait=True)


def kill(pool: ProcessPoolExecutor) -> None:
    """Kill the pool's workers now and drop its queued tasks."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)  # shutdown(wait=False) forgets it
    for process in processes:
        with contextlib.suppress(Exception):
            process.kill()
    with contextlib.suppress(Exception):
        pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(timeout=5)
    # Let the pool's manager thread finish closing its wake-up pipe now: left running, it races the
    # interpreter's exit hook, which writes to that pipe and prints "Bad file descriptor" with a
    # traceback after the command's own one-line message (Python 3.11's concurrent.futures).
    if manager is not None:
        with contextlib.suppress(Exception):
            manager.join(timeout=5)
        with contextlib.suppress(Exception):
            from concurrent.futures import process as futures_process

            futures_process._threads_wakeups.pop(manager, None)
