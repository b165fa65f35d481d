"""One interface for running an experiment's independent folds (users, scenes, trials).

An experiment describes each fold as a picklable task and a module-level function; a
runner maps the function over the tasks and returns the results in task order. The local
runner uses worker processes on this machine (each limited to ``threads_per_worker``
PyTorch / BLAS threads, so that folds do not fight over cores); another engine (Ray, a
cluster queue) only has to offer the same ``map``.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Protocol, TypeVar

T = TypeVar("T")
R = TypeVar("R")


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


class LocalRunner:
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
        ctx = multiprocessing.get_context("spawn")
        results: list[Any] = [None] * n
        with ProcessPoolExecutor(
            max_workers=min(self.workers, n),
            mp_context=ctx,
            initializer=limit_threads,
            initargs=(self.threads_per_worker,),
        ) as pool:
            futures = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
            from concurrent.futures import as_completed

            done = 0
            for f in as_completed(futures):
                results[futures[f]] = f.result()
                done += 1
                if progress is not None:
                    progress(done, n)
        return results
