"""Work of concurrent sessions served together: their PING decisions (as the engine
batches walkers) and their database commits.

A :class:`Gatherer` takes jobs from the event loop; jobs that arrive within ``window_s``
of the first, or while the previous gathering is being served, are served together in
one worker thread, so that the event loop keeps serving the sockets meanwhile.

:class:`Batcher`: sessions hand it a :mod:`pingnav.planning.batch` computation (a
generator that yields model requests and returns its answer); a gathering is stepped in
lockstep, round after round, every pending request handed to
:func:`pingnav.planning.batch.execute` at once (compatible requests in one model call).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Generator
from typing import Any, Generic, TypeVar

from pingnav.planning.batch import execute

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


class Batcher(Gatherer[Generator[Any, Any, Any]]):
    """Lockstep execution of the computations submitted from the event loop."""

    def __init__(self, window_s: float) -> None:
        super().__init__(serve_lockstep, window_s)


def serve_lockstep(gens: list[Generator[Any, Any, Any]]) -> list[tuple[bool, Any]]:
    """Run every computation of ``gens`` to its end, their requests served together
    round by round. Returns ``(True, value)`` or ``(False, exception)`` per computation."""
    out: list[tuple[bool, Any]] = [(False, None)] * len(gens)
    pending: dict[int, Any] = {}
    for k, g in enumerate(gens):
        _advance(k, g, None, True, pending, out)
    while pending:
        keys = list(pending)
        try:
            answers = execute([pending[k] for k in keys])
        except Exception as e:  # a bad request fails its round's computations only
            for k in keys:
                out[k] = (False, e)
                del pending[k]
            break
        for k, answer in zip(keys, answers, strict=True):
            _advance(k, gens[k], answer, False, pending, out)
    return out


def _advance(
    k: int,
    gen: Generator[Any, Any, Any],
    answer: Any,
    first: bool,
    pending: dict[int, Any],
    out: list[tuple[bool, Any]],
) -> None:
    try:
        pending[k] = next(gen) if first else gen.send(answer)
    except StopIteration as stop:
        pending.pop(k, None)
        out[k] = (True, stop.value)
    except Exception as e:
        pending.pop(k, None)
        out[k] = (False, e)
