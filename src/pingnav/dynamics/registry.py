"""The one registry of saved model kinds: each ``kind`` name (a model's ``name``, written
into its saved file) maps to the import path of the class that loads it.

Classes are imported lazily, on lookup, so the dynamics layer names the personalization
schemes without importing them, and loading a saved model or scheme does not depend on
what was imported before. A subclass of :class:`~pingnav.dynamics.base.DynamicsModel`
that sets a ``name`` must be listed here (checked when the class is defined).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from pingnav.dynamics.spec import ModelError

if TYPE_CHECKING:
    from pingnav.dynamics.base import DynamicsModel

__all__ = ["KINDS", "check_listed", "model_class"]

KINDS: dict[str, str] = {
    "constant_velocity": "pingnav.dynamics.baselines:ConstantVelocity",
    "kalman": "pingnav.dynamics.baselines:Kalman",
    "linear": "pingnav.dynamics.baselines:Linear",
    "lstm_reparam": "pingnav.dynamics.lstm:LSTMReparam",
    "lstm_velocity": "pingnav.dynamics.lstm:LSTMVelocity",
    "scratch": "pingnav.personalization.nets:Scratch",
    "finetune": "pingnav.personalization.nets:FineTune",
    "finetune_mh": "pingnav.personalization.nets:FineTuneMH",
    "experts": "pingnav.personalization.experts:Experts",
    "experts_ns": "pingnav.personalization.experts:ExpertsNS",
}
"""Saved model kind -> ``"module:ClassName"`` of the class that loads it."""


def model_class(kind: str) -> type[DynamicsModel]:
    """The class of saved model ``kind``, imported now if it was not yet; a
    :class:`~pingnav.dynamics.spec.ModelError` names an unknown kind."""
    path = KINDS.get(kind)
    if path is None:
        raise ModelError(f"unknown model {kind!r}; known: {', '.join(sorted(KINDS))}")
    module, _, qualname = path.partition(":")
    cls: type[DynamicsModel] = getattr(importlib.import_module(module), qualname)
    if cls.name != kind:
        raise ModelError(f"the registry maps {kind!r} to {path}, whose name is {cls.name!r}")
    return cls


def check_listed(cls: type) -> None:
    """Refuse (TypeError) a model class with a ``name`` that :data:`KINDS` does not map to
    it, so that every saved kind can be loaded in a fresh interpreter."""
    name = getattr(cls, "name", "")
    if not name:
        return
    path = f"{cls.__module__}:{cls.__qualname__}"
    if KINDS.get(name) != path:
        raise TypeError(
            f"model class {path} is named {name!r}, but pingnav.dynamics.registry.KINDS "
            f"maps {name!r} to {KINDS.get(name)!r}; list the class there"
        )
