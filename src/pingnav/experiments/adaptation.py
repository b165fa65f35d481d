"""The online adaptation experiment (paper Sec. 5.2 and the appendix's adaptation figure).

Leave one user out: the personalization schemes (:mod:`pingnav.personalization.schemes`)
learn from the other users only. The new user's data is split into two temporally
disjoint sets: the *adaptation set* and the *test set* (:func:`split_user`). From time 0
the schemes observe the adaptation set in ``batch_s`` (30 s) batches of walking, in the
order it was walked; after each update (and once before any), every scheme predicts the
whole, fixed test set (every window, :mod:`pingnav.dynamics.evaluate`) for each horizon.

Experts are person-specific models of single earlier users (one per user, trained once on
that user's data and shared by every fold in which that user is an earlier user); with
more earlier users than ``max_experts`` the earlier users of each fold are clustered and
one expert is trained per cluster.

``metrics.json``:

- ``curves[scheme][horizon_s][subset]``: lists of ``{minutes, ade_m, epe_m, sd_epe_m,
  n_users}``: the mean over users of each user's mean error at that much adaptation data,
  and the SD over users (a user whose adaptation set has ended keeps its last value);
  subsets ``all`` and ``turns``;
- ``per_user[user][scheme][horizon_s][subset]``: that user's ``{minutes, ade_m, epe_m}``;
- ``table[scheme][horizon_s][subset]``: EPE at 0, 0.5, 1, 2, 3 minutes and at the end;
- ``reduction[scheme][horizon_s][subset]``: relative change of EPE from time 0 to the end;
- ``time_to_converge_min[scheme]``: the first time after which the mean 20 s EPE (all
  events; the longest horizon when 20 s is not run) stays within 5% of its final value;
- ``tests``: Experts against each baseline at every time point, on the longest horizon's
  EPE, paired by test window (Wilcoxon signed-rank, two-sided) for ``all`` and ``turns``:
  ``tests[baseline][subset]`` = list of ``{minutes, mean_diff_m, p, n}`` (``mean_diff_m`` =
  Experts minus baseline; ``ci95_m`` its 95% t-interval); ``tests_users`` the same
  paired by user (mean per user), also written per user into ``report.md``;
- ``split``, ``events`` (rejected updates), ``update_ms`` (median per scheme),
  ``dataset``, ``config``, ``seconds``.

Also: ``config.json``, ``report.md``, ``adaptation_<h>s.png`` (the paper's figure: ADE and
EPE vs minutes per scheme with SD bands, all and turn events) and
``per_user_<h>s.png``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.dynamics.evaluate import Windows, make_windows, window_errors
from pingnav.dynamics.lstm import LSTMModel
from pingnav.dynamics.spec import SurroundingsEncoder
from pingnav.dynamics.transitions import Segment, TransitionSet, slice_segment
from pingnav.errors import PingnavError
from pingnav.experiments.contract import Progress
from pingnav.experiments.datasets import DataSource
from pingnav.experiments.runner import FoldRunner, LocalRunner
from pingnav.fsio import plain, write_json_atomic, write_text_atomic, write_with
from pingnav.personalization.schemes import (
    AGNOSTIC,
    SCHEME_NAMES,
    Experts,
    Scheme,
    SchemeConfig,
    make_scheme,
    segment_batch,
    train_agnostic,
    train_expert,
    train_experts,
)
from pingnav.report.adaptation import adaptation_figure, adaptation_report, per_user_figure

TABLE_MINUTES = (0.0, 0.5, 1.0, 2.0, 3.0)
STUDY_ROUTES = {"adapt": ("route1", "route2"), "test": ("route3",)}
"""The cohort's (and the paper's data.mat's) split: routes 1-2 adapt, route 3 tests."""


class AdaptationError(PingnavError):
    """The adaptation experiment cannot run as asked."""


