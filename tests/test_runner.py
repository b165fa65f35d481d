"""The fold runners: the Ray runner gives the local runner's results for the same tasks,
keeps task order, runs a job again when its worker dies, and raises a fold's own error;
Ctrl-C of a multi-process run ends with the parent's one line."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pingnav.dynamics.transitions import build_transitions
from pingnav.engine.cohort import CohortConfig, generate_cohort
from pingnav.errors import PingnavError
from pingnav.experiments.prediction import PredictionConfig, folds_loo, run_fold, spec_for
from pingnav.experiments.runner import LocalRunner, RunnerError, make_runner

ROOT = Path(__file__).resolve().parents[1]


def nap_then_echo(x: float) -> float:
    time.sleep(x)
    return x


def die_once(marker: str) -> int:
    """Kill this worker process the first time (writing its pid to ``marker``); the job
    run again returns the pid of the worker that ran it."""
    m = Path(marker)
    if not m.exists():
        m.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return os.getpid()


def fail_as_user(x: int) -> int:
    raise PingnavError(f"fold {x} cannot run", item="the fold")


@pytest.fixture(scope="module")
def fold_tasks() -> list:
    from pingnav.building.default import default_building

    ds, _ = generate_cohort(CohortConfig(seed=3, n_users=3, guide_dog_users=0, routes=("route1",)))
    plan = default_building()
    cfg = PredictionConfig(
        models=("lstm_reparam", "constant_velocity"),
        horizons_s=(5.0,),
        lstm_hidden=8,
        lstm_updates=15,
        seed=7,
    )
    ts = build_transitions(ds, spec_for(cfg, True), plan)
    return folds_loo(ts, plan, cfg)


def test_ray_runner_equals_local_runner_on_prediction_folds(ray_runner, fold_tasks) -> None:
    local = LocalRunner(workers=2).map(run_fold, fold_tasks)
    remote = ray_runner.map(run_fold, fold_tasks)
    assert [r.name for r in remote] == [t.name for t in fold_tasks]
    for a, b in zip(local, remote, strict=True):
        assert a.seeds == b.seeds
        assert a.fit["lstm_reparam"]["loss_last"] == b.fit["lstm_reparam"]["loss_last"]
        for model in ("lstm_reparam", "constant_velocity"):
            ea, eb = a.errors[model]["5"], b.errors[model]["5"]
            assert len(ea.epe_m) > 0
            np.testing.assert_array_equal(ea.epe_m, eb.epe_m)
            np.testing.assert_array_equal(ea.heading_err_deg, eb.heading_err_deg)


def test_ray_runner_keeps_task_order_and_counts_progress(ray_runner) -> None:
    tasks = [1.5, 0.0, 0.8, 0.1]  # finish out of order on 2 CPUs
    seen: list[tuple[int, int]] = []
    assert ray_runner.map(nap_then_echo, tasks, progress=lambda d, n: seen.append((d, n))) == tasks
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert ray_runner.map(nap_then_echo, []) == []


def test_killed_worker_runs_the_job_again(ray_runner, tmp_path: Path) -> None:
    marker = tmp_path / "killed"
    (pid,) = ray_runner.map(die_once, [str(marker)])
    killed = int(marker.read_text())
    assert pid != killed  # the first worker died; another ran the job to the end


def test_a_fold_error_is_raised_as_itself(ray_runner) -> None:
    with pytest.raises(PingnavError) as e:
        ray_runner.map(fail_as_user, [1, 2])
    assert "cannot run" in str(e.value) and "\n" not in str(e.value)


def test_make_runner_errors_name_the_option() -> None:
    with pytest.raises(RunnerError, match="--ray-address: needs --runner ray"):
        make_runner("local", workers=2, address="auto")
    with pytest.raises(RunnerError, match="--runner: unknown runner 'dask'"):
        make_runner("dask", workers=2, address=None)
    with pytest.raises(RunnerError, match="--workers"):
        make_runner("local", workers=0, address=None)
    assert isinstance(make_runner("local", workers=3, address=None), LocalRunner)


def _run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "RAY_ADDRESS": ""}
    return subprocess.run(
        [sys.executable, "-m", "pingnav", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )


def test_no_cluster_at_the_address_is_one_line(tmp_path: Path) -> None:
    # (not 'auto': that joins any Ray running on this machine, the fixture's included;
    # Ray Client gives up on a closed port after about 30 s)
    pytest.importorskip("ray")
    p = _run_cli(
        "experiment", "navigation", "--out", str(tmp_path / "o"), "--policies", "navcog",
        "--trials", "1", "--runner", "ray", "--ray-address", "ray://127.0.0.1:1",
    )  # fmt: skip
    assert p.returncode == 2, p.stderr
    lines = [x for x in p.stderr.splitlines() if x.startswith("pingnav: error")]
    assert lines == [
        "pingnav: error: --ray-address: cannot join Ray at ray://127.0.0.1:1: "
        "ray client connection timeout"
    ], p.stderr


CTRL_C_SCRIPT = """
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
sys.path.insert(0, {tests!r})
import click
import pingnav.cli as c
from pingnav.experiments.runner import make_runner
import test_runner

if sys.argv[1] == "ray":
    import ray.cloudpickle
    ray.cloudpickle.register_pickle_by_value(test_runner)

@c.cli.command("naps")
@click.option("--runner", default="local")
def naps(runner):
    with make_runner(runner, workers=2) as r:
        r.map(test_runner.nap_then_echo, [60.0, 60.0, 60.0])

if __name__ == "__main__":
    sys.exit(c.main(["naps", "--runner", sys.argv[1]]))
"""


@pytest.mark.serial
@pytest.mark.parametrize(("kind", "start_s"), [("local", 8), ("ray", 25)])
def test_ctrl_c_of_a_parallel_run_is_one_line(tmp_path: Path, kind: str, start_s: float) -> None:
    if kind == "ray":
        pytest.importorskip("ray")
    script = tmp_path / "naps.py"
    script.write_text(CTRL_C_SCRIPT.format(tests=str(ROOT / "tests")))
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    p = subprocess.Popen(
        [sys.executable, str(script), kind],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # its own process group, as a terminal's job
    )
    time.sleep(start_s)  # the workers are started and napping
    t0 = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)  # what Ctrl-C sends: to the parent and its workers
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130
    assert time.monotonic() - t0 < 10  # the workers were stopped, not waited for
    assert [x for x in err.splitlines() if x.strip()] == ["interrupted"], err
