"""The navigation evaluation (paper Sec. 5.3): NavCog's rules against MPC and PING.

``trials`` walkers are drawn from the wide population (reaction time, turn slow-down,
veering and over-rotation spread twice as wide as the study's), each on one of the
embedded building's routes (in turn), and guided by every policy with the same walker,
sensor and localizer seeds:

- ``navcog``: NavCog3's rules;
- ``mpc_agnostic``: the PING agent's MPC over a person-agnostic LSTM on the reparameterized
  state (2 x 100), trained on the whole cohort, never updated;
- ``ping``: the PING agent with weighted experts (one person-specific expert per cohort
  user, clustered to ``max_experts``, and a person-agnostic member: by default
  ``mpc_agnostic``'s model, :attr:`NavigationConfig.ping_agnostic`), adapted online every
  30 s; by default a gate keeps all the weight on the person-agnostic member until
  another member has beaten its free runs at 0.99 confidence
  (:attr:`NavigationConfig.ping_gate`);

and, when asked for, the baselines and bounds of issue 14 (docs/planning.md):

- ``navcog_tuned``: NavCog's rules with one timing configuration for everyone
  (:data:`TUNED_NAVCOG`, chosen on validation walkers from
  :data:`pingnav.planning.oracle.TIMING_GRID`);
- ``oracle_timing``: per walker, the grid's configuration best on another noise replicate
  of the same walker (:func:`oracle_timing_config`; 8 extra walks per walker);
- ``mpc_oracle``: MPC over copies of the true walk (:mod:`pingnav.planning.oracle`).

The models learn from the cohort's *estimated* poses, which are what the app logs and what
the agent sees.

Per trial (on the true poses, every 0.5 s): ``reward`` (the paper's reward,
:mod:`pingnav.mdp.reward`, on the planned route), ``on_path_fraction`` (share of time
within 1.5 m of the planned route), ``large_deviations`` (runs of at least 1 s outside
the 1.5 m band), ``arrived``, ``arrival_time_s`` (when arrived), ``n_instructions``.

``metrics.json``: ``policies[name]`` with ``reward_mean``, ``on_path_fraction``,
``large_deviations_mean``, ``arrival_rate``, ``arrival_time_s_mean``,
``n_instructions_mean`` (means over trials; arrival time over arrived trials);
``comparisons[f"{a}_vs_{b}"][metric]`` = paired difference a - b: ``mean``, ``ci95``
(t interval), ``p`` (Wilcoxon signed-rank), ``n``; ``trials`` (per trial and policy);
``decision_ms`` (median MPC decision time per policy); ``deviations`` (every large
deviation of every trial: ``trial``, ``policy``, ``start_s``, ``duration_s``,
``max_distance_m``, ``x``, ``y``, ``floor``, ``localization_error_m``, ``context``;
:mod:`pingnav.experiments.attribution`) and ``by_context[policy][context]`` (their
counts); ``config``; ``seconds`` (wall
time in all), ``seconds_models`` (cohort and model training) and ``seconds_trials``.
Also ``report.md``, ``navigation.png`` (the paper's navigation-success figure: the
metrics per policy with 95% intervals) and ``example_trials.png`` (trajectories on the
floor plan with the instruction points).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.errors import PingnavError
from pingnav.experiments.runner import FoldRunner, LocalRunner
from pingnav.fsio import plain, write_json_atomic, write_text_atomic, write_with
from pingnav.planning.mpc import MPCConfig
from pingnav.planning.navcog import NavCogConfig
from pingnav.planning.oracle import OracleConfig, timing_configs
from pingnav.report.text import fmt, markdown_table

POLICIES = ("navcog", "mpc_agnostic", "ping")
"""The evaluation's policies by default."""
BOUND_POLICIES = ("navcog_tuned", "oracle_timing", "mpc_oracle")
"""Baselines and bounds of issue 14, run when asked for (``--policies``)."""
KNOWN_POLICIES = POLICIES + BOUND_POLICIES
PING_AGNOSTIC = ("member", "planner")
"""What :attr:`NavigationConfig.ping_agnostic` may be."""
MODEL_POLICIES = frozenset({"mpc_agnostic", "ping"})
"""The policies that need the learned models."""
ROUTE_NAMES = ("route1", "route2", "route3")


class NavigationError(PingnavError):
    """The navigation evaluation cannot run as asked."""


