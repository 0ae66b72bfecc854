"""Sensitivity methods against closed forms: Ishigami Sobol', linear Morris, given data."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from chatter import ConvergenceError, InvalidParameter, StudyError
from studies.sensitivity import (
    SensitivityResult,
    check_power_of_two,
    given_data_indices,
    method_agreement,
    morris_design,
    morris_indices,
    morris_screening,
    problem_from_bounds,
    require_validated,
    sobol_indices,
)

PI = math.pi
A, B = 7.0, 0.1


def ishigami(df: pd.DataFrame) -> np.ndarray:
    x1, x2, x3 = (df[c].to_numpy() for c in ("x1", "x2", "x3"))
    return np.sin(x1) + A * np.sin(x2) ** 2 + B * x3**4 * np.sin(x1)


def ishigami_exact(a: float = A, b: float = B) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form S1 and ST (Ishigami & Homma 1990; Sobol' & Levitan 1999)."""
    v = a**2 / 8 + b * PI**4 / 5 + b**2 * PI**8 / 18 + 0.5
    v1 = 0.5 * (1 + b * PI**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * PI**8 * (1 / 18 - 1 / 50)
    return np.array([v1, v2, 0.0]) / v, np.array([v1 + v13, v2, v13]) / v


ISHIGAMI = problem_from_bounds({n: (-PI, PI) for n in ("x1", "x2", "x3")})


@pytest.fixture(scope="module")
def ishigami_sobol() -> SensitivityResult:
    return sobol_indices(ISHIGAMI, ishigami, n=2**13, seed=0, target="y")


def test_closed_form_matches_published_values():
    s1, st = ishigami_exact()
    np.testing.assert_allclose(s1, [0.3139, 0.4424, 0.0], atol=1e-4)
    np.testing.assert_allclose(st, [0.5576, 0.4424, 0.2437], atol=1e-4)


def test_ishigami_sobol_within_002_and_intervals_cover(ishigami_sobol):
    s1, st = ishigami_exact()
    r = ishigami_sobol
    assert np.abs(r.indices["S1"] - s1).max() < 0.02
    assert np.abs(r.indices["ST"] - st).max() < 0.02
    for name, exact in (("S1", s1), ("ST", st)):
        lo = r.indices[name] - r.indices[f"{name}_conf"]
        hi = r.indices[name] + r.indices[f"{name}_conf"]
        assert np.all((lo <= exact) & (exact <= hi)), (name, lo, hi, exact)
    assert r.ranking() == ["x1", "x2", "x3"]  # by ST
    # S1 of x3 is 0: its interval must say so
    assert not r.distinguishable("S1")[2]
    assert r.distinguishable("S1")[:2].all()


def test_sobol_convergence_check(ishigami_sobol):
    d = ishigami_sobol.diagnostics
    assert [h["n"] for h in d["convergence"]] == [2**k for k in range(8, 14)]
    assert d["converged"] is True
    assert d["n_evaluations"] == 2**13 * (3 + 2)
    # a tiny N does not meet a tight tolerance and says so
    small = sobol_indices(ISHIGAMI, ishigami, n=2**6, n_min=2**5, convergence_tol=1e-3)
    assert small.diagnostics["converged"] is False


def test_sobol_design_is_nested():
    """The convergence check re-uses prefixes: SALib's design for N/2 = first rows for N."""
    from SALib.sample import sobol as sobol_sample

    big = sobol_sample.sample(ISHIGAMI.salib(), 2**8, calc_second_order=False, seed=3)
    half = sobol_sample.sample(ISHIGAMI.salib(), 2**7, calc_second_order=False, seed=3)
    np.testing.assert_array_equal(big[: len(half)], half)


def test_sobol_same_seed_same_numbers_seed_zero_included():
    a = sobol_indices(ISHIGAMI, ishigami, n=2**9, seed=0, n_min=2**9)
    b = sobol_indices(ISHIGAMI, ishigami, n=2**9, seed=0, n_min=2**9)
    c = sobol_indices(ISHIGAMI, ishigami, n=2**9, seed=1, n_min=2**9)
    for key in ("S1", "S1_conf", "ST", "ST_conf"):
        np.testing.assert_array_equal(a.indices[key], b.indices[key])
    assert not np.array_equal(a.indices["S1_conf"], c.indices["S1_conf"])


@pytest.mark.parametrize("n", [1000, 0, 3, 2.0, True])
def test_sobol_n_must_be_power_of_two(n):
    with pytest.raises(InvalidParameter, match="power of two"):
        check_power_of_two(n)


def test_sobol_refuses_non_finite_predictions():
    with pytest.raises(InvalidParameter, match="non-finite"):
        sobol_indices(ISHIGAMI, lambda df: np.full(len(df), np.nan), n=2**4, n_min=2**4)


LINEAR = {"x1": (0.0, 1.0), "x2": (0.0, 2.0), "x3": (-1.0, 1.0), "x4": (0.0, 5.0),
          "x5": (10.0, 20.0)}
COEF = {"x1": 4.0, "x2": -1.5, "x3": 0.5, "x4": 0.0, "x5": 0.0}


def linear(df: pd.DataFrame) -> np.ndarray:
    return sum(c * df[n].to_numpy() for n, c in COEF.items())


def test_morris_linear_closed_form_and_inert_inputs():
    """For y = sum c_i x_i every elementary effect is c_i (high - low): mu* exact, sigma 0."""
    problem = problem_from_bounds(LINEAR)
    r = morris_screening(problem, linear, n_trajectories=12, seed=4)
    expected = np.array([abs(COEF[n]) * (hi - lo) for n, (lo, hi) in LINEAR.items()])
    np.testing.assert_allclose(r.indices["mu_star"], expected, atol=1e-9)
    np.testing.assert_allclose(r.indices["sigma"], 0.0, atol=1e-9)
    assert r.ranking()[:3] == ["x1", "x2", "x3"]
    assert set(r.not_distinguishable()) == {"x4", "x5"}


def test_morris_ranks_nonlinear_function_with_inert_inputs():
    problem = problem_from_bounds({f"x{i}": (0.0, 1.0) for i in range(1, 7)})

    def f(df):
        x = df.to_numpy()
        return 5 * x[:, 0] + 3 * np.sin(3 * x[:, 1]) + 2 * x[:, 0] * x[:, 2] ** 2

    r = morris_screening(problem, f, n_trajectories=20, seed=0)
    assert r.ranking()[:3] == ["x1", "x2", "x3"]
    assert set(r.not_distinguishable()) == {"x4", "x5", "x6"}
    assert r.indices["sigma"][1] > 0  # sin: not linear
    assert r.to_dict()["mu_star"][3] == 0.0


def test_morris_keeps_the_evaluated_steps_of_broken_trajectories():
    problem = problem_from_bounds(LINEAR)
    design = morris_design(problem, n_trajectories=6, seed=1)
    y_full = linear(design)
    # with every point evaluated, the stepwise estimator is SALib's (mu*, mu, sigma)
    from studies.sensitivity._morris import _stepwise_indices

    nonlin = y_full + 0.3 * design["x1"].to_numpy() ** 2 * design["x2"].to_numpy()
    salib = morris_indices(problem, design, nonlin).indices
    mine, steps = _stepwise_indices(problem, design[list(problem.names)].to_numpy(), nonlin,
                                    num_resamples=100, conf_level=0.95, seed=0, target="y")
    for k in ("mu_star", "mu", "sigma"):
        np.testing.assert_allclose(mine[k], salib[k], rtol=1e-10, atol=1e-12)
    assert set(steps.values()) == {6}
    # a failed point costs only its two steps, and the linear effects stay exact
    y = y_full.copy()
    y[7] = np.nan  # trajectory 1 (rows 6..11)
    r = morris_indices(problem, design, y)
    assert r.diagnostics["n_trajectories_used"] == 5
    assert r.diagnostics["n_trajectories_dropped"] == 1
    assert sum(r.diagnostics["n_steps_used"].values()) == 6 * 5 - 2
    expected = np.array([abs(COEF[n]) * (hi - lo) for n, (lo, hi) in LINEAR.items()])
    np.testing.assert_allclose(r.indices["mu_star"], expected, atol=1e-9)
    y[:] = np.nan
    y[:6] = y_full[:6]
    with pytest.raises(ConvergenceError, match="at least 2"):
        morris_indices(problem, design, y)


def test_morris_bad_settings():
    problem = problem_from_bounds(LINEAR)
    with pytest.raises(InvalidParameter, match="n_trajectories"):
        morris_design(problem, n_trajectories=1)
    with pytest.raises(InvalidParameter, match="num_levels"):
        morris_design(problem, num_levels=3)


def _ishigami_sample(n: int, seed: int) -> pd.DataFrame:
    from scipy.stats import qmc

    u = qmc.LatinHypercube(d=3, seed=np.random.default_rng(seed)).random(n)
    return ISHIGAMI.frame(-PI + 2 * PI * u)


def test_rbd_fast_on_a_sample_covers_exact_first_order():
    X = _ishigami_sample(1000, seed=0)
    r = given_data_indices(ISHIGAMI, X, ishigami(X), method="rbd_fast", seed=0)
    s1, _ = ishigami_exact()
    err = np.abs(r.indices["S1"] - s1)
    assert err.max() < 0.06, r.indices["S1"]
    # intervals (bias of RBD-FAST is small at N = 1000) cover the exact values
    assert np.all(err <= r.indices["S1_conf"] + 0.02)
    assert r.ranking() == ["x2", "x1", "x3"]
    assert r.not_distinguishable() == ["x3"]


def test_delta_finds_the_inert_input_and_restores_global_state():
    problem = problem_from_bounds({"x1": (0.0, 1.0), "x2": (0.0, 1.0), "x3": (0.0, 1.0)})
    rng = np.random.default_rng(5)
    X = pd.DataFrame(rng.uniform(size=(200, 3)), columns=["x1", "x2", "x3"])
    y = 3 * X["x1"] + np.sin(2 * np.pi * X["x2"])  # x3 inert
    np.random.seed(123)  # noqa: NPY002 - checking SALib does not disturb the global RNG
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    r = given_data_indices(problem, X, y, method="delta", num_resamples=10, seed=0)
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002
    assert r.ranking()[2] == "x3"
    assert r.indices["delta"][2] < 0.5 * min(r.indices["delta"][:2])
    # the inert input's delta is biased above 0 at N = 200, but not above the dummy's floor
    assert r.indices["delta"][2] > 0 and "x3" in r.not_distinguishable()
    assert "x1" not in r.not_distinguishable()
    again = given_data_indices(problem, X, y, method="delta", num_resamples=10, seed=0)
    np.testing.assert_array_equal(r.indices["delta"], again.indices["delta"])


def test_given_data_bad_input():
    X = _ishigami_sample(50, 0)
    with pytest.raises(InvalidParameter, match="one of"):
        given_data_indices(ISHIGAMI, X, ishigami(X), method="fast")
    with pytest.raises(InvalidParameter, match="lacks parameter"):
        given_data_indices(ISHIGAMI, X.drop(columns="x2"), ishigami(X), method="rbd_fast")
    with pytest.raises(InvalidParameter, match="usable rows"):
        given_data_indices(ISHIGAMI, X.head(20), ishigami(X.head(20)), method="rbd_fast")


def test_result_roundtrip_table_and_agreement(ishigami_sobol):
    back = SensitivityResult.from_dict(ishigami_sobol.to_dict())
    np.testing.assert_array_equal(back.indices["ST"], ishigami_sobol.indices["ST"])
    table = ishigami_sobol.table()
    assert list(table["parameter"]) == ["x1", "x2", "x3"]
    assert {"S1_low", "S1_high", "S1_distinguishable_from_0"} <= set(table.columns)
    X = _ishigami_sample(1000, seed=1)
    rbd = given_data_indices(ISHIGAMI, X, ishigami(X), method="rbd_fast", seed=0)
    agreement = method_agreement([ishigami_sobol, rbd])
    pair = agreement["pairs"][0]
    assert pair["top_k_equal"] is True  # {x1, x2} by ST and by S1
    assert agreement["all_top_k_equal"] is True


class _Model:
    def __init__(self, validation):
        self.validation_ = validation


def test_gate_refuses_failed_or_unvalidated_surrogate_unless_forced():
    assert require_validated(_Model({"passed": True, "reasons": []}))["forced"] is False
    with pytest.raises(StudyError, match="q2_holdout 0.7 < 0.9"):
        require_validated(_Model({"passed": False, "reasons": ["q2_holdout 0.7 < 0.9"]}))
    with pytest.raises(StudyError, match="no validation_"):
        require_validated(object())
    forced = require_validated(_Model({"passed": False, "reasons": ["x"]}), force=True)
    assert forced["forced"] is True and forced["passed"] is False


def test_sobol_over_gp_sample_paths_covers_the_true_g_function_indices():
    """Issue 19: with the surrogate's error in the intervals, all ten true indices of the
    G-function (a = 0, 1, 4.5, 9, 99) lie inside them; the mean predictor's Monte Carlo
    intervals miss the weak inputs' total indices."""
    from SALib.test_functions import Sobol_G
    from scipy.stats import qmc

    from surrogate.gp import GPSurrogate

    a = np.array([0.0, 1.0, 4.5, 9.0, 99.0])
    names = [f"x{i + 1}" for i in range(5)]
    X = qmc.LatinHypercube(d=5, seed=0).random(256)
    gp = GPSurrogate(bounds=[(0.0, 1.0)] * 5, kernel_family="matern52", trend="constant",
                     n_restarts_optimizer=0).fit(X, Sobol_G.evaluate(X, a))
    paths = gp.sample_paths(48, seed=0)
    res = sobol_indices(
        problem_from_bounds({n: (0.0, 1.0) for n in names}),
        lambda F: gp.predict(F[names].to_numpy()), n=2**12, seed=0,
        paths=lambda F: paths(F[names].to_numpy()),
    )
    err = res.diagnostics["surrogate_error"]
    missed_by_mean = 0
    for key, truth in (("S1", Sobol_G.sensitivity_index(a)),
                       ("ST", Sobol_G.total_sensitivity_index(a))):
        value, conf = res.indices[key], res.indices[f"{key}_conf"]
        assert np.all(np.abs(value - truth) <= conf), (key, value, conf, truth)
        mean_only = np.abs(np.asarray(err[f"{key}_mean_predictor"]) - truth)
        missed_by_mean += int(np.sum(mean_only > np.asarray(err[f"{key}_conf_mean_predictor"])))
        assert np.all(np.asarray(err[f"{key}_conf_surrogate"]) > 0)
    assert missed_by_mean >= 1
    assert res.settings["n_paths"] == 48 and paths.variance_captured > 0.8
