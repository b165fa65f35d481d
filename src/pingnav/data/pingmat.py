"""The layout of the paper's data release (``data.mat``), read and written.

``contextdata`` (1 x F struct array, one per floor): ``floorid`` (-1, 1, 3), ``floorplan``
(H x W uint8, 1 free / 0 occupied), ``floorobstacles`` and ``floortactile`` (H x W
logical), ``scale`` (pixels per metre), ``origin`` ([x, y] pixel of the map origin, the
elevator; row 0 at the bottom), ``plannedpath`` (cell of K x 2 route polylines in metres).

``trajdata`` (1 x P struct array, one per participant): ``gtpos`` (T x 2 m), ``gttime`` (T
s), ``gtroute`` (T route numbers), ``gtfloor`` (T) at 1 s; ``estpos`` (T x 2, the estimate
at the same 1 s times); ``logtime`` (L s), ``logposition`` (L x 2 m),
``logorientation`` (L, degrees counter-clockwise from +x) at the app's higher rate;
``instructions`` (struct array: ``type``, ``direction``, ``amount``, ``text``, ``onset``,
``timeend`` in s on the same clock).

A participant's walks lie on one clock, one after another. The importer splits them where
``gtroute`` changes and takes the estimated poses from the logs, as the paper's protocol
does (routes 1-2 adapt, route 3 tests).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io

from pingnav.data.importers import heading_from_motion
from pingnav.data.schema import (
    Dataset,
    DatasetError,
    UserInfo,
    Walk,
    instructions_frame,
    samples_frame,
)
from pingnav.fsio import write_with
from pingnav.mdp.actions import Direction, Instruction, InstructionType
from pingnav.mdp.reparam import wrap

GAP_S = 10.0
"""Clock gap between a participant's consecutive walks in an exported file [s]."""


def _route_number(route_id: str, known: dict[str, int]) -> int:
    digits = "".join(ch for ch in route_id if ch.isdigit())
    if digits:
        return int(digits)
    return known.setdefault(route_id, 100 + len(known))


def export_pingmat(ds: Dataset, path: str | Path, *, pixels_per_m: float = 5.0) -> Path:
    """Write ``ds`` in the data.mat layout (atomically). Its map, if any, is rasterized into
    ``contextdata``; walks of a user are put on one clock, ``GAP_S`` apart."""
    from pingnav.building.io import load_map
    from pingnav.building.raster import FloorRaster

    path = Path(path)
    context: list[dict[str, Any]] = []
    if ds.map_kind != "none":
        plan = load_map(ds.map_spec or "default")
        for level in plan.levels:
            r = FloorRaster.from_plan(plan, level, 1.0 / pixels_per_m)
            tactile = np.zeros(r.free.shape, dtype=bool)
            for lm in plan.landmarks_on(level):
                if lm.type.value == "tactile_paving":
                    row, col, inside = r.cell(np.array([lm.x]), np.array([lm.y]))
                    if inside[0]:
                        tactile[row[0], col[0]] = True
            obstacles = np.zeros(r.free.shape, dtype=bool)
            for ob in plan.obstacles_on(level):
                minx, miny, maxx, maxy = ob.polygon.bounds
                r0, c0, _ = r.cell(np.array([minx]), np.array([miny]))
                r1, c1, _ = r.cell(np.array([maxx]), np.array([maxy]))
                obstacles[max(r0[0], 0) : r1[0] + 1, max(c0[0], 0) : c1[0] + 1] = True
            context.append(
                {
                    "floorid": float(level),
                    "floorplan": r.free.astype(np.uint8),
                    "floorobstacles": obstacles,
                    "floortactile": tactile,
                    "scale": float(pixels_per_m),
                    "origin": np.array([-r.origin[0] * pixels_per_m, -r.origin[1] * pixels_per_m]),
                    "plannedpath": np.empty((0,), dtype=object),
                }
            )
    traj: list[dict[str, Any]] = []
    known: dict[str, int] = {}
    for uid in ds.users:
        walks = ds.walks_of(uid)
        if not walks:
            continue
        gt_t, gt_xy, gt_route, gt_floor, est_xy = [], [], [], [], []
        lt, lxy, lh = [], [], []
        ins: list[dict[str, Any]] = []
        clock = 0.0
        for w in walks:
            t = w.samples["t_s"].to_numpy(dtype=float)
            t = t - t[0]
            est = w.pose_array("est")
            true = w.pose_array("true")
            rn = _route_number(w.route_id, known)
            lt.append(clock + t)
            lxy.append(est[:, :2])
            lh.append(np.degrees(est[:, 2]))
            grid = np.arange(0.0, t[-1] + 1e-9, 1.0)
            if grid[-1] < t[-1]:  # the last log sample needs ground truth at its time
                grid = np.append(grid, t[-1])
            gt_t.append(clock + grid)
            gt_xy.append(
                np.stack([np.interp(grid, t, true[:, 0]), np.interp(grid, t, true[:, 1])], axis=1)
            )
            est_xy.append(
                np.stack([np.interp(grid, t, est[:, 0]), np.interp(grid, t, est[:, 1])], axis=1)
            )
            idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
            fl = np.where(np.isnan(true[idx, 3]), est[idx, 3], true[idx, 3])
            gt_floor.append(fl)
            gt_route.append(np.full(len(grid), float(rn)))
            for on, end, i in w.instruction_list():
                ins.append(
                    {
                        "type": i.type.value,
                        "direction": i.direction.value,
                        "amount": math.nan if i.amount is None else float(i.amount),
                        "text": i.text(),
                        "onset": clock + on,
                        "timeend": clock + end,
                    }
                )
            clock += float(t[-1]) + GAP_S
        rec = {
            "participant": uid,
            "gtpos": np.concatenate(gt_xy),
            "estpos": np.concatenate(est_xy),
            "gttime": np.concatenate(gt_t)[:, None],
            "gtroute": np.concatenate(gt_route)[:, None],
            "gtfloor": np.concatenate(gt_floor)[:, None],
            "logtime": np.concatenate(lt)[:, None],
            "logposition": np.concatenate(lxy),
            "logorientation": np.concatenate(lh)[:, None],
            "instructions": _struct_array(
                ins, ("type", "direction", "amount", "text", "onset", "timeend")
            ),
        }
        traj.append(rec)
    mat = {
        "contextdata": _struct_array(
            context,
            (
                "floorid",
                "floorplan",
                "floorobstacles",
                "floortactile",
                "scale",
                "origin",
                "plannedpath",
            ),
        ),
        "trajdata": _struct_array(
            traj,
            (
                "participant",
                "gtpos",
                "estpos",
                "gttime",
                "gtroute",
                "gtfloor",
                "logtime",
                "logposition",
                "logorientation",
                "instructions",
            ),
        ),
        "pingnav": np.array([f"exported from dataset {ds.name!r} by pingnav"], dtype=object),
    }
    write_with(path, lambda p: scipy.io.savemat(p, mat, do_compression=True))
    return path