@dataclass(frozen=True)
class NavigationConfig:
    """Everything that decides the navigation evaluation's result."""

    trials: int = 100
    """Walkers (each guided by every policy)."""
    policies: tuple[str, ...] = POLICIES
    """Policies to compare."""
    wide: bool = True
    """Draw walkers from the wide population (else the study's)."""
    max_time_s: float = 600.0
    """A walk ends unarrived after this long [s]."""
    mpc: MPCConfig = field(default_factory=MPCConfig)
    """The planner of the MPC policies."""
    cohort_seed: int = 0
    """Seed of the cohort the models learn from."""
    cohort_users: int = 9
    """Users of that cohort (the study's 9; fewer for quick runs)."""
    cohort_explore: bool = False
    """Record that cohort under the exploring guide (NavCog's rules with words re-timed,
    dropped and added: :mod:`pingnav.planning.exploring`'s defaults), so that the models
    see what other instructions do; False: under NavCog's rules, as the paper's study."""
    cohort_corrections_per_min: float = 0.0
    """With ``cohort_explore``: heading corrections the exploring guide adds per minute
    (:attr:`pingnav.planning.exploring.ExploreConfig.correction_rate_per_min`; 0: none)."""
    model_updates: int = 1500
    """SGD updates of the person-agnostic model and of each expert."""
    instruction_memory: bool = False
    """Give the person-agnostic model (``mpc_agnostic``'s) the instruction memory: the
    last word heard and its age as inputs (:data:`pingnav.dynamics.lstm.MEMORY_SIZE`);
    False: the paper's inputs."""
    rollout_weight: float = 1.0
    """Weight of the free-run (multi-step) loss in the training of the person-agnostic
    model (``mpc_agnostic``'s; :attr:`pingnav.dynamics.lstm.LSTMConfig.rollout_weight`;
    0: the paper's one-step loss). 1 was chosen on validation seeds 1000 and 1001
    (docs/planning.md, "Training for planning")."""
    member_rollout_weight: float = 0.0
    """The same for PING's members (:attr:`pingnav.personalization.base.SchemeConfig.
    member_rollout_weight`); 0, since no weight was better on the validation seeds."""
    ping_agnostic: str = "planner"
    """PING's person-agnostic member: ``member`` (the experts' own, a 1 x 50 LSTM trained
    as they are) or ``planner`` (``mpc_agnostic``'s model, in the member's place; the
    experts still start from the 1 x 50 member). ``planner`` with :attr:`ping_gate`
    0.99 was chosen on validation seeds 1000 and 1001 (docs/planning.md, "A gate on the
    combiner")."""
    ping_gate: float = 0.99
    """The confidence at which a member of PING's experts (or its new-user model) must
    have beaten the person-agnostic member's free runs before it gets weight
    (:attr:`pingnav.personalization.base.SchemeConfig.rollout_gate`; 0: no gate)."""
    seed: int = 0
    """Root seed of the trials."""
    workers: int = 2
    """Trials run in parallel processes."""
    map: str | None = None
    """The building, as ``pingnav route`` reads maps (None: the embedded building); a map
    without beacons gets them by :func:`pingnav.building.default.corridor_beacons`."""
    routes: tuple[tuple[str, str], ...] = ()
    """Route ends ``(start, goal)``, walked in turn by the walkers (empty: the embedded
    building's route1, route2, route3)."""
    oracle: OracleConfig = field(default_factory=OracleConfig)
    """The planner of ``mpc_oracle`` (its candidates, replicates and horizon)."""
    batch: bool = True
    """Step each process's walks in lockstep, their planners deciding together
    (:mod:`pingnav.engine.batch`); False: one walk after the other (the reference)."""

    def __post_init__(self) -> None:
        bad = [p for p in self.policies if p not in KNOWN_POLICIES]
        if bad or not self.policies:
            raise NavigationError(
                f"unknown policies {', '.join(bad) or '(none)'}; known: {', '.join(KNOWN_POLICIES)}"
            )
        if self.trials < 1:
            raise NavigationError("trials must be at least 1")
        for name in ("rollout_weight", "member_rollout_weight"):
            w = getattr(self, name)
            if not (math.isfinite(w) and w >= 0):
                raise NavigationError(f"{name} must be a finite number >= 0, not {w}")
        if self.ping_agnostic not in PING_AGNOSTIC:
            raise NavigationError(
                f"ping_agnostic must be one of {', '.join(PING_AGNOSTIC)}, not "
                f"{self.ping_agnostic!r}"
            )
        if not 0.0 <= self.ping_gate < 1.0:
            raise NavigationError(f"ping_gate must be in [0, 1), not {self.ping_gate}")
        c = self.cohort_corrections_per_min
        if not (math.isfinite(c) and c >= 0 and (c == 0 or self.cohort_explore)):
            raise NavigationError(
                f"cohort_corrections_per_min must be >= 0, and 0 without cohort_explore, not {c}"
            )

    def scheme_config(self) -> Any:
        """The configuration PING's weighted experts are trained with."""
        from pingnav.personalization.schemes import SchemeConfig

        return replace(
            SchemeConfig(),
            expert_updates=self.model_updates,
            seed=self.seed,
            member_rollout_weight=self.member_rollout_weight,
        )

    def adapt_config(self) -> Any:
        """The configuration PING's weighted experts adapt with, walk by walk
        (:func:`fresh_experts`): the defaults, and the gate."""
        from pingnav.personalization.schemes import SchemeConfig

        return replace(SchemeConfig(), rollout_gate=self.ping_gate)


