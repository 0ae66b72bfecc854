"""The optuna search: seeded, resumable after a stop or a kill, shared by two processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from chatter import InvalidParameter, StudyError
from studies.proposals import RobustObjective, design_search, open_storage, operating_points, toy

BOUNDS = {"neck_width_mm": (0.5, 2.0), "neck_height_mm": (0.5, 1.5),
          "shoulder_edge_mm": (0.0, 0.4)}
ROOT = Path(__file__).resolve().parents[1]


def predict(X: pd.DataFrame):
    y = np.array([toy.evaluate(**r)["instability_index"] for r in X.to_dict("records")])
    return y, np.zeros(len(y))


def objective(kappa: float = 2.0, delay_s: float = 0.0) -> RobustObjective:
    """The toy's worst case over the operating grid; ``delay_s`` makes each trial slow."""
    ops = operating_points({"friction_coefficient": (0.2, 1.2), "arm_force_n": (6.0, 18.0)})

    def slow(X):
        time.sleep(delay_s)
        return predict(X)

    return RobustObjective(predict=slow if delay_s else predict, operating=ops, kappa=kappa)


def params(study) -> list[tuple]:
    return [tuple(t.params[n] for n in BOUNDS) for t in study.trials if t.state.is_finished()]


def test_same_seed_same_trials_and_seeded_sweep_points(tmp_path):
    seeds = pd.DataFrame({"neck_width_mm": [1.0, 2.0, 9.0], "neck_height_mm": [1.0, 1.0, 1.0],
                          "shoulder_edge_mm": [0.0, 0.0, 0.0]})  # the third is out of bounds
    a = design_search(objective(), BOUNDS, n_trials=15, seed=3, seed_designs=seeds)
    b = design_search(objective(), BOUNDS, n_trials=15, seed=3, seed_designs=seeds)
    assert params(a) == params(b)
    assert params(a)[:2] == [(1.0, 1.0, 0.0), (2.0, 1.0, 0.0)]
    c = design_search(objective(), BOUNDS, n_trials=15, seed=4)
    assert params(c) != params(a)
    # the values are the toy's closed-form worst case
    t = a.trials[0]
    assert t.value == pytest.approx(toy.worst_case_index(*params(a)[0]))


def test_resume_after_a_stop_continues_with_the_trials_done(tmp_path):
    path = tmp_path / "optuna.journal"

    def stop_after_5(study, trial):
        if len(study.trials) >= 5:
            study.stop()

    first = design_search(objective(), BOUNDS, n_trials=20, storage=str(path), seed=0,
                          callbacks=[stop_after_5])
    done = params(first)
    assert len(done) == 5
    resumed = design_search(objective(), BOUNDS, n_trials=20, storage=str(path), seed=0)
    assert len(params(resumed)) == 20
    assert params(resumed)[:5] == done  # kept, not repeated
    again = design_search(objective(), BOUNDS, n_trials=20, storage=str(path), seed=0)
    assert len(again.trials) == 20  # nothing left to do
    with pytest.raises(StudyError, match="other settings .*kappa"):
        design_search(objective(kappa=0.0), BOUNDS, n_trials=25, storage=str(path))


WORKER = textwrap.dedent(
    """
    import sys, time
    import optuna
    sys.path.insert(0, {tests!r})
    from test_proposals_search import BOUNDS, objective
    from studies.proposals import design_search
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage, worker, n, delay = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    design_search(objective(delay_s=delay), BOUNDS, n_trials=n, storage=storage, seed=0,
                  worker=worker)
    print("done", worker)
    """
)


def _worker(tmp_path: Path, storage: str, worker: int, n: int, delay: float = 0.0):
    script = tmp_path / "worker.py"
    script.write_text(WORKER.format(tests=str(ROOT / "tests")), encoding="utf-8")
    return subprocess.Popen([sys.executable, str(script), storage, str(worker), str(n),
                             str(delay)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT)


def _complete(path: Path) -> list:
    import optuna

    study = optuna.load_study(study_name="proposals", storage=open_storage(str(path)))
    return study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))


def test_two_workers_share_one_journal_storage(tmp_path):
    path = tmp_path / "shared.journal"
    design_search(objective(), BOUNDS, n_trials=1, storage=str(path))  # create, store settings
    procs = [_worker(tmp_path, str(path), w, 24) for w in (1, 2)]
    for p in procs:
        out, err = p.communicate(timeout=240)
        assert p.returncode == 0, err
        assert "lock" not in err.lower()
    done = _complete(path)
    assert 24 <= len(done) <= 25  # MaxTrialsCallback: one running trial may finish past it
    assert len({tuple(t.params.values()) for t in done}) == len(done)


def test_resume_after_the_process_is_killed(tmp_path):
    path = tmp_path / "killed.journal"
    proc = _worker(tmp_path, str(path), 0, 40, delay=0.2)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and len(_complete(path)) >= 3:
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()[1]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    before = _complete(path)
    assert 3 <= len(before) < 40
    resumed = design_search(objective(), BOUNDS, n_trials=12, storage=str(path), seed=0)
    import optuna

    complete = resumed.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert len(complete) == max(12, len(before))
    assert [t.params for t in complete[: len(before)]] == [t.params for t in before]


def test_bad_trials_and_unreachable_storage(tmp_path):
    with pytest.raises(InvalidParameter, match="n_trials"):
        design_search(objective(), BOUNDS, n_trials=0)
    with pytest.raises(StudyError, match="cannot open the database"):
        open_storage("postgresql+psycopg2://nobody@127.0.0.1:1/none")
    with pytest.raises(StudyError, match="cannot open the database"):
        open_storage(f"sqlite:///{tmp_path}/missing/dir/x.db")
    with pytest.raises(InvalidParameter, match="low < high"):
        design_search(objective(), {"neck_width_mm": (2.0, 1.0)}, n_trials=1)


def test_sqlite_url_storage_resumes(tmp_path):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    design_search(objective(), BOUNDS, n_trials=4, storage=url, seed=0)
    study = design_search(objective(), BOUNDS, n_trials=8, storage=url, seed=0)
    assert len(study.trials) == 8
