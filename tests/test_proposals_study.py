"""``propose_study`` and ``chatter propose`` on a study swept with the toy evaluator."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import doe
from chatter import InvalidParameter, StudyError
from studies.proposals import propose_study, split_space, toy

ROOT = Path(__file__).resolve().parents[1]
SPACE = """
[study]
name = "toy"
evaluator = "studies.proposals.toy:evaluate"

[parameters.neck_width_mm]
bounds = [0.5, 2.0]
[parameters.neck_height_mm]
bounds = [0.5, 1.5]
[parameters.shoulder_edge_mm]
bounds = [0.0, 0.4]
[parameters.friction_coefficient]
bounds = [0.2, 1.2]
[parameters.arm_force_n]
bounds = [6.0, 18.0]
[parameters.glass]
kind = "categorical"
choices = ["dry", "wet"]

[fixed]
speed_rad_s = 1.8
"""


def _toy_study(root: Path, evaluator: str, n: int, seed: int) -> Path:
    """A toy study swept serially: ``evaluator`` a name in ``studies.proposals.toy``."""
    spec = "studies.proposals.toy:evaluate"
    (root / "toy.toml").write_text(SPACE.replace(spec, f"studies.proposals.toy:{evaluator}"),
                                   encoding="utf-8")
    space = doe.load_space(root / "toy.toml")
    out = root / "toy"
    doe.run_sweep(space, doe.design_lhs(space, n, seed=seed), getattr(toy, evaluator), out,
                  backend="serial", jobs=1, progress=False)
    return out


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory) -> Path:
    return _toy_study(tmp_path_factory.mktemp("prop"), "evaluate", 50, seed=0)


def test_split_space_design_vs_operating(study_dir):
    design, ranges, choices = split_space(doe.open_study(study_dir).space)
    assert list(design) == ["neck_width_mm", "neck_height_mm", "shoulder_edge_mm"]
    assert ranges == {"friction_coefficient": (0.2, 1.2), "arm_force_n": (6.0, 18.0)}
    assert choices == {"glass": ["dry", "wet"]}
    with pytest.raises(InvalidParameter, match="not free parameters"):
        split_space(doe.open_study(study_dir).space, ["speed_rad_s"])


def test_propose_study_end_to_end(study_dir):
    report = propose_study(study_dir, n_trials=30, top_k=2, backend="serial", jobs=1,
                           constraints=[("contact_force_n", None, 21.0)])
    assert report.settings["gate"]["passed"] is True  # GP on 50 toy points
    assert report.settings["n_operating_points"] == 3 * 3 * 2  # friction x force x glass
    assert report.proposals
    for p in report.proposals:
        assert p["verified_quiet"] and p["n_points"] == 18 and p["n_failed"] == 0
        assert p["verified"] == pytest.approx(toy.worst_case_index(**p["parameters"]))
        assert p["verified_constraint_contact_force_n"] <= 0
    assert report.comparison["beats_every_preset"] is True
    reports = study_dir / "reports"
    data = json.loads((reports / "proposals.json").read_text())
    assert {"proposals", "presets", "comparison"} <= set(data)
    assert {"parameters", "predicted", "verified", "verified_quiet"} <= set(data["presets"][0])
    table = pd.read_csv(reports / "proposals.csv")
    assert set(table["kind"]) == {"candidate", "preset"}
    runs = pd.read_csv(reports / "proposals-verification.csv")
    assert len(runs) == 18 * (len(report.candidates) + 6)
    assert (study_dir / "proposals" / "optuna.journal").is_file()
    # resuming: the stored trials are kept and the budget is a total
    again = propose_study(study_dir, n_trials=35, top_k=2, backend="serial", jobs=1,
                          constraints=[("contact_force_n", None, 21.0)], write=False)
    assert again.search["n_trials_complete"] == 35


def test_propose_study_refuses_bad_input(study_dir, tmp_path):
    with pytest.raises(InvalidParameter, match="trials"):
        propose_study(study_dir, n_trials=0)
    with pytest.raises(StudyError, match="cannot open the database"):
        propose_study(study_dir, storage=f"sqlite:///{tmp_path}/no/such/dir.db")
    with pytest.raises(StudyError, match="not a study directory"):
        propose_study(tmp_path)


def chatter(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "studies", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--trials", "0"], "--trials"),
        (["--top", "0"], "--top"),
        (["--storage", "postgresql+psycopg2://nobody@127.0.0.1:1/none"], "cannot open"),
        (["--keep", "contact_force_n"], "--keep"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(study_dir, args, message, capsys):
    from studies.cli import main

    # in-process (the exit-code mapping is the CLI's; one subprocess run per command below)
    assert main(["propose", str(study_dir), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_cli_propose_json(study_dir, tmp_path):
    proc = chatter("propose", str(study_dir), "--trials", "20", "--top", "2", "--backend",
                   "serial", "--storage", str(tmp_path / "cli.journal"), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert {"proposals", "presets"} <= set(out)
    for entry in out["proposals"] + out["presets"]:
        assert {"parameters", "predicted", "verified", "verified_quiet"} <= set(entry)
    assert all(p["verified_quiet"] for p in out["proposals"])


@pytest.fixture(scope="module")
def sprag_study_dir(tmp_path_factory) -> Path:
    return _toy_study(tmp_path_factory.mktemp("prop-sprag"), "evaluate_with_sprag", 60, seed=1)


def test_the_search_keeps_to_the_trusted_region(sprag_study_dir):
    """Wide necks are untrusted (toy.evaluate_with_sprag). Without the trust constraint the
    search follows the surrogate into them and verification cannot call anything quiet
    there; with it every candidate keeps to necks the classifier trusts."""
    free = propose_study(sprag_study_dir, n_trials=40, top_k=3, backend="serial", jobs=1,
                         min_trust=0, study_name="free", write=False)
    assert free.settings["trust_constraint"]["applied"] is False
    assert any(c["parameters"]["neck_width_mm"] >= toy.SPRAG_NECK_WIDTH_MM
               for c in free.candidates)
    kept = propose_study(sprag_study_dir, n_trials=40, top_k=3, backend="serial", jobs=1,
                         min_trust=0.9, study_name="kept", write=False)
    setting = kept.settings["trust_constraint"]
    assert setting["applied"] is True and setting["n_untrusted"] > 0
    assert kept.candidates
    for c in kept.candidates:
        assert c["parameters"]["neck_width_mm"] < toy.SPRAG_NECK_WIDTH_MM + 0.05
        assert c["all_converged"]  # every verified point trusted


def test_min_trust_is_checked(sprag_study_dir):
    with pytest.raises(InvalidParameter, match="min_trust"):
        propose_study(sprag_study_dir, n_trials=1, min_trust=1.5, write=False)


def test_no_feasible_trial_is_reported_not_raised(sprag_study_dir):
    """A trust level no design reaches (the classifier's P stays below 0.999 everywhere):
    optuna has no best trial; the round still selects, verifies and reports."""
    report = propose_study(sprag_study_dir, n_trials=12, top_k=2, backend="serial", jobs=1,
                           min_trust=0.999, study_name="strict", write=False)
    assert report.search["n_trials_feasible"] == 0
    assert report.search["best_trial"] is None
    assert report.candidates and not report.proposals
