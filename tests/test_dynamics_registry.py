"""The model registry: every saved kind loads in a fresh interpreter, whatever was
imported before, and the table names exactly the classes that carry each name."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from pingnav.dynamics.base import MODEL_NAMES, DynamicsModel
from pingnav.dynamics.registry import KINDS, check_listed, model_class
from pingnav.dynamics.spec import ModelError

SAVE = textwrap.dedent(
    """
    import sys
    import numpy as np
    from pingnav.dynamics.base import make_model, save_model
    from pingnav.dynamics.spec import FeatureSpec
    from pingnav.personalization.schemes import SchemeConfig, make_scheme

    spec = FeatureSpec(surroundings="none")
    model = make_model("linear", spec)
    model.w = np.random.default_rng(3).normal(0.0, 0.3, model.w.shape)
    save_model(model, sys.argv[1] + "/linear.npz")
    save_model(make_scheme("finetune", spec, SchemeConfig(seed=11)), sys.argv[1] + "/ft.npz")
    """
)
LOAD = textwrap.dedent(
    """
    import sys
    from pingnav.dynamics import load_model

    before = sorted(m for m in sys.modules if m.startswith("pingnav.personalization"))
    for name in ("linear", "ft"):
        m = load_model(sys.argv[1] + f"/{name}.npz")
        print(name, type(m).__module__ + ":" + type(m).__qualname__, m.name)
    print("imported before loading:", before)
    """
)


def _python(code: str, *args: str) -> str:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    out = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_a_saved_model_and_scheme_load_in_a_fresh_interpreter(tmp_path: Path) -> None:
    _python(SAVE, str(tmp_path))
    lines = _python(LOAD, str(tmp_path)).splitlines()
    assert lines == [
        "linear pingnav.dynamics.baselines:Linear linear",
        "ft pingnav.personalization.nets:FineTune finetune",
        "imported before loading: []",
    ]


def test_every_kind_maps_to_the_class_of_that_name() -> None:
    assert set(MODEL_NAMES) <= set(KINDS)
    for kind, path in KINDS.items():
        cls = model_class(kind)
        assert issubclass(cls, DynamicsModel) and cls.name == kind
        assert f"{cls.__module__}:{cls.__qualname__}" == path


def test_every_named_model_class_is_in_the_table() -> None:
    import pingnav.personalization.schemes  # noqa: F401  (defines the schemes)

    def named(c: type) -> list[type]:
        return [s for s in c.__subclasses__() if s.__module__.startswith("pingnav.")] + [
            d for s in c.__subclasses__() for d in named(s)
        ]

    found = {c.name: f"{c.__module__}:{c.__qualname__}" for c in named(DynamicsModel) if c.name}
    assert found == KINDS


def test_an_unknown_kind_and_an_unlisted_class_are_refused() -> None:
    with pytest.raises(ModelError, match=r"unknown model 'nope'; known: constant_velocity, "):
        model_class("nope")
    with pytest.raises(TypeError, match=r"named 'linear', but .*KINDS maps 'linear' to "):

        class Impostor(DynamicsModel):  # defining it is refused: the name is Linear's
            name = "linear"

    class Unnamed(DynamicsModel):  # a class without a name (a test double) is fine
        pass

    check_listed(Unnamed)  # no error: nothing to load it by
