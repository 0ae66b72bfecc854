"""The optuna journal of ``chatter propose`` after a killed run (issue 17): a left-over journal
lock on a relative study path hung the next run forever (with an absolute path it waited
30 s), and the killed run's trial stayed RUNNING. The next run now removes the lock and fails
the trial, each said in one line, and finishes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest

import doe
from studies.proposals import toy
from studies.proposals._search import journal_session, open_storage

TESTS = Path(__file__).resolve().parent
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
SPACE = """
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


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("journal")
    (root / "toy.toml").write_text(SPACE)
    space = doe.load_space(root / "toy.toml")
    doe.run_sweep(space, doe.design_lhs(space, 30, seed=0), toy.evaluate, root / "d2",
                  backend="serial", progress=False)
    return root


def _propose(root: Path, study: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "studies", "propose", study, "--trials", "5", "--top", "1",
         "--backend", "serial", "--force", "--json", *extra],
        cwd=root, env=ENV, capture_output=True, text=True, timeout=120)


def test_a_killed_runs_lock_and_running_trial_are_cleaned_by_the_next(root):
    journal = root / "d2" / "proposals" / "optuna.journal"
    journal.parent.mkdir(exist_ok=True)
    study = optuna.create_study(storage=open_storage(str(journal)), study_name="proposals",
                                direction="minimize")
    study.ask()  # a trial that the killed process never told
    # the reproduction of the issue: the lock a propose killed inside a write leaves behind,
    # on the relative study path it was started with
    os.symlink("d2/proposals/optuna.journal", f"{journal}.lock")
    r = _propose(root, "d2")  # hung forever before (optuna waits on the dangling link)
    assert r.returncode == 0, r.stderr
    (line,) = [x for x in r.stderr.splitlines() if "journal lock" in x]
    assert "removed the optuna journal lock" in line and "left by a killed run" in line
    assert not os.path.lexists(f"{journal}.lock")
    assert "marked 1 trial(s) left RUNNING by a killed run as FAIL" in r.stderr
    trials = optuna.load_study(study_name="proposals", storage=open_storage(str(journal))).trials
    assert trials[0].state == optuna.trial.TrialState.FAIL
    assert optuna.trial.TrialState.RUNNING not in [t.state for t in trials]
    assert sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials) == 5


def test_a_run_beside_a_live_one_touches_nothing(tmp_path):
    """While another run holds the journal (a second worker on one storage), a new run
    neither removes the journal lock nor fails RUNNING trials: they may be live."""
    journal = tmp_path / "j.journal"
    with journal_session(str(journal)):  # the live run, inside a trial and a write
        study = optuna.create_study(storage=open_storage(str(journal)), study_name="s",
                                    direction="minimize")
        study.ask()
        os.symlink(str(journal), f"{journal}.lock")  # it is inside a write right now
        with journal_session(str(journal)):  # the second worker
            assert os.path.lexists(f"{journal}.lock")
        os.unlink(f"{journal}.lock")
    running = optuna.load_study(study_name="s", storage=open_storage(str(journal))).trials
    assert running[0].state == optuna.trial.TrialState.RUNNING
