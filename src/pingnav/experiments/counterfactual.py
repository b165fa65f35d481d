"""The counterfactual prediction check: does a model know what another instruction does?

A model can predict walks recorded under NavCog's rules well and still be useless for
planning, if it has never seen what a different instruction, or the same one at another
time, does to a walker. This check asks that question directly (the planning issue's
``pingnav benchmark counterfactual``; docs/planning.md):

1. Held-out walkers (the wide population, seed ``seed``: a validation seed, 1000 and up)
   walk their route under NavCog's rules; every word the rules speak is recorded with
   the time the rules asked for it.
2. For ``events_per_walk`` of those words (spread over the walk, each on an MPC leg:
   after the first 30 s, not within 5 m of a floor change), edits: the word said
   ``shift_s`` earlier or later (``-3 .. +3`` s), dropped, or replaced by another word of
   the planner's vocabulary (drawn from the check's own stream); and, for each word of
   ``insert_words`` (none by default; for example ``slight_left`` and ``slight_right``,
   heading corrections the rules would not give), that word inserted ``insert_after_s``
   after the edited word, the rules' own words unchanged.
3. **True change**: the walk is copied at the edit's start ``t0`` (walker, sensors,
   localizer, rules and speech as they are, *the same noise streams*, so the unedited
   copy is the recorded walk) and walked ``horizon_s`` on, once as recorded and once
   edited; the return of each is the planner's (:class:`~pingnav.mdp.reward.RouteReward`
   on the true poses every 0.5 s, discounted by the MPC's ``gamma``, 0 after arriving).
4. **Predicted change**: the model, warmed up on the last ``history_steps`` estimates
   before ``t0`` and the words given there (as the PING agent does), rolls out the word
   sequence each copy actually heard (per 0.5 s step), and the same reward scores the
   predicted poses from the estimate's next waypoint.
5. Per model, the Spearman rank correlation of the predicted against the true changes
   over all edits (a model whose prediction does not change with the words ranks
   nothing: its correlation is 0 by definition here), with a 95% interval (Fisher's z,
   standard error ``1.06 / sqrt(n - 3)``), over all edits and per kind of edit
   (``by_kind``: shift, drop, replace, insert).

Models: ``constant_velocity`` (ignores instructions: the floor), ``agnostic`` (the
person-agnostic LSTM the ``mpc_agnostic`` policy plans with), ``experts`` (the PING
agent's weighted experts as a new user starts with them, not yet adapted), and
``oracle``: the walker's true simulator, copies of the walk with fresh noise
(``oracle_replicates`` per sequence, common random numbers), the bound of any model.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.errors import PingnavError
from pingnav.experiments.contract import Progress
from pingnav.experiments.navigation import NavigationConfig
from pingnav.experiments.runner import FoldRunner, LocalRunner
from pingnav.mdp.vocabulary import (
    FLOOR_CHANGE_INDEX,
    PLANNER_VOCABULARY,
    SILENCE_INDEX,
    check_extra_words,
    index_of,
    nearest_index,
)

__all__ = [
    "MODELS",
    "CounterfactualConfig",
    "CounterfactualError",
    "Edit",
    "rank_correlation",
    "run",
]

MODELS = ("constant_velocity", "agnostic", "experts", "oracle")
"""The models the check scores (see the module docstring)."""


class CounterfactualError(PingnavError):
    """A counterfactual check that cannot run as configured."""


@dataclass(frozen=True)
class CounterfactualConfig:
    """Everything that decides the check's result."""

    walkers: int = 24
    """Held-out walkers (the routes in turn)."""
    seed: int = 1000
    """Root seed of the walkers and of the edits (a validation seed: never 0)."""
    events_per_walk: int = 3
    """Words of each walk that are edited (spread over the walk)."""
    shifts_s: tuple[float, ...] = (-3.0, -2.0, -1.0, 1.0, 2.0, 3.0)
    """Shifts of a word [s] (negative: said earlier)."""
    drop: bool = True
    """Also drop each word."""
    replace_word: bool = True
    """Also replace each word by another of the planner's vocabulary."""
    insert_words: tuple[str, ...] = ()
    """Words (:data:`~pingnav.mdp.vocabulary.EXTRA_WORD_NAMES`) also inserted after each
    edited word, one edit per word."""
    insert_after_s: float = 4.0
    """How long after the edited word an inserted word is said [s]."""
    horizon_s: float = 20.0
    """How far both copies walk, and the models predict, from the edit's start [s]."""
    models: tuple[str, ...] = MODELS
    """Models to score (:data:`MODELS`)."""
    oracle_replicates: int = 2
    """Fresh-noise copies per sequence of the ``oracle`` model."""
    navigation: NavigationConfig = field(
        default_factory=lambda: NavigationConfig(policies=("mpc_agnostic", "ping"))
    )
    """Where the walkers walk and how the models are trained (its ``seed`` is replaced by
    this config's; ``trials`` and ``policies`` are not used)."""
    workers: int = 2
    """Walkers checked in parallel processes."""

    def __post_init__(self) -> None:
        bad = [m for m in self.models if m not in MODELS]
        if bad or not self.models:
            raise CounterfactualError(
                f"unknown models {', '.join(bad) or '(none)'}; known: {', '.join(MODELS)}"
            )
        if self.walkers < 1 or self.events_per_walk < 1:
            raise CounterfactualError("walkers and events_per_walk must be at least 1")
        if self.horizon_s < 1.0:
            raise CounterfactualError("horizon_s must be at least 1 s")
        if self.oracle_replicates < 1:
            raise CounterfactualError("oracle_replicates must be at least 1")
        if not self.insert_after_s > 0.0:
            raise CounterfactualError("insert_after_s must be above 0 s")
        try:
            check_extra_words(self.insert_words)
        except ValueError as exc:
            raise CounterfactualError(str(exc).replace("extra_words", "insert_words")) from None

    def walk_config(self) -> NavigationConfig:
        """The navigation config the walkers are drawn with."""
        return replace(self.navigation, seed=self.seed, trials=self.walkers)


