"""Parameter spaces: TOML parsing, one-line validation errors, unit-cube mapping, examples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from doe_evaluators import TOY_SPACE

import doe
from chatter import ChatterError, InvalidParameter, StudyError
from doe.space import ParameterSpace, check_space

EXAMPLES = Path(doe.__file__).parent / "examples"

#: What the FE pipeline accepts (the brief); fem.evaluate is not imported in default tests.
FEM_RANGES = {
    "neck_width_mm": (0.3, 2.5),
    "neck_height_mm": (0.3, 2.0),
    "shoulder_edge_mm": (0.0, 1.0),
    "friction_coefficient": (0.0, 1e3),
    "arm_force_n": (1e-9, 1e3),
    "speed_rad_s": (0.0, 1e2),
    "glass": ("dry", "wet"),
    "fidelity": ("coarse", "default", "fine"),
    "setting": ("realistic", "reference"),
    "holder_tilt_tolerance_deg": (0.0, 10.0),
}


def test_toy_space_views_and_unit_cube_round_trip():
    space = ParameterSpace.from_dict(TOY_SPACE)
    assert space.names == ["x", "y", "k", "glass"]
    assert space.dim == 4 and space.fixed == {}
    assert space.bounds == {"x": (0.0, 1.0), "y": (-1.0, 1.0), "k": (0, 3)}
    u = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0], [0.5, 0.25, 0.3, 0.6]])
    df = space.from_unit(u)
    assert df["x"].tolist() == [0.0, 1.0, 0.5]
    assert df["y"].tolist() == [-1.0, 1.0, -0.5]
    # integer 0..3: four equal cells of the unit interval, u=1 falls in the last one
    assert df["k"].tolist() == [0, 3, 1]
    assert df["glass"].tolist() == ["dry", "wet", "wet"]
    back = space.to_unit(df)
    np.testing.assert_allclose(back[:, 0], [0.0, 1.0, 0.5])
    np.testing.assert_allclose(back[:, 2], [0.125, 0.875, 0.375])  # cell centres
    np.testing.assert_allclose(back[:, 3], [0.25, 0.75, 0.75])


def test_toml_round_trip_gives_an_equal_space(tmp_path):
    space = ParameterSpace.from_dict(
        {**TOY_SPACE, "fixed": {"fidelity": "coarse", "speed_rad_s": 1.8, "n_modes": 8}}
    )
    path = tmp_path / "s.toml"
    path.write_text(space.to_toml())
    again = doe.load_space(path)
    assert again == space
    assert again.fixed == {"fidelity": "coarse", "speed_rad_s": 1.8, "n_modes": 8}
    assert space.with_fixed("fidelity", "fine").fixed["fidelity"] == "fine"


@pytest.mark.parametrize("name, glass", [("wiper.toml", "wet"), ("wiper_dry.toml", "dry")])
def test_shipped_examples_load_and_fit_their_evaluators(name, glass):
    wiper = doe.load_space(EXAMPLES / name)
    assert wiper.names == [
        "neck_width_mm", "neck_height_mm", "shoulder_edge_mm", "friction_coefficient",
        "arm_force_n",
    ]
    assert wiper.evaluator == "fem:evaluate"
    assert set(wiper.fixed) == {"speed_rad_s", "glass", "fidelity", "setting",
                                "holder_tilt_tolerance_deg"}
    assert wiper.fixed["glass"] == glass and wiper.fixed["setting"] == "realistic"
    check_space(wiper, FEM_RANGES)  # within what the FE pipeline accepts (brief)
    # the reference presets (baseline, NBM1, NBM3, NBM4 neck sizes) lie inside the swept
    # ranges; NBM2's 0.5 mm neck is left out on purpose (wiper.toml: the preload and the
    # reversal-band branch below 0.7 mm) and verified as a preset instead
    lo_w, hi_w = wiper.bounds["neck_width_mm"]
    lo_h, hi_h = wiper.bounds["neck_height_mm"]
    for w, h in [(1.0, 1.0), (2.0, 1.0), (1.0, 0.5), (1.0, 1.5)]:
        assert lo_w <= w <= hi_w and lo_h <= h <= hi_h
    assert not lo_w <= 0.5 <= hi_w
    demo = doe.load_space(EXAMPLES / "demo.toml")
    ishigami = doe.import_callable(demo.evaluator)
    doe.check_evaluator(demo, ishigami)


BAD_SPACES = [
    ({"parameters": {"x": {"bounds": [1.0, 0.0]}}}, StudyError, "parameters.x.bounds: reversed"),
    ({"parameters": {"x": {"bounds": [0.5, 0.5]}}}, StudyError, "parameters.x.bounds: empty"),
    ({"parameters": {"x": {"bounds": [0, "a"]}}}, StudyError, "high must be a number"),
    ({"parameters": {"x": {"bounds": [0, 1], "colour": 1}}}, StudyError, "unknown key(s) colour"),
    ({"parameters": {"x": {"bounds": [0, 1], "kind": "fuzzy"}}}, StudyError, "kind: expected"),
    ({"parameters": {"x": {"kind": "integer", "bounds": [0, 1.5]}}}, StudyError, "whole numbers"),
    ({"parameters": {"g": {"choices": ["dry", "dry"]}}}, StudyError, "duplicate"),
    ({"parameters": {"g": {"choices": ["dry", "wet"], "value": "icy"}}}, InvalidParameter,
     "is not one of"),
    ({"parameters": {"x": {"bounds": [0, 1], "value": 2}}}, InvalidParameter, "outside the bounds"),
    ({"parameters": {"x": {"value": 1.0}}}, StudyError, "no free parameter"),
    ({"parameters": {"x": {"bounds": [0, 1]}}, "extras": {}}, StudyError, "unknown"),
    ({"parameters": {"x": {"bounds": [0, 1]}}, "fixed": {"x": 1.0}}, StudyError, "already defined"),
    ({"parameters": {"x y": {"bounds": [0, 1]}}}, StudyError, "not a valid identifier"),
]


@pytest.mark.parametrize("data, error, fragment", BAD_SPACES)
def test_malformed_spaces_raise_one_line_naming_the_field(data, error, fragment):
    with pytest.raises(error) as info:
        ParameterSpace.from_dict(data)
    msg = str(info.value)
    assert fragment in msg and "\n" not in msg
    assert isinstance(info.value, ChatterError) and isinstance(info.value, ValueError)


def test_file_errors_name_the_file(tmp_path):
    with pytest.raises(StudyError, match="not found"):
        doe.load_space(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters.x\nbounds = [0, 1]\n")
    with pytest.raises(StudyError, match="invalid TOML"):
        doe.load_space(bad)
    rev = tmp_path / "rev.toml"
    rev.write_text("[parameters.x]\nbounds = [2, 1]\n")
    with pytest.raises(StudyError, match=r"^rev.toml: parameters.x.bounds: reversed"):
        doe.load_space(rev)


@pytest.mark.parametrize(
    "params, fragment",
    [
        ({"neck_width_mm": {"bounds": [0.1, 1.0]}}, "outside the accepted range [0.3, 2.5]"),
        ({"neck_wdth_mm": {"bounds": [0.5, 1.0]}}, "neck_wdth_mm: unknown parameter"),
        ({"neck_width_mm": {"bounds": [0.5, 1.0]}, "glass": {"value": "icy"}}, "'icy'"),
        ({"neck_width_mm": {"bounds": [0.5, 1.0]}, "glass": {"bounds": [0, 1]}}, "expected one"),
        ({"neck_width_mm": {"choices": ["a", "b"]}}, "expected numbers"),
    ],
)
def test_space_checked_against_what_the_model_accepts(params, fragment):
    space = ParameterSpace.from_dict({"parameters": params})
    with pytest.raises(InvalidParameter) as info:
        check_space(space, FEM_RANGES)
    assert fragment in str(info.value)


def test_out_of_range_design_values_are_refused():
    space = ParameterSpace.from_dict(TOY_SPACE)
    df = pd.DataFrame({"x": [0.5, 1.5], "y": [0.0, 0.0], "k": [1, 1], "glass": ["dry", "wet"]})
    with pytest.raises(InvalidParameter, match=r"x: value 1.5 outside \[0.0, 1.0\]"):
        space.to_unit(df)
    df = pd.DataFrame({"x": [0.5], "y": [0.0], "k": [1], "glass": ["icy"]})
    with pytest.raises(InvalidParameter, match="glass: value 'icy' is not one of"):
        space.to_unit(df)
