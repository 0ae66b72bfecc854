"""The dask backend on a real cluster: a scheduler and two workers started as separate
processes (``dask scheduler`` / ``dask worker`` with nannies, as on a SLURM or PBS
allocation), reached through a scheduler file.

A worker SIGKILLed mid-sweep costs at most a reschedule of its point; a point that kills
every worker it lands on ends as a failed row (KilledWorker) instead of hanging the sweep; a
point over its time limit is failed and its worker restarted, which stops the call.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import doe_evaluators as ev
import numpy as np
import pandas as pd
import pytest

import doe
from doe.space import ParameterSpace
from studies.cli import main

distributed = pytest.importorskip("distributed")

TESTS = Path(__file__).resolve().parent
ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
    # two deaths of one task's worker make it a KilledWorker (the default, 3, is slower)
    "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1",
}
XY = ParameterSpace.from_dict(
    {"parameters": {"x": {"bounds": [0.0, 1.0]}, "y": {"bounds": [-1.0, 1.0]}}}
)


def _kill_session(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(10)


def _client(scheduler_file: Path):
    return distributed.Client(scheduler_file=str(scheduler_file), timeout="20s",
                              set_as_default=False)


def _worker_pids(scheduler_file: Path, n: int = 2, wait_s: float = 60) -> dict[str, int]:
    """Worker address -> pid, once ``n`` workers are registered."""
    with _client(scheduler_file) as client:
        client.wait_for_workers(n, timeout=wait_s)
        return client.run(os.getpid)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes (1 thread each, with nannies)."""
    folder = tmp_path_factory.mktemp("dask")
    scheduler_file = folder / "scheduler.json"
    common = ["--no-dashboard", "--host", "127.0.0.1"]
    procs = [subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--scheduler-file",
         str(scheduler_file), "--port", "0", *common],
        env=ENV, cwd=folder, start_new_session=True, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        for i in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                 str(scheduler_file), "--nthreads", "1", "--nworkers", "1", "--name", f"w{i}",
                 *common],
                env=ENV, cwd=folder, start_new_session=True, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL))
        _worker_pids(scheduler_file)
        yield scheduler_file
    finally:
        for proc in procs:
            _kill_session(proc)


