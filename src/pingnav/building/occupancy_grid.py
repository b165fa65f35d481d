"""Reading a ROS ``map_server`` occupancy grid: the yaml (:func:`read_map_yaml`), the
image as free and known masks (:func:`read_grid`), cleaning them (:func:`coarsen_mask`,
:func:`clean_free_mask`) and pixel centres in the map frame (:func:`pixel_to_world`).
The conventions are in :mod:`pingnav.building.occupancy`'s docstring."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError
from scipy import ndimage

from pingnav.errors import MapError, PingnavError

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]

MODES = ("trinary", "scale", "raw")
"""The ``mode`` values of map_server."""

DEFAULT_OCCUPIED_THRESH = 0.65
"""map_server's usual ``occupied_thresh``, used (and recorded) when the yaml omits it."""
DEFAULT_FREE_THRESH = 0.196
"""map_server's usual ``free_thresh``, used (and recorded) when the yaml omits it."""

MIN_FREE_AREA_M2 = 1.0
"""Free patches smaller than this (square metres) are scan noise and are removed."""
MAX_HOLE_AREA_M2 = 0.05
"""Non-free pinholes inside free space smaller than this (square metres) are filled."""
MIN_WIDTH_M = 0.6
"""Smallest corridor width given to a link (metres)."""

_YAML_SUFFIXES = (".yaml", ".yml")
_EIGHT = np.ones((3, 3), dtype=bool)
_FOUR = ndimage.generate_binary_structure(2, 1)


# ---------------------------------------------------------------------------- yaml


@dataclass(frozen=True)
class GridSpec:
    """A map_server yaml, checked and with defaults filled in.

    ``image`` is resolved relative to the yaml; ``resolution_m`` is metres per pixel;
    ``origin`` is ``(x, y, yaw)`` in metres, metres and radians (counter-clockwise) of the
    image's lower-left corner; thresholds are occupancy probabilities in [0, 1].
    ``assumptions`` lists every default the reader filled in.
    """

    yaml_path: Path
    image: Path
    resolution_m: float
    origin: tuple[float, float, float]
    negate: bool = False
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH
    free_thresh: float = DEFAULT_FREE_THRESH
    mode: str = "trinary"
    assumptions: tuple[str, ...] = field(default_factory=tuple)


def is_occupancy_yaml(path: str | Path) -> bool:
    """True when ``path`` is a .yaml/.yml file whose mapping has ``image`` and ``resolution``.

    Cheap sniffing: never raises; files over 64 kB are not map_server yamls.
    """
    p = Path(path)
    try:
        if p.suffix.lower() not in _YAML_SUFFIXES or not p.is_file():
            return False
        if p.stat().st_size > 65536:
            return False
        doc = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, ValueError):
        return False
    return isinstance(doc, Mapping) and "image" in doc and "resolution" in doc


