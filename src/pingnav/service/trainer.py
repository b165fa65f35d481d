"""The sessions' model updates, trained in a process of their own.

A PING model update (:meth:`~pingnav.personalization.base.Scheme.update`: SGD over the
experts' combiner and the new-user model) is many small PyTorch calls, most of its time
spent in Python, holding the interpreter lock. Trained in a thread of the service, the
updates of sessions that fall due together slow every other session's decisions (their
batch waits for the lock); trained here, in one worker process at a lower CPU priority
(``nice``), they do not.

The frozen experts every session's scheme shares are sent to the worker once, when it
starts; a job carries only what an update changes (the scheme with its experts replaced
by references, :func:`dumps_sharing`) and the batch, and comes back the same way, its
experts the service's own again (so that the sessions' decisions are still batched
together: :func:`pingnav.planning.batch.prepare` groups them by their experts).
"""

from __future__ import annotations

import io
import multiprocessing
import os
import pickle
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

_SHARED: list[object] = []
"""The worker's copies of the shared objects (set by :func:`_start`)."""


class _Pickler(pickle.Pickler):
    def __init__(self, file: io.BytesIO, ids: dict[int, int]) -> None:
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self._ids = ids

    def persistent_id(self, obj: Any) -> int | None:
        return self._ids.get(id(obj))


class _Unpickler(pickle.Unpickler):
    def __init__(self, file: io.BytesIO, shared: Sequence[object]) -> None:
        super().__init__(file)
        self._shared = shared

    def persistent_load(self, pid: Any) -> object:
        return self._shared[int(pid)]


def dumps_sharing(obj: Any, shared: Sequence[object]) -> bytes:
    """``obj`` pickled with every object of ``shared`` in it replaced by its index."""
    buf = io.BytesIO()
    _Pickler(buf, {id(o): i for i, o in enumerate(shared)}).dump(obj)
    return buf.getvalue()


def loads_sharing(data: bytes, shared: Sequence[object]) -> Any:
    """The object of :func:`dumps_sharing`, its references resolved into ``shared``."""
    return _Unpickler(io.BytesIO(data), shared).load()


def _start(shared: bytes, nice: int) -> None:
    import torch

    torch.set_num_threads(1)  # the service's decisions keep the other cores
    if nice:
        os.nice(nice)
    _SHARED[:] = pickle.loads(shared)
    parent = os.getppid()
    threading.Thread(target=_watch, args=(parent,), daemon=True).start()


def _watch(parent: int) -> None:
    """End the worker when the service is gone (killed with SIGKILL, it cannot say so)."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(0)


def _update(job: bytes) -> bytes:
    model, batch = loads_sharing(job, _SHARED)
    report = model.update(batch)
    return dumps_sharing((model, report), _SHARED)


class Trainer:
    """One worker process that trains model updates (see the module docstring), started
    (and its experts loaded) before this returns; it ends by itself when the service's
    process is gone.

    ``shared``: the objects the models share and no update changes (the experts).
    ``nice``: how much lower the worker's CPU priority is than the service's."""

    def __init__(self, shared: Sequence[object], *, nice: int = 10) -> None:
        self.shared = list(shared)
        ctx = multiprocessing.get_context("spawn")  # no fork of a threaded server
        self.pool = ProcessPoolExecutor(
            max_workers=1,
            mp_context=ctx,
            initializer=_start,
            initargs=(pickle.dumps(self.shared, protocol=pickle.HIGHEST_PROTOCOL), nice),
        )
        self.pool.submit(os.getpid).result()  # started now, not at the first update

    def train(self, model: Any, batch: Any) -> tuple[Any, Any]:
        """``model`` updated on ``batch`` in the worker: the updated model (a new object,
        sharing :attr:`shared`) and its update report. Blocks until done (call it from a
        thread)."""
        out = self.pool.submit(_update, dumps_sharing((model, batch), self.shared)).result()
        trained, report = loads_sharing(out, self.shared)
        return trained, report

    def close(self) -> None:
        """Stop the worker (a job in progress is finished first)."""
        self.pool.shutdown(wait=True, cancel_futures=True)
