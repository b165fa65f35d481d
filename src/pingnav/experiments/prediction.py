"""The long-term prediction benchmark (paper appendix, "Additional Model Evaluation").

Every model of :data:`~pingnav.dynamics.base.MODEL_NAMES` (or those asked for) is trained
and tested per fold, and rolled out from every window of the test data
(:mod:`pingnav.dynamics.evaluate`) for each horizon.

Protocols:

- ``loo`` (leave one user out; the cohort, WeAllWalk, any dataset with user ids): each
  user in turn is the test user, the models learn from all the others. Windows observe
  ``history_s`` (10 s) and start every ``stride_s`` (1 s); horizons 5, 10 and 20 s.
- ``standard`` (ETH/UCY only): leave one scene out as in Social-GAN, Trajectron++ and
  AgentFormer: scene ``eth`` tests on biwi_eth, ``hotel`` on biwi_hotel, ``zara1`` /
  ``zara2`` on crowds_zara01 / 02, ``univ`` on students001 + students003; the models learn
  from the ``_train`` and ``_val`` files of every other sequence. 8 positions observed
  (7 steps), 12 predicted (4.8 s) at the native 0.4 s, every window of 20 frames.

``metrics.json``:

- ``results[model][horizon_s][subset]`` with ``ade_m``, ``epe_m``, ``heading_err_deg``,
  ``n_windows``: pooled over the windows of all folds; ``horizon_s`` as a string
  (``"20"``; ``"4.8"`` for the standard protocol); ``subset`` ``all`` or ``turns``;
- ``per_fold[fold][model][horizon_s]``: the same per test user (or scene), ``all`` only;
- ``fit[model]``: training seconds per fold and the last training loss;
- ``findings``: the paper's comparison (LSTM on s_hat^H vs on s_dot^H at the longest
  horizon, and against constant velocity and the Kalman filter) where those models ran;
- ``published`` (standard protocol): the published ETH/UCY figures and, per scene, the
  measured constant-velocity gap to them;
- ``dataset``, ``config``, ``seeds``, ``seconds``.

Also written: ``config.json``, ``table.md``, ``report.md``, ``prediction_error.png`` (error
vs horizon per model, the paper's figure).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.dynamics.base import MODEL_NAMES, make_model
from pingnav.dynamics.evaluate import WindowErrors, Windows, make_windows, window_errors
from pingnav.dynamics.spec import FeatureSpec, ModelError, SurroundingsEncoder
from pingnav.dynamics.transitions import TransitionSet
from pingnav.errors import PingnavError
from pingnav.experiments.contract import Progress
from pingnav.experiments.datasets import DataSource
from pingnav.experiments.runner import FoldRunner, LocalRunner
from pingnav.fsio import plain, write_json_atomic, write_text_atomic, write_with
from pingnav.report.text import fmt, markdown_table

PROTOCOLS = ("loo", "standard")
PAPER_EPE20_M = {"lstm_velocity": 10.5, "lstm_reparam": 9.1}
"""The paper's 20 s end-point errors (appendix): LSTM on s_dot^H vs on s_hat^H."""
PUBLISHED_ETHUCY: dict[str, Any] = {
    "source": "../shared/data/README.md: constant velocity from Schoeller et al. 2020 "
    "(recomputed on these files), the rest from Social-GAN's table (Gupta et al. 2018) and "
    "Social-STGCNN (Mohamed et al. 2020); ADE/FDE in m, 8 observed, 12 predicted",
    "constant_velocity": {
        "eth": [1.08, 2.28],
        "hotel": [0.32, 0.61],
        "univ": [0.52, 1.17],
        "zara1": [0.43, 0.95],
        "zara2": [0.32, 0.72],
        "mean": [0.53, 1.15],
    },
    "others_mean": {
        "Linear": [0.79, 1.59],
        "S-LSTM": [0.72, 1.54],
        "S-GAN-P": [0.61, 1.21],
        "Social-STGCNN": [0.44, 0.75],
    },
}


