"""Designs: Latin property, optimisation quality against plain LHS, Sobol', grids, extension,
and reproducibility from the seed."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from doe_evaluators import TOY_SPACE
from scipy.spatial.distance import cdist

import doe
from chatter import InvalidParameter
from doe.space import ParameterSpace

CUBE5 = ParameterSpace.from_dict(
    {"parameters": {f"x{i}": {"bounds": [0.0, 1.0]} for i in range(5)}}
)


def _is_latin(u: np.ndarray) -> bool:
    n = len(u)
    return all(sorted(np.floor(u[:, j] * n).astype(int)) == list(range(n))
               for j in range(u.shape[1]))


def test_optimised_lhs_beats_plain_lhs_and_keeps_the_latin_property():
    """random-cd lowers the centred discrepancy on every seed (measured median ratio about
    0.4 at n=32, d=5) and spreads points further apart, while staying a Latin hypercube."""
    plain, opt, d_plain, d_opt = [], [], [], []
    for seed in range(5):
        p = doe.design_lhs(CUBE5, 32, seed=seed, optimization=None)
        o = doe.design_lhs(CUBE5, 32, seed=seed, optimization="random-cd")
        assert _is_latin(CUBE5.to_unit(p)) and _is_latin(CUBE5.to_unit(o))
        plain.append(p.attrs["quality"]["discrepancy_cd"])
        opt.append(o.attrs["quality"]["discrepancy_cd"])
        d_plain.append(p.attrs["quality"]["min_distance"])
        d_opt.append(o.attrs["quality"]["min_distance"])
        assert opt[-1] < plain[-1]
    assert np.median(np.array(opt) / np.array(plain)) < 0.7
    assert np.median(d_opt) > np.median(d_plain)


def test_reported_quality_matches_an_independent_computation():
    df = doe.design_lhs(CUBE5, 20, seed=1)
    q = df.attrs["quality"]
    from scipy.stats import qmc

    u = df.to_numpy()  # unit bounds: values are unit-cube coordinates
    assert q["discrepancy_cd"] == pytest.approx(qmc.discrepancy(u, method="CD"), rel=1e-12)
    d = cdist(u, u)
    np.fill_diagonal(d, np.inf)
    assert q["min_distance"] == pytest.approx(d.min(), rel=1e-12)
    assert q["n"] == 20 and q["seed"] == 1 and q["optimization"] == "random-cd"


@pytest.mark.parametrize("make", [
    lambda s, seed: doe.design_lhs(s, 24, seed=seed),
    lambda s, seed: doe.design_lhs(s, 24, seed=seed, optimization="lloyd"),
    lambda s, seed: doe.design_sobol(s, 16, seed=seed),
])
def test_same_seed_same_design_other_seed_other_design(make):
    space = ParameterSpace.from_dict(TOY_SPACE)
    a, b, c = make(space, 7), make(space, 7), make(space, 8)
    pd.testing.assert_frame_equal(a, b)
    assert not a.equals(c)
    assert set(a["glass"]) <= {"dry", "wet"} and a["k"].between(0, 3).all()


def test_lhs_is_balanced_over_integer_and_categorical_levels():
    space = ParameterSpace.from_dict(TOY_SPACE)
    df = doe.design_lhs(space, 40, seed=0)  # 40 = multiple of 4 levels and 2 choices
    assert df["k"].value_counts().to_dict() == {0: 10, 1: 10, 2: 10, 3: 10}
    assert df["glass"].value_counts().to_dict() == {"dry": 20, "wet": 20}


def test_sobol_needs_a_power_of_two_and_is_a_balanced_net():
    with pytest.raises(InvalidParameter, match="power-of-two.*got 20, use 16 or 32"):
        doe.design_sobol(CUBE5, 20, seed=0)
    df = doe.design_sobol(CUBE5, 32, seed=0)
    u = df.to_numpy()
    for j in range(5):  # a (0, m, d)-net: each of the 32 strata of every axis holds one point
        assert sorted(np.floor(u[:, j] * 32).astype(int)) == list(range(32))
    with pytest.warns(UserWarning, match="power of two"):
        assert len(doe.design_sobol(CUBE5, 20, seed=0, allow_non_power_of_two=True)) == 20


def test_full_factorial_grid():
    space = ParameterSpace.from_dict(TOY_SPACE)
    df = doe.design_grid(space, {"x": 3, "y": 2, "k": 10})
    assert len(df) == 3 * 2 * 4 * 2  # k takes all of its 4 values, glass both choices
    assert sorted(set(df["x"])) == [0.0, 0.5, 1.0]
    assert sorted(set(df["k"])) == [0, 1, 2, 3]
    assert not df.duplicated().any()
    with pytest.raises(InvalidParameter, match="exceed max_points"):
        doe.design_grid(CUBE5, 10, max_points=1000)
    with pytest.raises(InvalidParameter, match="levels: missing for parameter 'y'"):
        doe.design_grid(space, {"x": 3})


def test_extend_design_fills_the_gaps():
    """Greedy maximin extension: the new points lie further from the existing design than
    random points would, and the combined design has no near-duplicates."""
    existing = doe.design_lhs(CUBE5, 16, seed=0)
    new = doe.extend_design(CUBE5, existing, 8, seed=1)
    assert len(new) == 8 and list(new.columns) == CUBE5.names
    u_old, u_new = CUBE5.to_unit(existing), CUBE5.to_unit(new)
    d_new = cdist(u_new, u_old).min(axis=1)
    rng = np.random.default_rng(2)
    d_rand = cdist(rng.random((2000, 5)), u_old).min(axis=1)
    assert np.median(d_new) > np.quantile(d_rand, 0.9)
    q = new.attrs["quality"]
    assert q["min_distance_to_existing"] == pytest.approx(d_new.min())
    pd.testing.assert_frame_equal(new, doe.extend_design(CUBE5, existing, 8, seed=1))


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "8"])
def test_bad_sizes_are_refused(bad):
    with pytest.raises(InvalidParameter, match="n: expected a positive integer"):
        doe.design_lhs(CUBE5, bad, seed=0)
