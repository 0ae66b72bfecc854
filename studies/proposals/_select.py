"""Pick the top-k candidates that are also different designs.

The best trials of a search cluster around one optimum; verifying five near-copies of one
design on the FE model wastes four runs and says nothing about alternatives. Greedy
selection: walk the trials from best to worst (feasible ones first) and keep a trial only if
its normalised distance to every kept one is at least ``min_distance``. The distance is the
Euclidean distance in the unit cube of the design bounds divided by ``sqrt(d)``, so it lies
in [0, 1] whatever the number of design parameters.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from chatter import InvalidParameter

__all__ = ["normalised_distance", "select_diverse"]


def normalised_distance(
    a: np.ndarray, b: np.ndarray, bounds: Mapping[str, tuple[float, float]]
) -> np.ndarray:
    """Distance between rows of ``a`` (n, d) and ``b`` (m, d) -> (n, m), in [0, 1]."""
    lo = np.array([v[0] for v in bounds.values()], dtype=float)
    span = np.array([v[1] - v[0] for v in bounds.values()], dtype=float)
    ua = (np.atleast_2d(a) - lo) / span
    ub = (np.atleast_2d(b) - lo) / span
    d = np.sqrt(((ua[:, None, :] - ub[None, :, :]) ** 2).sum(axis=-1))
    return d / np.sqrt(len(span))


def select_diverse(
    trials: pd.DataFrame,
    bounds: Mapping[str, tuple[float, float]],
    *,
    k: int,
    min_distance: float = 0.1,
    value: str = "objective",
) -> pd.DataFrame:
    """The first ``k`` trials (feasible first by ``value`` ascending, then infeasible ones by
    their largest ``constraint_*`` violation) pairwise apart.

    Returns fewer than ``k`` rows when the trials do not hold ``k`` designs that far apart.
    """
    if isinstance(k, bool) or k < 1:
        raise InvalidParameter(f"top k must be >= 1, got {k}")
    if not 0.0 <= min_distance <= 1.0:
        raise InvalidParameter(f"min_distance must be in [0, 1], got {min_distance}")
    if len(trials) == 0:
        return trials.copy()
    names = list(bounds)
    feasible = trials["feasible"] if "feasible" in trials else pd.Series(True, index=trials.index)
    feasible = feasible.astype(bool)
    # infeasible trials (only picked when too few are feasible) by their largest constraint
    # violation first, as optuna ranks them: the nearest to feasible, not the best objective
    # (which is often far outside, e.g. deep in the untrusted region)
    cons = [c for c in trials.columns if c.startswith("constraint_")]
    violation = (trials[cons].apply(pd.to_numeric, errors="coerce").max(axis=1).clip(lower=0)
                 .fillna(np.inf) if cons else pd.Series(0.0, index=trials.index))
    order = trials.assign(_infeasible=~feasible, _violation=violation.where(~feasible, 0.0))
    order = order.sort_values(["_infeasible", "_violation", value], kind="stable")
    X = order[names].to_numpy(dtype=float)
    kept: list[int] = []
    for i in range(len(order)):
        if kept and normalised_distance(X[i], X[kept], bounds).min() < min_distance:
            continue
        kept.append(i)
        if len(kept) == k:
            break
    return order.iloc[kept].drop(columns=["_infeasible", "_violation"]).reset_index(drop=True)
