"""Sampling designs over a :class:`~doe.space.ParameterSpace`.

Every design is drawn in the unit cube and mapped through ``space.from_unit`` so the kinds
(continuous, integer, categorical) are treated alike by all of them. Each function returns a
DataFrame with one column per free parameter; its quality metrics, where they apply, are in
``df.attrs["quality"]`` (a plain dict, also written to the study manifest):

- ``discrepancy_cd``: centred L2 discrepancy (``scipy.stats.qmc.discrepancy``) of the design
  mapped back to the unit cube; lower is more uniform.
- ``min_distance``: smallest Euclidean distance between two design points in the unit cube;
  larger is better spread (maximin).

We wrap ``scipy.stats.qmc`` rather than keep our own sequences (SALib issue #486).
"""

from __future__ import annotations

import inspect
import itertools
import logging
import math
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter
from doe.space import ParameterSpace

logger = logging.getLogger(__name__)

SeedLike = int | np.random.Generator | None
OPTIMIZATIONS = ("random-cd", "lloyd", None)
#: Largest design accepted (a million FE points is months of CPU; beyond, the arrays alone
#: exhaust memory before anything is evaluated).
MAX_POINTS = 1_000_000
MAX_SEED = 2**32 - 1


def _qmc():
    from scipy.stats import qmc  # lazy: scipy.stats is slow to import

    return qmc


def check_seed(seed: Any, what: str = "seed") -> SeedLike:
    """``seed`` if it is None, a Generator or an integer 0..2^32-1; else InvalidParameter."""
    if seed is None or isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not (
            0 <= seed <= MAX_SEED):
        raise InvalidParameter(f"{what}: expected an integer 0..{MAX_SEED}, got {seed!r}")
    return int(seed)


def _rng_kwargs(engine: type, seed: SeedLike) -> dict[str, Any]:
    """scipy >= 1.15 takes ``rng``; older releases take ``seed``."""
    rng = np.random.default_rng(check_seed(seed))
    key = "rng" if "rng" in inspect.signature(engine).parameters else "seed"
    return {key: rng}


def _check_n(n: Any, what: str = "n", most: int = MAX_POINTS) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise InvalidParameter(f"{what}: expected a positive integer, got {n!r}")
    if n > most:
        raise InvalidParameter(f"{what}: expected at most {most} points, got {n}")
    return int(n)


def design_quality(space: ParameterSpace, df: pd.DataFrame) -> dict[str, Any]:
    """Discrepancy and minimum pairwise distance of a design, computed in the unit cube."""
    from scipy.spatial.distance import pdist

    u = space.to_unit(df)
    quality: dict[str, Any] = {"n": len(u)}
    quality["discrepancy_cd"] = float(_qmc().discrepancy(u, method="CD")) if len(u) else None
    quality["min_distance"] = float(pdist(u).min()) if len(u) > 1 else None
    return quality


def _finish(space: ParameterSpace, u: np.ndarray, quality: dict[str, Any]) -> pd.DataFrame:
    df = space.from_unit(u)
    quality.update(design_quality(space, df))
    df.attrs["quality"] = quality
    return df


def design_lhs(
    space: ParameterSpace,
    n: int,
    *,
    seed: SeedLike,
    optimization: str | None = "random-cd",
) -> pd.DataFrame:
    """An optimised Latin hypercube of ``n`` points (scipy.stats.qmc.LatinHypercube).

    ``optimization="random-cd"`` permutes coordinates to lower the centred discrepancy while
    keeping the Latin property (one point per stratum in each dimension); ``"lloyd"`` moves
    points towards a centroidal Voronoi tessellation (better spread, the Latin property is
    only approximate); ``None`` is a plain scrambled LHS.
    """
    n = _check_n(n)
    if optimization not in OPTIMIZATIONS:
        raise InvalidParameter(
            f"optimization: expected one of {OPTIMIZATIONS}, got {optimization!r}"
        )
    qmc = _qmc()
    engine = qmc.LatinHypercube(
        space.dim, optimization=optimization, **_rng_kwargs(qmc.LatinHypercube, seed)
    )
    u = engine.random(n)
    return _finish(space, u, {"design": "lhs", "optimization": optimization, "seed": _seed(seed)})


def design_sobol(
    space: ParameterSpace,
    n: int,
    *,
    seed: SeedLike,
    allow_non_power_of_two: bool = False,
) -> pd.DataFrame:
    """The first ``n`` points of a scrambled Sobol' sequence (scipy.stats.qmc.Sobol).

    Sobol' points are balanced only in blocks of a power of two (SALib issue #414): any other
    ``n`` is refused unless ``allow_non_power_of_two=True``, which warns and takes the first
    ``n`` points of the next power of two.
    """
    n = _check_n(n)
    m = math.ceil(math.log2(n))
    if 2**m != n:
        lower, upper = 2 ** (m - 1), 2**m
        msg = (
            f"n: a Sobol' design needs a power-of-two size for its balance properties; "
            f"got {n}, use {lower} or {upper}"
        )
        if not allow_non_power_of_two:
            raise InvalidParameter(msg)
        warnings.warn(msg + " (pass a power of two to silence this warning)", stacklevel=2)
    qmc = _qmc()
    engine = qmc.Sobol(space.dim, scramble=True, **_rng_kwargs(qmc.Sobol, seed))
    u = engine.random_base2(m)[:n]
    return _finish(space, u, {"design": "sobol", "scramble": True, "seed": _seed(seed)})


