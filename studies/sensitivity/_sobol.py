"""Sobol' indices of a cheap predictor (a validated surrogate), with a convergence check.

Variance-based indices need ``N (D + 2)`` evaluations (``N (2D + 2)`` with second order),
far too many for the FE model but cheap on a GP. SALib's Saltelli design built on a scrambled
Sobol' sequence is *nested*: with the same seed, the design for ``N/2`` is the first rows of
the design for ``N``. So the predictor is evaluated once at ``N = 2^k`` and the indices are
re-estimated on the prefixes ``N = 2^m, ..., 2^k``; the largest change over the last doubling
says whether ``N`` was enough. Confidence intervals are SALib's bootstrap (``num_resamples``
resamples, ``conf_level``, seeded).

**The surrogate's own error.** Indices of the GP *mean* are indices of one function the
simulator might be; their bootstrap interval is Monte Carlo error only, and on the
G-function the true indices of the weak inputs fell outside it. With ``paths`` (posterior
sample paths of the GP, :mod:`surrogate.paths`) the indices are computed on every path on the
same design (Le Gratiet, Cannamela & Iooss 2014): the reported index is their mean over the
paths, and the half-width combines both errors, ``z sqrt(var_paths + mean(conf_mc / z)^2)``
(the spread over paths is the surrogate's uncertainty, the per-path bootstrap the Monte Carlo
one). Both parts are in ``diagnostics["surrogate_error"]``, next to the mean predictor's
indices.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from chatter import InvalidParameter
from studies.sensitivity._problem import SensitivityProblem
from studies.sensitivity._result import SensitivityResult
from studies.sensitivity._threads import one_blas_thread

__all__ = ["sobol_indices", "check_power_of_two"]

log = logging.getLogger(__name__)

Predict = Callable[[pd.DataFrame], Any]


def check_power_of_two(n: int, field: str = "n") -> int:
    """Return ``n`` if it is a power of two >= 2, else raise InvalidParameter saying so."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2 or (n & (n - 1)):
        lower = 2 ** int(np.floor(np.log2(max(float(n), 2.0)))) if _is_number(n) else 1024
        raise InvalidParameter(
            f"{field} must be a power of two >= 2 (Sobol' designs need N = 2^k), got {n!r}; "
            f"try {lower} or {2 * lower}"
        )
    return int(n)