@dataclass(frozen=True)
class Edit:
    """One change to a recorded walk's words: ``kind`` ``shift`` (by ``shift_s``),
    ``drop`` or ``replace`` (by vocabulary entry ``replacement``) of the word ``word``
    (vocabulary index) that the rules asked for at ``t_word_s``; or ``insert``: the word
    ``word``, which the rules did not ask for, said at ``t_word_s``."""

    kind: str
    word: int
    t_word_s: float
    shift_s: float = 0.0
    replacement: int = 0

    @property
    def t0_s(self) -> float:
        """When the edited walk starts to differ (the copies' start)."""
        return self.t_word_s + min(self.shift_s, 0.0)

    def label(self) -> str:
        if self.kind == "shift":
            return f"shift {self.shift_s:+.0f} s"
        if self.kind == "insert":
            return f"insert {PLANNER_VOCABULARY[self.word].type.value}"
        return self.kind


class _Edited:
    """NavCog's rules with one :class:`Edit` applied: the edited word is held back (and
    said later, replaced or not at all), or said early with the rules' own later
    utterance of it dropped."""

    def __init__(self, edit: Edit | None, instruction: Any) -> None:
        self.edit = edit
        self.instruction = instruction
        self.suppressed = False
        self.say_at: float | None = None
        if edit is not None and edit.kind == "shift" and edit.shift_s > 0:
            self.say_at = edit.t_word_s + edit.shift_s

    def filter(self, t_s: float, out: list[Any]) -> list[Any]:
        e = self.edit
        if e is None:
            return out
        res = []
        if e.kind == "shift" and e.shift_s < 0 and abs(t_s - e.t0_s) < 1e-6:
            res.append(self.instruction)  # said early: now
        if e.kind == "insert":
            if abs(t_s - e.t0_s) < 1e-6:
                return [*out, PLANNER_VOCABULARY[e.word]]
            return out
        for ins in out:
            if (
                not self.suppressed
                and not ins.is_vibration
                and nearest_index(ins) == e.word
                and t_s <= e.t_word_s + 1.0 + 1e-6
            ):
                self.suppressed = True
                if e.kind == "replace":
                    res.append(PLANNER_VOCABULARY[e.replacement])
                continue
            res.append(ins)
        if self.say_at is not None and t_s + 1e-6 >= self.say_at:
            res.append(self.instruction)
            self.say_at = None
        return res


@dataclass(frozen=True)
class _Task:
    index: int
    config: CounterfactualConfig
    models: dict[str, Any]


