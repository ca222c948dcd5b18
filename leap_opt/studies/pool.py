"""Where the work of a sweep, a co-design or a comparison runs: worker processes on this
machine, or a Dask cluster.

Both run a list of tasks (each a picklable call) and hand back the results as they finish.
What they guarantee:

* **Ctrl-C stops at once.** Workers ignore SIGINT (the terminal sends it to the whole process
  group): only the parent decides, so an interrupt is never recorded as a solver failure in
  the middle of a point. On ``KeyboardInterrupt`` the parent terminates its workers (or cancels
  the cluster's tasks), ignores any further Ctrl-C while it does, and raises :class:`Interrupted`
  (exit status 130) for the caller to say what was kept.
* **No orphans.** A worker dies with its parent, however the parent dies (``kill -9``
  included): on Linux the kernel sends it SIGTERM when the parent exits
  (``PR_SET_PDEATHSIG``), and everywhere a watchdog thread exits the worker within a second of
  finding itself re-parented.
* **One thread per worker for linear algebra.** Each worker is one of the machine's cores:
  OpenBLAS's own threads, spinning beside them, only slowed them down.

:func:`executor` picks the local pool or, with a scheduler address (or ``local`` for a
``LocalCluster`` of this machine's cores), Dask's distributed scheduler; ``dask[distributed]``
is an optional dependency (``pip install leap-opt[dask]``).
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from ..errors import InputError, Interrupted, first_interrupt_only

#: How long a study waits for a first worker to join a Dask scheduler, in seconds.
WORKER_WAIT_S = 30.0
#: How to get Dask, for messages.
DASK_INSTALL = "pip install 'leap-opt[dask]' (or: pip install 'dask[distributed]')"


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def require_dask() -> None:
    """``InputError`` (``--scheduler``, saying how to install it) where Dask's distributed
    scheduler cannot be imported."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise InputError("--scheduler", "", f"needs Dask's distributed scheduler: "
                         f"{DASK_INSTALL}") from None


def _die_with_parent(parent: int) -> None:
    """Make this worker exit when ``parent`` does (see the module docstring)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before this could be set up
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="leap-opt-parent-watch", daemon=True).start()


def _single_threaded_blas() -> None:
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(1)


def worker_start(parent: int) -> None:
    """What every worker process does first (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(parent)
    _single_threaded_blas()


def _leap_opt_version() -> str:
    from .. import __version__
    return __version__


def dask_setup(worker: Any) -> None:
    """What a worker of the ``LocalCluster`` started for a run does first (Dask calls it, the
    module being the workers' ``preload``): ignore SIGINT, as the local pool's workers do."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _call(task: tuple[int, Callable[..., Any], tuple[Any, ...]]) -> tuple[int, Any]:
    index, fn, args = task
    return index, fn(*args)


class LocalPool:
    """``workers`` processes of this machine, forked where the platform can (the built
    integrators and imported modules come along), else spawned."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
        self._pool = context.Pool(workers, initializer=worker_start, initargs=(os.getpid(),))

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]
            ) -> Iterator[tuple[int, Any]]:
        """``(index, fn(*tasks[index]))`` for every task, in the order they finish."""
        calls = [(i, fn, args) for i, args in enumerate(tasks)]
        yield from self._pool.imap_unordered(_call, calls)

    def close(self) -> None:
        """Wait for the workers to finish and end them."""
        self._pool.close()
        self._pool.join()

    def stop(self) -> None:
        """End the workers now, work in progress abandoned."""
        self._pool.terminate()
        self._pool.join()


