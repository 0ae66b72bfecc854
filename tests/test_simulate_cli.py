"""``chatter simulate`` and ``chatter synthesize --records`` as subprocesses, and the record
through the measured-record path (Welch peak) back to a measurement table."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from studies.reconcile import read_measurements, synthesize_records


def _chatter(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "studies", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_simulate_prints_json_and_writes_the_record(tmp_path):
    csv = tmp_path / "rec.csv"
    r = _chatter("simulate", "--fidelity", "coarse", "--duration-s", "0.05", "--json",
                 "--csv", str(csv))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("chatter", "dominant_frequency_hz", "amplitude_m_s2", "growth_rate_1_s",
                "stick_fraction", "separation_fraction"):
        assert key in out
    assert "record" not in out and out["record_csv"] == str(csv)
    rec = pd.read_csv(csv, comment="#")
    assert list(rec.columns) == ["time_s", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"]
    assert len(rec) == out["settings"]["n_steps"]


def test_simulate_stopped_at_onset_prints_its_summary_without_settled_figures():
    """The text summary of a run with nothing settled (it crashed on the missing amplitude)."""
    r = _chatter("simulate", "--fidelity", "coarse", "--duration-s", "0.3",
                 "--perturbation-m-s", "0.1", "--stop-at-onset")
    assert r.returncode == 0, r.stderr
    assert "no settled amplitude (stopped at the onset" in r.stdout
    assert "growth +" in r.stdout


@pytest.mark.parametrize(
    "args, field",
    [(("--duration-s", "100"), "duration_s"), (("--setting", "bogus"), "setting"),
     (("--time-step-s", "1"), "time_step_s"), (("--friction-coefficient", "9"),
                                               "friction_coefficient")],
)
def test_simulate_bad_input_is_one_line_and_status_2(tmp_path, args, field):
    csv = tmp_path / "rec.csv"
    r = _chatter("simulate", "--fidelity", "coarse", *args, "--csv", str(csv))
    assert r.returncode == 2
    assert field in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not csv.exists()


def _fake_simulate(calls):
    """A stand-in for fem.simulate: a 23 Hz limit cycle on wet glass, a decay on dry."""

    def simulate(point, *, duration_s, seed):
        calls.append(point)
        t = np.arange(int(duration_s * 1000)) / 1000.0
        chatter = point["glass"] == "wet"
        az = (3.0 * np.sin(2 * np.pi * 23.0 * t) if chatter
              else 1e-4 * np.exp(-5 * t) * np.sin(2 * np.pi * 40.0 * t))
        return {"record": {"time_s": t, "accel_x_m_s2": 0 * t, "accel_y_m_s2": 0.3 * az,
                           "accel_z_m_s2": az},
                "settled_window_s": [duration_s / 2, duration_s]}

    return simulate


def test_synthetic_records_read_back_through_the_welch_peak(tmp_path):
    conditions = pd.DataFrame({"design": ["baseline", "baseline"], "glass": ["wet", "dry"],
                               "speed_rad_s": [1.8, 2.5], "kind": ["operating", "operating"]})
    calls = []
    table = synthesize_records(conditions, tmp_path / "records", {"stribeck": 0.4},
                               noise_m_s2=0.2, seed=1, duration_s=8.0,
                               relative_to=tmp_path, simulate=_fake_simulate(calls))
    assert list(table["kind"]) == ["record", "record"]
    assert all(c["effects"] == {"stribeck": 0.4} for c in calls)
    path = tmp_path / "measured.csv"
    table.to_csv(path, index=False)
    back = read_measurements(path)
    assert list(back["kind"]) == ["chatter_peak", "no_chatter"]
    assert abs(back["value_hz"].iloc[0] - 23.0) <= 2 * back["sigma_hz"].iloc[0]
    # a second run reuses the records (resumable): nothing is simulated again
    again = synthesize_records(conditions, tmp_path / "records", {"stribeck": 0.4},
                               noise_m_s2=0.2, seed=1, duration_s=8.0, relative_to=tmp_path,
                               simulate=_fake_simulate(calls))
    assert len(calls) == 2 and again.equals(table)


@pytest.mark.slow
def test_synthesize_records_then_read_them_as_measurements(tmp_path):
    """The FE time domain end to end: records of two conditions, read back through Welch."""
    conditions = tmp_path / "conditions.csv"
    conditions.write_text("design,glass,speed_rad_s,kind\nbaseline,wet,1.8,operating\n"
                          "baseline,wet,2.5,operating\n")
    out = tmp_path / "measured.csv"
    r = _chatter("synthesize", "--conditions", str(conditions), "--records",
                 str(tmp_path / "records"), "--duration-s", "1.0", "--out", str(out))
    assert r.returncode == 0, r.stderr
    table = pd.read_csv(out)
    assert list(table["kind"]) == ["record", "record"]
    assert len(list((tmp_path / "records").glob("record-*.csv"))) == 2
    back = read_measurements(out)
    assert set(back["kind"]) <= {"chatter_peak", "no_chatter"}