def _walk_until(walk: Any, until_s: float) -> bool:
    """Walk ``walk`` under its own rules until ``until_s``; False when it ended first."""
    while walk.t_s + 1e-6 < until_s:
        obs = walk.begin()
        if obs is None:
            return False
        walk.advance(walk.policy.act(obs))
    return True


def _continue(
    walk: Any, edited: _Edited, n_steps: int, reward: Any, k: int, gamma: float
) -> tuple[float, np.ndarray]:
    """Walk a copy ``n_steps`` decision steps (0.5 s) on: its discounted return on the true
    poses and the vocabulary index heard in each step."""
    every = max(1, round(0.5 / walk.config.dt_s))
    ret, heard = 0.0, np.zeros(n_steps, dtype=np.int64)
    arrived = False
    for j in range(n_steps):
        for _ in range(every):
            obs = walk.begin()
            if obs is None:
                arrived = True
                break
            out = edited.filter(obs.t_s, walk.policy.act(obs))
            n_before = len(walk.events)
            walk.advance(out)
            spoken = [
                e.instruction for e in walk.events[n_before:] if not e.instruction.is_vibration
            ]
            if spoken and heard[j] == 0:
                heard[j] = nearest_index(spoken[0])
        if arrived:
            break
        p = walk.pose
        r, k = reward.step(p.x, p.y, p.heading_rad, p.floor, k)
        ret += (gamma**j) * (0.0 if walk.at_goal(p) else r)
    return ret, heard


def _walk_words(cfg: CounterfactualConfig, index: int) -> tuple[list[tuple[float, Any]], Any]:
    """The recorded walk of walker ``index``: the words the rules asked for (time, word)
    and the walk's log."""
    from pingnav.experiments.navigation import new_walk, trial_route

    nav = cfg.walk_config()
    walk, _ = new_walk(index, "navcog", nav, {}, trial_route(nav, index))
    words: list[tuple[float, Any]] = []
    while (obs := walk.begin()) is not None:
        out = walk.policy.act(obs)
        words += [(obs.t_s, i) for i in out if not i.is_vibration]
        walk.advance(out)
    return words, walk


def _choose_edits(
    cfg: CounterfactualConfig, words: list[tuple[float, Any]], rng: np.random.Generator
) -> list[tuple[Edit, Any]]:
    """The edits of a walk's words: ``events_per_walk`` words spread over the walk (after
    its first 33 s, when MPC would plan; not silence or the floor change), each shifted,
    dropped and replaced as the config says."""
    cands = [
        (t, w)
        for t, w in words
        if nearest_index(w) not in (SILENCE_INDEX, FLOOR_CHANGE_INDEX) and t >= 33.0
    ]
    if not cands:
        return []
    picks = np.unique(np.linspace(0, len(cands) - 1, cfg.events_per_walk).round().astype(int))
    edits: list[tuple[Edit, Any]] = []
    for p in picks:
        t, w = cands[int(p)]
        k = nearest_index(w)
        for s in cfg.shifts_s:
            edits.append((Edit("shift", k, t, shift_s=float(s)), w))
        if cfg.drop:
            edits.append((Edit("drop", k, t), w))
        if cfg.replace_word:
            others = [i for i in range(1, len(PLANNER_VOCABULARY)) if i != k]
            edits.append((Edit("replace", k, t, replacement=int(rng.choice(others))), w))
        t_in = _on_tick(t + cfg.insert_after_s)
        for name in cfg.insert_words:
            j = index_of(name)
            edits.append((Edit("insert", j, t_in), PLANNER_VOCABULARY[j]))
    return edits


def _on_tick(t_s: float) -> float:
    """``t_s`` on the walks' tick grid (the times a walk observes)."""
    from pingnav.engine.walk import WalkConfig

    dt = WalkConfig().dt_s
    return round(round(t_s / dt) * dt, 6)


