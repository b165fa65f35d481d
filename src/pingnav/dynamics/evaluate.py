"""Long-term prediction errors of a dynamics model over windows of a transition set.

A *window* starts at pose ``k0`` of a segment: the model sees the ``H`` steps before it
(:class:`~pingnav.dynamics.rollout.History`) and the instructions actually given from
``k0`` on, and predicts ``N`` steps. Its errors against the observed poses:

- ``ade_m``: mean distance over the ``N`` predicted poses [m];
- ``epe_m``: distance at the last one (end-point error, the paper's EPE) [m];
- ``heading_err_deg``: absolute heading difference at the last one [deg].

A window is a *turn event* when a turn instruction is given during its ``N`` steps or the
observed heading turns by at least :data:`TURN_EVENT_DEG` from its start at some pose of it
(datasets without instructions have only the second).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pingnav.dynamics.base import DynamicsModel
from pingnav.dynamics.rollout import FeaturesFn, History, rollout_from, warm_start
from pingnav.dynamics.spec import ModelError
from pingnav.dynamics.transitions import TransitionSet
from pingnav.mdp.reparam import wrap

TURN_EVENT_DEG = 45.0


@dataclass
class Windows:
    """``W`` windows of ``H`` observed and ``N`` predicted steps, batched."""

    history: History
    planned: np.ndarray  # W x N x 27
    truth: np.ndarray  # W x (N+1) x 3, from pose k0
    turn: np.ndarray  # W bool
    user: np.ndarray  # W str
    segment: np.ndarray  # W int (index into the transition set)
    k0: np.ndarray  # W int

    def __len__(self) -> int:
        return len(self.turn)

    def take(self, idx: np.ndarray | slice) -> Windows:
        h = self.history
        return Windows(
            History(
                h.pose[idx],
                h.actions[idx],
                h.beta0[idx],
                h.floor[idx],
                None if h.features is None else h.features[idx],
            ),
            self.planned[idx],
            self.truth[idx],
            self.turn[idx],
            self.user[idx],
            self.segment[idx],
            self.k0[idx],
        )


def make_windows(
    data: TransitionSet, history_steps: int, horizon_steps: int, stride_steps: int = 1
) -> Windows:
    """Every window of ``data`` with ``history_steps`` observed and ``horizon_steps``
    predicted steps, starting every ``stride_steps`` poses. Raises when there is none."""
    hh, n = int(history_steps), int(horizon_steps)
    if hh < 1 or n < 1 or stride_steps < 1:
        raise ModelError("history, horizon and stride must be at least one step")
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("pose", "act", "b0", "fl", "ft", "pl", "tr", "turn", "u", "s", "k")
    }
    for si, seg in enumerate(data.segments):
        t = seg.n_steps
        starts = np.arange(hh, t - n + 1, stride_steps)
        if len(starts) == 0:
            continue
        hist_idx = starts[:, None] + np.arange(-hh, 1)[None]
        fut_idx = starts[:, None] + np.arange(0, n + 1)[None]
        parts["pose"].append(seg.pose[hist_idx])
        parts["act"].append(seg.actions[hist_idx[:, :-1]])
        parts["b0"].append(seg.beta_in[starts - hh])
        parts["fl"].append(np.full(len(starts), seg.floor))
        parts["ft"].append(seg.features[hist_idx])
        parts["pl"].append(seg.actions[fut_idx[:, :-1]])
        truth = seg.pose[fut_idx]
        parts["tr"].append(truth)
        dh = np.abs(wrap(truth[:, :, 2] - truth[:, :1, 2]))
        turned = dh.max(axis=1) >= np.radians(TURN_EVENT_DEG)
        parts["turn"].append(turned | seg.turn_onset[fut_idx[:, :-1]].any(axis=1))
        parts["u"].append(np.full(len(starts), seg.user_id, dtype=object))
        parts["s"].append(np.full(len(starts), si))
        parts["k"].append(starts)
    if not parts["pose"]:
        longest = max((s.n_steps for s in data.segments), default=0)
        raise ModelError(
            f"no window of {hh} observed + {n} predicted steps fits: the longest segment of "
            f"{data.dataset_name or 'the data'} has {longest} steps "
            f"({longest * data.spec.dt_s:g} s)"
        )
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return Windows(
        History(cat["pose"], cat["act"], cat["b0"], cat["fl"], cat["ft"]),
        cat["pl"],
        cat["tr"],
        cat["turn"].astype(bool),
        cat["u"],
        cat["s"],
        cat["k"],
    )


@dataclass
class WindowErrors:
    """Per-window errors (``W`` each) and the windows' labels."""

    ade_m: np.ndarray
    epe_m: np.ndarray
    heading_err_deg: np.ndarray
    turn: np.ndarray
    user: np.ndarray

    def summary(self, mask: np.ndarray | None = None) -> dict[str, float | int | None]:
        m = np.ones(len(self.ade_m), dtype=bool) if mask is None else mask
        if not m.any():
            return {"ade_m": None, "epe_m": None, "heading_err_deg": None, "n_windows": 0}
        return {
            "ade_m": float(self.ade_m[m].mean()),
            "epe_m": float(self.epe_m[m].mean()),
            "heading_err_deg": float(self.heading_err_deg[m].mean()),
            "n_windows": int(m.sum()),
        }

    def summaries(self) -> dict[str, dict[str, float | int | None]]:
        return {"all": self.summary(), "turns": self.summary(self.turn)}


def predict_windows(
    model: DynamicsModel,
    w: Windows,
    features_fn: FeaturesFn | None = None,
    *,
    batch: int = 4096,
) -> np.ndarray:
    """``W x (N+1) x 3`` predicted poses of every window (in batches)."""
    out = []
    for a in range(0, len(w), batch):
        part = w.take(slice(a, a + batch))
        cur = warm_start(model, part.history, features_fn)
        out.append(rollout_from(model, cur, part.planned, features_fn).pose)
    return np.concatenate(out)


def window_errors(
    model: DynamicsModel,
    w: Windows,
    features_fn: FeaturesFn | None = None,
    *,
    batch: int = 4096,
) -> WindowErrors:
    pred = predict_windows(model, w, features_fn, batch=batch)
    d = np.hypot(pred[:, 1:, 0] - w.truth[:, 1:, 0], pred[:, 1:, 1] - w.truth[:, 1:, 1])
    he = np.degrees(np.abs(wrap(pred[:, -1, 2] - w.truth[:, -1, 2])))
    return WindowErrors(d.mean(axis=1), d[:, -1], he, w.turn, w.user)
