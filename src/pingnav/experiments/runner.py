"""One interface for running an experiment's independent folds (users, scenes, trials).

An experiment describes each fold as a picklable task and a module-level function; a
runner maps the function over the tasks and returns the results in task order. Two
engines offer the same ``map``:

- :class:`LocalRunner`: worker processes on this machine, each limited to
  ``threads_per_worker`` PyTorch / BLAS threads so that folds do not fight over cores;
- :class:`RayRunner`: Ray tasks, on a local Ray instance or a cluster, one CPU and as
  many threads per task; a task whose worker process dies runs again (Ray's
  ``max_retries``).

Tasks seed themselves, so both give the same results for the same tasks. Workers of
both ignore SIGINT: Ctrl-C reaches the parent, which stops the workers and exits with
its one ``interrupted`` line. :func:`make_runner` builds either one from the CLI's
``--runner`` / ``--ray-address``; runners are context managers (the Ray runner shuts
down the Ray instance it started).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from types import TracebackType
from typing import Any, Protocol, TypeVar

from pingnav.errors import PingnavError

T = TypeVar("T")
R = TypeVar("R")

RUNNERS = ("local", "ray")


class RunnerError(PingnavError):
    """A runner cannot start or run as asked (Ray absent, a cluster out of reach)."""


class FoldRunner(Protocol):
    """Anything that maps a function over fold tasks, results in task order."""

    def map(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        *,
        progress: Callable[[int, int], None] | None = None,
    ) -> list[R]: ...


def limit_threads(n: int) -> None:
    """Limit this process to ``n`` PyTorch and BLAS threads."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)
    import torch

    torch.set_num_threads(n)


def worker_setup(threads: int) -> None:
    """What every worker process does first: leave Ctrl-C to the parent (which stops the
    workers itself) and limit its threads."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread of this process: nothing to ignore here
        pass
    limit_threads(threads)


class _Closing:
    """Context-manager support: ``with make_runner(...) as runner:`` closes it."""

    def close(self) -> None:
        """Release what the runner holds (nothing, unless said otherwise)."""

    def __enter__(self) -> Any:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class LocalRunner(_Closing):
    """Folds in ``workers`` processes (``workers=1``: in this process, in order)."""

    def __init__(self, workers: int = 1, threads_per_worker: int = 1) -> None:
        if workers < 1 or threads_per_worker < 1:
            raise ValueError("workers and threads_per_worker must be at least 1")
        self.workers = workers
        self.threads_per_worker = threads_per_worker

    def map(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        *,
        progress: Callable[[int, int], None] | None = None,
    ) -> list[R]:
        n = len(tasks)
        if self.workers == 1 or n <= 1:
            out: list[R] = []
            for i, t in enumerate(tasks):
                out.append(fn(t))
                if progress is not None:
                    progress(i + 1, n)
            return out
        results: list[Any] = [None] * n
        pool = ProcessPoolExecutor(
            max_workers=min(self.workers, n),
            mp_context=multiprocessing.get_context("spawn"),
            initializer=worker_setup,
            initargs=(self.threads_per_worker,),
        )
        try:
            futures = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
            pending = set(futures)
            finished = 0
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:  # progress once per fold, even when several end together
                    results[futures[f]] = f.result()
                    finished += 1
                    if progress is not None:
                        progress(finished, n)
        except BaseException:
            # an error or Ctrl-C: the remaining results are lost anyway, so do not wait
            # for folds that may run for minutes (the workers ignore SIGINT)
            _stop_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return results


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    # the executor offers no public way to end running calls (3.14 adds
    # terminate_workers()); its worker processes are in ``_processes``, which
    # shutdown() forgets, so take them first
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()


def _ray_call(fn: Callable[[Any], Any], task: Any, threads: int) -> Any:
    """The body of every Ray task: set the worker up, then run the fold."""
    worker_setup(threads)
    return fn(task)


class RayRunner(_Closing):
    """Folds as Ray tasks: on a new local Ray instance (``address=None``, ``num_cpus``
    CPUs, default this machine's) or on the cluster at ``address`` (``auto``: the one
    this machine belongs to, ``ray://host:port``: through Ray Client). If Ray is already
    initialized in this process, that instance is used and left running.

    Each task takes ``threads_per_worker`` CPUs and runs on as many threads; a task whose
    worker dies runs again, up to ``max_retries`` times. Raises :class:`RunnerError`
    when Ray is absent or cannot start or connect.
    """

    def __init__(
        self,
        address: str | None = None,
        *,
        threads_per_worker: int = 1,
        num_cpus: int | None = None,
        max_retries: int = 3,
    ) -> None:
        if threads_per_worker < 1 or max_retries < 0:
            raise ValueError("threads_per_worker must be at least 1 and max_retries >= 0")
        try:
            import ray
        except ImportError as e:
            raise RunnerError(f"ray is not installed ({e})", item="--runner ray") from None
        self.threads_per_worker = threads_per_worker
        self.max_retries = max_retries
        self._owns = False
        if not ray.is_initialized():
            # never phone home from a library run; the user can still turn it on
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            what = "start a local Ray instance" if address is None else f"join Ray at {address}"
            kw: dict[str, Any] = {}
            if address is None:
                kw["num_cpus"] = num_cpus or len(os.sched_getaffinity(0))
            try:
                ray.init(
                    address="local" if address is None else address,
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level=logging.ERROR,
                    **kw,
                )
            except Exception as e:  # Ray raises ConnectionError, RuntimeError, ValueError
                first = (str(e).strip().splitlines() or [type(e).__name__])[0]
                item = "--ray-address" if address is not None else "--runner ray"
                raise RunnerError(f"cannot {what}: {first}", item=item) from None
            self._owns = True
        self._remote = ray.remote(_ray_call).options(
            num_cpus=threads_per_worker, max_retries=max_retries
        )

    def map(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        *,
        progress: Callable[[int, int], None] | None = None,
    ) -> list[R]:
        import ray

        n = len(tasks)
        refs = [self._remote.remote(fn, t, self.threads_per_worker) for t in tasks]
        index = {r: i for i, r in enumerate(refs)}
        results: list[Any] = [None] * n
        pending = list(refs)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for r in ready:
                    try:
                        results[index[r]] = ray.get(r)
                    except ray.exceptions.RayTaskError as e:
                        # the fold's own exception, as the local runner raises it
                        cause = getattr(e, "cause", None)
                        if isinstance(cause, Exception):
                            raise cause from e
                        raise
                if progress is not None:
                    progress(n - len(pending), n)
        except BaseException:
            for r in pending:
                ray.cancel(r, force=True)
            raise
        return results

    def close(self) -> None:
        """Shut down the Ray instance this runner started (not one it joined)."""
        if self._owns:
            import ray

            ray.shutdown()
            self._owns = False


def make_runner(kind: str, *, workers: int, address: str | None = None) -> LocalRunner | RayRunner:
    """The runner of ``--runner kind`` (``local``: ``workers`` processes; ``ray``: Ray at
    ``address``, see :class:`RayRunner`)."""
    if kind == "local":
        if address is not None:
            raise RunnerError("needs --runner ray", item="--ray-address")
        if workers < 1:
            raise RunnerError("must be at least 1", item="--workers")
        return LocalRunner(workers)
    if kind == "ray":
        return RayRunner(address)
    raise RunnerError(f"unknown runner {kind!r}; known: {', '.join(RUNNERS)}", item="--runner")