def read_map_yaml(path: str | Path) -> GridSpec:
    """Read and check a map_server yaml; raise :class:`MapError` naming the file and key."""
    p = Path(path)
    src = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapError("the map yaml does not exist", file=src, item="yaml") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"cannot be read: {_one_line(exc)}", file=src, item="yaml") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or _one_line(exc)
        item = f"line {mark.line + 1}" if mark is not None else "yaml"
        raise MapError(f"is not valid YAML: {problem}", file=src, item=item) from None
    if not isinstance(doc, Mapping):
        raise MapError(
            "is not a map_server yaml: expected a mapping with 'image' and 'resolution', "
            f"got {type(doc).__name__}",
            file=src,
            item="yaml",
        )
    assumptions: list[str] = []

    for key in ("image", "resolution"):
        if key not in doc:
            raise MapError(f"the required key {key!r} is missing", file=src, item=key)
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapError(f"must be an image file name, not {image!r}", file=src, item="image")
    img_path = Path(image.strip()).expanduser()
    if not img_path.is_absolute():
        img_path = p.parent / img_path

    res = _number(doc["resolution"], src, "resolution")
    if not res > 0:
        raise MapError(
            f"must be a positive number of metres per pixel, not {res}", file=src, item="resolution"
        )

    if "origin" in doc:
        raw = doc["origin"]
        if not isinstance(raw, Sequence) or isinstance(raw, str) or len(raw) not in (2, 3):
            raise MapError(f"must be a list [x, y, yaw], not {raw!r}", file=src, item="origin")
        vals = [_number(v, src, "origin") for v in raw]
        if len(vals) == 2:
            vals.append(0.0)
            assumptions.append("origin has no yaw; yaw 0 assumed")
        origin = (vals[0], vals[1], vals[2])
    else:
        origin = (0.0, 0.0, 0.0)
        assumptions.append("origin missing; [0, 0, 0] assumed")

    negate_raw = doc.get("negate", 0)
    if isinstance(negate_raw, bool) or negate_raw in (0, 1):
        negate = bool(negate_raw)
    else:
        raise MapError(f"must be 0 or 1, not {negate_raw!r}", file=src, item="negate")
    if "negate" not in doc:
        assumptions.append("negate missing; 0 assumed")

    thresholds: dict[str, float] = {}
    for key, default in (
        ("occupied_thresh", DEFAULT_OCCUPIED_THRESH),
        ("free_thresh", DEFAULT_FREE_THRESH),
    ):
        if key in doc:
            val = _number(doc[key], src, key)
        else:
            val = default
            assumptions.append(f"{key} missing; {default} assumed")
        if not 0.0 <= val <= 1.0:
            raise MapError(f"must be a probability between 0 and 1, not {val}", file=src, item=key)
        thresholds[key] = val
    occ, free = thresholds["occupied_thresh"], thresholds["free_thresh"]
    if free >= occ:
        raise MapError(
            f"free_thresh {free} must be below occupied_thresh {occ}", file=src, item="free_thresh"
        )

    mode = doc.get("mode", "trinary")
    if not isinstance(mode, str) or mode.strip().lower() not in MODES:
        raise MapError(f"must be one of {', '.join(MODES)}, not {mode!r}", file=src, item="mode")
    mode = mode.strip().lower()
    return GridSpec(
        yaml_path=p,
        image=img_path,
        resolution_m=res,
        origin=origin,
        negate=negate,
        occupied_thresh=occ,
        free_thresh=free,
        mode=mode,
        assumptions=tuple(assumptions),
    )


