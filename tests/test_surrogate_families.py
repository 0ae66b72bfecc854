"""One GP per root family: the split, the maximum's distribution, the fit, the model file."""

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from scipy.stats import qmc

import doe
from surrogate.families import (
    FamilyMaxSurrogate,
    family_edges,
    family_targets,
    family_values,
    max_quantile,
)
from surrogate.gp import GPSurrogate
from surrogate.study import fit_study, load_surrogate, model_path


def _roots(x1, x2):
    """Two smooth root families whose maximum switches along a curve (a kink)."""
    a = 2.0 * np.sin(3.0 * x1) + x2
    b = 1.5 * np.cos(2.5 * x2) + 0.5 * x1
    return a, b


def test_max_quantiles_match_monte_carlo():
    rng = np.random.default_rng(0)
    mu = np.array([[0.0, 0.5, -1.0], [2.0, 1.9, 0.0]])
    sd = np.array([[1.0, 0.3, 2.0], [0.1, 0.5, 1e-12]])
    n = 200_000
    draws = np.max(mu[:, :, None] + sd[:, :, None] * rng.standard_normal((2, 3, n)), axis=1)
    for q in (0.025, 0.5, 0.975):
        # the share of draws below our quantile is q within 4 binomial standard errors
        share = np.mean(draws <= max_quantile(mu, sd, q)[:, None], axis=1)
        np.testing.assert_allclose(share, q, atol=4 * np.sqrt(q * (1 - q) / n))


def test_family_edges_fall_in_the_gaps_between_root_clusters():
    rng = np.random.default_rng(1)
    freqs = [np.array([11 + 0.3 * rng.random(), 30 + 8 * rng.random(),
                       52 + 10 * rng.random(), 75 + 3 * rng.random(), 140.0])
             for _ in range(200)]
    edges = family_edges(freqs, 100.0)
    assert len(edges) == 3
    assert 12 < edges[0] < 30 and 38 < edges[1] < 52 and 62 < edges[2] < 75
    table = pd.DataFrame({"mode_frequencies_hz": [json.dumps(f.tolist()) for f in freqs],
                          "mode_real_parts": [json.dumps([1.0, 2.0, 3.0, 4.0, 9.0])] * 200})
    vals = family_values(table, edges, 100.0)
    np.testing.assert_array_equal(vals[0], [1.0, 2.0, 3.0, 4.0])  # 140 Hz is out of band


def test_family_max_beats_one_gp_of_the_kinked_maximum():
    X = qmc.LatinHypercube(d=2, seed=0).random(60)
    a, b = _roots(X[:, 0], X[:, 1])
    Y = np.column_stack([a, b])
    y = Y.max(axis=1)
    fam = FamilyMaxSurrogate(bounds=[(0, 1)] * 2, n_restarts_optimizer=0).fit(X, Y)
    one = GPSurrogate(bounds=[(0, 1)] * 2, n_restarts_optimizer=0).fit(X, y)
    Xt = qmc.LatinHypercube(d=2, seed=5).random(2000)
    yt = np.maximum(*_roots(Xt[:, 0], Xt[:, 1]))
    rmse = lambda m: float(np.sqrt(np.mean((m.predict(Xt) - yt) ** 2)))  # noqa: E731
    assert rmse(fam) < 0.5 * rmse(one)
    lo, hi = fam.predict_interval(Xt)
    assert 0.9 <= np.mean((yt >= lo) & (yt <= hi)) <= 1.0
    p = fam.probability_above(Xt[:5], 1.0)
    mu, sd = fam._moments(Xt[:5])
    np.testing.assert_allclose(p, 1 - np.prod(stats.norm.cdf((1.0 - mu) / sd), axis=1))
    loo = fam.loo()
    assert loo.y.shape == (60,) and np.all(np.isfinite(loo.standardized))
    paths = fam.sample_paths(8, seed=0)(Xt[:10])
    assert paths.shape == (10, 8)


def _modes_evaluator(*, x1, x2):
    a, b = _roots(x1, x2)
    freqs = [11.0, 30.0 + 5.0 * x1, 60.0 + 5.0 * x2, 160.0]
    reals = [-3.0, float(a), float(b), 50.0]
    return {"chatter_index": max(reals[:3]), "mode_frequencies_hz": freqs,
            "mode_real_parts": reals}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("fam")
    (root / "space.toml").write_text(
        "[study]\nname = 'fam'\n[parameters.x1]\nbounds = [0.0, 1.0]\n"
        "[parameters.x2]\nbounds = [0.0, 1.0]\n")
    space = doe.load_space(root / "space.toml")
    doe.run_sweep(space, doe.design_lhs(space, 40, seed=0), _modes_evaluator, root / "s",
                  backend="serial", progress=False)
    return root / "s"


def test_fit_study_fits_root_families_for_the_chatter_index_and_round_trips(study):
    sur, rep = fit_study(study, "chatter_index", n_restarts=0, families=True)
    assert sur.info["model"] == "family_max" and len(sur.info["families"]) == 3
    ft = family_targets(doe.load_study(study), sur.encoder)
    np.testing.assert_allclose(np.nanmax(ft.Y, axis=1), ft.y)  # the max is the index itself
    assert rep.q2_holdout > 0.9 and rep.holdout_indices and rep.kernel_selection
    back = load_surrogate(model_path(study, "chatter_index"))
    assert json.loads(model_path(study, "chatter_index").read_text())["model"]["kind"] == \
        "family_max"
    pts = pd.DataFrame({"x1": [0.1, 0.7], "x2": [0.9, 0.2]})
    pd.testing.assert_frame_equal(back.predict(pts), sur.predict(pts), rtol=1e-9)
    single, _ = fit_study(study, "chatter_index", n_restarts=0, run_validation=False,
                          write=False)  # the default: one GP
    assert single.info["model"] == "gp"