def _struct_array(rows: list[dict[str, Any]], fields: tuple[str, ...]) -> np.ndarray:
    dtype = [(f, object) for f in fields]
    arr = np.zeros((1, len(rows)), dtype=dtype)
    for k, r in enumerate(rows):
        for f in fields:
            arr[0, k][f] = r[f]
    return arr


def import_pingmat(path: str | Path) -> Dataset:
    """Read a data.mat (the paper's layout) into a dataset: one user per participant, one
    walk per route run, samples at the log times with the estimated pose (log position and
    orientation) and the true position interpolated from the 1 s ground truth (heading
    from its motion; nothing is interpolated across more than 1 s)."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError("is a folder, not a data.mat file", file=path)
    if not path.is_file():
        raise DatasetError("no such file", file=path)
    try:
        mat = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False, appendmat=False)
    except FileNotFoundError:
        raise DatasetError("no such file", file=path) from None
    except Exception as e:  # scipy raises ValueError/TypeError/MatReadError on bad files
        raise DatasetError(f"cannot read as a MATLAB file: {e}", file=path) from None
    if "trajdata" not in mat:
        raise DatasetError("has no 'trajdata' (not the paper's data.mat layout)", file=path)
    parts = np.atleast_1d(mat["trajdata"])
    floors = (
        sorted({int(c.floorid) for c in np.atleast_1d(mat.get("contextdata", []))})
        if "contextdata" in mat
        else []
    )
    walks: list[Walk] = []
    users: dict[str, UserInfo] = {}
    for p, rec in enumerate(parts):
        item = f"trajdata({p + 1})"
        try:
            uid = str(getattr(rec, "participant", f"P{p + 1}"))
            gt_t = np.atleast_1d(rec.gttime).astype(float).reshape(-1)
            gt_xy = np.atleast_2d(rec.gtpos).astype(float).reshape(-1, 2)
            gt_route = np.atleast_1d(rec.gtroute).astype(float).reshape(-1)
            gt_floor = np.atleast_1d(rec.gtfloor).astype(float).reshape(-1)
            lt = np.atleast_1d(rec.logtime).astype(float).reshape(-1)
            lxy = np.atleast_2d(rec.logposition).astype(float).reshape(-1, 2)
            lh = np.radians(np.atleast_1d(rec.logorientation).astype(float).reshape(-1))
        except AttributeError as e:
            raise DatasetError(f"field missing: {e}", file=path, item=item) from None
        except (ValueError, TypeError) as e:
            raise DatasetError(f"a field has the wrong shape: {e}", file=path, item=item) from None
        if not (len(gt_t) == len(gt_xy) == len(gt_route) == len(gt_floor)) or not (
            len(lt) == len(lxy) == len(lh)
        ):
            raise DatasetError("gt* or log* fields differ in length", file=path, item=item)
        if len(gt_t) == 0 or len(lt) == 0:
            raise DatasetError("no samples", file=path, item=item)
        _check_series(
            path,
            item,
            gttime=gt_t,
            gtpos=gt_xy,
            gtroute=gt_route,
            gtfloor=gt_floor,
            logtime=lt,
            logposition=lxy,
            logorientation=lh,
        )
        users[uid] = UserInfo(uid, None, {"participant": p + 1})
        ins_all = _instructions(getattr(rec, "instructions", None), path, item)
        cuts = np.nonzero(np.diff(gt_route) != 0)[0] + 1
        bounds = [0, *cuts.tolist(), len(gt_t)]
        for a, b in itertools.pairwise(bounds):
            t0, t1 = gt_t[a], gt_t[b - 1]
            sel = (lt >= t0) & (lt <= t1 + 1e-9)
            if sel.sum() < 2:
                continue
            t = lt[sel]
            est = np.stack(
                [
                    lxy[sel, 0],
                    lxy[sel, 1],
                    wrap(lh[sel]),
                    gt_floor[np.clip(np.searchsorted(gt_t, t, side="right") - 1, a, b - 1)],
                ],
                axis=1,
            )
            tx = np.interp(t, gt_t[a:b], gt_xy[a:b, 0])
            ty = np.interp(t, gt_t[a:b], gt_xy[a:b, 1])
            th = heading_from_motion(gt_xy[a:b, 0], gt_xy[a:b, 1])
            th_t = np.interp(t, gt_t[a:b], np.unwrap(th))
            true = np.stack([tx, ty, wrap(th_t), est[:, 3]], axis=1)
            route_id = f"route{int(gt_route[a])}"
            wid = f"{uid}-{route_id}-{a}"
            events = [(on - t[0], end - t[0], i) for on, end, i in ins_all if t0 <= on <= t1]
            walks.append(
                Walk(
                    wid,
                    uid,
                    route_id,
                    samples_frame(t - t[0], true, est, wid),
                    instructions_frame(events, wid),
                )
            )
    return Dataset(
        name=path.stem,
        walks=walks,
        users=users,
        map_kind="none",
        provenance={"format": "pingmat", "source": str(path), "floors": floors},
        assumptions=[
            "estimated poses from logposition/logorientation (degrees -> radians)",
            "true positions from gtpos at 1 s, interpolated to the log times; true heading "
            "from the direction of motion",
            "walks split where gtroute changes",
        ],
    )


def _check_series(path: Path, item: str, **series: np.ndarray) -> None:
    """Refuse non-finite values (nothing is dropped silently) and clocks that do not
    increase, naming the field and the first sample."""
    for name, v in series.items():
        bad = ~np.isfinite(v).reshape(len(v), -1).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise DatasetError(
                f"{name} is not finite at sample {k + 1} of {len(v)}", file=path, item=item
            )
    for name in ("gttime", "logtime"):
        back = np.diff(series[name]) <= 0
        if back.any():
            k = int(np.argmax(back)) + 1
            raise DatasetError(
                f"{name} does not increase at sample {k + 1} "
                f"({series[name][k - 1]:g} s then {series[name][k]:g} s)",
                file=path,
                item=item,
            )


def _instructions(obj: Any, path: Path, item: str) -> list[tuple[float, float, Instruction]]:
    if obj is None:
        return []
    out = []
    for k, r in enumerate(np.atleast_1d(obj)):
        try:
            ty = InstructionType(str(r.type))
            di = Direction(str(getattr(r, "direction", "none")))
        except ValueError as e:
            raise DatasetError(
                f"unknown instruction label: {e}", file=path, item=f"{item}.instructions({k + 1})"
            ) from None
        amount = float(getattr(r, "amount", math.nan))
        ins = Instruction(ty, di, None if math.isnan(amount) else amount)
        out.append((float(r.onset), float(r.timeend), ins))
    return out