@dataclass(frozen=True)
class AdaptationConfig:
    """Everything that decides the adaptation experiment's result."""

    schemes: tuple[str, ...] = SCHEME_NAMES
    """Schemes to compare (``experts`` is needed for the tests)."""
    horizons_s: tuple[float, ...] = (5.0, 10.0, 20.0)
    """Prediction horizons [s]."""
    history_s: float = 10.0
    """Observed time before each test window [s]."""
    stride_s: float = 1.0
    """Time between test window starts [s]."""
    batch_s: float = 30.0
    """Walking time per update [s] (the paper: 30 s)."""
    max_minutes: float | None = None
    """Stop adapting after this much data (None: the whole adaptation set)."""
    max_users: int | None = None
    """Only the first users are test users (quick runs); all are still earlier users."""
    test_users: tuple[str, ...] | None = None
    """Only these users are test users (None: all, or the first ``max_users``); all are
    still earlier users."""
    scheme: SchemeConfig = field(default_factory=SchemeConfig)
    """Sizes, pretraining and update rule of the schemes."""
    seed: int = 0
    """Root seed."""
    workers: int = 2
    """Folds in parallel processes."""

    def __post_init__(self) -> None:
        bad = [s for s in self.schemes if s not in SCHEME_NAMES]
        if bad or not self.schemes:
            raise AdaptationError(
                f"unknown scheme(s) {', '.join(bad) or '(none given)'}; "
                f"known: {', '.join(SCHEME_NAMES)}"
            )
        if not self.horizons_s or min(self.horizons_s) <= 0 or self.batch_s <= 0:
            raise AdaptationError("horizons and batch_s must be positive")

    def quick(self) -> AdaptationConfig:
        """Three test users, horizons 5 and 10 s, 3 minutes of adaptation, short training."""
        return replace(
            self,
            max_users=3,
            horizons_s=(5.0, 10.0),
            max_minutes=3.0,
            scheme=replace(self.scheme, pretrain_updates=150, expert_updates=150),
        )


def hkey(h: float) -> str:
    return f"{h:g}"


# ---------------------------------------------------------------------------- the split
def split_user(data: TransitionSet, user: str) -> tuple[TransitionSet, TransitionSet, str]:
    """(adaptation set, test set, the rule used) of one user's data.

    Where the user walked the study routes (route1-3: the cohort, data.mat), routes 1-2
    adapt and route 3 tests. Otherwise (WeAllWalk) the user's walks of the last route in
    route order test and the earlier routes adapt.
    """
    mine = data.of_users([user])
    routes = sorted({s.route_id for s in mine})
    if set(STUDY_ROUTES["test"]) <= set(routes) and set(routes) & set(STUDY_ROUTES["adapt"]):
        a = mine.where(lambda s: s.route_id in STUDY_ROUTES["adapt"])
        t = mine.where(lambda s: s.route_id in STUDY_ROUTES["test"])
        return a, t, "routes route1 and route2 adapt, route3 tests"
    if len(routes) < 2:
        raise AdaptationError(
            f"user {user} walked only {routes or 'nothing'}: two routes are needed to "
            "split adaptation and test data"
        )
    last = routes[-1]
    a = mine.where(lambda s: s.route_id != last)
    t = mine.where(lambda s: s.route_id == last)
    return a, t, "the last route (in route order) tests, the earlier routes adapt"


def validation_view(data: TransitionSet) -> TransitionSet:
    """``data`` without each user's last route (in route order): run on it, the
    experiment adapts on a user's first routes and tests on the next-to-last, and no
    model sees any last route; the data for choosing settings without the test routes.
    A user left with one route is an earlier user only (no split is possible)."""
    last = {u: sorted({s.route_id for s in data.of_users([u])})[-1] for u in data.users}
    return data.where(lambda s: s.route_id != last[s.user_id])


def validation_users(data: TransitionSet) -> tuple[str, ...]:
    """The users of ``data`` that have two routes or more (those that can be test users)."""
    return tuple(u for u in data.users if len({s.route_id for s in data.of_users([u])}) >= 2)