def design_grid(
    space: ParameterSpace,
    levels: int | Mapping[str, int],
    *,
    max_points: int = 10_000,
) -> pd.DataFrame:
    """A full factorial grid (first parameter varies slowest).

    ``levels`` is the number of evenly spaced values per continuous parameter (an int for all,
    or a mapping name -> int). Integer parameters take all their values when they have at most
    that many, otherwise evenly spaced rounded ones; categorical parameters take every choice.
    Refuses grids larger than ``max_points``: use a Latin hypercube instead.
    """
    axes = []
    for p in space.free:
        k = levels.get(p.name) if isinstance(levels, Mapping) else levels
        if p.kind == "categorical":
            axes.append(list(p.choices))
            continue
        if k is None:
            raise InvalidParameter(f"levels: missing for parameter {p.name!r}")
        k = _check_n(k, f"levels[{p.name}]")
        if k < 2:
            raise InvalidParameter(f"levels[{p.name}]: expected at least 2, got {k}")
        if p.kind == "integer":
            values = np.unique(np.round(np.linspace(p.low, p.high, min(k, p.n_levels))))
            axes.append([int(v) for v in values])
        else:
            axes.append([float(v) for v in np.linspace(p.low, p.high, k)])
    if isinstance(levels, Mapping):
        unknown = set(levels) - set(space.names)
        if unknown:
            raise InvalidParameter(f"levels: unknown parameter(s) {', '.join(sorted(unknown))}")
    size = math.prod(len(a) for a in axes)
    if size > max_points:
        raise InvalidParameter(
            f"grid: {size} points exceed max_points={max_points}; use fewer levels or a "
            "Latin hypercube"
        )
    rows = list(itertools.product(*axes))
    df = pd.DataFrame(rows, columns=space.names)
    for p in space.free:
        if p.kind == "categorical":
            df[p.name] = df[p.name].astype(object)
    quality = {"design": "grid", "levels": dict(levels) if isinstance(levels, Mapping) else levels}
    quality.update(design_quality(space, df))
    df.attrs["quality"] = quality
    return df


def extend_design(
    space: ParameterSpace,
    existing_df: pd.DataFrame,
    n_new: int,
    *,
    seed: SeedLike,
    n_candidates: int | None = None,
) -> pd.DataFrame:
    """``n_new`` space-filling points added to an existing design (greedy maximin).

    Candidates are a scrambled Sobol' set (``n_candidates``, default ``max(1024, 64 n_new)``,
    snapped to the integer/categorical cells); each new point is the candidate farthest (in
    the unit cube) from every existing and already chosen point. Returns the new points only.
    """
    from scipy.spatial.distance import cdist

    n_new = _check_n(n_new, "n_new")
    existing = space.to_unit(existing_df)
    n_cand = n_candidates if n_candidates is not None else max(1024, 64 * n_new)
    n_cand = _check_n(n_cand, "n_candidates", most=2**22)
    if n_cand < n_new:
        raise InvalidParameter(f"n_candidates: expected at least n_new={n_new}, got {n_cand}")
    qmc = _qmc()
    m = math.ceil(math.log2(n_cand))
    cand = qmc.Sobol(space.dim, scramble=True, **_rng_kwargs(qmc.Sobol, seed)).random_base2(m)
    cand = space.to_unit(space.from_unit(cand))  # snap discrete kinds to their cell centres
    if len(existing):
        dmin = cdist(cand, existing).min(axis=1)
    else:
        dmin = np.full(len(cand), np.inf)
    chosen: list[int] = []
    for _ in range(n_new):
        dmin_masked = dmin.copy()
        dmin_masked[chosen] = -np.inf
        i = int(np.argmax(dmin_masked))
        chosen.append(i)
        dmin = np.minimum(dmin, np.linalg.norm(cand - cand[i], axis=1))
    new_u = cand[chosen]
    df = space.from_unit(new_u)
    quality: dict[str, Any] = {
        "design": "extend",
        "seed": _seed(seed),
        "n_existing": len(existing),
        "n_candidates": len(cand),
        "min_distance_to_existing": (
            float(cdist(new_u, existing).min()) if len(existing) else None
        ),
    }
    combined = pd.concat([existing_df[space.names], df], ignore_index=True)
    combined_q = design_quality(space, combined)
    quality.update(
        {
            "n": len(df),
            "discrepancy_cd": combined_q["discrepancy_cd"],
            "min_distance": combined_q["min_distance"],
        }
    )
    df.attrs["quality"] = quality
    return df


def _seed(seed: SeedLike) -> int | None:
    return int(seed) if isinstance(seed, int | np.integer) else None
