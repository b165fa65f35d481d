"""pingnav's trajectory dataset format: users' walks with the instructions they heard.

On disk a dataset is a folder:

- ``manifest.json``: ``{"format": "pingnav-dataset", "version": 1, "name": ...,
  "map": {"kind": "embedded" | "file" | "none", "spec": "default" | <path relative to the
  folder> | null}, "units": {"position": "m", "time": "s", "heading": "rad"},
  "sample_period_s": <float or null>, "users": [{"user_id": ..., "profile": {...} | null,
  "meta": {...}}], "walks": [{"walk_id", "user_id", "route_id", "n_samples",
  "duration_s"}], "provenance": {...}, "assumptions": [...]}``
- ``samples.parquet``: one row per sample: ``walk_id``, ``t_s`` (seconds from the walk's
  start), ``true_x``, ``true_y``, ``true_heading`` [rad], ``true_floor`` (true pose where
  known; NaN / null where not), ``est_x``, ``est_y``, ``est_heading``, ``est_floor`` (what
  the app estimated; NaN where not known).
- ``instructions.parquet``: one row per instruction event: ``walk_id``, ``onset_s``,
  ``end_s``, ``type``, ``direction``, ``amount`` (NaN if none), ``text``, ``floor`` (null
  if none), with the labels of :mod:`pingnav.mdp.actions`.

Loading validates everything and names the file and the row of the first problem.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pingnav.errors import PingnavError
from pingnav.fsio import atomic_dir, plain
from pingnav.mdp.actions import (
    DIRECTIONS,
    INSTRUCTION_TYPES,
    Direction,
    Instruction,
    InstructionType,
)
from pingnav.mdp.reparam import wrap

FORMAT = "pingnav-dataset"
VERSION = 1
UNITS = {"position": "m", "time": "s", "heading": "rad"}
POSE_COLUMNS = ("x", "y", "heading", "floor")
SAMPLE_COLUMNS = (
    "walk_id",
    "t_s",
    *(f"true_{c}" for c in POSE_COLUMNS),
    *(f"est_{c}" for c in POSE_COLUMNS),
)
INSTRUCTION_COLUMNS = (
    "walk_id",
    "onset_s",
    "end_s",
    "type",
    "direction",
    "amount",
    "text",
    "floor",
)
MAX_GAP_S = 1.0
"""Samples further apart than this split a walk; nothing is interpolated across them."""


class DatasetError(PingnavError):
    """A dataset file is invalid."""


@dataclass
class UserInfo:
    """One user: an id, the simulated profile if any (a plain dict), free metadata."""

    user_id: str
    profile: dict[str, Any] | None = None
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass
class Walk:
    """One walk of one user: samples (t_s sorted) and instruction events."""

    walk_id: str
    user_id: str
    route_id: str
    samples: pd.DataFrame
    instructions: pd.DataFrame

    @property
    def duration_s(self) -> float:
        t = self.samples["t_s"]
        return float(t.iloc[-1] - t.iloc[0]) if len(t) else 0.0

    def pose_array(self, which: str = "est") -> np.ndarray:
        """``N x 4`` float array (x, y, heading, floor) of the true or estimated poses."""
        cols = [f"{which}_{c}" for c in POSE_COLUMNS]
        return self.samples[cols].to_numpy(dtype=float)

    def instruction_list(self) -> list[tuple[float, float, Instruction]]:
        """(onset_s, end_s, Instruction) for every event, in onset order."""
        out = []
        for row in self.instructions.itertuples(index=False):
            amount = None if pd.isna(row.amount) else float(row.amount)
            floor = None if pd.isna(row.floor) else int(row.floor)
            ins = Instruction(
                InstructionType(row.type),
                Direction(row.direction),
                amount,
                subject=str(row.text) if row.type == InstructionType.INFORMATION.value else "",
                floor=floor,
            )
            out.append((float(row.onset_s), float(row.end_s), ins))
        return out


@dataclass
class Dataset:
    """A set of walks by users, on one map (or none)."""

    name: str
    walks: list[Walk]
    users: dict[str, UserInfo]
    map_kind: str = "none"
    map_spec: str | None = None
    sample_period_s: float | None = None
    provenance: dict[str, Any] = field(default_factory=dict)
    assumptions: list[str] = field(default_factory=list)

    @property
    def n_samples(self) -> int:
        return sum(len(w.samples) for w in self.walks)

    @property
    def duration_s(self) -> float:
        return sum(w.duration_s for w in self.walks)

    def walks_of(self, user_id: str) -> list[Walk]:
        return [w for w in self.walks if w.user_id == user_id]


# ---------------------------------------------------------------------------- building
def samples_frame(
    t_s: Iterable[float],
    true: np.ndarray | None,
    est: np.ndarray | None,
    walk_id: str,
) -> pd.DataFrame:
    """A samples table from arrays: ``true``/``est`` are ``N x 4`` (x, y, heading, floor)
    or None where unknown."""
    t = np.asarray(list(t_s), dtype=float)
    n = len(t)
    data: dict[str, Any] = {"walk_id": np.full(n, walk_id, dtype=object), "t_s": t}
    for prefix, arr in (("true", true), ("est", est)):
        a = np.full((n, 4), np.nan) if arr is None else np.asarray(arr, dtype=float).reshape(n, 4)
        for k, c in enumerate(POSE_COLUMNS):
            if c == "floor":
                col = a[:, k]
                mask = np.isnan(col)
                data[f"{prefix}_floor"] = pd.arrays.IntegerArray(
                    np.where(mask, 0, np.rint(np.nan_to_num(col))).astype(np.int64), mask
                )
            else:
                data[f"{prefix}_{c}"] = a[:, k]
    return pd.DataFrame(data, columns=list(SAMPLE_COLUMNS))


def instructions_frame(
    events: Iterable[tuple[float, float, Instruction]], walk_id: str
) -> pd.DataFrame:
    """An instruction table from (onset_s, end_s, Instruction) events."""
    events = list(events)
    if not events:
        return _EMPTY_INSTRUCTIONS.copy()
    rows = [
        {
            "walk_id": walk_id,
            "onset_s": float(on),
            "end_s": float(end),
            "type": ins.type.value,
            "direction": ins.direction.value,
            "amount": np.nan if ins.amount is None else float(ins.amount),
            "text": ins.text(),
            "floor": ins.floor,
        }
        for on, end, ins in events
    ]
    df = pd.DataFrame(rows, columns=list(INSTRUCTION_COLUMNS))
    df["floor"] = pd.array(df["floor"].tolist(), dtype="Int64")
    df["amount"] = df["amount"].astype(float)
    return df


_EMPTY_INSTRUCTIONS = pd.DataFrame(
    {
        "walk_id": pd.Series([], dtype=object),
        "onset_s": pd.Series([], dtype=float),
        "end_s": pd.Series([], dtype=float),
        "type": pd.Series([], dtype=object),
        "direction": pd.Series([], dtype=object),
        "amount": pd.Series([], dtype=float),
        "text": pd.Series([], dtype=object),
        "floor": pd.Series([], dtype="Int64"),
    }
)


# ---------------------------------------------------------------------------- save / load
def save_dataset(ds: Dataset, folder: str | Path) -> Path:
    """Write ``ds`` to ``folder`` atomically (a temporary folder beside it, then a rename;
    an existing dataset folder there is replaced only once the new one is complete)."""
    folder = Path(folder)
    with atomic_dir(folder, durable=True) as tmp:
        samples = (
            pd.concat([w.samples for w in ds.walks], ignore_index=True)
            if ds.walks
            else samples_frame([], None, None, "")
        )
        instr = (
            pd.concat([w.instructions for w in ds.walks], ignore_index=True)
            if ds.walks
            else instructions_frame([], "")
        )
        samples.to_parquet(tmp / "samples.parquet", index=False)
        instr.to_parquet(tmp / "instructions.parquet", index=False)
        manifest = {
            "format": FORMAT,
            "version": VERSION,
            "name": ds.name,
            "map": {"kind": ds.map_kind, "spec": ds.map_spec},
            "units": UNITS,
            "sample_period_s": ds.sample_period_s,
            "users": [
                {"user_id": u.user_id, "profile": u.profile, "meta": u.meta}
                for u in ds.users.values()
            ],
            "walks": [
                {
                    "walk_id": w.walk_id,
                    "user_id": w.user_id,
                    "route_id": w.route_id,
                    "n_samples": len(w.samples),
                    "duration_s": round(w.duration_s, 6),
                }
                for w in ds.walks
            ],
            "provenance": ds.provenance,
            "assumptions": ds.assumptions,
        }
        (tmp / "manifest.json").write_text(
            json.dumps(plain(manifest), indent=2, allow_nan=False), encoding="utf-8"
        )
    return folder


def load_dataset(folder: str | Path) -> Dataset:
    """Read and validate a dataset folder; raise :class:`DatasetError` on the first problem."""
    folder = Path(folder)
    mpath = folder / "manifest.json"
    if not folder.is_dir():
        raise DatasetError("no such dataset folder", file=folder)
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError("missing (a dataset folder holds manifest.json)", file=mpath) from None
    except json.JSONDecodeError as e:
        raise DatasetError(
            f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}", file=mpath
        ) from None
    except UnicodeDecodeError:
        raise DatasetError("is not UTF-8 text", file=mpath) from None
    _check_manifest(manifest, mpath, folder)
    samples = _read_parquet(folder / "samples.parquet", SAMPLE_COLUMNS)
    instr = _read_parquet(folder / "instructions.parquet", INSTRUCTION_COLUMNS)
    _check_samples(samples, folder / "samples.parquet")
    _check_instructions(instr, folder / "instructions.parquet")
    users = {
        u["user_id"]: UserInfo(u["user_id"], u.get("profile"), u.get("meta") or {})
        for u in manifest["users"]
    }
    walks = []
    s_groups = dict(tuple(samples.groupby("walk_id", sort=False)))
    i_groups = dict(tuple(instr.groupby("walk_id", sort=False)))
    for w in manifest["walks"]:
        wid = w["walk_id"]
        if w["user_id"] not in users:
            raise DatasetError(
                f"walk {wid!r} names unknown user {w['user_id']!r}", file=mpath, item="walks"
            )
        s = s_groups.get(wid)
        if s is None or len(s) == 0:
            raise DatasetError(f"walk {wid!r} has no samples", file=folder / "samples.parquet")
        claimed = w.get("n_samples")
        if claimed is not None and claimed != len(s):
            raise DatasetError(
                f"walk {wid!r} claims {claimed!r} samples; samples.parquet holds {len(s)}",
                file=mpath,
                item="walks",
            )
        inst = i_groups.get(wid, instructions_frame([], wid))
        walks.append(
            Walk(
                wid,
                w["user_id"],
                str(w.get("route_id", "")),
                s.reset_index(drop=True),
                inst.reset_index(drop=True),
            )
        )
    known = {w["walk_id"] for w in manifest["walks"]}
    extra = set(s_groups) - known
    if extra:
        raise DatasetError(
            f"samples of walk {sorted(extra)[0]!r}, which the manifest does not list",
            file=folder / "samples.parquet",
        )
    return Dataset(
        name=manifest["name"],
        walks=walks,
        users=users,
        map_kind=manifest["map"]["kind"],
        map_spec=manifest["map"].get("spec"),
        sample_period_s=manifest.get("sample_period_s"),
        provenance=manifest.get("provenance") or {},
        assumptions=list(manifest.get("assumptions") or []),
    )


def dataset_map_path(ds: Dataset, folder: Path) -> str | None:
    """The map spec to load for a dataset read from ``folder`` (None when it has none)."""
    if ds.map_kind == "embedded":
        return ds.map_spec or "default"
    if ds.map_kind == "file" and ds.map_spec:
        return str((folder / ds.map_spec).resolve())
    return None


def _check_manifest(m: Any, path: Path, folder: Path) -> None:
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise DatasetError(f"is not a pingnav dataset manifest (format {FORMAT!r})", file=path)
    if m.get("version") != VERSION:
        raise DatasetError(f"unsupported version {m.get('version')!r}", file=path)
    for key in ("name", "map", "units", "users", "walks"):
        if key not in m:
            raise DatasetError(f"key {key!r} is missing", file=path)
    units = m["units"]
    for k, v in UNITS.items():
        if not isinstance(units, dict) or units.get(k) != v:
            got = units.get(k) if isinstance(units, dict) else units
            raise DatasetError(
                f"{k} unit is {got!r}; pingnav datasets use {v!r}", file=path, item="units"
            )
    mp = m["map"]
    if not isinstance(mp, dict) or mp.get("kind") not in ("embedded", "file", "none"):
        raise DatasetError("map.kind must be 'embedded', 'file' or 'none'", file=path, item="map")
    if mp["kind"] == "embedded" and mp.get("spec") not in (None, "default"):
        raise DatasetError(f"unknown embedded map {mp.get('spec')!r}", file=path, item="map")
    if mp["kind"] == "file":
        spec = mp.get("spec")
        if not isinstance(spec, str) or not (folder / spec).exists():
            raise DatasetError(f"the map {spec!r} it names is missing", file=path, item="map")
    period = m.get("sample_period_s")
    if period is not None and not (
        isinstance(period, (int, float)) and math.isfinite(period) and period > 0
    ):
        raise DatasetError(
            f"sample_period_s {period!r} is not a positive number of seconds (or null)",
            file=path,
            item="sample_period_s",
        )
    for key in ("users", "walks"):
        if not isinstance(m[key], list):
            raise DatasetError(f"{key} must be a list", file=path, item=key)
    ids = [u.get("user_id") for u in m["users"] if isinstance(u, dict)]
    if len(ids) != len(m["users"]) or not _all_str(ids) or len(set(ids)) != len(ids):
        raise DatasetError("users must be objects with unique user_id", file=path, item="users")
    for u in m["users"]:
        if not isinstance(u.get("meta") or {}, dict) or not isinstance(
            u.get("profile") or {}, dict
        ):
            raise DatasetError("a user's profile and meta must be objects", file=path, item="users")
    wids = [w.get("walk_id") for w in m["walks"] if isinstance(w, dict)]
    if len(wids) != len(m["walks"]) or not _all_str(wids) or len(set(wids)) != len(wids):
        raise DatasetError("walks must be objects with unique walk_id", file=path, item="walks")
    if not _all_str([w.get("user_id") for w in m["walks"]]):
        raise DatasetError("every walk needs a user_id", file=path, item="walks")
    if not isinstance(m.get("name"), str):
        raise DatasetError("name must be a string", file=path, item="name")
    for key in ("provenance",):
        if not isinstance(m.get(key) or {}, dict):
            raise DatasetError(f"{key} must be an object", file=path, item=key)
    if not isinstance(m.get("assumptions") or [], list):
        raise DatasetError("assumptions must be a list", file=path, item="assumptions")


def _all_str(values: list[Any]) -> bool:
    return all(isinstance(v, str) and v for v in values)


def _read_parquet(path: Path, columns: tuple[str, ...]) -> pd.DataFrame:
    try:
        df = pd.read_parquet(path)
    except FileNotFoundError:
        raise DatasetError("missing", file=path) from None
    except Exception as e:  # pyarrow raises several types for corrupt files
        raise DatasetError(f"cannot read as Parquet: {e}", file=path) from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise DatasetError(f"column {missing[0]!r} is missing", file=path)
    return df


def _check_samples(df: pd.DataFrame, path: Path) -> None:
    for c in SAMPLE_COLUMNS[1:]:
        if c.endswith("floor"):
            continue
        vals = pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float)
        bad = np.isinf(vals)
        if c == "t_s":
            bad |= np.isnan(vals)
        if bad.any():
            r = int(np.argmax(bad))
            raise DatasetError(
                f"{c} is {float(vals[r])}: not a finite number", file=path, item=f"row {r}"
            )
    for which in ("true", "est"):
        xy = df[[f"{which}_x", f"{which}_y", f"{which}_heading"]].to_numpy(dtype=float)
        partial = np.isnan(xy).any(axis=1) & ~np.isnan(xy).all(axis=1)
        if partial.any():
            r = int(np.argmax(partial))
            raise DatasetError(
                f"{which} pose is partly NaN (x, y and heading go together)",
                file=path,
                item=f"row {r}",
            )
        h = xy[:, 2]
        big = np.abs(np.nan_to_num(h)) > 4.0 * math.pi
        if big.any():
            r = int(np.argmax(big))
            raise DatasetError(
                f"{which}_heading {h[r]:g} is beyond 4 pi: degrees in a radian column? "
                "(mixed units)",
                file=path,
                item=f"row {r}",
            )
    has_pose = ~(df[["true_x", "est_x"]].isna().all(axis=1))
    if not has_pose.all():
        r = int(np.argmax(~has_pose.to_numpy()))
        raise DatasetError("neither a true nor an estimated pose", file=path, item=f"row {r}")
    t = df["t_s"].to_numpy(dtype=float)
    w = df["walk_id"].to_numpy()
    same = w[1:] == w[:-1]
    dt = np.diff(t)
    back = same & (dt < 0)
    if back.any():
        r = int(np.argmax(back)) + 1
        raise DatasetError(
            f"timestamps not sorted within walk {w[r]!r}", file=path, item=f"row {r}"
        )
    dup = same & (dt == 0)
    if dup.any():
        r = int(np.argmax(dup)) + 1
        raise DatasetError(
            f"duplicate timestamp {t[r]:g} s in walk {w[r]!r}", file=path, item=f"row {r}"
        )


def _check_instructions(df: pd.DataFrame, path: Path) -> None:
    types = {t.value for t in INSTRUCTION_TYPES}
    dirs = {d.value for d in DIRECTIONS}
    for r, (ty, di, on, end) in enumerate(
        zip(df["type"], df["direction"], df["onset_s"], df["end_s"], strict=True)
    ):
        if ty not in types:
            raise DatasetError(f"unknown instruction type {ty!r}", file=path, item=f"row {r}")
        if di not in dirs:
            raise DatasetError(f"unknown direction {di!r}", file=path, item=f"row {r}")
        if not (math.isfinite(on) and math.isfinite(end)) or end < on:
            raise DatasetError(
                f"onset {on!r} / end {end!r} are not finite or end before onset",
                file=path,
                item=f"row {r}",
            )


# ---------------------------------------------------------------------------- resampling
def resample(ds: Dataset, period_s: float = 0.5, *, max_gap_s: float = MAX_GAP_S) -> Dataset:
    """Resample every walk to ``period_s`` steps (the paper's 0.5 s).

    A walk is first split where consecutive samples are more than ``max_gap_s`` apart
    (pieces become walks ``<walk_id>#<k>`` when there is more than one); within a piece,
    positions are interpolated linearly, headings along the shorter arc, floors taken from
    the sample before. Instruction events go with the piece they start in.
    """
    walks: list[Walk] = []
    for w in ds.walks:
        t = w.samples["t_s"].to_numpy(dtype=float)
        cuts = np.nonzero(np.diff(t) > max_gap_s)[0] + 1
        bounds = [0, *cuts.tolist(), len(t)]
        pieces = [(a, b) for a, b in itertools.pairwise(bounds) if b - a >= 1]
        for k, (a, b) in enumerate(pieces):
            wid = w.walk_id if len(pieces) == 1 else f"{w.walk_id}#{k}"
            tt = t[a:b]
            grid = np.arange(tt[0], tt[-1] + 1e-9, period_s)
            cols: dict[str, np.ndarray] = {}
            for which in ("true", "est"):
                arr = w.samples[[f"{which}_{c}" for c in POSE_COLUMNS]].to_numpy(dtype=float)[a:b]
                cols[which] = _interp_poses(tt, arr, grid)
            s = samples_frame(grid, cols["true"], cols["est"], wid)
            inst = w.instructions
            on = inst["onset_s"].to_numpy(dtype=float)
            lo = tt[0] if k > 0 else -math.inf
            hi = t[b] if b < len(t) else math.inf
            sel = inst[(on >= lo) & (on < hi)].copy()
            sel["walk_id"] = wid
            walks.append(Walk(wid, w.user_id, w.route_id, s, sel.reset_index(drop=True)))
    return Dataset(
        name=ds.name,
        walks=walks,
        users=ds.users,
        map_kind=ds.map_kind,
        map_spec=ds.map_spec,
        sample_period_s=period_s,
        provenance={**ds.provenance, "resampled_from": ds.sample_period_s},
        assumptions=[
            *ds.assumptions,
            f"resampled to {period_s} s; split at gaps over {max_gap_s} s",
        ],
    )


def _interp_poses(t: np.ndarray, poses: np.ndarray, grid: np.ndarray) -> np.ndarray:
    out = np.full((len(grid), 4), np.nan)
    known = ~np.isnan(poses[:, 0])
    if known.sum() == 0:
        return out
    tk, pk = t[known], poses[known]
    if len(tk) == 1:
        out[:] = pk[0]
        return out
    out[:, 0] = np.interp(grid, tk, pk[:, 0])
    out[:, 1] = np.interp(grid, tk, pk[:, 1])
    h = np.unwrap(pk[:, 2])
    out[:, 2] = wrap(np.interp(grid, tk, h))
    idx = np.clip(np.searchsorted(tk, grid, side="right") - 1, 0, len(tk) - 1)
    out[:, 3] = pk[idx, 3]
    return out
