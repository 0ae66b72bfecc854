"""Measurement schema: the reference campaigns convert, bad rows are named, records become peaks."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from chatter import InvalidParameter, StudyError
from studies.reconcile import convert_reference, peak_from_record, read_measurements
from studies.reconcile.measurements import (
    SCHEMA_COLUMNS,
    default_sigma_hz,
    validate_measurements,
)

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference"
needs_reference = pytest.mark.skipif(not REFERENCE.exists(), reason="reference data absent")


@needs_reference
def test_reference_campaigns_convert_to_the_schema():
    table = convert_reference(REFERENCE)
    assert list(table.columns) == list(SCHEMA_COLUMNS)
    peaks = table[table["kind"] == "chatter_peak"]
    assert len(peaks) == 8
    a = peaks[peaks["campaign"] == "A"]
    np.testing.assert_allclose(a["value_hz"], [11.54, 10.99])
    np.testing.assert_allclose(a["magnitude_m_s2"], [19.46, 55.35])
    b_wet = peaks[(peaks["campaign"] == "B") & (peaks["glass"] == "wet")]
    np.testing.assert_allclose(b_wet["value_hz"], [68, 70, 36])
    modal = table[table["kind"] == "modal_test"]
    assert len(modal) == 9 + 14
    blade = modal[(modal["campaign"] == "A") & (modal["component"] == "rubber_blade")]
    np.testing.assert_allclose(blade["value_hz"], [61, 153, 286])
    # documented default uncertainties
    assert a["sigma_hz"].iloc[0] == pytest.approx(default_sigma_hz("chatter_peak", 11.54))
    assert blade["sigma_hz"].iloc[2] == pytest.approx(0.03 * 286)
    assert set(table["neck_width_mm"]) == {1.0}


def _write(tmp_path, text):
    path = tmp_path / "m.csv"
    path.write_text(text)
    return path


def test_tidy_file_round_trip_and_defaults(tmp_path):
    path = _write(tmp_path, "# comment\ncampaign,design,glass,speed_rad_s,kind,value_hz\n"
                  "X,NBM1,wet,1.8,chatter_peak,12.0\nX,NBM5,dry,2.5,no_chatter,\n")
    table = read_measurements(path)
    assert table["kind"].tolist() == ["chatter_peak", "no_chatter"]
    assert table["neck_width_mm"].tolist() == [2.0, 1.0]
    assert table["shoulder_edge_mm"].iloc[1] > 0
    assert table["sigma_hz"].iloc[0] == 0.5
    assert table["group"].tolist() == ["X/NBM1/wet/1.8", "X/NBM5/dry/2.5"]


@pytest.mark.parametrize(
    ("body", "row", "column"),
    [
        ("X,wet,1.8,chatter_peak,abc\n", 3, "value_hz"),
        ("X,wet,1.8,chatter_peak,12\n# note\nX,moist,1.8,no_chatter,\n", 5, "glass"),
        ("X,wet,1.8,squeal,12\n", 3, "kind"),
        ("X,wet,-1,chatter_peak,12\n", 3, "speed_rad_s"),
        ("X,wet,1.8,chatter_peak,\n", 3, "value_hz"),
    ],
)
def test_malformed_rows_get_one_line_naming_row_and_column(tmp_path, body, row, column):
    path = _write(tmp_path, "# c\ncampaign,glass,speed_rad_s,kind,value_hz\n" + body)
    with pytest.raises(StudyError) as err:
        read_measurements(path)
    message = str(err.value)
    assert f"row {row}," in message and repr(column) in message and "\n" not in message


def _record(f_hz, seconds=20.0, fs=400.0, noise=0.05, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * fs)) / fs
    z = np.sin(2 * np.pi * f_hz * t) + noise * rng.standard_normal(t.size)
    y = 0.3 * np.sin(2 * np.pi * f_hz * t + 0.4) + noise * rng.standard_normal(t.size)
    return t, np.column_stack([z, y])


def test_welch_peak_of_a_record_within_its_uncertainty():
    t, a = _record(11.54)
    peak = peak_from_record(t, a)
    assert peak["sigma_hz"] == pytest.approx(0.5 * 400.0 / 3200)
    assert abs(peak["peak_hz"] - 11.54) <= 2 * peak["sigma_hz"]
    quiet = np.random.default_rng(1).standard_normal(t.size)
    assert peak_from_record(t, quiet) is None
    with pytest.raises(InvalidParameter, match="uniform"):
        peak_from_record(np.r_[t[:-1], t[-1] + 1.0], a)


def test_record_rows_become_peaks(tmp_path):
    t, a = _record(36.0)
    pd.DataFrame({"time_s": t, "az": a[:, 0]}).to_csv(tmp_path / "run1.csv", index=False)
    path = _write(tmp_path, "campaign,glass,speed_rad_s,kind,record_path\n"
                  "R,dry,2.5,record,run1.csv\n")
    table = read_measurements(path)
    assert table["kind"].iloc[0] == "chatter_peak"
    assert abs(table["value_hz"].iloc[0] - 36.0) <= 2 * table["sigma_hz"].iloc[0]


@pytest.mark.parametrize("column, value, fragment", [
    ("speed_rad_s", 1000, "speed_rad_s: accepted range is 0.1 to 10 rad/s, got 1000"),
    ("arm_force_n", 7000, "arm_force_n: accepted range is 0.5 to 60 N, got 7000"),
    ("friction_coefficient", 5, "friction_coefficient: accepted range is 0 to 3, got 5"),
    ("speed_rad_s", 0.01, "speed_rad_s: accepted range is 0.1 to 10 rad/s, got 0.01"),
])
def test_operating_values_the_model_refuses_are_refused_like_analyze(tmp_path, capsys, column,
                                                                     value, fragment):
    """``chatter analyze`` refuses a speed of 1000 rad/s and an arm force of 7000 N; the
    measurements took them (issue 17). Now the row and column are named, fem's range given."""
    from studies.cli import main

    row = {"glass": "wet", "speed_rad_s": 1.8, "arm_force_n": 10.0, "kind": "chatter_peak",
           "value_hz": 11.0}
    table = pd.DataFrame([row, {**row, column: value}])
    with pytest.raises(StudyError, match=f"row 2, column '{column}': {fragment}"):
        validate_measurements(table)
    path = tmp_path / "m.csv"
    table.to_csv(path, index=False)
    assert main(["reconcile", str(path), "--model", "toy", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv"]