def _within(seconds: float, call):
    """``call()`` in a daemon thread; fails the test (instead of hanging the suite) if it
    has not returned after ``seconds``."""
    box: dict = {}

    def target() -> None:
        try:
            box["value"] = call()
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            box["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"still running after {seconds} s"
    if "error" in box:
        raise box["error"]
    return box["value"]


def _starts(log_dir: Path) -> list[tuple[float, int]]:
    path = log_dir / "starts.log"
    if not path.exists():
        return []
    return [(float(x), int(pid)) for x, pid in
            (line.split() for line in path.read_text().splitlines() if line)]


def test_a_worker_sigkilled_mid_sweep_loses_nothing(cluster, tmp_path):
    n = 12
    log_dir = tmp_path / "log"
    log_dir.mkdir()
    space = XY.with_fixed("log_dir", str(log_dir)).with_fixed("delay_s", 0.6)
    design = doe.design_lhs(XY, n, seed=4)
    out = tmp_path / "study"
    box: dict = {}

    def sweep() -> None:
        try:
            box["study"] = doe.run_sweep(space, design, ev.logged, out, backend="dask",
                                         scheduler=str(cluster), chunk_size=1, progress=False)
        except BaseException as exc:  # noqa: BLE001 - reported by the test below
            box["error"] = exc

    pids = _worker_pids(cluster)
    thread = threading.Thread(target=sweep, daemon=True)
    thread.start()
    # kill a worker while it evaluates a point: the third start logged by a worker pid
    deadline = time.monotonic() + 60
    victim = None
    while victim is None and time.monotonic() < deadline:
        started = [s for s in _starts(log_dir) if s[1] in pids.values()]
        if len(started) >= 3:
            victim = started[-1]
        time.sleep(0.02)
    assert victim is not None, "the sweep did not start"
    os.kill(victim[1], signal.SIGKILL)
    thread.join(120)
    assert not thread.is_alive() and "error" not in box, box.get("error")
    res = box["study"].results()
    assert res["point_id"].tolist() == list(range(n))  # exactly N distinct points
    starts = _starts(log_dir)
    on_victim = {x for x, pid in starts if pid == victim[1]}
    counts = pd.Series([x for x, _ in starts]).value_counts()
    # only points the killed worker had were run again (a result it had not yet reported
    # is lost with it); every other point ran once: nothing repeated, nothing lost
    assert set(counts[counts > 1].index) <= on_victim
    failed = res[res["status"] != "ok"]
    assert set(failed["x"]) <= on_victim and failed["error"].str.startswith("KilledWorker").all()
    # the point that was running when the worker died was retried (ok) or failed
    assert any(counts[x] == 2 for x in on_victim) or len(failed)
    ok = res["status"] == "ok"
    np.testing.assert_allclose(res.loc[ok, "f"], (res["x"] + res["y"])[ok])
    _worker_pids(cluster)  # the nanny restarted the killed worker: two workers again


def test_a_point_that_kills_its_workers_is_a_failed_row_not_a_hang(cluster, tmp_path):
    # on joblib's dask backend this sweep never returned (issue 17)
    design = pd.DataFrame({"x": [0.1, 0.95, 0.3, 0.5], "y": [0.0, 0.0, 0.1, 0.2]})
    t0 = time.monotonic()
    study = _within(90, lambda: doe.run_sweep(XY, design, ev.crashing, tmp_path / "s",
                                              backend="dask", scheduler=str(cluster),
                                              progress=False))
    res = study.results()
    assert res["point_id"].tolist() == [0, 1, 2, 3]
    crashed = res["x"] >= 0.9
    assert res.loc[crashed, "error"].str.startswith("KilledWorker").all()
    assert (res.loc[~crashed, "status"] == "ok").all()
    assert time.monotonic() - t0 < 90
    _worker_pids(cluster)


def test_an_overrun_is_failed_and_its_worker_restarted(cluster, tmp_path):
    design = pd.DataFrame({"x": [0.95, 0.1], "y": [0.0, 0.5]})  # 0.95 hangs for an hour
    before = _worker_pids(cluster)
    study = _within(90, lambda: doe.run_sweep(XY, design, ev.misbehaving, tmp_path / "s",
                                              backend="dask", scheduler=str(cluster),
                                              timeout_s=1.0, progress=False))
    res = study.results().set_index("point_id")
    assert res.loc[0, "status"] == "failed"
    assert res.loc[0, "error"].startswith("PointTimeout: exceeded the time limit of 1 s")
    assert res.loc[0, "error"].endswith("its worker was restarted")
    assert res.loc[1, "status"] == "ok"
    after = _worker_pids(cluster)
    # the hung call is gone with its process: one worker process is new
    assert set(after.values()) != set(before.values())
    hung = int(study.results(include_meta=True)["_worker"].iloc[0].split(":")[1])
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and doe._environment.pid_alive(hung):
        time.sleep(0.1)
    assert not doe._environment.pid_alive(hung)


def test_every_evaluating_command_reaches_the_scheduler(cluster, tmp_path, capsys):
    """sweep, refine, sensitivity --method morris and propose (its verification) run their
    points on the cluster named by a scheduler file (``--scheduler FILE``)."""
    space = tmp_path / "space.toml"
    space.write_text(
        '[study]\nevaluator = "doe_evaluators:smooth"\n[parameters.x]\nbounds = [0.0, 1.0]\n'
        '[parameters.y]\nbounds = [-1.0, 1.0]\n')
    out = tmp_path / "study"
    assert main(["sweep", str(space), "--n", "16", "--out", str(out), "--scheduler",
                 str(cluster), "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["done"] == 16
    run = doe.open_study(out).manifest["runs"][-1]
    assert run["backend"] == "dask" and not run["local_cluster"]
    pids = set(_worker_pids(cluster).values())
    workers = {int(w.split(":")[1]) for w in
               doe.open_study(out).results(include_meta=True)["_worker"]}
    assert workers <= pids  # evaluated on the cluster's workers, not here
    assert main(["sensitivity", str(out), "--method", "morris", "--n", "4", "--target", "f",
                 "--scheduler", str(cluster), "--json"]) == 0
    sub = Path(json.loads(capsys.readouterr().out)["sub_study"])
    assert doe.open_study(sub).manifest["runs"][-1]["backend"] == "dask"


def _bad_scheduler(tmp_path, capsys, target: str) -> None:
    space = tmp_path / "space.toml"
    space.write_text('[parameters.x]\nbounds = [0.0, 1.0]\n')
    rc = main(["sweep", str(space), "--n", "4", "--out", str(tmp_path / "o"),
               "--evaluator", "doe.analytic:nothing", "--scheduler", target])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "scheduler" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["space.toml"]


def test_a_missing_scheduler_file_is_one_line(tmp_path, capsys):
    _bad_scheduler(tmp_path, capsys, str(tmp_path / "missing-scheduler.json"))


@pytest.mark.slow  # the client waits its 10 s connect timeout
def test_an_unreachable_scheduler_is_one_line(tmp_path, capsys):
    _bad_scheduler(tmp_path, capsys, "tcp://127.0.0.1:9")


TOY_SPACE = """
[study]
evaluator = "studies.proposals.toy:evaluate"
[parameters.neck_width_mm]
bounds = [0.5, 2.0]
[parameters.neck_height_mm]
bounds = [0.5, 1.5]
[parameters.friction_coefficient]
bounds = [0.2, 1.2]
[fixed]
shoulder_edge_mm = 0.0
arm_force_n = 10.0
glass = "dry"
speed_rad_s = 1.8
"""


def test_refine_and_the_proposals_verification_run_on_the_cluster(cluster, tmp_path, capsys):
    (tmp_path / "toy.toml").write_text(TOY_SPACE)
    out = tmp_path / "toy"
    assert main(["sweep", str(tmp_path / "toy.toml"), "--n", "24", "--out", str(out),
                 "--scheduler", str(cluster), "--no-progress"]) == 0
    capsys.readouterr()
    # The stop rule is not under test here: with a smooth toy the surrogate can be sure
    # enough (min U > 2) before adding anything, so --u-stop is set out of reach.
    assert main(["refine", str(out), "--budget", "2", "--batch", "2", "--candidates", "100",
                 "--u-stop", "1e9", "--scheduler", str(cluster), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_added"] == 2
    assert doe.open_study(out).manifest["runs"][-1]["backend"] == "dask"
    assert main(["propose", str(out), "--trials", "6", "--top", "1", "--force",
                 "--scheduler", str(cluster), "--json"]) == 0
    capsys.readouterr()
    subs = sorted((out / "proposals").glob("verify-*"))
    assert subs and all(doe.open_study(s).manifest["runs"][-1]["backend"] == "dask"
                        for s in subs)


def test_the_reconciliation_fe_grid_runs_on_the_cluster(cluster, tmp_path):
    """``reconcile --scheduler`` hands the emulator ``doe.backends.dask_map``: the FE records of
    its grid are made by the cluster's workers and give the local run's predictions."""
    from doe.backends import dask_client, dask_map
    from studies.reconcile import FEEmulator

    rows = pd.DataFrame({"glass": ["dry", "wet"], "speed_rad_s": [1.8, 2.5],
                         "arm_force_n": [10.0, 12.0], "friction_coefficient": [np.nan] * 2,
                         "kind": ["operating"] * 2})
    local = FEEmulator(ev.fe_like_record, evaluator_id="fake", n_friction=3)
    with dask_client(scheduler=str(cluster)) as (client, _):
        remote = FEEmulator(ev.fe_like_record, evaluator_id="fake", n_friction=3,
                            map=dask_map(client), cache_dir=tmp_path / "cache")
        got = remote.predict(rows, {"friction_dry": 0.7, "friction_wet": 0.4}, {})
    want = local.predict(rows, {"friction_dry": 0.7, "friction_wet": 0.4}, {})
    pd.testing.assert_frame_equal(got, want)
    records = [json.loads(p.read_text())["record"] for p in (tmp_path / "cache").glob("*.json")]
    assert len(records) == 6 and {r["pid"] for r in records} <= set(
        _worker_pids(cluster).values())
