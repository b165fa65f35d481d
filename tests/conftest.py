"""Shared fixtures: where the real data of ../shared/data lives (or PINGNAV_SHARED_DATA)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    env = os.environ.get("PINGNAV_SHARED_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The shared data folder; tests that need it skip, saying so, where it is absent."""
    d = shared_data_dir()
    if not d.is_dir():
        pytest.skip(f"shared data folder {d} is absent (set PINGNAV_SHARED_DATA to use another)")
    return d


@pytest.fixture(scope="session")
def cmu_dir(shared_data: Path) -> Path:
    d = shared_data / "maps" / "cmu-hulop"
    if not (d / "features.json").is_file():
        pytest.skip(f"{d}/features.json is absent from the shared data")
    return d


@pytest.fixture(scope="session", autouse=True)
def private_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Artifacts the tests cache (pingnav.cache) go to a temporary folder, not the user's
    ~/.cache; tests that check the cache set PINGNAV_CACHE themselves."""
    mp = pytest.MonkeyPatch()
    mp.setenv("PINGNAV_CACHE", str(tmp_path_factory.mktemp("pingnav-cache")))
    yield
    mp.undo()


@pytest.fixture(scope="module")
def ray_runner(request: pytest.FixtureRequest) -> Iterator[object]:
    """A RayRunner on a local Ray instance of 2 CPUs, shut down after the module; the
    module's tests skip, saying why, where Ray cannot start. The test module's own task
    functions are sent to the workers by value (they cannot import a test module)."""
    from pingnav.experiments.runner import RayRunner, RunnerError

    try:
        runner = RayRunner(num_cpus=2)
    except RunnerError as e:
        pytest.skip(f"ray cannot start here: {e}")
    import ray.cloudpickle

    ray.cloudpickle.register_pickle_by_value(request.module)
    with runner:
        yield runner


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """Tiny LSTMs train ~10x faster on one thread than on two busy cores: a module that
    trains them runs on one (``pytestmark = pytest.mark.usefixtures(...)``)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
