"""Space-filling subsets of the training data, the platform's strategy past ~2000 points.

An exact GP costs O(n^3) time and O(n^2) memory per likelihood evaluation (about 0.1 s and
8 MB at n = 1000, ~3 s and 200 MB at n = 4000, times ~100 evaluations per restart), and a
dense sweep adds little information per extra point in a smooth region. So when a study
has more than ``n_max`` usable points, the surrogate is fitted on ``n_max`` of them chosen by
greedy **farthest-point sampling** in the encoded unit cube (start at a seeded random point,
then repeatedly add the point farthest from all chosen ones). This keeps coverage of the
whole space, including its corners, which k-means centroids would pull inwards. The points
left out are not wasted: :mod:`surrogate.validation` scores the surrogate on them as an
extra held-out set, and the validation output says how many points were used.

Before that, past ``N_HYPER`` (500) points, :func:`fit_hyper_subset` optimises the
hyperparameters on a farthest-point subset only and conditions on all points (the
likelihood optimisation, not the single factorisation, is what becomes slow first).

Alternatives for much larger studies (not implemented): local GPs per region, sparse
variational GPs (inducing points), or a random-feature approximation.
"""

from __future__ import annotations

import numpy as np

from chatter import InvalidParameter


def farthest_point_subset(z: np.ndarray, n_max: int, *, seed: int | None = 0) -> np.ndarray:
    """Indices (in selection order) of ``min(n_max, n)`` rows of ``z`` chosen far apart.

    ``z`` has shape (n, d), ideally in the unit cube so that all inputs weigh alike. Costs
    O(n * n_max * d) time and O(n) extra memory.
    """
    z = np.asarray(z, dtype=float)
    n = z.shape[0]
    if n_max < 1:
        raise InvalidParameter(f"n_max must be >= 1; got {n_max}")
    if n <= n_max:
        return np.arange(n)
    rng = np.random.default_rng(seed)
    chosen = np.empty(n_max, dtype=int)
    chosen[0] = rng.integers(n)
    dist = np.sum((z - z[chosen[0]]) ** 2, axis=1)
    for k in range(1, n_max):
        nxt = int(np.argmax(dist))
        chosen[k] = nxt
        np.minimum(dist, np.sum((z - z[nxt]) ** 2, axis=1), out=dist)
    return chosen


N_HYPER = 500
"""Most points the marginal likelihood is optimised on (see :func:`fit_hyper_subset`)."""


def fit_hyper_subset(estimator, Z: np.ndarray, y: np.ndarray, n_hyper: int = N_HYPER,
                     *, seed: int | None = 0):
    """Fit ``estimator`` with hyperparameters optimised on a subset, conditioned on all points.

    Optimising the marginal likelihood costs ~100-300 evaluations of O(n^3) each (measured:
    ~1 s at n = 100, ~20 s at n = 300, ~5 min at n = 1000 on 2 shared cores; see
    benchmarks/bench_surrogate.py), while conditioning on given hyperparameters is one
    Cholesky factorisation. Past ``n_hyper`` points the hyperparameters are therefore fitted
    on a farthest-point subset of ``n_hyper`` points (length scales are well determined by a
    few hundred space-filling points), then frozen and the GP conditioned on every point.

    Returns ``(fitted, frozen)``: the fitted surrogate and an unfitted copy with those
    hyperparameters frozen, for validation folds (one factorisation each; slightly
    optimistic since the folds do not re-optimise, which the validation output records).
    With ``n <= n_hyper`` it is a plain fit and ``frozen`` is ``estimator`` itself.
    """
    from sklearn.base import clone

    if n_hyper < 2:
        raise InvalidParameter(f"n_hyper must be >= 2; got {n_hyper}")
    if len(y) <= n_hyper:
        return clone(estimator).fit(Z, y), estimator
    keep = farthest_point_subset(Z, n_hyper, seed=seed)
    sub = clone(estimator).fit(Z[keep], y[keep])
    frozen = clone(estimator).set_params(
        kernel=sub.kernel_, optimizer=None, n_restarts_optimizer=0
    )
    return clone(frozen).fit(Z, y), frozen
