"""Posterior sample paths: closed-form posterior moments, exact at the data, fixed functions."""

import numpy as np
import pytest
from scipy.stats import qmc

from chatter import InvalidParameter
from surrogate import test_functions as tf
from surrogate.gp import GPSurrogate

B = np.array(tf.BRANIN_BOUNDS)


def _lhs(n, seed):
    return qmc.scale(qmc.LatinHypercube(d=2, seed=seed).random(n), *B.T)


@pytest.mark.parametrize("family, trend", [("matern32", "constant"), ("rbf", "linear")])
def test_path_moments_match_the_closed_form_posterior(family, trend):
    X = _lhs(30, 0)
    m = GPSurrogate(bounds=B, kernel_family=family, trend=trend,
                    n_restarts_optimizer=1).fit(X, tf.branin(X))
    n_paths = 2000
    paths = m.sample_paths(n_paths, seed=1)
    assert paths.variance_captured > 0.9
    Xq = np.array([[0.0, 5.0], [9.0, 14.0], [2.5, 7.5], [-2.0, 11.0]])
    F = paths(Xq)
    assert F.shape == (4, n_paths)
    mu, sd = m.latent_predict(Xq, include_noise=False)
    # sample mean within 4.5 standard errors, sample std within 8 % (2000 draws: SE 1.6 %)
    assert np.all(np.abs(F.mean(axis=1) - mu) <= 4.5 * sd / np.sqrt(n_paths))
    np.testing.assert_allclose(F.std(axis=1), sd, rtol=0.08)


def test_paths_are_fixed_functions_exact_at_the_data():
    X = _lhs(25, 2)
    y = tf.branin(X)
    m = GPSurrogate(bounds=B, kernel_family="matern52", trend="constant",
                    n_restarts_optimizer=0).fit(X, y)
    paths = m.sample_paths(16, seed=3)
    at_data = paths(X)
    np.testing.assert_allclose(at_data, np.repeat(y[:, None], 16, axis=1),
                               atol=1e-3 * np.ptp(y))
    Xq = _lhs(50, 4)
    whole = paths(Xq)
    np.testing.assert_allclose(np.vstack([paths(Xq[:20]), paths(Xq[20:])]), whole,
                               rtol=1e-12, atol=1e-12 * np.ptp(y))
    np.testing.assert_array_equal(m.sample_paths(16, seed=3)(Xq), whole)
    assert not np.allclose(m.sample_paths(16, seed=4)(Xq), whole)
    with pytest.raises(InvalidParameter, match="n_paths"):
        m.sample_paths(0)