class PredictionError(PingnavError):
    """The prediction benchmark cannot run as asked."""


@dataclass(frozen=True)
class PredictionConfig:
    """Everything that decides the prediction benchmark's result."""

    models: tuple[str, ...] = MODEL_NAMES
    """Models to benchmark (names of :data:`~pingnav.dynamics.base.MODEL_NAMES`)."""
    protocol: str = "loo"
    """``loo`` (leave one user out) or ``standard`` (ETH/UCY leave one scene out)."""
    horizons_s: tuple[float, ...] = (5.0, 10.0, 20.0)
    """Prediction horizons [s] (the standard protocol uses 4.8 s)."""
    history_s: float = 10.0
    """Observed time before each window [s] (the standard protocol: 7 steps)."""
    stride_s: float = 1.0
    """Time between window starts [s] (the standard protocol: every step)."""
    dt_s: float = 0.5
    """Model step [s] (the standard protocol: the native 0.4 s)."""
    surroundings: str = "auto"
    """Model surroundings: ``auto`` (obstacle bins where the data has a map, else none)."""
    lstm_layers: int = 1
    """LSTM layers of both LSTMs (the same size for a fair reparam/velocity comparison)."""
    lstm_hidden: int = 50
    """LSTM units per layer."""
    lstm_updates: int = 1500
    """SGD updates per LSTM fit."""
    lstm_lr: float | None = None
    """SGD learning rate of the LSTM fits (None: the LSTM's default,
    :attr:`pingnav.dynamics.lstm.LSTMConfig.lr`)."""
    max_folds: int | None = None
    """Run only the first folds (for quick runs)."""
    seed: int = 0
    """Root seed: model seeds derive from it, the fold and the model."""
    workers: int = 2
    """Folds run in parallel processes."""

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise PredictionError(f"protocol must be one of {', '.join(PROTOCOLS)}")
        bad = [m for m in self.models if m not in MODEL_NAMES]
        if bad or not self.models:
            raise PredictionError(
                f"unknown model(s) {', '.join(bad) or '(none given)'}; "
                f"known: {', '.join(MODEL_NAMES)}"
            )
        if not self.horizons_s or min(self.horizons_s) <= 0:
            raise PredictionError("horizons must be positive")
        if self.workers < 1:
            raise PredictionError("workers must be at least 1")
        if min(self.lstm_layers, self.lstm_hidden, self.lstm_updates) < 1:
            raise PredictionError("LSTM layers, hidden units and updates must be at least 1")
        if self.lstm_lr is not None and not self.lstm_lr > 0:
            raise PredictionError("the LSTM learning rate must be positive")

    @staticmethod
    def standard() -> PredictionConfig:
        """The ETH/UCY standard protocol."""
        return PredictionConfig(
            protocol="standard", horizons_s=(4.8,), history_s=2.8, stride_s=0.4, dt_s=0.4
        )

    def quick(self) -> PredictionConfig:
        """Few folds and updates (tests, CI)."""
        return replace(self, lstm_updates=min(self.lstm_updates, 100), max_folds=2)

    def steps(self, seconds: float) -> int:
        return max(1, round(seconds / self.dt_s))


def hkey(h: float) -> str:
    """A horizon as a metrics key: ``"20"``, ``"4.8"``."""
    return f"{h:g}"


# ---------------------------------------------------------------------------- folds
@dataclass
class FoldTask:
    """One fold: learn on ``train``, test on ``test`` (picklable for worker processes)."""

    name: str
    index: int
    train: TransitionSet
    test: TransitionSet
    plan: FloorPlan | None
    config: PredictionConfig


@dataclass
class FoldResult:
    name: str
    errors: dict[str, dict[str, WindowErrors]] = field(default_factory=dict)
    fit: dict[str, dict[str, Any]] = field(default_factory=dict)
    seeds: dict[str, int] = field(default_factory=dict)


