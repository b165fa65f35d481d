"""Loading a map from what a user names: the embedded building, a native file, a HULOP
features file or folder, or an occupancy-grid yaml."""

from __future__ import annotations

import json
from pathlib import Path

from pingnav.building.default import default_building
from pingnav.building.model import FloorPlan
from pingnav.errors import MapError

DEFAULT_NAMES = ("default", "")


def load_map(spec: str | Path | None = None, *, strict: bool = False) -> FloorPlan:
    """Load the map named by ``spec``.

    ``None``, ``""`` or ``"default"``: the embedded default building. A ``.yaml``/``.yml``
    file: a ROS map_server occupancy grid. A folder, or a JSON/GeoJSON file: a native
    pingnav map when it says so, else a HULOP MapService map. ``strict`` makes the HULOP
    importer fail on the first inconsistency instead of dropping and reporting it.
    """
    if spec is None or str(spec) in DEFAULT_NAMES:
        return default_building()
    path = Path(spec)
    if not path.exists():
        raise MapError(
            "no such file or folder (give a map file, a folder, or 'default')", file=path
        )
    if path.is_file() and path.suffix.lower() in (".yaml", ".yml"):
        from pingnav.building.occupancy import load_occupancy_grid

        return load_occupancy_grid(path)
    if path.is_file() and _says_native(path):
        from pingnav.building.native import load_native

        return load_native(path)
    from pingnav.building.hulop import is_hulop_file, load_hulop

    if path.is_dir() or is_hulop_file(path):
        return load_hulop(path, strict=strict)
    raise MapError(
        "is not a map pingnav reads (a native .geojson, a HULOP features file or folder, "
        "or a map_server .yaml)",
        file=path,
    )


def _says_native(path: Path) -> bool:
    """True when the file's opening bytes declare the native format (cheap sniff)."""
    try:
        with path.open("rb") as fh:
            head = fh.read(4096).decode("utf-8", errors="replace")
    except OSError as e:
        raise MapError(f"cannot read: {e.strerror or e}", file=path) from None
    if '"pingnav-map"' in head:
        return True
    # a small or oddly ordered file: fall back to parsing
    if path.stat().st_size < 1_000_000 and path.suffix.lower() in (".json", ".geojson"):
        try:
            obj = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            from pingnav.building.native import load_native

            load_native(path)  # raises the precise error
            return False
        from pingnav.building.native import is_native

        return is_native(obj)
    return False