def walk_routes(cfg: NavigationConfig) -> tuple[Any, dict[str, Any]]:
    """The plan and the routes of ``cfg`` by name (``route1``.. on the embedded building,
    ``START:GOAL`` otherwise), walkers walking them in turn; loaded once per process."""
    return _walk_routes(cfg.map, cfg.routes)


@functools.lru_cache(maxsize=4)
def _walk_routes(map_spec: str | None, routes: tuple[tuple[str, str], ...]) -> tuple[Any, Any]:
    from pingnav.building.default import ROUTES, with_beacons
    from pingnav.building.io import load_map
    from pingnav.building.route import plan_route

    plan = with_beacons(load_map(map_spec))
    if routes:
        ends = {f"{a}:{b}": (a, b) for a, b in routes}
    elif map_spec is None or str(map_spec) == "default":
        ends = {k: ROUTES[k] for k in ROUTE_NAMES}
    else:
        raise NavigationError(f"map {map_spec}: give the routes to walk (--routes A:B[,C:D])")
    return plan, {name: plan_route(plan, a, b) for name, (a, b) in ends.items()}


def trial_route(cfg: NavigationConfig, index: int) -> str:
    """The name of the route walker ``index`` walks (the routes in turn)."""
    names = list(walk_routes(cfg)[1])
    return names[index % len(names)]


@dataclass
class TrialTask:
    index: int
    policy: str
    config: NavigationConfig
    models: dict[str, Any]


