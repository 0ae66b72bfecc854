"""Robust objective, diverse selection, verification and the end-to-end proposal logic.

The 'FE model' is the toy evaluator (``studies.proposals.toy``) whose quiet region is known in
closed form, so the tests can tell a right proposal from a wrong one.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from chatter import InvalidParameter
from studies.proposals import (
    DEFAULT_PRESETS,
    OutputConstraint,
    RobustObjective,
    normalised_distance,
    operating_points,
    propose_designs,
    select_diverse,
    summarize_verification,
    toy,
)

BOUNDS = {"neck_width_mm": (0.5, 2.0), "neck_height_mm": (0.5, 1.5),
          "shoulder_edge_mm": (0.0, 0.4)}
RANGES = {"friction_coefficient": (0.2, 1.2), "arm_force_n": (6.0, 18.0)}
HELD = {"speed_rad_s": 1.8, "glass": "dry"}


def toy_index(X: pd.DataFrame) -> np.ndarray:
    return np.array([toy.evaluate(**r)["instability_index"] for r in X.to_dict("records")])


class Predictor:
    """A 'surrogate' = the toy index shifted in the neck plane, with a constant std."""

    def __init__(self, shift_mm=(0.0, 0.0), std=0.0):
        self.shift_mm, self.std = shift_mm, std

    def __call__(self, X: pd.DataFrame):
        moved = X.assign(neck_width_mm=X["neck_width_mm"] - self.shift_mm[0],
                         neck_height_mm=X["neck_height_mm"] - self.shift_mm[1])
        mean = toy_index(moved)
        return mean, np.full(len(mean), self.std)


def toy_runner(table: pd.DataFrame) -> pd.DataFrame:
    rows = [toy.evaluate(**r) for r in table.to_dict("records")]
    return pd.DataFrame(rows).assign(status="ok")


def objective(predictor=None, **kw) -> RobustObjective:
    return RobustObjective(predict=predictor or Predictor(), operating=operating_points(RANGES),
                           held=HELD, **kw)


def test_operating_grid_contains_the_corners_and_choices():
    ops = operating_points(RANGES, {"glass": ["dry", "wet"]}, levels=3)
    assert len(ops) == 3 * 3 * 2
    assert {(1.2, 18.0, "wet"), (0.2, 6.0, "dry")} <= set(map(tuple, ops.to_numpy().tolist()))
    lhs = operating_points(RANGES, method="lhs", n_points=5, seed=1)
    assert len(lhs) == 5 and lhs.equals(operating_points(RANGES, method="lhs", n_points=5,
                                                         seed=1))
    with pytest.raises(InvalidParameter, match="levels"):
        operating_points(RANGES, levels=1)
    with pytest.raises(InvalidParameter, match="low <= high"):
        operating_points({"arm_force_n": (18.0, 6.0)})


def test_objective_is_the_worst_case_ucb_in_closed_form():
    design = {"neck_width_mm": 1.0, "neck_height_mm": 1.0, "shoulder_edge_mm": 0.0}
    exact = toy.worst_case_index(**design)
    assert objective().score_one(design)["objective"] == pytest.approx(exact)
    ucb = objective(Predictor(std=0.05), kappa=2.0).score_one(design)
    assert ucb["objective"] == pytest.approx(exact + 0.1)
    assert ucb["worst_mean"] == pytest.approx(exact)
    # the median over the 9 points is the centre point (mu = 0.7, F = 12)
    med = objective(quantile=0.5).score_one(design)["objective"]
    assert med == pytest.approx(toy.evaluate(**design, friction_coefficient=0.7,
                                             arm_force_n=12.0)["instability_index"])
    with pytest.raises(InvalidParameter, match="kappa"):
        objective(kappa=-1.0)
    with pytest.raises(InvalidParameter, match="quantile"):
        objective(quantile=0.0)


def test_output_constraint_marks_infeasible_designs():
    force = OutputConstraint("contact_force_n", lambda X: (
        X["arm_force_n"].to_numpy() * (0.9 + 0.1 * X["neck_width_mm"].to_numpy()),
        np.zeros(len(X))), high=19.0)
    obj = objective(constraints=(force,))
    narrow = obj.score_one({"neck_width_mm": 0.5, "neck_height_mm": 1.0, "shoulder_edge_mm": 0})
    wide = obj.score_one({"neck_width_mm": 2.0, "neck_height_mm": 1.0, "shoulder_edge_mm": 0})
    assert narrow["feasible"] and not wide["feasible"]  # 18 * 1.1 = 19.8 > 19
    assert wide["constraint_contact_force_n"] == pytest.approx(0.8)
    with pytest.raises(InvalidParameter, match="low or a high"):
        OutputConstraint("contact_force_n", force.predict)


def test_select_diverse_takes_the_least_violating_infeasible_trials():
    """When too few trials are feasible the rest come by their constraint violation, not by
    their objective (the best objective is often deep in the infeasible region)."""
    trials = pd.DataFrame({
        "trial": range(4),
        "neck_width_mm": [1.9, 1.2, 0.8, 1.5],
        "neck_height_mm": [0.6, 1.0, 1.4, 0.8],
        "shoulder_edge_mm": [0.1, 0.1, 0.1, 0.1],
        "objective": [-1.0, 0.2, 0.4, 0.1],
        "constraint_p_trusted": [0.45, 0.05, 0.2, -0.1],
        "feasible": [False, False, False, True],
    })
    chosen = select_diverse(trials, BOUNDS, k=3, min_distance=0.1)
    assert chosen["trial"].tolist() == [3, 1, 2]  # feasible, then violation 0.05, 0.2
    assert "_violation" not in chosen.columns


def test_select_diverse_keeps_distant_designs_feasible_first():
    trials = pd.DataFrame({
        "trial": range(5),
        "neck_width_mm": [1.6, 1.61, 1.0, 0.6, 1.62],
        "neck_height_mm": [0.7, 0.7, 1.0, 1.4, 0.71],
        "shoulder_edge_mm": [0.2, 0.2, 0.2, 0.2, 0.2],
        "objective": [-0.2, -0.19, 0.5, 1.0, -0.3],
        "feasible": [True, True, True, True, False],
    })
    chosen = select_diverse(trials, BOUNDS, k=3, min_distance=0.1)
    assert chosen["trial"].tolist() == [0, 2, 3]  # 1 is a near-copy of 0; 4 is infeasible
    d = normalised_distance(chosen[list(BOUNDS)].to_numpy(), chosen[list(BOUNDS)].to_numpy(),
                            BOUNDS)
    assert d[np.triu_indices(3, 1)].min() >= 0.1
    with pytest.raises(InvalidParameter, match="top k"):
        select_diverse(trials, BOUNDS, k=0)


def test_verification_needs_every_point_ok_converged_and_negative():
    results = pd.DataFrame({
        "instability_index": [-0.1, -0.2, -0.1, np.nan, -0.3, -0.2, 0.01, -0.5],
        "status": ["ok", "ok", "ok", "failed", "ok", "ok", "ok", "ok"],
        "converged": [True, True, True, None, True, False, True, True],
    })
    labels = np.array(["a", "a", "b", "b", "c", "c", "d", "d"], dtype=object)
    s = summarize_verification(results, labels).set_index("label")
    assert s.loc["a", "verified_quiet"] and s.loc["a", "verified"] == pytest.approx(-0.1)
    assert not s.loc["b", "verified_quiet"] and s.loc["b", "n_failed"] == 1
    assert not s.loc["c", "verified_quiet"] and not s.loc["c", "all_converged"]
    assert not s.loc["d", "verified_quiet"] and s.loc["d", "n_unstable_points"] == 1


def test_proposals_are_quiet_in_closed_form_and_beat_every_preset():
    report = propose_designs(objective(Predictor(std=0.01)), BOUNDS, toy_runner, n_trials=60,
                             top_k=3, seed=0)
    assert report.proposals, report.comparison
    for p in report.proposals:
        exact = toy.worst_case_index(**p["parameters"])
        assert p["verified"] == pytest.approx(exact)  # worst case over the grid = the corner
        assert exact < 0
        r = np.hypot(p["parameters"]["neck_width_mm"] - 1.6,
                     p["parameters"]["neck_height_mm"] - 0.7)
        assert r < toy.quiet_radius_mm(p["parameters"]["shoulder_edge_mm"])
        assert p["predicted"] == pytest.approx(exact + 0.02)  # kappa = 2, std = 0.01
    assert {e["label"] for e in report.presets} == set(DEFAULT_PRESETS)
    for e in report.presets:
        assert e["verified"] == pytest.approx(toy.worst_case_index(**e["parameters"]))
        assert not e["verified_quiet"]
    assert report.comparison["beats_every_preset"] is True
    assert report.comparison["best_preset"] == "NBM1"
    assert "below every preset" in report.comparison["summary"]
    table = report.table()
    assert set(table["kind"]) == {"candidate", "preset"}
    assert "# Design proposals" in report.markdown()


def test_proposals_contradicted_by_verification_are_rejected():
    # the surrogate believes the quiet disc is 0.8 mm narrower and 0.5 mm taller (wrong)
    wrong = Predictor(shift_mm=(-0.8, 0.5), std=0.0)
    report = propose_designs(objective(wrong), BOUNDS, toy_runner, n_trials=40, top_k=3,
                             seed=1)
    assert report.candidates
    assert all(c["predicted"] < 0 for c in report.candidates)  # predicted quiet ...
    assert all(c["contradicted"] and not c["verified_quiet"] for c in report.candidates)
    assert report.proposals == []  # ... but none is proposed
    assert report.comparison["beats_every_preset"] is None
    assert "nothing is proposed" in report.comparison["summary"]


def test_preset_outside_the_bounds_is_verified_not_predicted():
    presets = {"wide": {"neck_width_mm": 2.4, "neck_height_mm": 1.0, "shoulder_edge_mm": 0.0},
               **{k: v for k, v in DEFAULT_PRESETS.items() if k == "baseline"}}
    report = propose_designs(objective(), BOUNDS, toy_runner, n_trials=12, top_k=1,
                             presets=presets)
    wide = next(e for e in report.presets if e["label"] == "wide")
    assert wide["predicted"] is None and wide["notes"]["outside_bounds"] == ["neck_width_mm"]
    assert wide["verified"] == pytest.approx(toy.worst_case_index(2.4, 1.0, 0.0))
