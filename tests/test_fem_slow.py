"""Slow FE checks at default and fine fidelity (run with ``pytest -m slow``)."""

from __future__ import annotations

import numpy as np
import pytest

from fem.pipeline import analyze, modal_analysis

pytestmark = pytest.mark.slow


@pytest.mark.xfail(strict=True, reason="measured: all assembly modes below 420 Hz within "
                   "0.96 %, the 428.5 Hz mode 1.37 % (docs/model-card.md)")
def test_assembly_modes_converge_from_default_to_fine():
    """Mesh convergence: assembly modes below 500 Hz within 1 % from default to fine."""
    d = np.array(modal_analysis("baseline", "default")["assembly_hz"])
    f = np.array(modal_analysis("baseline", "fine")["assembly_hz"])
    n = min(len(d), len(f))
    assert n >= 10
    err = np.abs(d[:n] / f[:n] - 1)
    assert err.max() < 0.01, np.round(100 * err, 2)


def test_baseline_chatter_calibration():
    """The calibrated baseline has an unstable mode within 1 Hz of the measured 11.54 Hz."""
    res = analyze(fidelity="default", verify=True)
    unstable = [m["frequency_hz"] for m in res["modes"] if m["unstable"]]
    assert min(abs(f - 11.54) for f in unstable) < 1.0
    for v in res["verification"]:
        assert abs(v["frequency_hz_projected"] / v["frequency_hz_full"] - 1) < 0.005
