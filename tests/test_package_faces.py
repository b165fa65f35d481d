"""The packages' faces: ``building``, ``mdp``, ``data``, ``dynamics``,
``personalization`` and ``experiments`` export their
public names (``__all__``), each the very object of its submodule, and importing a
package imports none of its submodules until a name is used."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGES = ("building", "mdp", "data", "dynamics", "personalization", "experiments")


def _typed_imports(pkg: str) -> dict[str, str]:
    """Name -> submodule, from the ``if TYPE_CHECKING:`` block of the package's __init__."""
    mod = importlib.import_module(f"pingnav.{pkg}")
    tree = ast.parse(Path(str(mod.__file__)).read_text(encoding="utf-8"))
    names: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pingnav."):
            for alias in node.names:
                names[alias.asname or alias.name] = node.module
    return names


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_public_name_is_its_submodules_object(pkg: str) -> None:
    mod = importlib.import_module(f"pingnav.{pkg}")
    typed = _typed_imports(pkg)
    assert sorted(mod.__all__) == sorted(typed)  # the runtime face is the typed one
    for name, source in typed.items():
        assert getattr(mod, name) is getattr(importlib.import_module(source), name)
    with pytest.raises(AttributeError):
        _ = mod.no_such_name


def test_importing_a_package_imports_none_of_its_submodules() -> None:
    code = (
        "import sys\n"
        f"import {', '.join(f'pingnav.{p}' for p in PACKAGES)}\n"
        "print(sorted(m for m in sys.modules if m.startswith('pingnav.')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == [
        "['pingnav.building',",
        "'pingnav.data',",
        "'pingnav.dynamics',",
        "'pingnav.errors',",
        "'pingnav.experiments',",
        "'pingnav.mdp',",
        "'pingnav.personalization']",
    ]