class DaskPool:
    """The tasks on a Dask distributed scheduler: one at ``address``, or, for ``local``, a
    ``LocalCluster`` of this machine's cores (one single-threaded worker process each, started
    for the run). A worker that dies takes its tasks with it: the scheduler runs them again
    elsewhere."""

    def __init__(self, address: str) -> None:
        require_dask()
        from distributed import Client, LocalCluster
        self.address = address
        self._cluster = None
        self._local_pids: list[int] = []
        if address == "local":
            self._cluster = LocalCluster(n_workers=default_workers(), threads_per_worker=1,
                                         processes=True, dashboard_address=":0",
                                         silence_logs=logging.ERROR, preload=[__name__])
            self._client = Client(self._cluster)
            self._local_pids = list(self._client.run(os.getpid).values())
        else:
            try:
                self._client = Client(address, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError("--scheduler", "", f"cannot reach the Dask scheduler at "
                                 f"{address}: {exc}") from None
            self._check_workers()
        self.workers = len(self._client.scheduler_info().get("workers", {})) or 1
        self._futures: list[Any] = []

    def _check_workers(self) -> None:
        """``InputError`` unless a worker joins within :data:`WORKER_WAIT_S` and every
        worker runs this version of leap-opt (the tasks are this package's functions)."""
        try:
            self._client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            self.close()
            raise InputError("--scheduler", "", f"no worker joined the Dask scheduler at "
                             f"{self.address} within {WORKER_WAIT_S:g} s") from None
        try:
            found = self._client.run(_leap_opt_version)
        except Exception as exc:  # a worker could not even load this package's function
            found = {"a worker": f"none ({type(exc).__name__}: {exc})"}
        mine = _leap_opt_version()
        other = {worker: v for worker, v in found.items() if v != mine}
        if other:
            self.close()
            worker, theirs = next(iter(other.items()))
            raise InputError("--scheduler", "", f"{worker} of the Dask cluster at "
                             f"{self.address} has leap-opt {theirs}, this is {mine}: install "
                             f"the same version on every worker")

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]
            ) -> Iterator[tuple[int, Any]]:
        """``(index, fn(*tasks[index]))`` for every task, in the order they finish."""
        from distributed import as_completed
        self._futures = [self._client.submit(_call, (i, fn, args), pure=False)
                         for i, args in enumerate(tasks)]
        # on this client's event loop: by default as_completed tracks the futures on the
        # loop of the process's default client, which need not be this one (a user's own
        # client, a test's); a future's state then belongs to two loops, and result() of
        # one lost with a killed worker can raise "bound to a different event loop"
        for future in as_completed(self._futures, loop=self._client.loop):
            yield future.result()

    def close(self) -> None:
        """Disconnect (and end the local cluster if this run started it)."""
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    def stop(self) -> None:
        """Cancel what is not done, end the workers of a cluster this run started at once
        (asked to close, one busy in a long call takes seconds; told first that they go for
        good, their nannies start no others), then :meth:`close`."""
        if self._futures:
            self._client.cancel(self._futures)
        quiet = logging.getLogger("distributed")
        level = quiet.level
        if self._cluster is not None:
            # its scheduler, in this process, would log the connections the kills break
            quiet.setLevel(logging.CRITICAL)
            for nanny in self._cluster.workers.values():
                nanny.close_gracefully()
        for pid in self._local_pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            self.close()
        finally:
            quiet.setLevel(level)


def executor(workers: int, scheduler: str | None = None) -> LocalPool | DaskPool:
    """The local pool of ``workers`` processes, or Dask's scheduler at ``scheduler``."""
    return DaskPool(scheduler) if scheduler else LocalPool(workers)


def run_tasks(fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]], *, workers: int = 1,
              scheduler: str | None = None,
              on_result: Callable[[int, Any], None] | None = None,
              on_start: Callable[[int], None] | None = None) -> list[Any]:
    """``[fn(*task) for task in tasks]`` on a pool (in this process for one worker and no
    scheduler), with ``on_start(workers)`` called once the workers are there (a cluster's may
    differ from ``workers``) and ``on_result(index, result)`` as each task finishes.

    Raises
    ------
    Interrupted
        On Ctrl-C, once the workers are stopped (results delivered so far were handed to
        ``on_result``).
    """
    results: list[Any] = [None] * len(tasks)

    def deliver(index: int, value: Any) -> None:
        results[index] = value
        if on_result is not None:
            on_result(index, value)

    if scheduler is None and (workers == 1 or len(tasks) < 2):
        if on_start is not None:
            on_start(1)
        try:
            for i, args in enumerate(tasks):
                deliver(i, fn(*args))
        except KeyboardInterrupt:
            raise Interrupted("interrupted") from None
        return results
    pool: LocalPool | DaskPool | None = None
    with first_interrupt_only():  # a second Ctrl-C waits for the workers to stop
        try:
            pool = executor(workers, scheduler)  # (a local cluster takes seconds to start)
            if on_start is not None:
                on_start(pool.workers)
            for index, value in pool.run(fn, tasks):
                deliver(index, value)
        except KeyboardInterrupt:
            if pool is not None:
                pool.stop()
            raise Interrupted("interrupted") from None
        except BaseException:
            if pool is not None:
                pool.stop()
            raise
    pool.close()
    return results


__all__ = ["DASK_INSTALL", "DaskPool", "Interrupted", "LocalPool", "default_workers",
           "executor", "require_dask", "run_tasks", "worker_start"]
