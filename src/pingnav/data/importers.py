"""Importers of real trajectory data into the dataset schema.

- :func:`import_ethucy`: the ETH/UCY pedestrian files (``frame  pedestrian  x  y``,
  tab-separated, metres, 10 frame units = 0.4 s), one user per pedestrian track.
- :func:`import_csv`: a generic table of timestamped positions.

Every assumption made is written into the dataset's ``assumptions``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from pingnav.data.schema import (
    Dataset,
    DatasetError,
    UserInfo,
    Walk,
    instructions_frame,
    samples_frame,
)
from pingnav.mdp.reparam import wrap

ETHUCY_FRAME_S = 0.04
"""One frame unit of the ETH/UCY files [s] (10 units = 0.4 s)."""

ETHUCY_SCENES: dict[str, tuple[str, ...]] = {
    "eth": ("biwi_eth",),
    "hotel": ("biwi_hotel",),
    "univ": ("students001", "students003"),
    "zara1": ("crowds_zara01",),
    "zara2": ("crowds_zara02",),
}
"""The standard leave-one-scene-out protocol: each scene's test sequences (whole files)."""

ETHUCY_SEQUENCES = (
    "biwi_eth",
    "biwi_hotel",
    "crowds_zara01",
    "crowds_zara02",
    "crowds_zara03",
    "students001",
    "students003",
    "uni_examples",
)


def ethucy_splits() -> dict[str, dict[str, list[str]]]:
    """Per scene: its ``test`` files and the ``train`` / ``val`` files of every other
    sequence (file stems), as in Social-GAN, Trajectron++ and AgentFormer."""
    out: dict[str, dict[str, list[str]]] = {}
    for scene, tests in ETHUCY_SCENES.items():
        others = [s for s in ETHUCY_SEQUENCES if s not in tests]
        out[scene] = {
            "test": list(tests),
            "train": [f"{s}_train" for s in others],
            "val": [f"{s}_val" for s in others],
        }
    return out


