"""The evaluator adapter: the FE pipeline's per-point records as a reconciliation model."""

import pandas as pd
import pytest

from chatter import InvalidParameter
from studies.reconcile import EffectSpec, EvaluatorModel, resolve_model


class _Recorder:
    """A closed-form stand-in for fem.evaluate that records its calls."""

    def __init__(self):
        self.calls = []

    def __call__(self, p):
        self.calls.append(dict(p))
        mu = p["friction_coefficient"] * (1 - p.get("effects", {}).get("film", 0.0))
        return {"instability_index": 10 * (mu - 0.4), "dominant_frequency_hz":
                (11.0 + 2 * mu) if mu > 0.4 else None, "converged": True}


def test_points_are_built_deduplicated_and_effects_passed_only_when_nonzero():
    evaluate = _Recorder()
    spec = EffectSpec("film", 0.9, "water film", "fraction", "wet only")
    model = EvaluatorModel(evaluate, effects={"film": spec})
    rows = pd.DataFrame({"glass": ["dry", "dry", "wet"], "speed_rad_s": [1.8, 1.8, 1.8],
                         "arm_force_n": [float("nan")] * 3, "friction_coefficient":
                         [float("nan")] * 3, "kind": ["chatter_peak", "no_chatter", "chatter_peak"],
                         "neck_width_mm": 1.0, "neck_height_mm": 1.0, "shoulder_edge_mm": 0.0})
    p = model.predict(rows, {"friction_dry": 0.9, "friction_wet": 0.45}, {"film": 0.0})
    assert len(evaluate.calls) == 2  # the two dry rows are one point
    assert all("effects" not in c for c in evaluate.calls)
    assert evaluate.calls[0]["arm_force_n"] == 10.0  # unknown arm force -> documented default
    assert evaluate.calls[1]["friction_coefficient"] == 0.45  # wet row: calibrated wet friction
    assert p["dominant_frequency_hz"].iloc[0] == pytest.approx(12.8)
    assert p["instability_index"].iloc[2] == pytest.approx(0.5)
    model.predict(rows, {}, {"film": 0.5})
    assert evaluate.calls[-1]["effects"] == {"film": 0.5}
    assert p["unstable_frequencies_hz"].iloc[0] == ()


def test_resolve_model_names():
    assert resolve_model("toy").name == "toy"
    with pytest.raises(InvalidParameter, match="module:function"):
        resolve_model("fem")
    with pytest.raises(InvalidParameter, match="cannot be imported"):
        resolve_model("no_such_module_xyz:evaluate")


def test_fem_evaluate_offers_the_fe_effect_library_as_candidates():
    from fem.effects import LIBRARY

    model = resolve_model("fem:evaluate")
    assert set(model.effects) == set(LIBRARY)
    for name, spec in model.effects.items():
        assert spec.bounds == (0.0, LIBRARY[name].max_strength)
    assert model.fixed["fidelity"] == "coarse"


def test_records_mode_lists_are_passed_on():
    def evaluate(p):
        return {"instability_index": 3.0, "dominant_frequency_hz": 37.0,
                "unstable_frequencies_hz": [11.5, 37.0], "mode_frequencies_hz": [11.5, 20.0, 37.0],
                "least_stable_frequency_hz": 37.0}

    model = EvaluatorModel(evaluate)
    rows = pd.DataFrame({"glass": ["wet"], "speed_rad_s": [1.8], "arm_force_n": [10.0],
                         "friction_coefficient": [0.9], "kind": ["chatter_peak"]})
    p = model.predict(rows, {}, {})
    assert p["unstable_frequencies_hz"].iloc[0] == (11.5, 37.0)
    assert p["mode_frequencies_hz"].iloc[0] == (11.5, 20.0, 37.0)
    assert p["least_stable_frequency_hz"].iloc[0] == 37.0