def model_seed(root: int, fold: int, model: str) -> int:
    ss = np.random.SeedSequence([root, fold, MODEL_NAMES.index(model)])
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


def run_fold(task: FoldTask) -> FoldResult:
    """Fit every model on the fold's training data and score it on its test windows."""
    cfg = task.config
    spec = task.train.spec
    enc = SurroundingsEncoder(task.plan, spec) if spec.n_features else None
    res = FoldResult(task.name)
    windows: dict[str, Windows | None] = {}
    for h in cfg.horizons_s:
        try:
            windows[hkey(h)] = make_windows(
                task.test, cfg.steps(cfg.history_s), cfg.steps(h), cfg.steps(cfg.stride_s)
            )
        except ModelError:  # this fold's test data is too short for this horizon
            windows[hkey(h)] = None
    for name in cfg.models:
        conf: dict[str, Any] = {}
        if name.startswith("lstm"):
            seed = model_seed(cfg.seed, task.index, name)
            res.seeds[name] = seed
            conf = dict(
                layers=cfg.lstm_layers,
                hidden=cfg.lstm_hidden,
                n_updates=cfg.lstm_updates,
                seed=seed,
            )
            if cfg.lstm_lr is not None:
                conf["lr"] = cfg.lstm_lr
        model = make_model(name, spec, **conf)
        res.fit[name] = model.fit(task.train)
        res.errors[name] = {
            k: _no_windows() if w is None else window_errors(model, w, enc)
            for k, w in windows.items()
        }
    return res


def folds_loo(ts: TransitionSet, plan: FloorPlan | None, cfg: PredictionConfig) -> list[FoldTask]:
    users = ts.users
    if len(users) < 2:
        raise PredictionError(
            f"leave one user out needs two users or more; {ts.dataset_name or 'the data'} has "
            f"{len(users)}"
        )
    tasks = []
    for i, u in enumerate(users):
        train = ts.of_users([v for v in users if v != u])
        test = ts.of_users([u])
        tasks.append(FoldTask(u, i, train, test, plan, cfg))
    return tasks


def folds_standard(ts: TransitionSet, cfg: PredictionConfig) -> list[FoldTask]:
    from pingnav.data.importers import ethucy_splits

    stems = {s.route_id for s in ts.segments}
    tasks = []
    for i, (scene, split) in enumerate(ethucy_splits().items()):
        test_files = set(split["test"])
        learn_files = set(split["train"]) | set(split["val"])
        missing = sorted((test_files | learn_files) - stems)
        if missing:
            raise PredictionError(
                f"the standard protocol needs the ETH/UCY files {', '.join(missing)}, "
                "which this dataset lacks",
                item=f"scene {scene}",
            )
        train = ts.where(lambda s, f=learn_files: s.route_id in f)  # type: ignore[misc]
        test = ts.where(lambda s, f=test_files: s.route_id in f)  # type: ignore[misc]
        tasks.append(FoldTask(scene, i, train, test, None, cfg))
    return tasks


