"""The likelihood: pairing by frequency and stability, the robust frequency term, the model's
own error, and 'no chatter' as a censored observation."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm

from studies.reconcile._likelihood import (
    OUTLIER_FRACTION,
    OUTLIER_WIDTH_HZ,
    frequency_deviance,
    pair_mode,
    paired_frequency_hz,
    terms,
)


def test_scalar_models_pair_with_the_nearest_unstable_mode_not_the_least_stable():
    # least stable mode at 45 Hz, but the rig saw 11.6 Hz: pair with the 11.5 Hz unstable mode
    assert paired_frequency_hz(11.6, (11.5, 45.0), (11.5, 30.0, 45.0)) == 11.5
    # predicted stable: the nearest mode in the band
    assert paired_frequency_hz(29.0, (), (11.5, 30.0, 45.0)) == 30.0
    # scalar-only models fall back to the dominant frequency
    assert paired_frequency_hz(29.0, (), (), (12.0, math.nan)) == 12.0


def test_a_peak_pairs_with_the_mode_at_its_frequency_whose_stability_agrees_best():
    freqs, reals = (10.0, 45.47, 52.0), (8.0, -0.5, 3.0)
    # the 45.47 Hz mode is just stable: it still explains a 45.46 Hz peak far better than
    # the unstable 10 Hz one (35 Hz off) or the unstable 52 Hz one (13 sigma off)
    assert pair_mode(45.46, 0.5, 100.0, freqs, reals, scale_per_s=5.0) == 1
    # a strongly stable mode at the frequency loses to a near unstable one
    assert pair_mode(47.0, 0.5, 100.0, (45.5, 48.0), (-40.0, 2.0), scale_per_s=5.0) == 1
    assert pair_mode(12.0, 0.5, 100.0, (), (), scale_per_s=5.0) == -1


def test_the_frequency_term_is_gaussian_near_the_mode_and_bounded_far_from_it():
    sigma = np.array(0.5)
    dev, out = frequency_deviance(np.array([0.0, 1.0, 2.0]), sigma, sigma,
                                  np.array(OUTLIER_WIDTH_HZ))
    # the Gaussian's z^2, to the outlier term's share (0.2 % at 2 sigma)
    np.testing.assert_allclose(dev, [0.0, 1.0, 4.0], rtol=5e-3, atol=1e-12)
    assert not out.any()
    far, out_far = frequency_deviance(np.array([70.0, 700.0]), sigma, sigma,
                                      np.array(OUTLIER_WIDTH_HZ))
    bound = 2 * (math.log((1 - OUTLIER_FRACTION) / (sigma * math.sqrt(2 * math.pi))
                          + OUTLIER_FRACTION / OUTLIER_WIDTH_HZ)
                 - math.log(OUTLIER_FRACTION / OUTLIER_WIDTH_HZ))
    np.testing.assert_allclose(far, bound, rtol=1e-9)  # a 70-sigma miss costs the bound only
    assert out_far.all()


def _peak_rows(errors=None):
    data = pd.DataFrame({"kind": ["chatter_peak"] * 2, "value_hz": [11.0, 37.0],
                         "sigma_hz": [0.5, 0.5]})
    pred = pd.DataFrame({"instability_index": [2.0, 2.0], "dominant_frequency_hz": [11.5, 38],
                         "frequency_hz": [np.nan, np.nan],
                         "mode_frequencies_hz": [(11.5,), (38.0,)],
                         "mode_real_parts": [(2.0,), (2.0,)]})
    if errors is not None:
        pred["mode_frequency_errors_hz"] = [(errors,), (errors,)]
        pred["mode_real_part_errors_per_s"] = [(0.0,), (0.0,)]
    return data, pred


def test_the_models_own_error_widens_the_frequency_term_with_its_normalisation():
    data, pred = _peak_rows()
    exact = terms(data, pred, 5.0)
    data, pred = _peak_rows(errors=1.0)
    widened = terms(data, pred, 5.0)
    # the 2-sigma miss of the second row weighs less with the model's 1 Hz error ...
    assert widened.freq_dev[1] < exact.freq_dev[1]
    # ... but a perfect match with a large error is not free: the variance term remains
    data, pred = _peak_rows(errors=1.0)
    pred["mode_frequencies_hz"] = [(11.0,), (37.0,)]
    t = terms(data, pred, 5.0)
    # log(sigma_eff^2 / sigma^2), to the outlier term's share (1e-3)
    assert t.freq_dev[0] == pytest.approx(math.log(1 + 1.0 / 0.25), rel=5e-3)
    np.testing.assert_allclose(t.freq_std, [0.0, 0.0])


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
    np.testing.assert_allclose(t.freq_dev[1:], [1.0, 1.0], atol=5e-3)  # Gaussian near the mode
    assert t.agree[0] == 0.0 and t.agree[1] == 1.0
    expected = 0.5 * (np.nansum(t.freq_dev) + t.stab_dev[0] + t.stab_dev[1])
    assert t.nll() == pytest.approx(expected)
