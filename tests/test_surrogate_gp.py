"""GPSurrogate: closed-form checks, Branin accuracy, seeds, transforms, bad input."""

import numpy as np
import pytest
from scipy import stats
from scipy.stats import qmc
from sklearn.base import clone
from sklearn.utils.estimator_checks import parametrize_with_checks

from chatter import InvalidParameter
from surrogate import test_functions as tf
from surrogate import transforms
from surrogate.gp import GPSurrogate, refit_fixed
from surrogate.validation import validate

BRANIN = np.array(tf.BRANIN_BOUNDS)


def _lhs(n, bounds, seed):
    return qmc.scale(qmc.LatinHypercube(d=len(bounds), seed=seed).random(n), *np.array(bounds).T)


@pytest.mark.slow
@parametrize_with_checks([GPSurrogate(n_restarts_optimizer=0)])
def test_sklearn_compatible(estimator, check):
    check(estimator)


def test_noise_free_gp_reproduces_training_points():
    X = _lhs(20, BRANIN, 1)
    y = tf.branin(X)
    m = GPSurrogate(bounds=BRANIN, noise=0, n_restarts_optimizer=1).fit(X, y)
    mean, std = m.predict(X, return_std=True)
    np.testing.assert_allclose(mean, y, atol=1e-5 * np.ptp(y))
    assert np.all(std < 1e-3 * np.std(y))


def test_branin_50_lhs_kernel_by_evidence_accuracy_and_coverage():
    """Branin is analytic: the evidence prefers the squared exponential, which is also the
    more accurate on an independent dense set; Matern 5/2 alone passes the old gate."""
    X = _lhs(50, BRANIN, 0)
    y = tf.branin(X)
    m = GPSurrogate(bounds=BRANIN, random_state=0).fit(X, y)
    assert m.kernel_family_ == "rbf"
    chosen = [c for c in m.selection_ if c["chosen"]]
    assert len(chosen) == 1 and len(m.selection_) == 4  # three families + the linear trend
    base = [c for c in m.selection_ if c["trend"] == "constant"]
    assert chosen[0]["kernel_family"] == max(base, key=lambda c: c["log_marginal_likelihood"])[
        "kernel_family"]
    m52 = GPSurrogate(bounds=BRANIN, kernel_family="matern52", trend="constant").fit(X, y)
    Xt = _lhs(2000, BRANIN, 99)
    yt = tf.branin(Xt)
    rmse = lambda g: float(np.sqrt(np.mean((g.predict(Xt) - yt) ** 2)))  # noqa: E731
    assert rmse(m) < 0.5 * rmse(m52)
    lo, hi = m.predict_interval(Xt)
    assert 0.85 <= np.mean((yt >= lo) & (yt <= hi)) <= 1.0
    rep = validate(GPSurrogate(bounds=BRANIN, kernel_family="matern52"), X, y)
    assert rep.q2_holdout >= 0.99 and rep.q2_cv >= 0.99
    assert rep.passed, rep.reasons
    assert not [n for n in rep.notes if "noise" in n]  # smooth: not flagged as rough


def test_closed_form_loo_equals_refit_without_the_point():
    X = _lhs(25, BRANIN, 3)
    y = tf.branin(X)
    m = GPSurrogate(bounds=BRANIN, n_restarts_optimizer=0).fit(X, y)
    loo = m.loo()
    for i in (0, 7, 24):
        keep = np.arange(len(y)) != i
        # same hyperparameters, same normalisation constants: drop point i by conditioning
        # on the rest with normalize_y disabled through a frozen kernel on centred data
        zc = (m.z_train_ - m.z_mean_) / m.z_std_
        K = m.gp_.kernel_(m._unit(X)) + 1e-10 * np.eye(len(y))
        k = K[i, keep]
        w = np.linalg.solve(K[np.ix_(keep, keep)], k)
        mu = m.z_mean_ + m.z_std_ * (w @ zc[keep])
        sd = m.z_std_ * np.sqrt(K[i, i] - k @ w)
        assert loo.latent_mean[i] == pytest.approx(mu, rel=1e-6, abs=1e-6)
        assert loo.latent_std[i] == pytest.approx(sd, rel=1e-5)


def test_same_seed_same_hyperparameters_other_seed_runs():
    X = _lhs(30, BRANIN, 2)
    y = tf.branin(X)
    a = GPSurrogate(bounds=BRANIN, random_state=4).fit(X, y)
    b = GPSurrogate(bounds=BRANIN, random_state=4).fit(X, y)
    assert a.hyperparameters() == b.hyperparameters()
    np.testing.assert_array_equal(a.predict(X[:5]), b.predict(X[:5]))