# ---------------------------------------------------------------------------- experiment
def run_prediction(
    ts: TransitionSet,
    plan: FloorPlan | None,
    cfg: PredictionConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Callable[[int, int], None] | None = None,
    dataset_info: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the benchmark on ``ts`` (built with the config's spec) and write the outputs."""
    t0 = time.perf_counter()
    tasks = folds_standard(ts, cfg) if cfg.protocol == "standard" else folds_loo(ts, plan, cfg)
    if cfg.max_folds is not None:
        tasks = tasks[: cfg.max_folds]
    # fail early, in this process, when no window of the shortest horizon fits anywhere
    tests = TransitionSet(
        ts.spec, [s for t in tasks for s in t.test.segments], ts.pose_source, ts.dataset_name
    )
    make_windows(
        tests, cfg.steps(cfg.history_s), cfg.steps(min(cfg.horizons_s)), cfg.steps(cfg.stride_s)
    )
    runner = runner or LocalRunner(cfg.workers)
    results = runner.map(run_fold, tasks, progress=progress)
    metrics = _metrics(results, cfg, ts, dataset_info or {})
    metrics["seconds"] = round(time.perf_counter() - t0, 2)
    write_outputs(metrics, cfg, Path(out_dir))
    return metrics


@dataclass(frozen=True)
class PredictionExperiment:
    """The prediction benchmark as one experiment: its data and its settings."""

    data: DataSource = field(default_factory=DataSource)
    """The dataset (``cohort``, ``weallwalk``, ``ethucy`` or a dataset folder)."""
    prediction: PredictionConfig = field(default_factory=PredictionConfig)
    """The benchmark's settings (models, protocol, horizons, training)."""


def run(
    config: PredictionExperiment,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Load ``config.data``, run :func:`run_prediction` on it into ``out_dir`` and write
    ``config.json`` (the settings, as :func:`run_prediction` writes them, and ``data``);
    returns the metrics. ``progress("", done, total)``: the folds."""
    from pingnav.dynamics.transitions import build_transitions

    ds, plan, info = config.data.load()
    ts = build_transitions(ds, spec_for(config.prediction, plan is not None), plan)
    tick = None if progress is None else (lambda d, n: progress("", d, n))
    m = run_prediction(
        ts, plan, config.prediction, out_dir, runner=runner, progress=tick, dataset_info=info
    )
    settings = plain(config.prediction, nan_as_none=True)
    write_json_atomic(Path(out_dir) / "config.json", {**settings, "data": plain(config.data)})
    return m


def _metrics(
    results: Sequence[FoldResult],
    cfg: PredictionConfig,
    ts: TransitionSet,
    info: dict[str, Any],
) -> dict[str, Any]:
    keys = [hkey(h) for h in cfg.horizons_s]
    out: dict[str, Any] = {
        "dataset": {
            "name": ts.dataset_name,
            "n_users": len(ts.users),
            "n_steps": ts.n_steps,
            "hours": round(ts.n_steps * ts.spec.dt_s / 3600.0, 3),
            "pose_source": ts.pose_source,
            "surroundings": ts.spec.surroundings,
            **info,
        },
        "protocol": cfg.protocol,
        "config": plain(cfg, nan_as_none=True),
        "folds": [r.name for r in results],
        "results": {},
        "per_fold": {},
        "fit": {},
        "seeds": {r.name: r.seeds for r in results},
    }
    for m in cfg.models:
        out["results"][m] = {}
        for k in keys:
            pooled = _concat([r.errors[m][k] for r in results])
            out["results"][m][k] = pooled.summaries()
        out["fit"][m] = {
            "seconds": {r.name: round(float(r.fit[m].get("seconds", 0.0)), 3) for r in results},
            "loss_last": {
                r.name: r.fit[m].get("loss_last") for r in results if "loss_last" in r.fit[m]
            },
        }
    for r in results:
        out["per_fold"][r.name] = {
            m: {k: r.errors[m][k].summary() for k in keys} for m in cfg.models
        }
    out["findings"] = _findings(out["results"], keys[-1])
    if cfg.protocol == "standard":
        out["published"] = _published(out)
    return out


def _no_windows() -> WindowErrors:
    e = np.zeros(0)
    return WindowErrors(e, e, e, np.zeros(0, dtype=bool), np.zeros(0, dtype=object))


def _concat(errs: Sequence[WindowErrors]) -> WindowErrors:
    return WindowErrors(
        *(
            np.concatenate([getattr(e, f) for e in errs])
            for f in ("ade_m", "epe_m", "heading_err_deg", "turn", "user")
        )
    )


def _findings(results: dict[str, Any], key: str) -> dict[str, Any]:
    def epe(m: str, subset: str = "all") -> float | None:
        r = results.get(m, {}).get(key, {}).get(subset, {})
        v = r.get("epe_m")
        return None if v is None else float(v)

    f: dict[str, Any] = {"horizon_s": key}
    rep, vel = epe("lstm_reparam"), epe("lstm_velocity")
    if rep is not None and vel is not None:
        f["reparam_vs_velocity"] = {
            "lstm_reparam_epe_m": rep,
            "lstm_velocity_epe_m": vel,
            "change": (rep - vel) / vel if vel else None,
            "reparam_better": rep < vel,
            "paper": {
                "horizon_s": "20",
                **{f"{k}_epe_m": v for k, v in PAPER_EPE20_M.items()},
                "change": (PAPER_EPE20_M["lstm_reparam"] - PAPER_EPE20_M["lstm_velocity"])
                / PAPER_EPE20_M["lstm_velocity"],
            },
        }
    for base in ("constant_velocity", "kalman", "linear"):
        b = epe(base)
        if rep is not None and b is not None:
            f[f"reparam_vs_{base}"] = {
                "lstm_reparam_epe_m": rep,
                f"{base}_epe_m": b,
                "change": (rep - b) / b if b else None,
                "reparam_better": rep < b,
            }
    return f


def _published(m: dict[str, Any]) -> dict[str, Any]:
    pub = PUBLISHED_ETHUCY
    out: dict[str, Any] = {**pub, "measured_constant_velocity": {}}
    if "constant_velocity" not in m["results"]:
        return out
    rows = {}
    for scene, per in m["per_fold"].items():
        r = per["constant_velocity"]["4.8"]
        ref = pub["constant_velocity"].get(scene)
        rows[scene] = {
            "ade_m": r["ade_m"],
            "fde_m": r["epe_m"],
            "published": ref,
            "gap": None if ref is None else [r["ade_m"] - ref[0], r["epe_m"] - ref[1]],
        }
    if len(rows) == 5:  # the published mean is the mean over the five scenes
        ade = float(np.mean([v["ade_m"] for v in rows.values()]))
        fde = float(np.mean([v["fde_m"] for v in rows.values()]))
        ref = pub["constant_velocity"]["mean"]
        rows["mean"] = {
            "ade_m": ade,
            "fde_m": fde,
            "published": ref,
            "gap": [ade - ref[0], fde - ref[1]],
            "reproduced_within_0.02": abs(ade - ref[0]) <= 0.02 and abs(fde - ref[1]) <= 0.02,
        }
    out["measured_constant_velocity"] = rows
    out["scene_means"] = {
        model: [
            float(np.mean([per[model]["4.8"]["ade_m"] for per in m["per_fold"].values()])),
            float(np.mean([per[model]["4.8"]["epe_m"] for per in m["per_fold"].values()])),
        ]
        for model in m["results"]
    }
    return out


# ---------------------------------------------------------------------------- outputs
def write_outputs(metrics: dict[str, Any], cfg: PredictionConfig, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", plain(cfg, nan_as_none=True))
    table = _table(metrics)
    write_text_atomic(out / "table.md", table)
    write_text_atomic(out / "report.md", _report(metrics, table))
    write_with(out / "prediction_error.png", lambda p: _figure(metrics, p))
    write_json_atomic(out / "metrics.json", plain(metrics, nan_as_none=True))


def _table(m: dict[str, Any]) -> str:
    keys = list(next(iter(m["results"].values())).keys())
    lines = []
    for subset in ("all", "turns"):
        lines.append(f"**{subset} windows** (ADE / EPE m, heading error deg)\n")
        rows = [
            [
                model,
                *(
                    f"{fmt(per[k][subset]['ade_m'])} / {fmt(per[k][subset]['epe_m'])}, "
                    f"{fmt(per[k][subset]['heading_err_deg'], 1)} deg "
                    f"(n={per[k][subset]['n_windows']})"
                    for k in keys
                ),
            ]
            for model, per in m["results"].items()
        ]
        lines += markdown_table(["model", *(f"{k} s" for k in keys)], rows)
        lines.append("")
    return "\n".join(lines)


def _pair(v: Any) -> str:
    """A table cell: an ``(ADE, FDE)`` pair as ``a.aa / f.ff``, anything else as text."""
    return f"{v[0]:.2f} / {v[1]:.2f}" if isinstance(v, (list, tuple)) else str(v)


def _report(m: dict[str, Any], table: str) -> str:
    d = m["dataset"]
    parts = [
        f"# Prediction benchmark: {d['name']}",
        "",
        f"Protocol `{m['protocol']}`, folds: {', '.join(m['folds'])}. {d['n_users']} users, "
        f"{d['hours']} h of steps, poses: {d['pose_source']}, surroundings: {d['surroundings']}.",
        "",
        table,
    ]
    f = m["findings"]
    if "reparam_vs_velocity" in f:
        r = f["reparam_vs_velocity"]
        parts += [
            f"## The paper's finding at {f['horizon_s']} s",
            "",
            f"EPE: LSTM on s_hat^H {r['lstm_reparam_epe_m']:.2f} m vs on s_dot^H "
            f"{r['lstm_velocity_epe_m']:.2f} m ({100 * r['change']:+.1f}%); paper: 9.1 vs "
            f"10.5 m ({100 * r['paper']['change']:+.1f}%).",
            "",
        ]
    for base in ("constant_velocity", "kalman", "linear"):
        if f"reparam_vs_{base}" in f:
            r = f[f"reparam_vs_{base}"]
            parts.append(
                f"- vs {base}: {r['lstm_reparam_epe_m']:.2f} vs {r[f'{base}_epe_m']:.2f} m "
                f"({100 * r['change']:+.1f}%)"
            )
    if "published" in m:
        p = m["published"]
        parts += ["", "## ETH/UCY against the published figures (ADE / FDE m)", ""]
        scenes = [
            [
                scene,
                f"{r['ade_m']:.3f} / {r['fde_m']:.3f}",
                "-"
                if r["published"] is None
                else f"{r['published'][0]:.2f} / {r['published'][1]:.2f}",
                "-" if r["gap"] is None else f"{r['gap'][0]:+.3f} / {r['gap'][1]:+.3f}",
            ]
            for scene, r in p["measured_constant_velocity"].items()
        ]
        parts += markdown_table(["scene", "measured CV", "published CV", "gap"], scenes)
        means = [[f"pingnav {k}", ade_fde] for k, ade_fde in p.get("scene_means", {}).items()]
        means += [[f"{k} (published)", ade_fde] for k, ade_fde in p["others_mean"].items()]
        parts += ["", *markdown_table(["model (mean over scenes)", "ADE / FDE m"], means, _pair)]
    parts += ["", f"Took {m.get('seconds', 0)} s.", ""]
    return "\n".join(parts)


def _figure(m: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(next(iter(m["results"].values())).keys())
    hs = [float(k) for k in keys]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    panels = [
        ("epe_m", "all", "EPE, all events [m]"),
        ("epe_m", "turns", "EPE, turn events [m]"),
        ("heading_err_deg", "all", "end-point heading error [deg]"),
    ]
    for ax, (metric, subset, title) in zip(axes, panels, strict=True):
        for model, per in m["results"].items():
            ys = [per[k][subset][metric] for k in keys]
            ax.plot(hs, [np.nan if y is None else y for y in ys], marker="o", label=model)
        ax.set_xlabel("prediction horizon [s]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Long-term prediction: {m['dataset']['name']} ({m['protocol']})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def spec_for(cfg: PredictionConfig, has_map: bool) -> FeatureSpec:
    """The models' feature spec for a dataset with or without a map."""
    s = cfg.surroundings
    if s == "auto":
        s = "obstacles" if has_map else "none"
    if s != "none" and not has_map:
        raise ModelError(f"surroundings={s!r} needs a map; the dataset has none")
    return FeatureSpec(dt_s=cfg.dt_s, surroundings=s)