def stream_batches(adapt: TransitionSet, batch_steps: int) -> list[list[Segment]]:
    """The adaptation set in walking order, cut into batches of ``batch_steps`` steps.

    A piece of a segment carries the pose before it, so that every step of the stream
    after a segment's first is a target exactly once.
    """
    batches: list[list[Segment]] = []
    cur: list[Segment] = []
    room = batch_steps
    for seg in adapt:
        a = 1  # step 0 of a segment has no previous step: never a target
        while a < seg.n_steps:
            k = min(room, seg.n_steps - a)
            cur.append(slice_segment(seg, a - 1, a + k))
            a += k
            room -= k
            if room == 0:
                batches.append(cur)
                cur, room = [], batch_steps
    if cur:
        batches.append(cur)
    return batches


# ---------------------------------------------------------------------------- folds
@dataclass
class AdaptTask:
    user: str
    index: int
    prior: TransitionSet
    adapt: TransitionSet
    test: TransitionSet
    plan: FloorPlan | None
    experts: list[LSTMModel] | None
    expert_names: list[str] | None
    config: AdaptationConfig


@dataclass
class AdaptResult:
    user: str
    minutes: list[float]
    # errors[scheme][h] = list over time points of (ade W, epe W) arrays
    errors: dict[str, dict[str, list[tuple[np.ndarray, np.ndarray]]]]
    turn: dict[str, np.ndarray]
    update_ms: dict[str, list[float]]
    events: dict[str, list[dict[str, Any]]]
    pretrain: dict[str, dict[str, Any]]
    expert_weights: list[list[float]]


def _scheme_for(task: AdaptTask, name: str) -> tuple[Scheme, dict[str, Any]]:
    cfg = task.config
    sc_cfg = replace(cfg.scheme, seed=_seed(cfg.seed, task.index, name))
    sc = make_scheme(name, task.prior.spec, sc_cfg)
    if isinstance(sc, Experts):
        t0 = time.perf_counter()
        if task.experts is None:  # clusters, or experts that start from the fold's agnostic
            task.experts, task.expert_names = train_experts(task.prior, sc_cfg)
        elif sc_cfg.agnostic_member and AGNOSTIC not in (task.expert_names or []):
            # the pool holds person-specific experts only: the fold's own agnostic member
            agn = train_agnostic(
                task.prior, replace(sc_cfg, seed=_seed(cfg.seed, task.index, name))
            )
            task.experts = [*task.experts, agn]
            task.expert_names = [*(task.expert_names or []), AGNOSTIC]
        sc.set_units(task.prior)
        sc.set_experts(task.experts, task.expert_names or [])
        return sc, {"seconds": time.perf_counter() - t0, "experts": task.expert_names}
    return sc, sc.pretrain(task.prior)


def _seed(root: int, fold: int, name: str) -> int:
    ss = np.random.SeedSequence([root, fold, SCHEME_NAMES.index(name)])
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


def run_adapt_fold(task: AdaptTask) -> AdaptResult:
    """Pretrain every scheme, then adapt it batch by batch, scoring the test set."""
    cfg = task.config
    spec = task.prior.spec
    dt = spec.dt_s
    enc = SurroundingsEncoder(task.plan, spec) if spec.n_features else None
    steps = max(1, round(cfg.batch_s / dt))
    batches = stream_batches(task.adapt, steps)
    if cfg.max_minutes is not None:
        batches = batches[: max(0, math.floor(cfg.max_minutes * 60.0 / cfg.batch_s))]
    windows: dict[str, Windows] = {}
    for h in cfg.horizons_s:
        windows[hkey(h)] = make_windows(
            task.test,
            max(1, round(cfg.history_s / dt)),
            max(1, round(h / dt)),
            max(1, round(cfg.stride_s / dt)),
        )
    minutes = [0.0]
    done = 0.0
    for b in batches:
        done += sum(s.n_steps - 1 for s in b) * dt / 60.0  # a piece's first step is context
        minutes.append(round(done, 4))
    res = AdaptResult(
        task.user,
        minutes,
        {},
        {k: w.turn for k, w in windows.items()},
        {},
        {},
        {},
        [],
    )
    for name in cfg.schemes:
        sc, info = _scheme_for(task, name)
        res.pretrain[name] = {k: v for k, v in info.items() if k != "experts"}
        weights = res.expert_weights if name == "experts" else None
        res.errors[name], res.update_ms[name] = adapt_and_score(sc, batches, windows, enc, weights)
        res.events[name] = sc.events
    return res


