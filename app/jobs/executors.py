"""Where the tasks run: this process, a local process pool, or a Dask distributed cluster.

All three take the same module-level task function and argument tuples (keys, not arrays) and
are driven by one loop that polls the futures, calls ``tick`` between polls and raises the
first task error (the tasks not started are cancelled).
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Sequence

#: Seconds between polls of the futures (and progress ticks).
POLL_S = 0.2
#: Modules the pool's fork server imports once, so that each worker starts warm.
_PRELOAD = ["app.jobs.service"]
#: One BLAS/OpenMP thread per worker process (as Dask's nannies set too): the processes are the
#: parallelism; BLAS threads on top only spin (a third more CPU for the same work) and
#: oversubscribe the cores.
_SINGLE_THREADED = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def default_workers() -> int:
    return os.cpu_count() or 1


def run_all(task: Callable, arguments: Sequence[tuple], workers: int | None = None,
            dask_address: str | None = None, tick: Callable[[], None] = lambda: None) -> list:
    """``task(*a)`` for every ``a``: on the Dask scheduler at ``dask_address`` if given, else on
    ``workers`` processes (None: one per CPU; 0: a thread of this process). Results in order."""
    if not arguments:
        return []
    if dask_address is not None:
        from dask.distributed import Client

        with Client(dask_address) as client:
            futures = [client.submit(task, *a, pure=False)
                       for a in arguments]
            return _drain(futures, tick, cancel=client.cancel)
    if workers == 0:
        executor = concurrent.futures.ThreadPoolExecutor(max_workers=1)
    else:
        for name, value in _SINGLE_THREADED.items():  # read by the fork server when it starts
            os.environ.setdefault(name, value)
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(_PRELOAD)
        executor = concurrent.futures.ProcessPoolExecutor(
            max_workers=min(workers or default_workers(), len(arguments)), mp_context=context,
            initializer=_exit_with, initargs=(os.getpid(),))
    with executor:
        futures = [executor.submit(task, *a) for a in arguments]
        return _drain(futures, tick, cancel=lambda fs: [f.cancel() for f in fs])


def _exit_with(parent_pid: int) -> None:
    """In a pool worker: exit when the process that runs the job is gone (killed), instead of
    lingering under the fork server (the job, run again, redoes the unfinished chunk)."""
    def watch() -> None:
        while True:
            time.sleep(1.0)
            try:
                os.kill(parent_pid, 0)
            except ProcessLookupError:
                os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _drain(futures: list, tick: Callable[[], None], cancel: Callable[[list], object]) -> list:
    pending = list(futures)
    try:
        while pending:
            finished = [f for f in pending if f.done()]
            for f in finished:
                f.result()  # raises the task's error
                pending.remove(f)
            tick()
            if pending and not finished:
                time.sleep(POLL_S)
    except BaseException:
        cancel(pending)
        raise
    return [f.result() for f in futures]