def trial_seeds(root: int, index: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([root, index])


def trial_profile(cfg: NavigationConfig, index: int) -> Any:
    """The profile of walker ``index`` of the population (the same for every policy)."""
    from pingnav.walkers.profile import sample_profile

    s_profile = trial_seeds(cfg.seed, index).spawn(5)[0]
    return sample_profile(np.random.default_rng(s_profile), wide=cfg.wide)


def new_walk(
    index: int,
    policy: str,
    cfg: NavigationConfig,
    models: dict[str, Any],
    route_name: str,
    *,
    profile: Any = None,
    replicate: int = 0,
    navcog: Any = None,
) -> tuple[Any, Any]:
    """Walker ``index`` of the population (its seeds from ``cfg.seed`` and ``index``, the
    same for every policy) on ``route_name``, guided by ``policy``, ready to walk: the
    :class:`~pingnav.engine.walk.GuidedWalk` and the policy object. ``profile``
    overrides the sampled walker profile; ``replicate`` > 0 walks the same profile with
    other noise (walker, sensor, localizer seeds from ``[cfg.seed, index, replicate]``);
    ``navcog`` (a :class:`~pingnav.planning.navcog.NavCogConfig`) replaces the rules'
    configuration of the ``navcog`` policy."""
    from pingnav.agent import AgentConfig, PINGAgent
    from pingnav.engine.walk import GuidedWalk, WalkConfig
    from pingnav.mdp.state import Pose
    from pingnav.planning.navcog import NavCogPolicy
    from pingnav.sensing.particle_filter import Localizer
    from pingnav.sensing.phone import PhoneSensors, SensorConfig
    from pingnav.walkers.walker import Walker

    plan, routes = walk_routes(cfg)
    route = routes[route_name]
    root = trial_seeds(cfg.seed, index)
    if replicate:  # the same walker (profile), other walker, sensor and localizer noise
        root = np.random.SeedSequence([cfg.seed, index, replicate])
    _, s_walker, s_sensors, s_loc, s_agent = root.spawn(5)
    if profile is None:
        profile = trial_profile(cfg, index)
    x, y, floor, heading = route.pose_at(0.0)
    start = Pose(x, y, heading, floor)
    walker = Walker(plan, profile, start, np.random.default_rng(s_walker))
    sc = SensorConfig()
    sensors = PhoneSensors(plan, sc, np.random.default_rng(s_sensors))
    loc = Localizer(plan, sc, np.random.default_rng(s_loc), start=start)
    agent: Any
    if policy == "navcog":
        agent = NavCogPolicy() if navcog is None else NavCogPolicy(navcog)
    elif policy == "navcog_tuned":
        agent = NavCogPolicy(TUNED_NAVCOG)
    elif policy == "oracle_timing":
        agent = NavCogPolicy(oracle_timing_config(index, cfg, route_name, profile))
    elif policy == "mpc_oracle":
        from pingnav.planning.oracle import OraclePlanner

        agent = OraclePlanner(cfg.oracle, s_agent.spawn(1)[0])
    elif policy == "mpc_agnostic":
        agent = PINGAgent(
            models["agnostic"],
            AgentConfig(mode="mpc", mpc=cfg.mpc),
            np.random.default_rng(s_agent),
        )
    else:
        agent = PINGAgent(
            fresh_experts(models),
            AgentConfig(mode="ping", mpc=cfg.mpc),
            np.random.default_rng(s_agent),
        )
    walk = GuidedWalk(
        plan, route, walker, sensors, loc, agent, WalkConfig(max_time_s=cfg.max_time_s)
    )
    if policy == "mpc_oracle":
        agent.attach(walk)
    return walk, agent


TUNED_NAVCOG = NavCogConfig(turn_lead_s=1.0, approaching_distance_m=6.0)
"""``navcog_tuned``: the configuration of :data:`pingnav.planning.oracle.TIMING_GRID`
chosen on validation walkers (``scripts/select_navcog_timing.py``; docs/planning.md)."""

ORACLE_REPLICATE = 1
"""``oracle_timing`` picks each walker's configuration on this noise replicate of it."""


def timing_score(log: Any, plan: Any) -> tuple[float, float]:
    """How a configuration did on a walk, lower is better: (large deviations, -reward)."""
    m = trial_metrics(log, plan)
    return (float(m["large_deviations"]), -float(m["reward"]))


def oracle_timing_config(
    index: int, cfg: NavigationConfig, route_name: str, profile: Any = None
) -> NavCogConfig:
    """``oracle_timing``: the configuration of the timing grid best for walker ``index``
    on its noise replicate :data:`ORACLE_REPLICATE` (never the run it is scored on):
    one walk per grid configuration (8 walks)."""
    plan = walk_routes(cfg)[0]
    best: tuple[tuple[float, float], NavCogConfig] | None = None
    for nc in timing_configs():
        walk, _ = new_walk(
            index,
            "navcog",
            cfg,
            {},
            route_name,
            profile=profile,
            replicate=ORACLE_REPLICATE,
            navcog=nc,
        )
        score = timing_score(walk.run(), plan)
        if best is None or score < best[0]:
            best = (score, nc)
    assert best is not None
    return best[1]


def guided_walk(*args: Any, **kw: Any) -> tuple[Any, Any]:
    """:func:`new_walk` (same arguments) walked to its end: the
    :class:`~pingnav.simulation.WalkLog` and the policy object."""
    walk, agent = new_walk(*args, **kw)
    return walk.run(), agent


def _trial_row(
    cfg: NavigationConfig, index: int, policy: str, log: Any, agent: Any, wall_s: float
) -> dict[str, Any]:
    """The result row of one trial (its metrics, decisions, updates, compact log)."""
    from pingnav.experiments.attribution import attribute

    m = trial_metrics(log, walk_routes(cfg)[0])
    devs = [{"trial": index, "policy": policy, **d} for d in attribute(log)]
    dec = [d["total"] for d in getattr(agent, "decisions", [])]
    ups = getattr(agent, "updates", [])
    return {
        "trial": index,
        "policy": policy,
        "route": trial_route(cfg, index),
        **m,
        "decision_ms_median": float(np.median(dec) * 1000.0) if dec else None,
        "n_decisions": len(dec),
        # mpc_oracle from the belief: copies that stayed at the true position
        "belief_misses": getattr(agent, "belief_misses", None),
        "n_updates": len(ups),
        "rejected_updates": sum(not u["accepted"] for u in ups),
        "wall_s": round(wall_s, 2),
        "_deviations": devs,
        "_log": _compact_log(log),
    }


def run_trial(task: TrialTask) -> dict[str, Any]:
    """One walker guided by one policy (the walker's seeds do not depend on the policy)."""
    route_name = trial_route(task.config, task.index)
    t0 = time.perf_counter()
    log, agent = guided_walk(task.index, task.policy, task.config, task.models, route_name)
    return _trial_row(task.config, task.index, task.policy, log, agent, time.perf_counter() - t0)


@dataclass
class BatchTask:
    """Trials ``(index, policy)`` walked together in lockstep."""

    trials: list[tuple[int, str]]
    config: NavigationConfig
    models: dict[str, Any]


def run_batch(task: BatchTask) -> list[dict[str, Any]]:
    """The trials of ``task`` in lockstep (:func:`pingnav.engine.batch.run_lockstep`),
    the planners' model calls served together (:func:`pingnav.planning.batch.execute`);
    each row's ``wall_s`` is the batch's wall time shared out over its trials."""
    from pingnav.engine.batch import run_lockstep
    from pingnav.planning.batch import execute

    t0 = time.perf_counter()
    built = [
        new_walk(i, p, task.config, task.models, trial_route(task.config, i))
        for i, p in task.trials
    ]
    logs = run_lockstep([w for w, _ in built], execute)
    wall = (time.perf_counter() - t0) / max(len(built), 1)
    return [
        _trial_row(task.config, i, p, log, agent, wall)
        for (i, p), log, (_, agent) in zip(task.trials, logs, built, strict=True)
    ]


def fresh_experts(models: dict[str, Any]) -> Any:
    """A new experts scheme over the pretrained experts of ``models`` (not yet adapted),
    with their ``scheme`` configuration (default: :class:`SchemeConfig`'s)."""
    from pingnav.personalization.schemes import SchemeConfig, make_scheme

    sc = make_scheme("experts", models["spec"], models.get("scheme") or SchemeConfig())
    sc.in_mean, sc.in_std, sc.out_mean, sc.out_std = models["units"]
    sc.set_experts(models["experts"], models["expert_names"])  # type: ignore[attr-defined]
    return sc


def trial_metrics(log: Any, plan: Any) -> dict[str, Any]:
    """The documented per-trial metrics of a :class:`~pingnav.simulation.WalkLog`."""
    from pingnav.experiments.attribution import deviation_runs
    from pingnav.mdp.reward import RouteReward
    from pingnav.simulation import route_deviation

    step = max(1, round(0.5 / float(log.t_s[1] - log.t_s[0]))) if len(log.t_s) > 1 else 1
    true = log.true[::step]
    rr = RouteReward(log.route, plan)
    total, k = 0.0, 0
    for x, y, h, f in true:
        r, k = rr.step(float(x), float(y), float(h), int(f), k)
        total += r
    dev = route_deviation(log.route, true)
    off = dev > 1.5
    runs = len(deviation_runs(off, 0.5, 1.0))
    return {
        "reward": float(total),
        "on_path_fraction": float(np.mean(~off)),
        "large_deviations": runs,
        "arrived": bool(log.arrived),
        "arrival_time_s": float(log.t_s[-1]) if log.arrived else None,
        "n_instructions": len(log.events),
    }


def _compact_log(log: Any) -> dict[str, Any]:
    step = 5
    return {
        "true": np.round(log.true[::step], 2).tolist(),
        "events": [[round(e.onset_s, 1), e.instruction.type.value] for e in log.events],
        "t_s": np.round(log.t_s[::step], 1).tolist(),
    }


# ---------------------------------------------------------------------------- models
@dataclass
class TrainJob:
    """One model to train for the evaluation: the person-agnostic LSTM (``member`` None)
    or a member of the weighted experts (:func:`~pingnav.personalization.schemes.
    expert_plan`: an expert of some earlier users, or the person-agnostic member)."""

    name: str
    ts: Any
    config: Any
    seed: int
    model_updates: int
    member: Any = None
    agnostic: Any = None
    """The trained person-agnostic member, for experts that start from it."""
    instruction_memory: bool = False
    """The person-agnostic LSTM with the instruction memory (``member`` None only)."""
    rollout_weight: float = 0.0
    """The person-agnostic LSTM's free-run loss weight (``member`` None only)."""


def train_job(job: TrainJob) -> Any:
    """The trained model of ``job`` (a fold of :func:`train_models`)."""
    from pingnav.dynamics.base import make_model
    from pingnav.personalization.schemes import train_member

    if job.member is not None:  # as train_experts trains it
        return train_member(job.ts, job.config, job.member, job.agnostic)
    m = make_model(
        "lstm_reparam",
        job.ts.spec,
        layers=2,
        hidden=100,
        n_updates=job.model_updates,
        seed=job.seed,
        instruction_memory=job.instruction_memory,
        rollout_weight=job.rollout_weight,
    )
    m.fit(job.ts)
    return m


def train_chain(jobs: list[TrainJob]) -> list[Any]:
    """The trained models of ``jobs`` in order, in one worker: the first is the
    person-agnostic member, the rest are experts that start from it (the same models as
    trained apart, :func:`train_job`)."""
    first = train_job(jobs[0])
    return [first, *(train_job(replace(j, agnostic=first)) for j in jobs[1:])]


def train_models(
    cfg: NavigationConfig,
    progress: Callable[[str], None] | None = None,
    *,
    runner: FoldRunner | None = None,
) -> dict[str, Any]:
    """The person-agnostic model and the experts, from the cohort's estimated poses (the
    cohort is generated once and cached, :func:`pingnav.cache.cached_cohort`), trained in
    parallel by ``runner`` (default: ``cfg.workers`` processes), one model per fold."""
    from pingnav.building.default import default_building
    from pingnav.cache import cached_cohort
    from pingnav.dynamics.spec import FeatureSpec
    from pingnav.dynamics.transitions import build_transitions
    from pingnav.engine.cohort import CohortConfig
    from pingnav.personalization.base import AGNOSTIC
    from pingnav.personalization.schemes import expert_plan, make_scheme

    out: dict[str, Any] = {}
    needs = set(cfg.policies) & MODEL_POLICIES
    if not needs:
        return out
    if progress:
        progress("cohort")
    explore = None
    if cfg.cohort_explore:
        from pingnav.planning.exploring import ExploreConfig

        explore = ExploreConfig(correction_rate_per_min=cfg.cohort_corrections_per_min)
    ds, _, _ = cached_cohort(
        CohortConfig(
            seed=cfg.cohort_seed,
            n_users=cfg.cohort_users,
            guide_dog_users=1 if cfg.cohort_users >= 2 else 0,
            explore=explore,
        )
    )
    plan = default_building()
    spec = FeatureSpec()
    ts = build_transitions(ds, spec, plan, pose="est")
    out["spec"] = spec
    sc_cfg = cfg.scheme_config()
    planner_member = "ping" in needs and cfg.ping_agnostic == "planner"
    jobs: list[TrainJob] = []
    if "mpc_agnostic" in needs or planner_member:
        jobs.append(
            TrainJob(
                "agnostic",
                ts,
                sc_cfg,
                cfg.seed,
                cfg.model_updates,
                instruction_memory=cfg.instruction_memory,
                rollout_weight=cfg.rollout_weight,
            )
        )
    members = expert_plan(ts, sc_cfg) if "ping" in needs else []
    # experts that start from the person-agnostic member train after it (a chain or a round)
    later = sc_cfg.expert_init == "agnostic"
    first = [m for m in members if m.agnostic or not later]
    jobs += [TrainJob(m.name, ts, sc_cfg, m.seed, cfg.model_updates, m) for m in first]
    if progress:
        progress("models")
    runner = runner or LocalRunner(cfg.workers)
    # experts that start from the agnostic member: trained once it is
    after = [
        TrainJob(m.name, ts, sc_cfg, m.seed, cfg.model_updates, m)
        for m in members
        if later and not m.agnostic
    ]
    head = [j for j in jobs if j.member is not None]  # with ``after``: the agnostic member
    if after and jobs[0].name == "agnostic" and len(head) == 1:
        # the 2 x 100 model takes longer than the agnostic member and all the experts
        # that start from it one after the other: those go as one chain beside it
        parts = [*([j] for j in jobs if j.member is None), [*head, *after]]
        done = runner.map(train_chain, parts)
        by = {
            j.name: mod
            for part, out in zip(parts, done, strict=True)
            for j, mod in zip(part, out, strict=True)
        }
    else:
        by = dict(zip([j.name for j in jobs], runner.map(train_job, jobs), strict=True))
        if after:
            agn = next((by[m.name] for m in members if m.agnostic), None)
            if agn is None:  # experts start from an agnostic model that is no member
                from pingnav.personalization.schemes import train_agnostic

                agn = train_agnostic(ts, sc_cfg)
            second = [replace(j, agnostic=agn) for j in after]
            by.update(zip([j.name for j in second], runner.map(train_job, second), strict=True))
    if "mpc_agnostic" in needs:
        out["agnostic"] = by["agnostic"]
    if "ping" in needs:
        units = make_scheme("experts", spec, sc_cfg)
        units.set_units(ts)
        names = [m.name for m in members]
        out["experts"] = [
            by["agnostic"] if planner_member and n == AGNOSTIC else by[n] for n in names
        ]
        out["expert_names"] = names
        out["scheme"] = cfg.adapt_config()
        out["units"] = (units.in_mean, units.in_std, units.out_mean, units.out_std)
    return out


def expert_models(
    ts: Any, config: Any, progress: Callable[[int, int], None] | None = None
) -> dict[str, Any]:
    """The experts pretrained on ``ts`` (one per earlier user, or cluster) and the units
    (standardization) of the experts scheme: the ``experts``, ``expert_names`` and
    ``units`` entries of the models :func:`fresh_experts` builds a scheme from."""
    from pingnav.personalization.schemes import make_scheme, train_experts

    experts, names = train_experts(ts, config, progress=progress)
    units = make_scheme("experts", ts.spec, config)
    units.set_units(ts)
    return {
        "experts": experts,
        "expert_names": names,
        "units": (units.in_mean, units.in_std, units.out_mean, units.out_std),
    }


# ---------------------------------------------------------------------------- experiment
def run_navigation(
    cfg: NavigationConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, Any]:
    """Train the models, walk every trial under every policy and write the outputs into
    ``out_dir``; returns the metrics (see the module docstring)."""
    t0 = time.perf_counter()
    walk_routes(cfg)  # a bad map or route fails here, before any work
    runner = runner or LocalRunner(cfg.workers)
    models = train_models(
        cfg, None if progress is None else (lambda s: progress(s, 0, 1)), runner=runner
    )
    t_models = time.perf_counter() - t0
    pairs = [(i, p) for i in range(cfg.trials) for p in cfg.policies]
    report = None if progress is None else (lambda d, n: progress("trials", d, n))
    results: list[dict[str, Any]]
    if cfg.batch:
        n_batches = max(1, min(cfg.workers, len(pairs)))
        batches = [BatchTask(share, cfg, models) for share in balanced_shares(pairs, n_batches)]
        results = [r for rows in runner.map(run_batch, batches, progress=report) for r in rows]
    else:
        tasks = [TrialTask(i, p, cfg, models) for i, p in pairs]
        results = runner.map(run_trial, tasks, progress=report)
    m = _metrics(results, cfg)
    m["seconds"] = round(time.perf_counter() - t0, 2)
    m["seconds_models"] = round(t_models, 2)
    m["seconds_trials"] = round(time.perf_counter() - t0 - t_models, 2)
    write_outputs(m, results, cfg, Path(out_dir))
    return m


def balanced_shares(pairs: list[tuple[int, str]], n: int) -> list[list[tuple[int, str]]]:
    """``pairs`` (trial, policy) shared out to ``n`` batches, in their order: the ``i``-th
    pair of the ``q``-th policy goes to batch ``(i + q) mod n``, so that every batch gets
    its share of every policy (one policy's walks may cost 50 times another's: the
    oracle's against NavCog's). Dealing the list out in turn (pair ``j`` to batch ``j mod
    n``), as before, is the same when the number of policies is one more than a multiple
    of ``n`` (3 policies, 2 workers: the default), and gives each batch one policy only
    when they are equal (2 policies, 2 workers)."""
    policies = list(dict.fromkeys(p for _, p in pairs))
    seen = dict.fromkeys(policies, 0)
    out: list[list[tuple[int, str]]] = [[] for _ in range(n)]
    for pair in pairs:
        q = policies.index(pair[1])
        out[(seen[pair[1]] + q) % n].append(pair)
        seen[pair[1]] += 1
    return [share for share in out if share]


def run(
    config: NavigationConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, Any]:
    """The experiment contract's ``run``: :func:`run_navigation` (the config holds
    everything, the cohort's seed and size included). ``progress(part, done, total)``:
    the models' training parts, then ``trials``."""
    return run_navigation(config, out_dir, runner=runner, progress=progress)


METRICS = ("reward", "on_path_fraction", "large_deviations", "n_instructions", "arrived")


def _metrics(results: Sequence[dict[str, Any]], cfg: NavigationConfig) -> dict[str, Any]:
    from scipy import stats

    from pingnav.experiments.stats import t_half_width95

    by: dict[str, list[dict[str, Any]]] = {p: [] for p in cfg.policies}
    for r in results:
        by[r["policy"]].append(r)
    for p in by:
        by[p].sort(key=lambda r: r["trial"])
    out: dict[str, Any] = {
        "config": plain(cfg, nan_as_none=True),
        "policies": {},
        "comparisons": {},
    }
    for p, rs in by.items():
        arr = [r["arrival_time_s"] for r in rs if r["arrived"]]
        dec = [r["decision_ms_median"] for r in rs if r["decision_ms_median"] is not None]
        out["policies"][p] = {
            "reward_mean": float(np.mean([r["reward"] for r in rs])),
            "on_path_fraction": float(np.mean([r["on_path_fraction"] for r in rs])),
            "large_deviations_mean": float(np.mean([r["large_deviations"] for r in rs])),
            "arrival_rate": float(np.mean([r["arrived"] for r in rs])),
            "arrival_time_s_mean": float(np.mean(arr)) if arr else None,
            "n_instructions_mean": float(np.mean([r["n_instructions"] for r in rs])),
            "n_trials": len(rs),
            "decision_ms_median": float(np.median(dec)) if dec else None,
        }
    pairs = [
        (a, b)
        for a in cfg.policies
        for b in cfg.policies
        if a != b and KNOWN_POLICIES.index(a) > KNOWN_POLICIES.index(b)
    ]
    for a, b in pairs:
        comp = {}
        for metric in METRICS:
            d = np.array(
                [float(ra[metric]) - float(rb[metric]) for ra, rb in zip(by[a], by[b], strict=True)]
            )
            row: dict[str, Any] = {"mean": float(d.mean()), "n": len(d)}
            if len(d) > 1 and d.std(ddof=1) > 0:
                half = t_half_width95(d)
                row["ci95"] = [float(d.mean() - half), float(d.mean() + half)]
                try:
                    row["p"] = float(stats.wilcoxon(d).pvalue) if np.any(d != 0) else None
                except ValueError:
                    row["p"] = None
            else:
                row["ci95"] = [float(d.mean()), float(d.mean())]
                row["p"] = None
            comp[metric] = row
        out["comparisons"][f"{a}_vs_{b}"] = comp
    if "navcog" in by and "ping" in by:
        nv = out["policies"]["navcog"]["large_deviations_mean"]
        pg = out["policies"]["ping"]["large_deviations_mean"]
        out["large_deviation_change_ping_vs_navcog"] = None if nv == 0 else (pg - nv) / nv
        out["paper_large_deviation_change"] = -0.49
    from pingnav.experiments.attribution import count_contexts

    out["deviations"] = [d for p in by for r in by[p] for d in r.get("_deviations", [])]
    out["by_context"] = {
        p: count_contexts([d for r in rs for d in r.get("_deviations", [])]) for p, rs in by.items()
    }
    out["trials"] = [
        {k: v for k, v in r.items() if k not in ("_log", "_deviations")} for r in results
    ]
    return out


def write_outputs(
    m: dict[str, Any], results: Sequence[dict[str, Any]], cfg: NavigationConfig, out: Path
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", plain(cfg, nan_as_none=True))
    write_with(out / "navigation.png", lambda p: _figure(m, p))
    write_with(out / "example_trials.png", lambda p: _examples(results, walk_routes(cfg)[0], p))
    write_text_atomic(out / "report.md", _report(m))
    write_json_atomic(out / "metrics.json", plain(m, nan_as_none=True))


def _report(m: dict[str, Any]) -> str:
    lines = ["# Navigation evaluation", ""]
    header = [
        "policy",
        "reward",
        "on path",
        "large deviations",
        "arrival rate",
        "arrival time [s]",
        "instructions",
        "decision [ms]",
    ]
    rows = [
        [
            p,
            fmt(r["reward_mean"], 1),
            fmt(r["on_path_fraction"], 3),
            fmt(r["large_deviations_mean"]),
            fmt(r["arrival_rate"]),
            fmt(r["arrival_time_s_mean"], 0),
            fmt(r["n_instructions_mean"], 1),
            fmt(r["decision_ms_median"], 0),
        ]
        for p, r in m["policies"].items()
    ]
    lines += markdown_table(header, rows)
    lines += ["", "Paired differences (95% CI, Wilcoxon p):", ""]
    for name, comp in m["comparisons"].items():
        parts = []
        for metric, row in comp.items():
            ci = row["ci95"]
            p = row.get("p")
            parts.append(
                f"{metric} {row['mean']:+.3f} [{ci[0]:+.3f}, {ci[1]:+.3f}]"
                + ("" if p is None else f" p={p:.3g}")
            )
        lines.append(f"- {name}: " + "; ".join(parts))
    if "large_deviation_change_ping_vs_navcog" in m:
        ch = m["large_deviation_change_ping_vs_navcog"]
        lines += [
            "",
            f"Large deviations, PING vs NavCog: {'-' if ch is None else f'{100 * ch:+.0f}%'} "
            "(paper: -49%).",
        ]
    if m.get("by_context"):
        from pingnav.experiments.attribution import CONTEXTS

        lines += [
            "",
            "Large deviations by context (:mod:`pingnav.experiments.attribution`):",
            "",
            *markdown_table(
                ["policy", *CONTEXTS, "all"],
                [
                    [p, *(counts[c] for c in CONTEXTS), sum(counts.values())]
                    for p, counts in m["by_context"].items()
                ],
            ),
        ]
    lines += ["", f"Took {m.get('seconds', 0)} s.", ""]
    return "\n".join(lines)


def _figure(m: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trials = m["trials"]
    pols = list(m["policies"])
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.5))
    for ax, metric, title in zip(
        axes,
        ("on_path_fraction", "large_deviations", "reward", "n_instructions"),
        (
            "time within 1.5 m of the path",
            "large deviations per walk",
            "cumulative reward",
            "instructions per walk",
        ),
        strict=True,
    ):
        means, errs = [], []
        for p in pols:
            v = np.array([float(t[metric]) for t in trials if t["policy"] == p])
            means.append(v.mean())
            errs.append(1.96 * v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else 0.0)
        ax.bar(pols, means, yerr=errs, capsize=4, color=["#888", "#4a90d9", "#d9534f"][: len(pols)])
        ax.set_title(title, fontsize=10)
        ax.tick_params(axis="x", labelsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _examples(results: Sequence[dict[str, Any]], plan: Any, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = min(r["trial"] for r in results)
    rs = [r for r in results if r["trial"] == first]
    true0 = np.array(rs[0]["_log"]["true"])
    level = int(
        np.bincount((true0[:, 3] - true0[:, 3].min()).astype(int)).argmax() + true0[:, 3].min()
    )
    fig, ax = plt.subplots(figsize=(8, 6))
    fl = plan.floors[level]
    for poly in getattr(fl.free_space, "geoms", [fl.free_space]):
        xs, ys = poly.exterior.xy
        ax.fill(xs, ys, color="#eee", zorder=0)
    colors = {"navcog": "#555", "mpc_agnostic": "#4a90d9", "ping": "#d9534f"}
    for r in rs:
        tr = np.array(r["_log"]["true"])
        on = tr[:, 3] == level
        ax.plot(tr[on, 0], tr[on, 1], color=colors.get(r["policy"], "k"), lw=1.2, label=r["policy"])
        ts = np.array(r["_log"]["t_s"])
        for onset, _typ in r["_log"]["events"]:
            i = int(np.searchsorted(ts, onset))
            if i < len(tr) and on[min(i, len(on) - 1)]:
                ax.plot(tr[i, 0], tr[i, 1], "o", ms=2.5, color=colors.get(r["policy"], "k"))
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title(
        f"trial {first} ({rs[0]['route']}), floor {level}: trajectories and instruction points"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
