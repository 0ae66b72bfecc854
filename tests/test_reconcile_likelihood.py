"""The likelihood: nearest-unstable-mode pairing and 'no chatter' as a censored observation."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm

from studies.reconcile._likelihood import paired_frequency_hz, terms


def test_peak_pairs_with_the_nearest_unstable_mode_not_the_least_stable():
    # least stable mode at 45 Hz, but the rig saw 11.6 Hz: pair with the 11.5 Hz unstable mode
    assert paired_frequency_hz(11.6, (11.5, 45.0), (11.5, 30.0, 45.0)) == 11.5
    # predicted stable: the nearest mode in the band
    assert paired_frequency_hz(29.0, (), (11.5, 30.0, 45.0)) == 30.0
    # scalar-only models fall back to the dominant frequency
    assert paired_frequency_hz(29.0, (), (), (12.0, math.nan)) == 12.0


def test_no_chatter_is_a_censored_stability_term():
    data = pd.DataFrame({"kind": ["no_chatter", "chatter_peak", "modal_test"],
                         "value_hz": [np.nan, 11.0, 42.0], "sigma_hz": [np.nan, 0.5, 1.0]})
    pred = pd.DataFrame({"instability_index": [2.0, 2.0, np.nan],
                         "dominant_frequency_hz": [30.0, 11.5, np.nan],
                         "unstable_frequencies_hz": [(30.0,), (11.5, 30.0), ()],
                         "frequency_hz": [np.nan, np.nan, 43.0]})
    t = terms(data, pred, scale_per_s=1.0)
    assert t.stab_dev[0] == pytest.approx(-2 * norm.logcdf(-2.0))  # quiet run, predicted unstable
    assert t.stab_dev[1] == pytest.approx(-2 * norm.logcdf(2.0))
    assert np.isnan(t.stab_dev[2])
    np.testing.assert_allclose(t.freq_std, [np.nan, -1.0, -1.0])
    assert t.agree[0] == 0.0 and t.agree[1] == 1.0
    expected = 0.5 * (1.0 + 1.0 + t.stab_dev[0] + t.stab_dev[1])
    assert t.nll() == pytest.approx(expected)