def _check_walker(task: _Task) -> list[dict[str, Any]]:
    """Every edit of one walker: true and predicted changes of return."""
    from pingnav.dynamics.rollout import History, warm_start
    from pingnav.experiments.navigation import new_walk, trial_route
    from pingnav.mdp.reward import RouteReward
    from pingnav.planning.mpc import MPCConfig

    cfg, i = task.config, task.index
    nav = cfg.walk_config()
    words, recorded = _walk_words(cfg, i)
    route, plan = recorded.route, recorded.plan
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, i, 7]))
    edits = _choose_edits(cfg, words, rng)
    gamma = MPCConfig().gamma
    dt = 0.5
    n_steps = max(1, round(cfg.horizon_s / dt))
    vocab = _vocab_matrix()
    predictors = _predictors(cfg, task.models, plan)
    log = recorded.log()
    est, t_log, true_log = log.est, log.t_s, log.true
    heard_log = [(ev.onset_s, ev.instruction) for ev in recorded.events]
    out: list[dict[str, Any]] = []
    by_t0: dict[float, list[tuple[Edit, Any]]] = {}
    for e, w in edits:
        by_t0.setdefault(round(e.t0_s, 6), []).append((e, w))
    cursor, _ = new_walk(i, "navcog", nav, {}, trial_route(nav, i))
    for t0 in sorted(by_t0):
        if not _walk_until(cursor, t0):
            break
        reward = RouteReward(route, plan)
        k_true = _waypoint_at(reward, true_log, t_log, t0)
        k_est = _waypoint_at(reward, est, t_log, t0)
        base = cursor.copy()
        ret0, heard0 = _continue(base, _Edited(None, None), n_steps, reward, k_true, gamma)
        hist = _history(est, t_log, heard_log, t0, dt, vocab)
        # per model: warmed up once on the history, the recorded words' predicted return
        warm: dict[str, tuple[Any, float]] = {}
        floor = -1  # hist's floor (read only where a model warmed up on it)
        if hist is not None:
            p, a, floor = hist
            h = History(p, a, np.array([p[0, 0, 2]]), np.array([floor]), None)
            for name, pred in predictors.items():
                if pred is not None:
                    cur = warm_start(pred[0], h, pred[1])
                    warm[name] = (
                        cur,
                        _predicted_return(pred, cur, vocab[heard0], reward, floor, k_est, gamma),
                    )
        for e, w in by_t0[t0]:
            twin = cursor.copy()
            ret1, heard1 = _continue(twin, _Edited(e, w), n_steps, reward, k_true, gamma)
            row: dict[str, Any] = {
                "walker": i,
                "route": trial_route(nav, i),
                "edit": e.label(),
                "kind": e.kind,
                "word": e.word,
                "t0_s": t0,
                "true_change": ret1 - ret0,
                "predicted_change": {},
            }
            for name, pred in predictors.items():
                if pred is None:  # the oracle: the walker's own simulator, fresh noise
                    row["predicted_change"][name] = _oracle_change(
                        cursor, e, w, n_steps, reward, k_true, gamma, cfg, i
                    )
                elif name not in warm:
                    row["predicted_change"][name] = None
                else:
                    cur, r0 = warm[name]
                    r1 = _predicted_return(pred, cur, vocab[heard1], reward, floor, k_est, gamma)
                    row["predicted_change"][name] = r1 - r0
            out.append(row)
    return out


def _predicted_return(
    pred: tuple[Any, Any],
    cur: Any,
    planned: np.ndarray,
    reward: Any,
    floor: int,
    next_wp: int,
    gamma: float,
) -> float:
    """The discounted return of the poses ``pred``'s model predicts from ``cur`` under the
    encoded words ``planned`` (``N x 27``), scored as MPC scores its candidates."""
    from pingnav.dynamics.rollout import rollout_from

    model, enc = pred
    q = rollout_from(model, cur, planned[None], enc).pose[:, 1:]
    rw, _ = reward.rollout_rewards(q[..., 0], q[..., 1], q[..., 2], floor, next_wp)
    return float((rw[0] * gamma ** np.arange(rw.shape[1])).sum())


def _vocab_matrix() -> np.ndarray:
    from pingnav.mdp.actions import encode_batch

    return encode_batch(list(PLANNER_VOCABULARY))


def _predictors(cfg: CounterfactualConfig, models: dict[str, Any], plan: Any) -> dict[str, Any]:
    from pingnav.dynamics.baselines import ConstantVelocity
    from pingnav.dynamics.spec import FeatureSpec, SurroundingsEncoder
    from pingnav.experiments.navigation import fresh_experts

    out: dict[str, Any] = {}
    for name in cfg.models:
        if name == "oracle":
            out[name] = None
            continue
        if name == "constant_velocity":
            model: Any = ConstantVelocity(models.get("spec", FeatureSpec()), "velocity")
        elif name == "agnostic":
            model = models["agnostic"]
        else:
            model = fresh_experts(models)
        enc = SurroundingsEncoder.shared(plan, model.spec) if model.spec.n_features else None
        out[name] = (model, enc)
    return out


