"""Many guided walks in lockstep, their planners deciding together.

:func:`run_lockstep` steps every walk one tick at a time until all have ended. A policy
that plans offers ``act_steps(obs)``: a generator that yields requests for its model
and returns its instructions (:class:`~pingnav.agent.PINGAgent` does). At every tick the
requests of all walks that decide are handed to ``execute`` together, round after round,
until every decision is made (:func:`pingnav.planning.batch.execute` serves compatible
requests in one call); policies without ``act_steps`` act as usual.

Each walk keeps its own walker, sensors, localizer, policy and random streams, so what a
walk does does not depend on the other walks in the batch: a batch of one is the walk run
alone, and walks whose policies do not plan are the same batched or not.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator, Sequence
from typing import Any

from pingnav.engine.walk import GuidedWalk, WalkLog
from pingnav.mdp.actions import Instruction

Executor = Callable[[list[Any]], list[Any]]
"""Requests of many walks -> their results, in order."""

__all__ = ["Executor", "run_lockstep"]


def run_lockstep(
    walks: Sequence[GuidedWalk],
    execute: Executor | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    timer: dict[str, float] | None = None,
    max_ticks: int | None = None,
) -> list[WalkLog]:
    """Walk every walk of ``walks`` to its end in lockstep (see the module docstring);
    without ``execute`` every policy acts on its own. ``progress(ended, total)`` is called
    whenever walks have ended; ``timer`` (when given) accumulates the seconds spent in
    the policies (``policy_s``, of which ``planning_s`` on ticks where some asked for
    their model, ``planning_cpu_s`` its process CPU time), the walks (``walk_s``) and
    counts the model-asking decisions (``decisions``) and serving rounds (``rounds``);
    ``max_ticks`` stops after that many ticks. Returns the logs, in order."""
    active = list(range(len(walks)))
    n = len(walks)
    tm = timer if timer is not None else {}
    for key in ("policy_s", "planning_s", "planning_cpu_s", "walk_s", "decisions", "rounds"):
        tm.setdefault(key, 0.0)
    ticks = 0
    while active and (max_ticks is None or ticks < max_ticks):
        ticks += 1
        t0, c0 = time.perf_counter(), time.process_time()
        still: list[int] = []
        said: dict[int, list[Instruction]] = {}
        pending: dict[int, tuple[Generator[Any, Any, list[Instruction]], Any]] = {}
        for k in active:
            walk = walks[k]
            obs = walk.begin()
            if obs is None:
                continue
            still.append(k)
            policy = walk.policy
            assert policy is not None, "walks in lockstep need their policies"
            steps: Any = getattr(policy, "act_steps", None)
            if steps is None or execute is None:
                said[k] = policy.act(obs)
                continue
            gen = steps(obs)
            try:
                pending[k] = (gen, next(gen))
            except StopIteration as stop:
                said[k] = stop.value
        planned = bool(pending)
        tm["decisions"] += len(pending)
        while pending:
            tm["rounds"] += 1
            assert execute is not None
            keys = list(pending)
            answers = execute([pending[k][1] for k in keys])
            for k, answer in zip(keys, answers, strict=True):
                gen = pending[k][0]
                try:
                    pending[k] = (gen, gen.send(answer))
                except StopIteration as stop:
                    said[k] = stop.value
                    del pending[k]
        t1 = time.perf_counter()
        tm["policy_s"] += t1 - t0
        if planned:
            tm["planning_s"] += t1 - t0
            tm["planning_cpu_s"] += time.process_time() - c0
        for k in still:
            walks[k].advance(said[k])
        tm["walk_s"] += time.perf_counter() - t1
        if progress is not None and len(still) < len(active):
            progress(n - len(still), n)
        active = still
    return [w.log() for w in walks]
