"""Adaptive sampling of the stability boundary (AK-MCS with kriging-believer batches).

Where the surrogate is sure of the sign of the instability index, more FE runs add little;
they are worth most where the sign is uncertain. Following Echard, Gayton & Lemaire (2011,
"AK-MCS"), the learning function on a large seeded candidate set inside the space is

    ``U(x) = |mu(x) - t| / sd(x)``  (t = the threshold, 0 for the index; mu, sd of the
    transformed target when a transform is used, with t transformed too),

the number of predictive standard deviations between the mean and the boundary, so
``Phi(-U)`` is the probability that the sign is wrong. The point of least U is evaluated
next; sampling stops when ``min U >= u_stop`` (2 in AK-MCS: every candidate's sign is right
with probability >= 97.7 %) or when the budget of evaluations is spent.

**Batches.** The FE runner evaluates points in parallel, so each round selects
``batch_size`` points. Taking the ``b`` smallest U would cluster them on one stretch of the
boundary; instead the **kriging believer** heuristic picks the least-U point, pretends its
outcome is the GP mean there (which leaves the mean unchanged but collapses the variance
around it), conditions the GP on that pseudo-observation with frozen hyperparameters (one
Cholesky factorisation) and picks again. Because U is small wherever the mean is near the
threshold, a believed point's neighbours on the boundary can keep a small U; candidates
within half a fitted length scale (scaled distance < 0.5) of a pick are therefore skipped
for the rest of the batch, so picks spread along the boundary. After each batch is
evaluated the GP's hyperparameters are re-fitted on the real data.

The core, :func:`refine_boundary`, takes any ``evaluate_batch(table) -> values`` callable,
so it is tested on analytic limit states without :mod:`doe`;
:func:`surrogate.study.refine_study` plugs in the sweep runner.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from sklearn.base import clone

from chatter import InvalidParameter
from surrogate import transforms
from surrogate.encoding import InputEncoder
from surrogate.gp import GPSurrogate, refit_fixed

log = logging.getLogger(__name__)

EvaluateBatch = Callable[[pd.DataFrame], np.ndarray]


@dataclass
class RefinementResult:
    """Outcome of :func:`refine_boundary`.

    ``X``/``y`` hold all points (initial first, failed evaluations kept with NaN ``y``),
    ``surrogate`` is the GP re-fitted on the final data (encoded inputs), ``history`` one dict
    per round: ``n_train``, ``min_u``, ``frac_uncertain`` (share of candidates with
    ``U < u_stop``), ``frac_unstable`` (share predicted above the threshold) and
    ``n_evaluated``; ``stopped`` is ``"converged"`` (min U >= u_stop) or ``"budget"``.
    """

    X: pd.DataFrame
    y: np.ndarray
    n_initial: int
    n_added: int
    n_failed: int
    stopped: str
    surrogate: GPSurrogate
    history: list[dict] = field(default_factory=list)


def learning_u(surrogate: GPSurrogate, z: np.ndarray, threshold: float = 0.0) -> np.ndarray:
    """AK-MCS learning function ``|mu - t| / sd`` at encoded points ``z`` (inf where sd = 0).

    ``sd`` is that of the smooth latent function (the fitted white noise excluded): the
    noise term is the kernel's misfit at kinks, which more points nearby cannot reduce.
    """
    mu, sd = surrogate.latent_predict(z, include_noise=False)
    level = float(
        transforms.forward(surrogate.target_transform, threshold, surrogate.transform_scale_)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.abs(mu - level) / sd
    return np.where(sd > 0, u, np.inf)


def select_batch(
    surrogate: GPSurrogate,
    z_train: np.ndarray,
    y_train: np.ndarray,
    candidates: np.ndarray,
    batch_size: int,
    *,
    threshold: float = 0.0,
    exclusion: float = 0.5,
) -> np.ndarray:
    """Indices into ``candidates`` of a kriging-believer batch of least-U points.

    Near the boundary ``mu ~ 0``, so U stays small next to a believed point even after its
    variance collapses; candidates closer than ``exclusion`` fitted length scales to a pick
    are therefore also skipped for the rest of the batch.
    """
    model = surrogate
    z_aug, y_aug = z_train, y_train
    picked: list[int] = []
    scale = np.asarray(surrogate.hyperparameters()["length_scale"], dtype=float)
    excluded = np.zeros(len(candidates), dtype=bool)
    for _ in range(min(batch_size, len(candidates))):
        u = learning_u(model, candidates, threshold)
        u[excluded] = np.inf
        if not np.isfinite(u).any():  # everything excluded: fall back to the plain ranking
            u = learning_u(model, candidates, threshold)
            u[picked] = np.inf
        i = int(np.argmin(u))
        picked.append(i)
        dist = np.sqrt(np.sum(((candidates - candidates[i]) / scale) ** 2, axis=1))
        excluded |= dist < exclusion
        if len(picked) == batch_size:
            break
        believed = model.predict(candidates[i : i + 1])
        z_aug = np.vstack([z_aug, candidates[i : i + 1]])
        y_aug = np.concatenate([y_aug, believed])
        model = refit_fixed(surrogate, z_aug, y_aug)
    return np.asarray(picked, dtype=int)


def refine_boundary(
    evaluate_batch: EvaluateBatch,
    X: pd.DataFrame,
    y,
    *,
    encoder: InputEncoder,
    budget: int,
    batch_size: int = 4,
    n_candidates: int = 10_000,
    u_stop: float = 2.0,
    threshold: float = 0.0,
    estimator: GPSurrogate | None = None,
    random_state: int = 0,
) -> RefinementResult:
    """Add up to ``budget`` points where the sign of ``y - threshold`` is uncertain.

    Parameters
    ----------
    evaluate_batch
        ``evaluate_batch(points) -> values``: ``points`` is a DataFrame of the free inputs
        (columns ``encoder.names``), the result one value per row (NaN for a failed run).
    X, y
        The initial design (a DataFrame with at least the free inputs) and its values.
    encoder
        Maps rows to the unit cube and back; also samples the candidate set.
    budget, batch_size
        Most new evaluations in total, and per round.
    n_candidates
        Size of the seeded uniform candidate set (fixed for the whole run, as in AK-MCS).
    u_stop
        Stop when every remaining candidate has ``U >= u_stop``.
    estimator
        Unfitted :class:`GPSurrogate` to use (its ``bounds`` are replaced by the unit cube);
        default: the platform's GP with 2 restarts seeded by ``random_state``.
    """
    if not isinstance(budget, int | np.integer) or budget < 0:
        raise InvalidParameter(f"budget must be an integer >= 0; got {budget!r}")
    if not isinstance(batch_size, int | np.integer) or batch_size < 1:
        raise InvalidParameter(f"batch must be an integer >= 1; got {batch_size!r}")
    if not isinstance(n_candidates, int | np.integer) or n_candidates < 1:
        raise InvalidParameter(f"n_candidates must be an integer >= 1; got {n_candidates!r}")
    if not u_stop > 0:
        raise InvalidParameter(f"u_stop must be > 0; got {u_stop!r}")
    X = pd.DataFrame(X)
    X = encoder.check_frame(X, passthrough=list(X.columns))
    y = np.asarray(y, dtype=float).reshape(-1)
    if len(y) != len(X):
        raise InvalidParameter(f"X has {len(X)} rows but y has {len(y)} values")
    unit = [(0.0, 1.0)] * encoder.n_features
    if estimator is None:
        estimator = GPSurrogate(n_restarts_optimizer=2, random_state=random_state)
    estimator = clone(estimator).set_params(bounds=unit)

    rng = np.random.default_rng(random_state)
    candidates = encoder.sample_unit(int(n_candidates), rng)
    z_all = encoder.transform(X)
    y_all = y.copy()
    n_initial = len(y)
    history: list[dict] = []
    spent = 0
    stopped = "budget"
    while True:
        ok = np.isfinite(y_all)
        model = clone(estimator).fit(z_all[ok], y_all[ok])
        u = learning_u(model, candidates, threshold)
        mu = model.predict(candidates)
        record = {
            "n_train": int(ok.sum()),
            "n_evaluated": spent,
            "min_u": float(np.min(u)) if len(u) else float("inf"),
            "frac_uncertain": float(np.mean(u < u_stop)) if len(u) else 0.0,
            "frac_unstable": float(np.mean(mu > threshold)) if len(mu) else float("nan"),
        }
        history.append(record)
        log.info("refine round %d: %s", len(history), record)
        if record["min_u"] >= u_stop:
            stopped = "converged"
            break
        if spent >= budget or not len(candidates):
            stopped = "budget"
            break
        b = int(min(batch_size, budget - spent))
        picks = select_batch(model, z_all[ok], y_all[ok], candidates, b, threshold=threshold)
        new_z = candidates[picks]
        points = encoder.inverse_transform(new_z)
        values = np.asarray(evaluate_batch(points), dtype=float).reshape(-1)
        if len(values) != len(points):
            raise InvalidParameter(
                f"evaluate_batch returned {len(values)} values for {len(points)} points"
            )
        candidates = np.delete(candidates, picks, axis=0)
        z_all = np.vstack([z_all, encoder.transform(points)])
        y_all = np.concatenate([y_all, values])
        spent += len(picks)
    X_out = pd.concat([X, encoder.inverse_transform(z_all[n_initial:])], ignore_index=True)
    return RefinementResult(
        X=X_out,
        y=y_all,
        n_initial=n_initial,
        n_added=spent,
        n_failed=int(np.sum(~np.isfinite(y_all))),
        stopped=stopped,
        surrogate=model,
        history=history,
    )