@pytest.mark.parametrize("name", transforms.TRANSFORMS)
def test_transforms_are_odd_monotone_and_invert(name):
    y = np.array([-50.0, -1.0, -1e-3, 0.0, 2e-3, 0.7, 80.0])
    z = transforms.forward(name, y, 0.5)
    np.testing.assert_allclose(transforms.inverse(name, z, 0.5), y, rtol=1e-12, atol=1e-15)
    assert np.all(np.diff(z) > 0)
    np.testing.assert_allclose(transforms.forward(name, -y, 0.5), -z)
    h = 1e-6
    slope = (transforms.inverse(name, z + h, 0.5) - transforms.inverse(name, z - h, 0.5)) / (2 * h)
    np.testing.assert_allclose(transforms.inverse_slope(name, z, 0.5), slope, rtol=1e-5)


def test_probability_above_matches_normal_cdf_under_transform():
    X = _lhs(20, BRANIN, 5)
    y = tf.branin(X) - 50.0
    m = GPSurrogate(bounds=BRANIN, target_transform="asinh", n_restarts_optimizer=0).fit(X, y)
    Xt = _lhs(50, BRANIN, 6)
    mu, sd = m.latent_predict(Xt)
    level = transforms.forward("asinh", 10.0, m.transform_scale_)
    np.testing.assert_allclose(m.probability_above(Xt, 10.0), stats.norm.cdf((mu - level) / sd))
    lo, hi = m.predict_interval(Xt, 0.9)
    # the interval is exact under the transform: P(lo < y < hi) = 0.9 at every point
    inside = np.array(
        [m.probability_above(Xt[i : i + 1], lo[i])[0] - m.probability_above(Xt[i : i + 1], hi[i])[0]
         for i in range(5)]
    )
    np.testing.assert_allclose(inside, 0.9, atol=1e-9)


def test_latent_std_without_noise_removes_exactly_the_white_variance():
    X = _lhs(30, tf.FOUR_BRANCH_BOUNDS, 0)
    m = GPSurrogate(bounds=tf.FOUR_BRANCH_BOUNDS, n_restarts_optimizer=0).fit(
        X, tf.four_branch_index(X)
    )
    Xt = _lhs(40, tf.FOUR_BRANCH_BOUNDS, 1)
    _, sd = m.latent_predict(Xt)
    _, sd_f = m.latent_predict(Xt, include_noise=False)
    noise_var = m.hyperparameters()["noise_level"] * m.z_std_**2
    assert noise_var > 0
    np.testing.assert_allclose(sd**2 - sd_f**2, noise_var, rtol=1e-6)


def test_refit_fixed_keeps_hyperparameters():
    X = _lhs(20, BRANIN, 7)
    y = tf.branin(X)
    m = GPSurrogate(bounds=BRANIN, n_restarts_optimizer=0).fit(X, y)
    m2 = refit_fixed(m, X[:15], y[:15])
    assert m2.hyperparameters() == m.hyperparameters()


@pytest.mark.parametrize(
    "params, field",
    [
        ({"n_restarts_optimizer": -1}, "n_restarts_optimizer"),
        ({"kernel_family": "matern12"}, "kernel_family"),
        ({"trend": "quadratic"}, "trend"),
        ({"length_scale_bounds": (1.0, 0.1)}, "length_scale_bounds"),
        ({"noise": "lots"}, "noise"),
        ({"target_transform": "log"}, "transform"),
        ({"bounds": [(0, 1)]}, "bounds"),
    ],
)
def test_bad_parameters_raise_one_line(params, field):
    X = _lhs(12, BRANIN, 0)
    with pytest.raises(InvalidParameter, match=field) as info:
        GPSurrogate(**params).fit(X, tf.branin(X))
    assert "\n" not in str(info.value)