def adapt_and_score(
    sc: Scheme,
    batches: Sequence[Sequence[Segment]],
    windows: dict[str, Windows],
    enc: SurroundingsEncoder | None,
    weights: list[list[float]] | None = None,
    score_after: Collection[int] | None = None,
) -> tuple[dict[str, list[tuple[np.ndarray, np.ndarray]]], list[float]]:
    """Score ``sc`` on every window set (by horizon key), then update it with each batch
    and score it again: the (ADE, EPE) arrays per horizon and time point, and each
    update's time [ms]. ``weights``: the experts' member weights are appended after each
    update. ``score_after``: score only after these numbers of updates (and before any;
    None: after every update)."""
    errs: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {k: [] for k in windows}

    def score() -> None:
        for k, w in windows.items():
            e = window_errors(sc, w, enc)
            errs[k].append((e.ade_m.astype(np.float32), e.epe_m.astype(np.float32)))

    score()
    ms: list[float] = []
    for i, b in enumerate(batches):
        rep = sc.update(segment_batch(b))
        ms.append(rep.seconds * 1000.0)
        if score_after is None or i + 1 in score_after:
            score()
        if weights is not None and isinstance(sc, Experts):
            weights.append(sc.weights().round(4).tolist())
    return errs, ms


# ---------------------------------------------------------------------------- experiment
def expert_pool(
    data: TransitionSet,
    cfg: AdaptationConfig,
    runner: FoldRunner,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, LSTMModel]:
    """One person-specific expert per user, trained on all of that user's data."""
    users = data.users
    tasks = [
        (data.of_users([u]), cfg.scheme, _seed(cfg.seed, 10_000 + i, "experts"))
        for i, u in enumerate(users)
    ]
    models = runner.map(_train_expert_task, tasks, progress=progress)
    return dict(zip(users, models, strict=True))


def _train_expert_task(t: tuple[TransitionSet, SchemeConfig, int]) -> LSTMModel:
    return train_expert(t[0], t[1], t[2])


