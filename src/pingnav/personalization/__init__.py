"""Personalization: adapting a dynamics model to a new user (paper Sec. 3.2, Algorithm 2).

The schemes (``scratch``, ``finetune``, ``finetune_mh``, ``experts``, ``experts_ns``) and
their training live in :mod:`pingnav.personalization.schemes`; this package exports
their public names, loaded on first use (``import pingnav.personalization`` stays light:
PyTorch is imported when a name is).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "AGNOSTIC",
    "PAPER_RULE",
    "SCHEMES",
    "SCHEME_NAMES",
    "Experts",
    "ExpertsNS",
    "FineTune",
    "FineTuneMH",
    "Member",
    "Scheme",
    "SchemeConfig",
    "Scratch",
    "UpdateReport",
    "expert_plan",
    "make_scheme",
    "segment_batch",
    "train_experts",
    "train_member",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("pingnav.personalization.schemes"), name)
    raise AttributeError(f"module 'pingnav.personalization' has no attribute {name!r}")
