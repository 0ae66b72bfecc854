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