def sobol_indices(
    problem: SensitivityProblem,
    predict: Predict,
    *,
    n: int = 2**13,
    seed: int = 0,
    calc_second_order: bool = False,
    num_resamples: int = 100,
    conf_level: float = 0.95,
    n_min: int = 2**8,
    convergence_tol: float = 0.02,
    batch_rows: int = 2**16,
    target: str = "y",
    paths: Callable[[pd.DataFrame], Any] | None = None,
) -> SensitivityResult:
    """First-order and total Sobol' indices of ``predict`` over ``problem``.

    Parameters
    ----------
    problem
        Varied inputs and bounds; held inputs are added as constant columns.
    predict
        ``predict(X: DataFrame) -> array (n,)`` of the target. A validated surrogate's mean
        in the platform, the Ishigami function in the tests: the same code path.
    n
        Base sample size ``N = 2^k``; the predictor sees ``N (D + 2)`` rows
        (``N (2D + 2)`` with ``calc_second_order``).
    seed
        Seeds both the scrambled Sobol' design and the bootstrap.
    num_resamples, conf_level
        Bootstrap resamples and level of the confidence intervals (half-widths ``*_conf``).
    n_min
        Smallest ``N`` of the convergence check (``N = n_min, 2 n_min, ..., n``).
    convergence_tol
        ``diagnostics["converged"]`` is True when no S1 or ST moved more than this over the
        last doubling of ``N``.
    batch_rows
        Rows per predictor call (bounds the memory of a GP prediction).
    target
        Name of the output, for the report.
    paths
        ``paths(X: DataFrame) -> array (n, S)``: S posterior sample paths of the surrogate
        (each column one function). When given, the indices and their intervals are those
        over the paths (module docstring); the convergence check stays on ``predict``.
    """
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import sobol as sobol_sample

    n = check_power_of_two(n, "n")
    n_min = min(check_power_of_two(n_min, "n_min"), n)
    if num_resamples < 1:
        raise InvalidParameter(f"num_resamples must be >= 1, got {num_resamples}")
    if not 0.0 < conf_level < 1.0:
        raise InvalidParameter(f"conf_level must be in (0, 1), got {conf_level}")
    salib = problem.salib()
    X = sobol_sample.sample(salib, n, calc_second_order=calc_second_order, seed=seed)
    Y = _predict_batched(problem, predict, X, batch_rows)
    D = problem.num_vars
    rows_per_base = 2 * D + 2 if calc_second_order else D + 2

    def analyze(n_base: int) -> dict:
        with one_blas_thread():
            return _sobol_analyze(n_base)

    def _sobol_analyze(n_base: int) -> dict:
        return sobol_analyze.analyze(
            salib,
            Y[: n_base * rows_per_base],
            calc_second_order=calc_second_order,
            num_resamples=num_resamples,
            conf_level=conf_level,
            print_to_console=False,
            # SALib's sobol.analyze falls back to the *global* RNG for seed=0 (falsy):
            # hand it a non-zero seed derived from ours so every seed is reproducible.
            seed=int(seed) + 1,
        )

    levels = [n_min * 2**j for j in range(int(np.log2(n // n_min)) + 1)]
    history = []
    final = None
    for n_base in levels:
        res = analyze(n_base)
        history.append(
            {
                "n": n_base,
                "S1": res["S1"].tolist(),
                "ST": res["ST"].tolist(),
                "S1_conf": res["S1_conf"].tolist(),
                "ST_conf": res["ST_conf"].tolist(),
            }
        )
        final = res
    diagnostics: dict[str, Any] = {"convergence": history, "n_evaluations": int(len(Y))}
    if len(history) >= 2:
        last, prev = history[-1], history[-2]
        change = {
            key: float(np.max(np.abs(np.subtract(last[key], prev[key])))) for key in ("S1", "ST")
        }
        diagnostics["max_change_last_doubling"] = max(change.values())
        diagnostics["max_change_last_doubling_by_index"] = change
        diagnostics["converged"] = bool(max(change.values()) <= convergence_tol)
    else:
        diagnostics["max_change_last_doubling"] = None
        diagnostics["converged"] = None
    if calc_second_order:
        diagnostics["S2"] = np.asarray(final["S2"]).tolist()
        diagnostics["S2_conf"] = np.asarray(final["S2_conf"]).tolist()
    if diagnostics["converged"] is False:
        log.warning(
            "Sobol' indices of %s moved by %.3g over the last doubling of N (tolerance %.3g); "
            "increase n beyond %d",
            target,
            diagnostics["max_change_last_doubling"],
            convergence_tol,
            n,
        )
    indices = {
        "S1": np.asarray(final["S1"], dtype=float),
        "S1_conf": np.asarray(final["S1_conf"], dtype=float),
        "ST": np.asarray(final["ST"], dtype=float),
        "ST_conf": np.asarray(final["ST_conf"], dtype=float),
    }
    estimator = "SALib.analyze.sobol (Saltelli 2010 S1, Jansen ST), bootstrap intervals"
    if paths is not None:
        Yp = _paths_batched(problem, paths, X, batch_rows)
        resamples = max(20, num_resamples // 5)

        def analyze_path(col: np.ndarray) -> dict:
            with one_blas_thread():
                return sobol_analyze.analyze(
                    salib, col, calc_second_order=calc_second_order,
                    num_resamples=resamples, conf_level=conf_level,
                    print_to_console=False, seed=int(seed) + 1,
                )

        per_path = [analyze_path(Yp[:, s]) for s in range(Yp.shape[1])]
        z = float(stats.norm.ppf(0.5 + conf_level / 2))
        error: dict[str, Any] = {"n_paths": int(Yp.shape[1]),
                                 "bootstrap_resamples_per_path": resamples}
        for key in ("S1", "ST"):
            vals = np.array([r[key] for r in per_path], dtype=float)  # (S, D)
            confs = np.array([r[f"{key}_conf"] for r in per_path], dtype=float)
            var_paths = vals.var(axis=0, ddof=1) if len(vals) > 1 else np.zeros(D)
            var_mc = np.mean((confs / z) ** 2, axis=0)
            error[f"{key}_mean_predictor"] = indices[key].tolist()
            error[f"{key}_conf_mean_predictor"] = indices[f"{key}_conf"].tolist()
            error[f"{key}_conf_surrogate"] = (z * np.sqrt(var_paths)).tolist()
            error[f"{key}_conf_monte_carlo"] = (z * np.sqrt(var_mc)).tolist()
            indices[key] = vals.mean(axis=0)
            indices[f"{key}_conf"] = z * np.sqrt(var_paths + var_mc)
        capture = getattr(paths, "variance_captured", None)
        if capture is not None:
            error["variance_captured"] = float(capture)
        diagnostics["surrogate_error"] = error
        estimator += (f"; over {Yp.shape[1]} GP posterior sample paths, intervals with the "
                      "surrogate's error")
    settings = {
        "n": n,
        "n_min": n_min,
        "seed": seed,
        "calc_second_order": calc_second_order,
        "num_resamples": num_resamples,
        "conf_level": conf_level,
        "convergence_tol": convergence_tol,
        "sampler": "SALib.sample.sobol (scrambled Sobol', Saltelli scheme)",
        "estimator": estimator,
        "n_paths": 0 if paths is None else int(diagnostics["surrogate_error"]["n_paths"]),
    }
    return SensitivityResult(
        method="sobol",
        target=target,
        parameters=problem.names,
        indices=indices,
        rank_by="ST",
        settings=settings,
        problem=problem.describe(),
        diagnostics=diagnostics,
    )


def _predict_batched(
    problem: SensitivityProblem, predict: Predict, X: np.ndarray, batch_rows: int
) -> np.ndarray:
    parts = []
    for start in range(0, len(X), max(int(batch_rows), 1)):
        chunk = X[start : start + batch_rows]
        y = np.asarray(predict(problem.frame(chunk)), dtype=float).reshape(-1)
        if y.shape[0] != chunk.shape[0]:
            raise InvalidParameter(
                f"predict returned {y.shape[0]} values for {chunk.shape[0]} rows; "
                "it must return one value per row"
            )
        parts.append(y)
    Y = np.concatenate(parts)
    bad = ~np.isfinite(Y)
    if bad.any():
        raise InvalidParameter(
            f"predict returned {int(bad.sum())} non-finite values of {len(Y)}; "
            "Sobol' indices need a finite prediction everywhere in the bounds"
        )
    return Y


def _paths_batched(
    problem: SensitivityProblem, paths: Callable[[pd.DataFrame], Any], X: np.ndarray,
    batch_rows: int,
) -> np.ndarray:
    parts = []
    for start in range(0, len(X), max(int(batch_rows), 1)):
        chunk = X[start : start + batch_rows]
        y = np.asarray(paths(problem.frame(chunk)), dtype=float)
        if y.ndim != 2 or y.shape[0] != chunk.shape[0]:
            raise InvalidParameter(
                f"paths returned shape {y.shape} for {chunk.shape[0]} rows; expected (rows, S)"
            )
        parts.append(y)
    Y = np.concatenate(parts)
    if not np.all(np.isfinite(Y)):
        raise InvalidParameter("paths returned non-finite values; Sobol' indices need finite "
                               "sample paths everywhere in the bounds")
    return Y


def _is_number(x: Any) -> bool:
    try:
        float(x)
    except (TypeError, ValueError):
        return False
    return np.isfinite(float(x))
