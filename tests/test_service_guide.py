"""The service's guide in-process (no server): a session resumed from its log goes on as
if it had never stopped, and a re-sent estimate gets the same answer; the batcher tells a
computation past its deadline to answer at once."""

from __future__ import annotations

import json
import time
from collections.abc import Generator
from typing import Any

import numpy as np

from pingnav.planning.batch import DeadlineExceeded, FeaturesRequest, drive
from pingnav.planning.navcog import NavCogPolicy
from pingnav.service.batcher import serve_lockstep
from pingnav.service.client import ReplayWalk
from pingnav.service.guide import Guide, event_record
from pingnav.service.protocol import Estimate


def _guide(rw: ReplayWalk) -> Guide:
    w = rw.walk
    return Guide(w.plan, w.route, NavCogPolicy(), dt_s=0.1, estimate_period_s=0.5)


def _estimate(rw: ReplayWalk) -> Estimate:
    m = rw.estimate()
    return Estimate(m["t_s"], m["x"], m["y"], m["floor"], m["heading_rad"], m["speaking"])


def _walk_to(rw: ReplayWalk, g: Guide, t_s: float, log: list[dict[str, Any]]) -> None:
    while rw.walk.t_s < t_s and not rw.finished:
        frame = drive(g.steps(_estimate(rw)))
        log.append(json.loads(json.dumps(g.record)))  # as the database keeps it
        rw.apply(frame)


def test_a_resumed_navcog_session_goes_on_as_if_it_never_stopped() -> None:
    rw = ReplayWalk("route1", 5, "navcog")
    live = _guide(rw)
    log: list[dict[str, Any]] = []
    _walk_to(rw, live, 40.0, log)
    # the app pauses and resumes (events are in the log too)
    for ev in ("paused", "resumed"):
        live.event(ev, rw.walk.t_s)
        log.append(event_record(ev, rw.walk.t_s))
    _walk_to(rw, live, 60.0, log)
    assert live.given, "the walk so far had instructions"

    resumed = _guide(rw)
    resumed.replay(log)
    assert resumed.given == live.given
    assert resumed.next_tick == live.next_tick and resumed.n_estimates == live.n_estimates
    assert resumed.speech.ends_s == live.speech.ends_s
    assert resumed.policy.tracker.s_m == live.policy.tracker.s_m

    fresh = _guide(rw)  # what a resume was before: the policy started over
    fresh.replay(log[-1:])
    differs = False
    while not rw.finished:
        est = _estimate(rw)
        a = drive(live.steps(est))
        b = drive(resumed.steps(est))
        assert b == a  # same instructions at the same ticks, same arrival time
        differs |= drive(fresh.steps(est))["instructions"] != a["instructions"]
        rw.apply(a)
    assert rw.walk.arrived
    assert differs, "a policy started over would have guided differently"


def test_an_estimate_sent_again_gets_the_same_answer() -> None:
    rw = ReplayWalk("route1", 5, "navcog")
    g = _guide(rw)
    log: list[dict[str, Any]] = []
    _walk_to(rw, g, 10.0, log)
    while True:  # the next estimate answered with an instruction
        est = _estimate(rw)
        assert g.repeat_of(est) is None  # a new estimate is not a repeat
        frame = drive(g.steps(est))
        log.append(json.loads(json.dumps(g.record)))
        if frame["instructions"]:
            break
        rw.apply(frame)
    again = g.repeat_of(est)
    assert again is not None and again["repeated"]
    assert again["instructions"] == frame["instructions"] and again["seq"] == frame["seq"]
    # also after a resume from the log (the answer was committed, then the server died)
    resumed = _guide(rw)
    resumed.replay(log)
    again = resumed.repeat_of(est)
    assert again is not None and again["instructions"] == frame["instructions"]


def _features(x: Any, y: Any, heading_rad: Any, floor: Any) -> Any:
    time.sleep(0.01)  # a round takes at least 10 ms
    return np.zeros((len(x), 2))


def _computation(rounds: int, seen: list[str]) -> Generator[Any, Any, str]:
    """A batchable computation of ``rounds`` requests that answers "late" when told to."""
    one = np.zeros(1)
    try:
        for _ in range(rounds):
            yield FeaturesRequest(_features, one, one, one, one.astype(int))
    except DeadlineExceeded:
        seen.append("told")
        return "late"
    return "done"


def test_a_computation_past_its_deadline_is_told_to_answer_and_the_others_go_on() -> None:
    seen: list[str] = []
    now = time.perf_counter()
    jobs = [
        (_computation(3, seen), None),  # no deadline
        (_computation(50, seen), now + 0.05),  # 50 rounds of 10 ms: past it after ~5
        (_computation(4, seen), now + 60.0),  # done long before its deadline
        (_computation(50, seen), now - 1.0),  # already late: told before its first answer
    ]
    out, late = serve_lockstep(jobs)
    assert out == [(True, "done"), (True, "late"), (True, "done"), (True, "late")]
    assert late == 2 and seen == ["told", "told"]
    assert time.perf_counter() - now < 0.05 + 0.5  # late by about one round, not 45 rounds
