"""The guidance service's settings."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from pingnav.errors import PingnavError


class ServiceError(PingnavError):
    """The guidance service cannot do what was asked (a bad setting, a bad request)."""


@dataclass(frozen=True)
class ServiceConfig:
    """How the guidance service runs."""

    db_url: str = ""
    """SQLAlchemy URL of the state database; empty: a SQLite file ``pingnav.sqlite3`` in
    :func:`data_dir`."""
    maps: tuple[str, ...] = ()
    """Map files or folders (as ``pingnav route`` reads them) loaded at start, beside the
    embedded building."""
    experts: str = "quick"
    """Pretrained experts of the PING policy: ``quick`` (``pingnav demo --quick``'s),
    ``full`` (``pingnav demo``'s), trained once and cached (:mod:`pingnav.cache`); or
    ``none`` (NavCog's rules only)."""
    cohort_users: int = 0
    """Cohort users the experts learn from; 0: the choice of ``experts``."""
    expert_updates: int = 0
    """SGD updates of each expert; 0: the choice of ``experts``."""
    mpc_candidates: int = 0
    """Candidate sequences of PING's planner; 0: the choice of ``experts``."""
    dt_s: float = 0.1
    """The decision tick [s]: the policy is asked every tick, as in the engine."""
    estimate_period_s: float = 0.5
    """The app sends an estimate this often (2 Hz) [s]; one estimate is answered with the
    instructions of the ticks until the next one."""
    rate_per_s: float = 50.0
    """Messages a session may send per second, sustained (token bucket; announced in the
    stream's hello frame, so that a client replaying faster than real time can pace
    itself)."""
    rate_burst: int = 100
    """Messages a session may send at once before the rate limit applies."""
    max_frame_bytes: int = 8192
    """Larger frames are refused with an error frame."""
    warm_up: bool = True
    """At start-up, before ``/v1/health`` answers, guide one simulated PING walk past its
    first model update and planned decisions (:meth:`pingnav.service.app.Service.warm_up`),
    so that no session pays the process's first-use costs (about 3 s); False: start
    without it, and the first sessions pay them."""
    batch_window_ms: float = 2.0
    """PING decisions arriving within this long are served together [ms]."""
    decision_budget_ms: float = 100.0
    """A PING decision not done this long after its estimate arrived is NavCog's choice
    of the moment instead (the planner is told to answer at once: a fallback, counted in
    ``/v1/health``), so that an instruction is never late because the service is busy
    [ms]; 0: no budget (a decision takes what it takes)."""
    await_updates: bool = False
    """A PING session's decision after a model update fell due waits for the update (its
    decisions are then those of an agent that updates at once, as in the simulations);
    False: the update trains a twin of the model beside the decisions, which use the
    model as it was until the update is done (a second or so), so that no answer waits
    for a training."""
    log_every: int = 1
    """A session's log (its estimates with what the policy said, the app's events: what a
    resume after a crash replays) is committed every this many records, before the answer
    is sent; instructions and model updates are always committed at once. 1: a resume is
    exact; more: fewer commits, and a crash may lose up to that many estimates from the
    policy's view of the walk."""

    def __post_init__(self) -> None:
        if self.experts not in ("quick", "full", "none"):
            raise ServiceError(f"experts must be quick, full or none, not {self.experts!r}")
        if self.log_every < 1:
            raise ServiceError(f"log_every must be at least 1, not {self.log_every}")
        if not (math.isfinite(self.decision_budget_ms) and self.decision_budget_ms >= 0):
            raise ServiceError(
                f"decision_budget_ms must be finite and >= 0, not {self.decision_budget_ms}"
            )
        if self.dt_s <= 0 or self.estimate_period_s < self.dt_s:
            raise ServiceError("dt_s must be positive and at most estimate_period_s")


def data_dir() -> Path:
    """Where the service keeps its database: ``$PINGNAV_DATA``, else the platform's user
    data folder (``platformdirs``)."""
    env = os.environ.get("PINGNAV_DATA")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_data_dir("pingnav", appauthor=False))


def default_db_url() -> str:
    """The SQLite file of :func:`data_dir` (the folder is made)."""
    d = data_dir()
    d.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{d / 'pingnav.sqlite3'}"
