"""Adaptive boundary sampling and the kinked-index toy, against closed-form answers."""

import numpy as np
import pandas as pd
import pytest
from scipy.stats import qmc

from chatter import InvalidParameter
from surrogate import test_functions as tf
from surrogate.adaptive import learning_u, refine_boundary, select_batch
from surrogate.encoding import InputEncoder
from surrogate.gp import GPSurrogate
from surrogate.validation import validate

FB = np.array(tf.FOUR_BRANCH_BOUNDS)
ENC = InputEncoder.from_bounds({"x1": tuple(FB[0]), "x2": tuple(FB[1])})


def _lhs(n, bounds, seed):
    return qmc.scale(qmc.LatinHypercube(d=len(bounds), seed=seed).random(n), *np.array(bounds).T)


def _four_branch_batch(points: pd.DataFrame) -> np.ndarray:
    return tf.four_branch_index(points[["x1", "x2"]].to_numpy())


def test_four_branch_matches_literature_failure_probability():
    """Echard et al. (2011) report Pf = 4.460e-3 (Monte Carlo, 1e6 samples) for k = 6."""
    assert tf.four_branch_failure_probability(6.0) == pytest.approx(4.46e-3, rel=0.01)
    x = np.random.default_rng(0).standard_normal((400_000, 2))
    mc = np.mean(tf.four_branch(x) <= 0)
    assert mc == pytest.approx(tf.four_branch_failure_probability(), rel=0.08)


def test_adaptive_halves_misclassification_of_lhs_at_equal_budget():
    """16 LHS + 64 AK-MCS points (8 batches of 8) vs 80 LHS points, 3 seeds, 101^2 grid."""
    g = np.linspace(-6, 6, 101)
    grid = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    truth = tf.four_branch_index(grid) > 0
    z_grid = ENC.transform(pd.DataFrame(grid, columns=["x1", "x2"]))
    adaptive, lhs = [], []
    for seed in range(3):
        X0 = pd.DataFrame(_lhs(16, FB, seed), columns=["x1", "x2"])
        res = refine_boundary(
            _four_branch_batch, X0, _four_branch_batch(X0), encoder=ENC, budget=64,
            batch_size=8, n_candidates=1500, random_state=seed,
        )
        assert res.n_added == 64 and len(res.y) == 80 and res.stopped == "budget"
        adaptive.append(np.mean((res.surrogate.predict(z_grid) > 0) != truth))
        X = _lhs(80, FB, 100 + seed)
        m = GPSurrogate(bounds=FB, n_restarts_optimizer=2, random_state=seed)
        lhs.append(np.mean((m.fit(X, tf.four_branch_index(X)).predict(grid) > 0) != truth))
    assert np.mean(adaptive) <= 0.5 * np.mean(lhs), (adaptive, lhs)


def test_refinement_stops_when_every_sign_is_sure():
    """A plane far from most of the box: U >= 2 everywhere is reached before the budget."""
    enc = InputEncoder.from_bounds({"a": (0.0, 1.0), "b": (0.0, 1.0)})

    def plane(df):
        return df["a"].to_numpy() + df["b"].to_numpy() - 0.3

    X0 = pd.DataFrame(_lhs(10, [(0, 1), (0, 1)], 0), columns=["a", "b"])
    res = refine_boundary(plane, X0, plane(X0), encoder=enc, budget=60, batch_size=4,
                          n_candidates=500, random_state=0)
    assert res.stopped == "converged" and res.n_added < 60
    assert res.history[-1]["min_u"] >= 2.0
    assert res.history[-1]["frac_unstable"] == pytest.approx(1 - 0.3**2 / 2, abs=0.03)