def _number(value: Any, src: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MapError(f"must be a number, not {value!r}", file=src, item=key)
    out = float(value)
    if not math.isfinite(out):
        raise MapError(f"must be a finite number, not {value!r}", file=src, item=key)
    return out


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


# ---------------------------------------------------------------------------- image


def read_grid(spec: GridSpec) -> tuple[BoolArray, BoolArray]:
    """The ``(free, unknown)`` masks of the map image, H x W, row 0 = top of the image.

    Colour images are averaged over their colour channels (map_server's rule); 16-bit
    images are scaled to 8 bits. In ``scale`` mode a pixel that is not fully opaque is
    unknown. In ``raw`` mode the value is the occupancy in percent (above 100: unknown)
    and ``negate`` is ignored. Raises :class:`MapError` naming the yaml and the image.
    """
    src = str(spec.yaml_path)
    img = spec.image
    if not img.exists():
        raise MapError(f"image file {img} does not exist", file=src, item="image")
    if not img.is_file():
        raise MapError(f"image {img} is not a file", file=src, item="image")
    try:
        with Image.open(img) as im:
            im.load()
            values, alpha = _image_values(im)
    except PingnavError as exc:
        raise exc.with_file(src) from None
    except (
        UnidentifiedImageError,
        OSError,
        ValueError,
        SyntaxError,
        EOFError,
        Image.DecompressionBombError,
    ) as exc:
        raise MapError(
            f"cannot read image {img}: {_one_line(exc)}", file=src, item="image"
        ) from None
    if values.ndim != 2 or values.size == 0:
        raise MapError(f"image {img} is empty", file=src, item="image")

    unknown_extra = np.zeros(values.shape, dtype=bool)
    if spec.mode == "raw":
        p = values / 100.0
        unknown_extra = values > 100.0
    else:
        p = values / 255.0 if spec.negate else (255.0 - values) / 255.0
        if spec.mode == "scale" and alpha is not None:
            unknown_extra = alpha < 255
    occupied = (p > spec.occupied_thresh) & ~unknown_extra
    free = (p < spec.free_thresh) & ~unknown_extra
    unknown = ~(occupied | free)
    return free, unknown


def _image_values(im: Image.Image) -> tuple[FloatArray, NDArray[np.uint8] | None]:
    """Grey values 0-255 (float) and the alpha channel (or None) of a Pillow image."""
    mode = im.mode
    if mode.startswith("I;16"):
        arr = np.asarray(im, dtype=np.float64) * (255.0 / 65535.0)
        return arr, None
    if mode in ("I", "F"):
        raise MapError(
            f"image mode {mode} (32-bit) is not supported; save the map as 8-bit", item="image"
        )
    if mode == "P":
        im = im.convert("RGBA" if "transparency" in im.info else "RGB")
        mode = im.mode
    if mode in ("1", "L"):
        return np.asarray(im.convert("L"), dtype=np.float64), None
    if mode in ("LA", "La"):
        arr = np.asarray(im.convert("LA"))
        return arr[..., 0].astype(np.float64), arr[..., 1].astype(np.uint8)
    if mode in ("RGBA", "RGBa"):
        arr = np.asarray(im.convert("RGBA"))
        return arr[..., :3].astype(np.float64).mean(axis=2), arr[..., 3].astype(np.uint8)
    rgb = np.asarray(im.convert("RGB"))
    return rgb.astype(np.float64).mean(axis=2), None


# ---------------------------------------------------------------------------- masks


def coarsen_mask(free: BoolArray, factor: int) -> BoolArray:
    """Block-reduce ``free`` by an integer ``factor``: a coarse cell is free only when all
    its fine cells are (conservative). Rows are padded (non-free) at the top and columns
    at the right, so the lower-left corner, and with it the map origin, stays put."""
    if factor < 1:
        raise ValueError(f"factor must be a positive integer, not {factor}")
    if factor == 1:
        return free.copy()
    h, w = free.shape
    ph = (-h) % factor
    pw = (-w) % factor
    padded = np.pad(free, ((ph, 0), (0, pw)), constant_values=False)
    hh, ww = padded.shape
    blocks = padded.reshape(hh // factor, factor, ww // factor, factor)
    return np.asarray(blocks.all(axis=(1, 3)), dtype=bool)


def clean_free_mask(
    free: BoolArray,
    resolution_m: float,
    *,
    min_area_m2: float = MIN_FREE_AREA_M2,
    max_hole_m2: float = MAX_HOLE_AREA_M2,
) -> tuple[BoolArray, dict[str, int]]:
    """Remove free specks smaller than ``min_area_m2`` (4-connected free regions) and fill
    non-free pinholes smaller than ``max_hole_m2`` (8-connected, not touching the image
    border); areas in square metres at ``resolution_m`` metres per pixel.

    Returns the cleaned mask and counts ``{"specks_removed", "holes_filled"}``.
    """
    cell = resolution_m * resolution_m
    out = free.copy()
    labels, n = ndimage.label(out, structure=_FOUR)
    specks = 0
    if n:
        sizes = np.bincount(labels.ravel())
        small = sizes * cell < min_area_m2
        small[0] = False
        specks = int(small.sum())
        out[small[labels]] = False
    labels, n = ndimage.label(~out, structure=_EIGHT)
    holes = 0
    if n:
        sizes = np.bincount(labels.ravel())
        small = sizes * cell < max_hole_m2
        small[0] = False
        border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
        small[border] = False
        holes = int(small.sum())
        out[small[labels]] = True
    return out, {"specks_removed": specks, "holes_filled": holes}


# ---------------------------------------------------------------------------- frames


def pixel_to_world(
    rows: NDArray[Any],
    cols: NDArray[Any],
    height: int,
    resolution_m: float,
    origin_xy: tuple[float, float],
    yaw: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Map-frame ``(x, y)`` metres of (fractional) pixel positions ``(row, col)`` of a grid
    with ``height`` rows; integer positions are pixel centres, row 0 is the top."""
    u = (np.asarray(cols, dtype=np.float64) + 0.5) * resolution_m
    v = (height - np.asarray(rows, dtype=np.float64) - 0.5) * resolution_m
    if yaw == 0.0:
        return origin_xy[0] + u, origin_xy[1] + v
    c, s = math.cos(yaw), math.sin(yaw)
    return origin_xy[0] + c * u - s * v, origin_xy[1] + s * u + c * v
