"""Personalization: adapting a dynamics model to a new user (paper Sec. 3.2, Algorithm 2).

The schemes (``scratch``, ``finetune``, ``finetune_mh``, ``experts``, ``experts_ns``):
their base and config (``base``), the nets (``nets``), the weighted experts
(``experts``), the experts' training (``training``), and ``schemes``, which holds them all.

Lazy face: see docs/architecture.md ("Package faces").
"""

from typing import TYPE_CHECKING

import lazy_loader  # type: ignore[import-untyped]

if TYPE_CHECKING:
    from pingnav.personalization.base import AGNOSTIC as AGNOSTIC
    from pingnav.personalization.base import PAPER_RULE as PAPER_RULE
    from pingnav.personalization.base import SCHEME_NAMES as SCHEME_NAMES
    from pingnav.personalization.base import Scheme as Scheme
    from pingnav.personalization.base import SchemeConfig as SchemeConfig
    from pingnav.personalization.base import UpdateReport as UpdateReport
    from pingnav.personalization.base import segment_batch as segment_batch
    from pingnav.personalization.experts import Experts as Experts
    from pingnav.personalization.experts import ExpertsNS as ExpertsNS
    from pingnav.personalization.nets import FineTune as FineTune
    from pingnav.personalization.nets import FineTuneMH as FineTuneMH
    from pingnav.personalization.nets import Scratch as Scratch
    from pingnav.personalization.schemes import SCHEMES as SCHEMES
    from pingnav.personalization.schemes import make_scheme as make_scheme
    from pingnav.personalization.training import Member as Member
    from pingnav.personalization.training import expert_plan as expert_plan
    from pingnav.personalization.training import train_experts as train_experts
    from pingnav.personalization.training import train_member as train_member

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "base": [
            "AGNOSTIC",
            "PAPER_RULE",
            "SCHEME_NAMES",
            "Scheme",
            "SchemeConfig",
            "UpdateReport",
            "segment_batch",
        ],
        "experts": ["Experts", "ExpertsNS"],
        "nets": ["FineTune", "FineTuneMH", "Scratch"],
        "training": ["Member", "expert_plan", "train_experts", "train_member"],
        "schemes": ["SCHEMES", "make_scheme"],
    },
)