def test_kriging_believer_batch_spreads_points():
    X = _lhs(20, FB, 1)
    z = ENC.transform(pd.DataFrame(X, columns=["x1", "x2"]))
    y = tf.four_branch_index(X)
    m = GPSurrogate(bounds=[(0, 1)] * 2, n_restarts_optimizer=0).fit(z, y)
    cand = ENC.sample_unit(1000, np.random.default_rng(0))
    picks = select_batch(m, z, y, cand, 6)
    assert len(set(picks.tolist())) == 6
    u = learning_u(m, cand)
    assert picks[0] == int(np.argmin(u))
    naive = np.argsort(u)[:6]
    spread = lambda p: np.min([np.linalg.norm(cand[i] - cand[j]) for i in p for j in p if i < j])  # noqa: E731
    assert spread(picks) > spread(naive)


def test_refinement_is_seeded():
    X0 = pd.DataFrame(_lhs(10, FB, 0), columns=["x1", "x2"])
    kw = dict(encoder=ENC, budget=8, batch_size=4, n_candidates=300, random_state=3)
    a = refine_boundary(_four_branch_batch, X0, _four_branch_batch(X0), **kw)
    b = refine_boundary(_four_branch_batch, X0, _four_branch_batch(X0), **kw)
    pd.testing.assert_frame_equal(a.X, b.X)


def test_failed_evaluations_are_kept_as_nan_and_not_fitted():
    X0 = pd.DataFrame(_lhs(10, FB, 0), columns=["x1", "x2"])

    def flaky(df):
        v = _four_branch_batch(df)
        v[::2] = np.nan
        return v

    res = refine_boundary(flaky, X0, _four_branch_batch(X0), encoder=ENC, budget=8,
                          batch_size=4, n_candidates=300)
    assert res.n_failed == 4 and res.history[-1]["n_train"] == 14


@pytest.mark.parametrize("kw, field", [({"budget": -1}, "budget"), ({"batch_size": 0}, "batch"),
                                       ({"u_stop": 0}, "u_stop")])
def test_bad_refinement_options(kw, field):
    X0 = pd.DataFrame(_lhs(10, FB, 0), columns=["x1", "x2"])
    args = {"budget": 4, **kw}
    with pytest.raises(InvalidParameter, match=field):
        refine_boundary(_four_branch_batch, X0, _four_branch_batch(X0), encoder=ENC, **args)


def test_flutter_toy_boundary_is_the_closed_form():
    x = _lhs(5000, tf.FLUTTER_BOUNDS, 0)
    idx, margin = tf.flutter_index(x), tf.flutter_margin(x)
    clear = np.abs(margin) > 1e-6
    np.testing.assert_array_equal(idx[clear] > 0, margin[clear] > 0)
    stable_merged = margin < 0
    # before the modes merge (D > 0) every real part is exactly -c/2: a flat plateau
    d = ((1 - x[:, 0]) / 2) ** 2 - x[:, 1]
    plateau = (d > 0) & (x[:, 2] ** 2 / 4 < (1 + x[:, 0]) / 2 - np.sqrt(np.maximum(d, 0)))
    np.testing.assert_allclose(idx[plateau], -x[plateau, 2] / 2, atol=1e-9)
    assert 0.25 < np.mean(~stable_merged) < 0.6


def test_kinked_index_is_rougher_than_its_smooth_companion():
    """Measured evidence for docs/surrogate.md: same 60 points, same GP settings."""
    X = _lhs(60, tf.FLUTTER_BOUNDS, 0)
    b = np.array(tf.FLUTTER_BOUNDS)
    reps = {
        name: validate(GPSurrogate(bounds=b, random_state=0, n_restarts_optimizer=1), X, f(X),
                       threshold=0.0)
        for name, f in (("index", tf.flutter_index), ("margin", tf.flutter_margin))
    }
    idx, mar = reps["index"], reps["margin"]
    assert mar.q2_cv > 0.999 and mar.classification_accuracy == 1.0
    assert idx.q2_cv < mar.q2_cv
    assert idx.classification_accuracy < mar.classification_accuracy
    assert idx.loo_residuals["max_abs"] > 2 * mar.loo_residuals["max_abs"]
    # the report flags the kinked index as rough, and not its smooth companion
    assert any("rough target" in n for n in idx.notes)
    assert not [n for n in mar.notes if "rough target" in n]