def run_adaptation(
    ts: TransitionSet,
    plan: FloorPlan | None,
    cfg: AdaptationConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    dataset_info: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the experiment on ``ts`` and write every output into ``out_dir``."""
    t0 = time.perf_counter()
    users = ts.users
    if len(users) < 2:
        raise AdaptationError(f"leave one user out needs two users or more, not {len(users)}")
    test_users = users[: cfg.max_users] if cfg.max_users else users
    if cfg.test_users is not None:
        missing = sorted(set(cfg.test_users) - set(users))
        if missing:
            raise AdaptationError(f"test user(s) {', '.join(missing)} not in the data")
        test_users = [u for u in test_users if u in cfg.test_users]
    splits = {u: split_user(ts, u) for u in test_users}
    for u, (a, t, _) in splits.items():
        if a.n_steps < 2:
            raise AdaptationError(f"user {u} has no adaptation data")
        make_windows(
            t,
            max(1, round(cfg.history_s / ts.spec.dt_s)),
            max(1, round(min(cfg.horizons_s) / ts.spec.dt_s)),
        )
    runner = runner or LocalRunner(cfg.workers)
    # experts trained from a random start are shared by every fold in which their user
    # is an earlier user; those fine-tuned from a fold's person-agnostic member are not
    per_user_experts = (
        len(users) - 1 <= cfg.scheme.max_experts and cfg.scheme.expert_init == "scratch"
    )
    pool: dict[str, LSTMModel] = {}
    if per_user_experts and any(s.startswith("experts") for s in cfg.schemes):
        pool = expert_pool(
            ts, cfg, runner, None if progress is None else (lambda d, n: progress("experts", d, n))
        )
    tasks = []
    for i, u in enumerate(test_users):
        a, t, _ = splits[u]
        prior = ts.of_users([v for v in users if v != u])
        ex = [pool[v] for v in users if v != u] if pool else None  # else: clusters, in the fold
        names = [v for v in users if v != u] if pool else None
        tasks.append(AdaptTask(u, i, prior, a, t, plan, ex, names, cfg))
    results = runner.map(
        run_adapt_fold,
        tasks,
        progress=None if progress is None else (lambda d, n: progress("folds", d, n)),
    )
    m = _metrics(results, cfg, ts, splits, dataset_info or {})
    m["seconds"] = round(time.perf_counter() - t0, 2)
    write_outputs(m, cfg, Path(out_dir))
    return m


@dataclass(frozen=True)
class AdaptationExperiment:
    """The adaptation experiment as one experiment: its data and its settings."""

    data: DataSource = field(default_factory=lambda: DataSource(groups=("WC",)))
    """The dataset (``cohort``, ``weallwalk``: its long-cane users, or a dataset folder)."""
    adaptation: AdaptationConfig = field(default_factory=AdaptationConfig)
    """The experiment's settings (schemes, horizons, test users, training)."""


def run(
    config: AdaptationExperiment,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Load ``config.data``, run :func:`run_adaptation` on it into ``out_dir`` and write
    ``config.json`` (the settings, as :func:`run_adaptation` writes them, and ``data``);
    returns the metrics. ``progress(part, done,
    total)``: ``experts`` (pretraining), then ``folds``."""
    from pingnav.dynamics.spec import FeatureSpec
    from pingnav.dynamics.transitions import build_transitions

    ds, plan, info = config.data.load()
    spec = FeatureSpec(surroundings="obstacles" if plan is not None else "none")
    ts = build_transitions(ds, spec, plan)
    m = run_adaptation(
        ts, plan, config.adaptation, out_dir, runner=runner, progress=progress, dataset_info=info
    )
    settings = plain(config.adaptation, nan_as_none=True)
    write_json_atomic(Path(out_dir) / "config.json", {**settings, "data": plain(config.data)})
    return m


# ---------------------------------------------------------------------------- metrics
def _grid(results: Sequence[AdaptResult]) -> list[float]:
    n = max(len(r.minutes) for r in results)
    longest = max(results, key=lambda r: len(r.minutes))
    return longest.minutes[:n]


def _at(r: AdaptResult, minutes: float) -> int:
    """Index of the last time point of ``r`` at or before ``minutes`` (carried forward)."""
    idx = [i for i, m in enumerate(r.minutes) if m <= minutes + 1e-9]
    return idx[-1] if idx else 0


def _metrics(
    results: Sequence[AdaptResult],
    cfg: AdaptationConfig,
    ts: TransitionSet,
    splits: dict[str, tuple[TransitionSet, TransitionSet, str]],
    info: dict[str, Any],
) -> dict[str, Any]:
    from scipy.stats import wilcoxon

    keys = [hkey(h) for h in cfg.horizons_s]
    batch_min = cfg.batch_s / 60.0
    n_pts = max(len(r.minutes) for r in results)
    grid = [round(i * batch_min, 4) for i in range(n_pts)]
    out: dict[str, Any] = {
        "dataset": {
            "name": ts.dataset_name,
            "n_users": len(ts.users),
            "test_users": [r.user for r in results],
            "pose_source": ts.pose_source,
            "surroundings": ts.spec.surroundings,
            **info,
        },
        "split": {
            u: {
                "rule": rule,
                "adapt_minutes": round(a.n_steps * ts.spec.dt_s / 60.0, 2),
                "test_minutes": round(t.n_steps * ts.spec.dt_s / 60.0, 2),
                "adapt_routes": sorted({s.route_id for s in a}),
                "test_routes": sorted({s.route_id for s in t}),
            }
            for u, (a, t, rule) in splits.items()
        },
        "config": plain(cfg, nan_as_none=True),
        "curves": {},
        "per_user": {r.user: {} for r in results},
        "table": {},
        "reduction": {},
        "time_to_converge_min": {},
        "update_ms": {},
        "events": {},
        "pretrain_seconds": {},
    }

    def user_mean(r: AdaptResult, s: str, k: str, i: int, subset: str) -> tuple[float, float]:
        ade, epe = r.errors[s][k][min(i, len(r.errors[s][k]) - 1)]
        m = r.turn[k] if subset == "turns" else np.ones(len(epe), dtype=bool)
        if not m.any():
            return math.nan, math.nan
        return float(ade[m].mean()), float(epe[m].mean())

    for s in cfg.schemes:
        out["curves"][s], out["table"][s], out["reduction"][s] = {}, {}, {}
        for k in keys:
            out["curves"][s][k], out["table"][s][k], out["reduction"][s][k] = {}, {}, {}
            for subset in ("all", "turns"):
                pts = []
                for gi, g in enumerate(grid):
                    vals = [user_mean(r, s, k, _at(r, g) if gi else 0, subset) for r in results]
                    a = np.array([v[0] for v in vals])
                    e = np.array([v[1] for v in vals])
                    ok = np.isfinite(e)
                    pts.append(
                        {
                            "minutes": g,
                            "ade_m": float(a[ok].mean()) if ok.any() else None,
                            "epe_m": float(e[ok].mean()) if ok.any() else None,
                            "sd_epe_m": float(e[ok].std(ddof=1)) if ok.sum() > 1 else None,
                            "n_users": int(ok.sum()),
                        }
                    )
                out["curves"][s][k][subset] = pts
                for r in results:
                    out["per_user"][r.user].setdefault(s, {}).setdefault(k, {})[subset] = [
                        {
                            "minutes": r.minutes[i],
                            **dict(
                                zip(
                                    ("ade_m", "epe_m"),
                                    _clean(user_mean(r, s, k, i, subset)),
                                    strict=True,
                                )
                            ),
                        }
                        for i in range(len(r.minutes))
                    ]
                tab = {}
                for tm in TABLE_MINUTES:
                    if tm <= grid[-1] + 1e-9:
                        gi = min(range(len(grid)), key=lambda j: abs(grid[j] - tm))
                        tab[f"{tm:g}"] = pts[gi]["epe_m"]
                tab["end"] = pts[-1]["epe_m"]
                out["table"][s][k][subset] = tab
                e0, e1 = pts[0]["epe_m"], pts[-1]["epe_m"]
                out["reduction"][s][k][subset] = (
                    None if e0 in (None, 0) or e1 is None else (e1 - e0) / e0
                )
        conv_k = "20" if "20" in keys else keys[-1]
        out["time_to_converge_min"][s] = _converge(out["curves"][s][conv_k]["all"])
        ms = [x for r in results for x in r.update_ms[s]]
        out["update_ms"][s] = float(np.median(ms)) if ms else None
        out["events"][s] = [dict(e, user=r.user) for r in results for e in r.events[s]]
        out["pretrain_seconds"][s] = {
            r.user: round(float(r.pretrain[s].get("seconds", 0.0)), 2) for r in results
        }
    out["converge_rule"] = (
        "first minute after which the mean EPE stays within 5% of its final value"
    )
    # tests: Experts vs each baseline, paired by test window and by user
    if "experts" in cfg.schemes:
        k = "20" if "20" in keys else keys[-1]
        out["tests"], out["tests_users"] = {}, {}
        out["tests_horizon_s"] = k
        for b in cfg.schemes:
            if b == "experts":
                continue
            out["tests"][b], out["tests_users"][b] = {}, {}
            for subset in ("all", "turns"):
                rows, rows_u = [], []
                for gi, g in enumerate(grid):
                    dx, du = [], []
                    for r in results:
                        i = _at(r, g) if gi else 0
                        ex = r.errors["experts"][k][min(i, len(r.errors["experts"][k]) - 1)][1]
                        bb = r.errors[b][k][min(i, len(r.errors[b][k]) - 1)][1]
                        m = r.turn[k] if subset == "turns" else np.ones(len(ex), dtype=bool)
                        if m.any():
                            dx.append(ex[m] - bb[m])
                            du.append(float((ex[m] - bb[m]).mean()))
                    d = np.concatenate(dx) if dx else np.zeros(0)
                    rows.append(_wilcoxon(wilcoxon, g, d))
                    rows_u.append(_wilcoxon(wilcoxon, g, np.array(du)))
                out["tests"][b][subset] = rows
                out["tests_users"][b][subset] = rows_u
        out["first_minute_turns"] = {
            b: {
                "experts_lower_and_p_below_0.01_at_every_point": all(
                    (
                        row["mean_diff_m"] is not None
                        and row["mean_diff_m"] < 0
                        and row["p"] is not None
                        and row["p"] < 0.01
                    )
                    for row in out["tests"][b]["turns"]
                    if 0 < row["minutes"] <= 1.0 + 1e-9
                )
            }
            for b in out["tests"]
        }
        if results and results[0].expert_weights:
            out["expert_weights_first_user"] = {
                "user": results[0].user,
                "per_update": results[0].expert_weights,
            }
    return out


def _clean(v: tuple[float, float]) -> tuple[float | None, float | None]:
    return tuple(None if not math.isfinite(x) else x for x in v)  # type: ignore[return-value]


def _wilcoxon(fn: Any, minutes: float, d: np.ndarray) -> dict[str, Any]:
    """The paired test of differences ``d``: mean, its 95% t-interval ``ci95_m`` and the
    Wilcoxon signed-rank p."""
    from pingnav.experiments.stats import t_half_width95

    row: dict[str, Any] = {"minutes": minutes, "n": len(d)}
    row["mean_diff_m"] = float(d.mean()) if len(d) else None
    row["ci95_m"] = None
    if len(d) >= 2:
        half = t_half_width95(d)
        row["ci95_m"] = [float(d.mean()) - half, float(d.mean()) + half]
    if len(d) < 2 or not np.any(d != 0):
        row["p"] = None
        return row
    try:
        row["p"] = float(fn(d).pvalue)
    except ValueError:
        row["p"] = None
    return row


def _converge(pts: list[dict[str, Any]]) -> float | None:
    vals = [p["epe_m"] for p in pts]
    if not vals or vals[-1] is None:
        return None
    final = vals[-1]
    for i, p in enumerate(pts):
        if all(v is not None and abs(v - final) <= 0.05 * final for v in vals[i:]):
            return float(p["minutes"])
    return None


# ---------------------------------------------------------------------------- outputs
def write_outputs(m: dict[str, Any], cfg: AdaptationConfig, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", plain(cfg, nan_as_none=True))
    for k in m["curves"][next(iter(m["curves"]))]:
        write_with(out / f"adaptation_{k}s.png", _plotter(adaptation_figure, m, k))
        write_with(out / f"per_user_{k}s.png", _plotter(per_user_figure, m, k))
    write_text_atomic(out / "report.md", adaptation_report(m))
    write_json_atomic(out / "metrics.json", plain(m, nan_as_none=True))


def _plotter(
    fn: Callable[[dict[str, Any], str, Path], None], m: dict[str, Any], k: str
) -> Callable[[Path], None]:
    def draw(p: Path) -> None:
        fn(m, k, p)

    return draw