def _waypoint_at(reward: Any, poses: np.ndarray, t_log: np.ndarray, t0: float) -> int:
    """The next waypoint's index at ``t0``, stepping the reward along ``poses`` every 0.5
    s from the walk's start (as the agent and the oracle track it)."""
    k = 0
    for j in range(len(t_log)):
        if t_log[j] > t0 + 1e-6:
            break
        if j % 5 == 0:
            x, y, h, f = poses[j]
            _, k = reward.step(float(x), float(y), float(h), int(f), k)
    return k


def _history(
    est: np.ndarray,
    t_log: np.ndarray,
    words: list[tuple[float, Any]],
    t0: float,
    dt: float,
    vocab: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """The last 20 estimates (every ``dt``) up to ``t0`` on ``t0``'s floor and the words
    heard at them (``words``: onset, instruction), as the PING agent warms its model up;
    None when fewer than two."""
    from pingnav.mdp.actions import ENCODING_SIZE

    j0 = int(np.searchsorted(t_log, t0 - 1e-6))
    if j0 >= len(t_log):
        return None
    every = max(1, round(dt / float(t_log[1] - t_log[0]))) if len(t_log) > 1 else 5
    idx = [j0 - every * k for k in range(20, -1, -1) if j0 - every * k >= 0]
    floor = int(est[j0, 3])
    idx = [j for j in idx if int(est[j, 3]) == floor]
    if len(idx) < 2:
        return None
    p = est[idx, :3][None].astype(float)
    acts = np.zeros((1, len(idx) - 1, ENCODING_SIZE), dtype=np.float32)
    for n, j in enumerate(idx[:-1]):
        t_a, t_b = t_log[j] - 1e-6, t_log[j] + dt - 1e-6
        said = [nearest_index(w) for t, w in words if t_a <= t < t_b and not w.is_vibration]
        acts[0, n] = vocab[said[0] if said else 0]
    return p, acts, floor


def _oracle_change(
    cursor: Any,
    e: Edit,
    w: Any,
    n_steps: int,
    reward: Any,
    k: int,
    gamma: float,
    cfg: CounterfactualConfig,
    index: int,
) -> float:
    """The change of return under fresh noise (the walker's true simulator as the
    model), averaged over ``oracle_replicates`` common-random-number pairs."""
    total = 0.0
    root = np.random.SeedSequence([cfg.seed, index, 11, round(e.t0_s * 10)])
    for s in root.spawn(cfg.oracle_replicates):
        a = cursor.copy(np.random.SeedSequence(s.entropy, spawn_key=s.spawn_key))
        b = cursor.copy(np.random.SeedSequence(s.entropy, spawn_key=s.spawn_key))
        r0, _ = _continue(a, _Edited(None, None), n_steps, reward, k, gamma)
        r1, _ = _continue(b, _Edited(e, w), n_steps, reward, k, gamma)
        total += r1 - r0
    return total / cfg.oracle_replicates


def rank_correlation(predicted: np.ndarray, true: np.ndarray) -> dict[str, Any]:
    """Spearman's rank correlation of ``predicted`` against ``true`` changes with a 95%
    interval (Fisher's z, standard error ``1.06 / sqrt(n - 3)``): ``{"spearman",
    "ci95", "n"}``. Constant predictions rank nothing: correlation 0, no interval."""
    from scipy import stats

    p, t = np.asarray(predicted, dtype=float), np.asarray(true, dtype=float)
    keep = np.isfinite(p) & np.isfinite(t)
    p, t = p[keep], t[keep]
    n = len(p)
    if n < 3 or np.ptp(p) == 0.0 or np.ptp(t) == 0.0:
        return {"spearman": 0.0, "ci95": None, "n": n}
    rho = float(stats.spearmanr(p, t).statistic)
    ci = None
    if n > 3 and abs(rho) < 1.0:
        z, se = math.atanh(rho), 1.06 / math.sqrt(n - 3)
        ci = [math.tanh(z - 1.96 * se), math.tanh(z + 1.96 * se)]
    return {"spearman": rho, "ci95": ci, "n": n}


def run(
    config: CounterfactualConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run the check (module docstring); writes ``metrics.json`` (``models[name]``:
    ``spearman``, ``ci95``, ``n``; ``by_kind[kind][name]``: the same over the edits of one
    kind; ``pairs``: every edit's true and predicted changes),
    ``config.json``, ``counterfactual.png`` and ``report.md`` into ``out_dir``."""
    from pingnav.experiments.navigation import train_models
    from pingnav.fsio import plain, write_json_atomic, write_text_atomic

    if config.seed == 0:
        raise CounterfactualError("seed 0 is the navigation evaluation's: use 1000 and up")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runner = runner or LocalRunner(config.workers)
    needs = {"agnostic": "mpc_agnostic", "experts": "ping"}
    pol = tuple(needs[m] for m in config.models if m in needs)
    models: dict[str, Any] = {}
    if pol:
        if progress:
            progress("models", 0, 1)
        models = train_models(replace(config.walk_config(), policies=pol), runner=runner)
    if progress:
        progress("walkers", 0, config.walkers)
    tasks = [_Task(i, config, models) for i in range(config.walkers)]
    pairs = [r for rs in runner.map(_check_walker, tasks) for r in rs]
    true = np.array([p["true_change"] for p in pairs], dtype=float)
    kinds = np.array([p["kind"] for p in pairs])
    per: dict[str, Any] = {}
    by_kind: dict[str, dict[str, Any]] = {k: {} for k in dict.fromkeys(kinds.tolist())}
    for m in config.models:
        pred = np.array(
            [
                np.nan if p["predicted_change"][m] is None else p["predicted_change"][m]
                for p in pairs
            ]
        )
        per[m] = rank_correlation(pred, true)
        for k in by_kind:
            by_kind[k][m] = rank_correlation(pred[kinds == k], true[kinds == k])
    metrics = {
        "models": per,
        "by_kind": by_kind,
        "n_pairs": len(pairs),
        "n_walkers": config.walkers,
        "true_change_abs_mean": float(np.abs(true).mean()) if len(true) else None,
        "true_change_nonzero": int((np.abs(true) > 1e-9).sum()),
        "pairs": pairs,
    }
    write_json_atomic(out_dir / "metrics.json", plain(metrics))
    write_json_atomic(out_dir / "config.json", plain(asdict(config)))
    _figure(pairs, config.models, out_dir / "counterfactual.png")
    write_text_atomic(out_dir / "report.md", _report(metrics, config))
    return metrics


def _figure(pairs: list[dict[str, Any]], models: tuple[str, ...], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pingnav.fsio import write_with

    fig, axes = plt.subplots(1, len(models), figsize=(3.2 * len(models), 3.0), squeeze=False)
    t = [p["true_change"] for p in pairs]
    for ax, m in zip(axes[0], models, strict=True):
        pr = [p["predicted_change"][m] for p in pairs]
        ok = [(a, b) for a, b in zip(t, pr, strict=True) if b is not None]
        ax.scatter([a for a, _ in ok], [b for _, b in ok], s=6)
        ax.set_title(m)
        ax.set_xlabel("true change of return")
    axes[0][0].set_ylabel("predicted change")
    fig.tight_layout()
    write_with(path, lambda p: fig.savefig(p, format="png", dpi=100))
    plt.close(fig)


def _report(m: dict[str, Any], cfg: CounterfactualConfig) -> str:
    from pingnav.report.text import fmt, markdown_table

    rows = []
    for name, r in m["models"].items():
        ci = r["ci95"]
        rows.append(
            [name, fmt(r["spearman"]), "-" if ci is None else f"[{ci[0]:.2f}, {ci[1]:.2f}]", r["n"]]
        )
    lines = [
        "# Counterfactual prediction check",
        "",
        f"{cfg.walkers} walkers of seed {cfg.seed}, {m['n_pairs']} edits "
        f"({m['true_change_nonzero']} changed the true return; mean |change| "
        f"{fmt(m['true_change_abs_mean'])}), horizon {cfg.horizon_s:.0f} s.",
        "",
        *markdown_table(["model", "Spearman", "95% interval", "edits"], rows),
        "",
        "By kind of edit (Spearman, edits):",
        "",
        *markdown_table(
            ["kind", *m["models"]],
            [
                [k, *(f"{fmt(r['spearman'])} ({r['n']})" for r in per.values())]
                for k, per in m["by_kind"].items()
            ],
        ),
        "",
    ]
    return "\n".join(lines)