def heading_from_motion(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Heading of the displacement to the next sample (the last repeats); a standing
    pedestrian keeps its previous heading (0 when it never moved)."""
    n = len(x)
    if n < 2:
        return np.zeros(n)
    dx, dy = np.diff(x), np.diff(y)
    moving = np.hypot(dx, dy) > 1e-6
    if not moving.any():
        return np.zeros(n)
    raw = np.arctan2(dy, dx)
    # index of the latest moving step at or before each step (forward fill)
    idx = np.where(moving, np.arange(n - 1), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = int(np.argmax(moving))  # before the first move: the first heading
    h = raw[idx]
    return np.append(h, h[-1])


def read_ethucy_file(path: Path) -> pd.DataFrame:
    """The four columns of one file as a DataFrame (frame, ped, x, y); errors name the line."""
    rows = []
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise DatasetError(f"cannot read: {e.strerror or e}", file=path) from None
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 4:
            raise DatasetError(
                f"expected 4 columns, found {len(parts)}", file=path, item=f"line {lineno}"
            )
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise DatasetError(
                f"not numbers: {line.strip()!r}", file=path, item=f"line {lineno}"
            ) from None
        if not all(math.isfinite(v) for v in vals):
            raise DatasetError("not finite", file=path, item=f"line {lineno}")
        rows.append(vals)
    if not rows:
        raise DatasetError("no trajectories in the file", file=path)
    return pd.DataFrame(rows, columns=["frame", "ped", "x", "y"])


def import_ethucy(root: str | Path, files: Sequence[str] | None = None) -> Dataset:
    """Import ETH/UCY files from ``root`` (file stems; all ``*.txt`` when None).

    Walk ids are ``<file stem>/<pedestrian id>``, user ids the same (each person is seen
    once); ``route_id`` is the file stem. Positions are the true poses (camera-tracked);
    headings are taken from the direction of motion. No map.
    """
    root = Path(root)
    if root.is_file():
        raise DatasetError("is a file; ethucy takes the folder of .txt files", file=root)
    if not root.is_dir():
        raise DatasetError("no such folder", file=root)
    stems = list(files) if files is not None else sorted(p.stem for p in root.glob("*.txt"))
    if not stems:
        raise DatasetError("holds no ETH/UCY .txt files", file=root)
    walks: list[Walk] = []
    users: dict[str, UserInfo] = {}
    counts: dict[str, int] = {}
    for stem in stems:
        path = root / f"{stem}.txt"
        if not path.is_file():
            raise DatasetError("missing", file=path)
        df = read_ethucy_file(path)
        scene = next(
            (s for s, seqs in ETHUCY_SCENES.items() if any(stem.startswith(q) for q in seqs)), ""
        )
        n_tracks = 0
        for ped, g in df.groupby("ped", sort=True):
            g = g.sort_values("frame")
            if g["frame"].duplicated().any():
                r = int(g.index[g["frame"].duplicated()][0])
                raise DatasetError(
                    f"pedestrian {ped:g} appears twice in frame {df.loc[r, 'frame']:g}",
                    file=path,
                    item=f"line {r + 1}",
                )
            t = (g["frame"].to_numpy() - g["frame"].iloc[0]) * ETHUCY_FRAME_S
            x, y = g["x"].to_numpy(), g["y"].to_numpy()
            h = heading_from_motion(x, y)
            true = np.stack([x, y, h, np.full(len(x), np.nan)], axis=1)
            wid = f"{stem}/{ped:g}"
            s = samples_frame(t, true, None, wid)
            walks.append(Walk(wid, wid, stem, s, instructions_frame([], wid)))
            users[wid] = UserInfo(
                wid, None, {"scene": scene, "file": stem, "first_frame": float(g["frame"].iloc[0])}
            )
            n_tracks += 1
        counts[stem] = n_tracks
    return Dataset(
        name="ethucy",
        walks=walks,
        users=users,
        map_kind="none",
        sample_period_s=0.4,
        provenance={
            "format": "ethucy",
            "source": str(root),
            "files": stems,
            "tracks_per_file": counts,
            "frame_s": ETHUCY_FRAME_S,
            "splits": ethucy_splits(),
        },
        assumptions=[
            "positions are true (camera-tracked) poses in metres, no floor",
            "heading = direction of motion to the next sample (standing: the previous one)",
            "each pedestrian track is its own user (no identity across passes)",
        ],
    )


COMPASS_RAD = {
    "E": 0.0,
    "NE": math.pi / 4,
    "N": math.pi / 2,
    "NW": 3 * math.pi / 4,
    "W": math.pi,
    "SW": -3 * math.pi / 4,
    "S": -math.pi / 2,
    "SE": -math.pi / 4,
}
WEALLWALK_STEP_M = {"WC": 0.6, "NA": 0.7, "GD": 0.7}
"""Assumed step lengths [m]: long-cane users (WC) shorter than sighted walkers (NA, about
0.7 m for sighted adults); WeAllWalk measures no positions."""


def import_weallwalk(
    root: str | Path,
    *,
    subjects: Sequence[int] | None = None,
    groups: Sequence[str] = ("WC", "NA"),
    step_length_m: dict[str, float] | None = None,
    rate_hz: float = 10.0,
) -> Dataset:
    """WeAllWalk (``root/xml`` annotations + ``root/sensor`` phone logs) by dead reckoning.

    Each heel strike advances one step length along the heading of the phone's gyroscope
    (rotation rate about the vertical, integrated), aligned at the start with the first
    segment's compass direction (E = +x, N = +y). Positions are sampled at ``rate_hz``
    (linear between heel strikes, still while stopped) as the *estimated* pose; the true
    pose is unknown. Each annotated turn segment becomes a turn instruction at its start
    (amount and direction from ``TurnInDegrees``). One user per subject and group.
    """
    from pingnav.data.weallwalk import (
        GROUPS,
        heading_track,
        list_walks,
        read_annotation,
        read_sensors,
    )
    from pingnav.mdp.actions import Instruction

    root = Path(root)
    steps_m = {**WEALLWALK_STEP_M, **(step_length_m or {})}
    walks: list[Walk] = []
    users: dict[str, UserInfo] = {}
    refs = [
        r
        for r in list_walks(root)
        if r.group in groups and (subjects is None or r.subject in subjects)
    ]
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise DatasetError(
            f"unknown group {unknown[0]!r} (WeAllWalk's groups: {', '.join(GROUPS)})",
            item="--groups",
        )
    if not refs:
        raise DatasetError("holds no walks of the subjects and groups asked for", file=root)
    if all(r.sensor_path is None for r in refs):
        raise DatasetError(
            "holds no sensor logs for the walks asked for (sensor/iPhoneSensors_*.csv.gz)",
            file=root / "sensor",
        )
    skipped: list[str] = []
    for ref in refs:
        if ref.sensor_path is None:
            skipped.append(f"{ref.xml_path.name}: no sensor log")
            continue
        ann = read_annotation(ref.xml_path)
        df = read_sensors(ref.sensor_path)
        t_sens, h_rel = heading_track(df)
        first = next((seg for seg in ann.segments if seg.direction in COMPASS_RAD), None)
        h0 = COMPASS_RAD[first.direction] if first is not None else 0.0
        t0, t1 = ann.start_s, ann.end_s
        grid = np.arange(t0, t1 + 1e-9, 1.0 / rate_hz)
        heading = np.interp(grid, t_sens, h_rel) - np.interp(t0, t_sens, h_rel) + h0
        strikes = ann.step_times()
        strikes = strikes[(strikes >= t0) & (strikes <= t1)]
        length = steps_m[ref.group]
        if len(strikes):
            hs = np.interp(strikes, t_sens, h_rel) - np.interp(t0, t_sens, h_rel) + h0
            sx = np.concatenate([[0.0], np.cumsum(length * np.cos(hs))])
            sy = np.concatenate([[0.0], np.cumsum(length * np.sin(hs))])
            st = np.concatenate([[t0], strikes])
            x = np.interp(grid, st, sx)
            y = np.interp(grid, st, sy)
        else:
            x = np.zeros_like(grid)
            y = np.zeros_like(grid)
        wrapped = wrap(heading)
        est = np.stack([x, y, wrapped, np.full(len(grid), np.nan)], axis=1)
        uid = f"ID{ref.subject}_{ref.group}"
        wid = f"T{ref.route}_{uid}"
        events = []
        for seg in ann.turns:
            if seg.turn_deg is None:
                continue
            ins = Instruction.turn(float(seg.turn_deg), style="ping")
            events.append((seg.start_s - t0, seg.start_s - t0 + ins.duration_s(), ins))
        walks.append(
            Walk(
                wid,
                uid,
                f"T{ref.route}",
                samples_frame(grid - t0, None, est, wid),
                instructions_frame(events, wid),
            )
        )
        if uid not in users:
            users[uid] = UserInfo(
                uid,
                None,
                {
                    "subject": ref.subject,
                    "group": ref.group,
                    "aid": GROUPS[ref.group],
                    "notes": list(ann.subject_notes),
                },
            )
    return Dataset(
        name="weallwalk",
        walks=walks,
        users=users,
        map_kind="none",
        provenance={
            "format": "weallwalk",
            "source": str(root),
            "step_length_m": steps_m,
            "rate_hz": rate_hz,
            "skipped": skipped,
            "citation": "Flores and Manduchi, WeAllWalk, ACM TACCESS 2018 (CC BY 4.0)",
        },
        assumptions=[
            f"positions by dead reckoning: every heel strike advances {steps_m['WC']} m (WC, "
            f"cane users), {steps_m['NA']} m (NA, sighted) or {steps_m['GD']} m (GD, guide-dog "
            "users, assumed as fast as sighted walkers); no positions are measured",
            "heading = the gyroscope's rotation rate about the vertical, integrated, aligned "
            "with the first segment's compass direction (E = +x, N = +y)",
            "each annotated turn segment = a turn instruction at its start (the walkers had "
            "no navigation app: the instruction marks the planned turn)",
            "poses are estimated (est_*), true poses unknown; no map",
        ],
    )


UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001, "ft": 0.3048}
TIME_SCALE = {"s": 1.0, "ms": 0.001}


def import_csv(
    path: str | Path,
    *,
    columns: Sequence[str] = ("t", "person", "x", "y"),
    delimiter: str = ",",
    units: str = "m",
    time_units: str = "s",
    heading_units: str = "rad",
    header: bool | None = None,
    name: str | None = None,
) -> Dataset:
    """A generic table of timestamped positions: one walk per person.

    ``columns`` names the file's columns in order, using ``t``, ``person``, ``x``, ``y``,
    optionally ``heading`` and ``floor``, and ``-`` for a column to skip. ``header``: None
    detects a header row (non-numeric first row). Positions are the estimated poses (what a
    user's device recorded); headings from motion when not given.
    """
    path = Path(path)
    cols = [c.strip() for c in columns]
    allowed = {"t", "person", "x", "y", "heading", "floor", "-"}
    bad = [c for c in cols if c not in allowed]
    if bad or not {"t", "person", "x", "y"} <= set(cols):
        raise DatasetError(
            "--columns must name t, person, x, y (and optionally heading, floor, -), "
            f"got {','.join(cols)}",
            file=path,
        )
    if units not in UNIT_SCALE:
        raise DatasetError(f"unknown unit {units!r} (one of {', '.join(UNIT_SCALE)})", file=path)
    if time_units not in TIME_SCALE:
        raise DatasetError(f"unknown time unit {time_units!r} (s or ms)", file=path)
    if heading_units not in ("rad", "deg"):
        raise DatasetError(f"unknown heading unit {heading_units!r} (rad or deg)", file=path)
    if path.is_dir():
        raise DatasetError("is a folder, not a CSV file", file=path)
    try:
        raw = pd.read_csv(path, sep=delimiter, header=None, dtype=str, skip_blank_lines=True)
    except FileNotFoundError:
        raise DatasetError("no such file", file=path) from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise DatasetError(f"cannot parse as CSV: {e}", file=path) from None
    if raw.shape[1] != len(cols):
        raise DatasetError(
            f"has {raw.shape[1]} columns, --columns names {len(cols)}", file=path, item="line 1"
        )
    first_numeric = pd.to_numeric(raw.iloc[0, cols.index("x")], errors="coerce")
    has_header = header if header is not None else bool(pd.isna(first_numeric))
    offset = 2 if has_header else 1
    if has_header:
        raw = raw.iloc[1:].reset_index(drop=True)
    if raw.empty:
        raise DatasetError("has a header but no data rows", file=path)
    raw.columns = [f"{c}_{i}" if c == "-" else c for i, c in enumerate(cols)]
    num: dict[str, np.ndarray] = {}
    for c in ("t", "x", "y", "heading", "floor"):
        if c not in raw.columns:
            continue
        vals = pd.to_numeric(raw[c], errors="coerce").to_numpy(dtype=float)
        bad_rows = ~np.isfinite(vals)
        if bad_rows.any():
            r = int(np.argmax(bad_rows))
            raise DatasetError(
                f"column {c!r} value {raw[c].iloc[r]!r} is not a finite number",
                file=path,
                item=f"line {r + offset}",
            )
        num[c] = vals
    t = num["t"] * TIME_SCALE[time_units]
    x = num["x"] * UNIT_SCALE[units]
    y = num["y"] * UNIT_SCALE[units]
    # ids by code, as first seen: comparing numpy strings would drop trailing NULs
    codes, ids = pd.factorize(raw["person"].astype(str), sort=False)
    walks: list[Walk] = []
    users: dict[str, UserInfo] = {}
    assumptions = [f"positions in {units} scaled to metres, times in {time_units} to seconds"]
    for k, pid in enumerate(ids.tolist()):
        idx = np.nonzero(codes == k)[0]
        order = idx[np.argsort(t[idx], kind="stable")]
        tt = t[order]
        dup = np.nonzero(np.diff(tt) == 0)[0]
        if len(dup):
            r = int(order[dup[0] + 1])
            raise DatasetError(
                f"person {pid!r} has two rows at t = {tt[dup[0]]:g}",
                file=path,
                item=f"line {r + offset}",
            )
        xs, ys = x[order], y[order]
        if "heading" in num:
            h = num["heading"][order]
            if heading_units == "deg":
                h = np.radians(h)
        else:
            h = heading_from_motion(xs, ys)
        fl = num["floor"][order] if "floor" in num else np.full(len(order), np.nan)
        est = np.stack([xs, ys, h, fl], axis=1)
        wid = f"{pid}"
        walks.append(
            Walk(
                wid,
                pid,
                "",
                samples_frame(tt - tt[0], est=est, true=None, walk_id=wid),
                instructions_frame([], wid),
            )
        )
        users[pid] = UserInfo(pid, None, {"t0_s": float(tt[0])})
    if "heading" not in num:
        assumptions.append("heading = direction of motion (no heading column)")
    return Dataset(
        name=name or path.stem,
        walks=walks,
        users=users,
        map_kind="none",
        provenance={"format": "csv", "source": str(path), "columns": cols, "delimiter": delimiter},
        assumptions=assumptions,
    )
