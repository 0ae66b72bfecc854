"""Analytic evaluators with known answers, for testing and benchmarking the runner.

They follow the evaluator contract (keyword parameters in, mapping of outputs out) and carry
``parameter_ranges`` so spaces are checked against them like against the FE pipeline.
"""

from __future__ import annotations

import math
import time

import numpy as np

_PI = math.pi


def ishigami(*, x1: float, x2: float, x3: float, a: float = 7.0, b: float = 0.1) -> dict:
    """Ishigami & Homma (1990): ``y = sin x1 + a sin^2 x2 + b x3^4 sin x1`` on [-pi, pi]^3.

    With x uniform on the cube: mean ``a/2``, variance ``a^2/8 + b pi^4/5 + b^2 pi^8/18 + 1/2``.
    """
    y = math.sin(x1) + a * math.sin(x2) ** 2 + b * x3**4 * math.sin(x1)
    return {"y": y}


ishigami.parameter_ranges = {
    "x1": (-_PI, _PI),
    "x2": (-_PI, _PI),
    "x3": (-_PI, _PI),
    "a": (-1e6, 1e6),
    "b": (-1e6, 1e6),
}


def ishigami_moments(a: float = 7.0, b: float = 0.1) -> tuple[float, float]:
    """Closed-form mean and variance of the Ishigami function on the uniform cube."""
    return a / 2.0, a**2 / 8.0 + b * _PI**4 / 5.0 + b**2 * _PI**8 / 18.0 + 0.5


def busy_matrix(params: dict, size: int = 256) -> tuple[np.ndarray, np.random.Generator]:
    """The symmetric ``size``-square matrix :func:`busy` works on, seeded by the numeric
    parameters (so the same point always gives the same matrix), and the generator after it."""
    numeric = np.array([float(v) for v in params.values()
                        if isinstance(v, int | float) and not isinstance(v, bool)])
    rng = np.random.default_rng(np.frombuffer(numeric.tobytes(), dtype=np.uint32).tolist())
    m = rng.standard_normal((size, size)) / math.sqrt(size)
    m = (m + m.T) / 2.0
    m[np.diag_indices(size)] += np.linspace(0.0, 1.0, size) * (1.0 + float(np.sum(numeric**2)))
    return m, rng


def busy(*, n_iter: int = 50, size: int = 256, **params: float | int | str) -> dict:
    """CPU-bound numpy work, deterministic in the parameters (about 0.1-0.2 s on one thread
    with the defaults): a stand-in for the FE pipeline in runner benchmarks.

    Runs ``n_iter`` block power-iteration steps (QR of ``size``-square matrix products) on
    :func:`busy_matrix` and returns the dominant eigenvalue estimate (the tests check it
    against ``numpy.linalg.eigvalsh``) and the measured compute time.
    """
    t0 = time.perf_counter()
    m, rng = busy_matrix(params, size)
    block = rng.standard_normal((size, size))
    for _ in range(n_iter):
        block, _r = np.linalg.qr(m @ block)
    ritz = np.linalg.eigvalsh(block.T @ m @ block)
    return {"lambda_max": float(ritz[-1]), "work_s": time.perf_counter() - t0}


def pause(*, delay_s: float = 0.2, **params: float | int | str) -> dict:
    """Waits ``delay_s`` without using the CPU: measures the runner's parallelism apart from
    core contention (a busy shared machine cannot distort it)."""
    time.sleep(delay_s)
    return {"delay_s": delay_s}


def nothing(**params: float | int | str) -> dict:
    """Does nothing: measures the runner's own overhead per point."""
    return {}