def test_hyperparameters_on_a_subset_then_conditioned_on_all_points():
    from surrogate.subset import farthest_point_subset, fit_hyper_subset

    X = _lhs(60, BRANIN, 4)
    y = tf.branin(X)
    est = GPSurrogate(bounds=BRANIN, n_restarts_optimizer=0)
    fitted, frozen = fit_hyper_subset(est, X, y, 25, seed=0)
    sub = GPSurrogate(bounds=BRANIN, n_restarts_optimizer=0).fit(
        X[farthest_point_subset(X, 25, seed=0)], y[farthest_point_subset(X, 25, seed=0)]
    )
    assert fitted.hyperparameters()["length_scale"] == pytest.approx(
        sub.hyperparameters()["length_scale"]
    )
    assert frozen.optimizer is None and len(fitted.z_train_) == 60
    Xt = _lhs(500, BRANIN, 8)
    rmse = lambda m: np.sqrt(np.mean((m.predict(Xt) - tf.branin(Xt)) ** 2))  # noqa: E731
    assert rmse(fitted) < rmse(sub)  # conditioning on all 60 points beats the 25-point fit


def test_farthest_point_subset_spreads_and_is_seeded():
    from surrogate.subset import farthest_point_subset

    z = np.random.default_rng(0).random((400, 2))
    idx = farthest_point_subset(z, 16, seed=1)
    assert len(set(idx.tolist())) == 16
    np.testing.assert_array_equal(idx, farthest_point_subset(z, 16, seed=1))
    d = np.min([np.linalg.norm(z[i] - z[j]) for i in idx for j in idx if i < j])
    rnd = np.random.default_rng(2).choice(400, 16, replace=False)
    d_rnd = np.min([np.linalg.norm(z[i] - z[j]) for i in rnd for j in rnd if i < j])
    assert d > 2 * d_rnd


def test_a_linear_input_is_not_clipped_and_a_bound_hit_is_reported():
    """Issue 19: the default fit carries a linear input by the trend (no bound clips it);
    the old length-scale bound of 100 clips it, and the validation report says so."""
    X = qmc.LatinHypercube(d=2, seed=0).random(40)
    f = lambda X: np.sin(2 * np.pi * X[:, 0]) + 3.0 * X[:, 1]  # noqa: E731
    unit = [(0.0, 1.0)] * 2
    m = GPSurrogate(bounds=unit, n_restarts_optimizer=1).fit(X, f(X))
    assert m.trend_ == "linear"
    assert not [h for h in m.bound_hits() if h["severity"] == "warning"], m.bound_hits()
    old = GPSurrogate(bounds=unit, kernel_family="matern52", trend="constant",
                      length_scale_bounds=(1e-2, 1e2), n_restarts_optimizer=1)
    rep = validate(old, X, f(X), feature_names=["x0", "x1"])
    hits = [h for h in rep.bound_hits if h["feature"] == "x1"]
    assert hits and hits[0]["bound"] == "upper" and hits[0]["severity"] == "warning"
    assert any("x1 at its upper bound" in n for n in rep.notes), rep.notes
    Xt = qmc.LatinHypercube(d=2, seed=1).random(2000)
    rmse = lambda g: float(np.sqrt(np.mean((g.predict(Xt) - f(Xt)) ** 2)))  # noqa: E731
    assert rmse(m) < 0.5 * rmse(clone(old).fit(X, f(X)))


class _RecordingGP(GPSurrogate):
    """Records the rows every fit sees (clones share the class-level log)."""

    fits: list = []

    def fit(self, X, y):
        _RecordingGP.fits.append(np.asarray(X, dtype=float).copy())
        return super().fit(X, y)


def test_the_holdout_is_disjoint_from_every_cv_fold():
    """Issue 19: the gated hold-out is set aside before the folds: no hold-out point is in
    any fit but the final one on all points, for several n and seeds."""
    for n, seed in ((30, 0), (57, 3), (120, 11)):
        X = _lhs(n, BRANIN, seed)
        _RecordingGP.fits.clear()
        rep = validate(_RecordingGP(bounds=BRANIN, kernel_family="rbf", trend="constant",
                                    n_restarts_optimizer=0), X, tf.branin(X),
                       random_state=seed)
        ho, cv = set(rep.holdout_indices), set(rep.cv_indices)
        assert ho and not ho & cv and ho | cv == set(range(n))
        held = {tuple(row) for row in X[sorted(ho)]}
        fits = _RecordingGP.fits
        assert len(fits) == 1 + rep.n_folds + 1  # hold-out model, the folds, all points
        for rows in fits[:-1]:
            assert not held & {tuple(r) for r in rows}
        # every design point is left out by exactly one fold
        design = {tuple(row) for row in X[sorted(cv)]}
        left_out = [design - {tuple(r) for r in rows} for rows in fits[1:-1]]
        assert sum(len(s) for s in left_out) == len(design) == len(set().union(*left_out))
        assert rep.n_holdout == len(ho) and "in no CV fold" in rep.context["split"]["holdout"]
