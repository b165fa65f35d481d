"""Running the stages: each into ``OUT/<stage>/``, skipping those already done, then the
report (``docs/reproduce.md`` describes the folder and the resuming)."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pingnav.experiments.contract import Progress
from pingnav.experiments.datasets import DatasetNotFound, DataSource
from pingnav.experiments.reproduce.report import build_report, stage_state
from pingnav.experiments.reproduce.stages import (
    STAGE_REGISTRY,
    ReproduceConfig,
    ReproduceError,
    Stage,
    StageSkipped,
    stage_configs,
)
from pingnav.experiments.runner import FoldRunner
from pingnav.fsio import plain, write_json_atomic

__all__ = ["run_reproduce"]


@contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _stage_progress(progress: Progress | None, stage: str) -> Progress | None:
    """An experiment's ``progress(part, done, total)`` as the stage's: ``stage`` for the
    part ``""``, else ``stage/part``."""
    if progress is None:
        return None

    def go(part: str, done: int, total: int) -> None:
        progress(f"{stage}/{part}" if part else stage, done, total)

    return go


def _run_stage(
    stage: Stage,
    config: Any,
    folder: Path,
    runner: FoldRunner | None,
    progress: Progress | None,
) -> None:
    """The stage's experiment into ``folder``; :class:`StageSkipped` when its shared data
    is absent."""
    data = getattr(config, "data", None)
    if isinstance(data, DataSource) and (why := data.missing()) is not None:
        raise StageSkipped(why)
    run = stage.runner()
    try:
        run(config, folder, runner=runner, progress=_stage_progress(progress, stage.name))
    except DatasetNotFound as e:
        raise StageSkipped(str(e)) from None


def _run_stages(
    cfg: ReproduceConfig,
    out: Path,
    wanted: list[str],
    resolved: dict[str, dict[str, Any]],
    progress: Progress | None,
    say: Callable[[str], None],
    runner: FoldRunner | None,
) -> dict[str, str]:
    """Run the wanted stages in order; returns what happened to each (ran, reused,
    skipped)."""
    from pingnav.cache import cache_key, code_version

    status: dict[str, str] = {}
    for name, stage in STAGE_REGISTRY.items():
        if name not in wanted:
            continue
        record = stage.record(cfg)
        key = cache_key(name, record)
        state, _info = stage_state(out, name, key)
        if state == "done":
            status[name] = "reused"
            say(f"{name}: done before (config {key}), reused")
            if progress is not None:
                progress(f"{name} (reused)", 1, 1)
            continue
        folder = out / name
        if folder.exists():
            say(f"{name}: removing the unfinished or outdated {folder}")
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        say(f"{name}: running")
        s0 = time.perf_counter()
        saved: dict[str, Any] = {
            "stage": name,
            "key": key,
            "config": resolved[name],
            "code_version": code_version(),
        }
        try:
            _run_stage(stage, record["config"], folder, runner, progress)
        except StageSkipped as e:
            saved["skipped"] = str(e)
            status[name] = "skipped"
            say(f"{name}: skipped: {e}")
            if progress is not None:
                progress(f"{name} (skipped)", 1, 1)
        else:
            status[name] = "ran"
            if not (folder / "metrics.json").is_file():
                raise ReproduceError(f"stage {name} wrote no metrics.json", file=folder)
        saved["seconds"] = round(time.perf_counter() - s0, 2)
        saved["finished_utc"] = datetime.now(UTC).isoformat(timespec="seconds")
        write_json_atomic(folder / "stage.json", saved)
        if status[name] == "ran":
            say(f"{name}: finished in {saved['seconds']:.1f} s")
    return status


def run_reproduce(
    cfg: ReproduceConfig,
    out_dir: str | Path,
    *,
    progress: Progress | None = None,
    stages: Iterable[str] | None = None,
    log: Callable[[str], None] | None = None,
    runner: FoldRunner | None = None,
) -> dict[str, Any]:
    """Run the stages (all, or those named in ``stages``), skipping those already done,
    then write the report; returns the top-level metrics (``docs/reproduce.md``).
    ``runner`` runs every stage's folds and trials (default: each experiment's
    :class:`~pingnav.experiments.runner.LocalRunner` of ``cfg.workers`` processes).

    ``progress(stage, done, total)``: per stage (and ``stage/part``) progress, compatible
    with the CLI's ``_StageBars``; ``log(msg)``: one line per event (a stage reused,
    skipped, finished). A KeyboardInterrupt or error inside a stage propagates; the
    stage is left without ``stage.json`` and reruns next time.
    """
    from pingnav.runinfo import write_run_info

    t0 = time.perf_counter()
    out = Path(out_dir)
    say = log or (lambda _msg: None)
    known = list(STAGE_REGISTRY)
    wanted = known if stages is None else list(dict.fromkeys(stages))
    unknown = [s for s in wanted if s not in STAGE_REGISTRY]
    if unknown:
        raise ReproduceError(f"unknown stage(s) {', '.join(unknown)}; known: {', '.join(known)}")
    out.mkdir(parents=True, exist_ok=True)
    resolved = stage_configs(cfg)
    write_json_atomic(out / "config.json", {"reproduce": plain(cfg), "stages": resolved})
    seeds = {"root": cfg.seed, "cohort": cfg.seed}
    write_run_info(out, seeds=seeds, config={"reproduce": cfg, "stages": resolved})

    with _torch_threads(cfg.threads):
        status = _run_stages(cfg, out, wanted, resolved, progress, say, runner)
    m = build_report(cfg, out, status=status, seconds=time.perf_counter() - t0)
    say(f"report: {out / 'report.html'}")
    return m
