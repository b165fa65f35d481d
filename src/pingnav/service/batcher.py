"""Work of concurrent sessions served together: their PING decisions (as the engine
batches walkers) and their database commits.

A :class:`Gatherer` takes jobs from the event loop; jobs that arrive within ``window_s``
of the first, or while the previous gathering is being served, are served together in
one worker thread, so that the event loop keeps serving the sockets meanwhile.

:class:`Batcher`: sessions hand it a :mod:`pingnav.planning.batch` computation (a
generator that yields model requests and returns its answer); a gathering is stepped in
lockstep, round after round, every pending request handed to
:func:`pingnav.planning.batch.execute` at once (compatible requests in one model call).
A computation may come with a deadline: once it has passed, the computation is told to
answer at once (:class:`~pingnav.planning.batch.DeadlineExceeded`; a PING decision then
falls back on NavCog's choice), so that an answer is late by at most one round.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Generator
from typing import Any, Generic, TypeVar

from pingnav.planning.batch import DeadlineExceeded, execute

J = TypeVar("J")


class Gatherer(Generic[J]):
    """Jobs submitted from the event loop, served together by ``serve`` (in a worker
    thread): ``serve(jobs)`` returns ``(True, value)`` or ``(False, exception)`` per job;
    an exception it raises fails every job of the gathering."""

    def __init__(
        self, serve: Callable[[list[J]], list[tuple[bool, Any]]], window_s: float = 0.0
    ) -> None:
        self.serve = serve
        self.window_s = window_s
        self._jobs: list[tuple[J, asyncio.Future[Any]]] = []
        self._wake = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self.rounds = 0
        """Gatherings served so far."""
        self.largest = 0
        """Most jobs served in one gathering."""
        self.served = 0
        """Jobs served so far."""

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass

    async def submit(self, job: J) -> Any:
        """The value of ``job``, served with the jobs of other sessions."""
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._jobs.append((job, fut))
        self._wake.set()
        return await fut

    async def _run(self) -> None:
        while True:
            await self._wake.wait()
            if self.window_s > 0:
                await asyncio.sleep(self.window_s)
            jobs, self._jobs = self._jobs, []
            self._wake.clear()
            if not jobs:
                continue
            self.rounds += 1
            self.largest = max(self.largest, len(jobs))
            self.served += len(jobs)
            try:
                results = await asyncio.to_thread(self.serve, [j for j, _ in jobs])
            except Exception as e:  # every job of the gathering hears of it
                results = [(False, e)] * len(jobs)
            for (_, fut), (ok, value) in zip(jobs, results, strict=True):
                if fut.done():
                    continue
                if ok:
                    fut.set_result(value)
                else:
                    fut.set_exception(value)


Job = tuple[Generator[Any, Any, Any], float | None]
"""A computation and its deadline (``time.perf_counter()`` seconds; None: none)."""


class Batcher(Gatherer[Job]):
    """Lockstep execution of the computations submitted from the event loop."""

    def __init__(self, window_s: float) -> None:
        super().__init__(self._serve, window_s)
        self.late = 0
        """Computations whose deadline passed before they were done (see
        :func:`serve_lockstep`)."""

    async def run(self, gen: Generator[Any, Any, Any], deadline: float | None = None) -> Any:
        """The value of ``gen``, computed with the other sessions' computations; past
        ``deadline`` it is told to answer at once."""
        return await self.submit((gen, deadline))

    def _serve(self, jobs: list[Job]) -> list[tuple[bool, Any]]:
        out, late = serve_lockstep(jobs)
        self.late += late
        return out


def serve_lockstep(jobs: list[Job]) -> tuple[list[tuple[bool, Any]], int]:
    """Run every computation of ``jobs`` to its end, their requests served together
    round by round. A computation still making requests when its deadline has passed
    gets :class:`~pingnav.planning.batch.DeadlineExceeded` thrown in instead of its next
    answer (it answers with what it can give at once). Returns ``(True, value)`` or
    ``(False, exception)`` per computation, and how many were told so."""
    gens = [g for g, _ in jobs]
    deadlines = [math.inf if d is None else d for _, d in jobs]
    out: list[tuple[bool, Any]] = [(False, None)] * len(gens)
    pending: dict[int, Any] = {}
    late: set[int] = set()
    for k, g in enumerate(gens):
        _advance(k, g, None, "first", pending, out)
    while pending:
        now = time.perf_counter()
        for k in [k for k in pending if now >= deadlines[k]]:
            late.add(k)
            _advance(k, gens[k], None, "late", pending, out)
        if not pending:
            break
        keys = list(pending)
        try:
            answers = execute([pending[k] for k in keys])
        except Exception as e:  # a bad request fails its round's computations only
            for k in keys:
                out[k] = (False, e)
                del pending[k]
            break
        for k, answer in zip(keys, answers, strict=True):
            _advance(k, gens[k], answer, "send", pending, out)
    return out, len(late)


def _advance(
    k: int,
    gen: Generator[Any, Any, Any],
    answer: Any,
    how: str,
    pending: dict[int, Any],
    out: list[tuple[bool, Any]],
) -> None:
    try:
        if how == "first":
            pending[k] = next(gen)
        elif how == "late":
            pending[k] = gen.throw(DeadlineExceeded())
        else:
            pending[k] = gen.send(answer)
    except StopIteration as stop:
        pending.pop(k, None)
        out[k] = (True, stop.value)
    except Exception as e:
        pending.pop(k, None)
        out[k] = (False, e)
