"""A cached expert that no longer loads is named, with the way out (--fresh)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pingnav.experiments.demo import DemoConfig, DemoError, pretrained_experts


def test_broken_cached_experts_suggest_fresh(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PINGNAV_CACHE", str(tmp_path))
    import dataclasses

    base = DemoConfig().quick()
    cohort = dataclasses.replace(base.cohort, n_users=2, routes=("route1",))
    cfg = dataclasses.replace(base, cohort=cohort, expert_updates=2)
    pretrained_experts(cfg)
    (broken,) = list((tmp_path / "experts").glob("*/expert_0.npz"))
    broken.write_bytes(b"not a model")
    with pytest.raises(DemoError, match="--fresh"):
        pretrained_experts(cfg)
    models, reused = pretrained_experts(cfg, fresh=True)
    assert not reused["experts"] and models["experts"]
