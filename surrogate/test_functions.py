"""Analytic test functions with known answers, for verifying surrogates and adaptive sampling.

They ship with the package (as SALib ships Ishigami) so that tests, benchmarks and examples
share one definition. Each takes an array of shape ``(n, d)`` and returns shape ``(n,)``.

- :func:`branin`: the smooth 2-D benchmark for GP regression, on ``[-5, 10] x [0, 15]``.
- :func:`four_branch`: the series system with four branches of Waarts (2000), used by
  Echard, Gayton & Lemaire (2011, AK-MCS) as the reference limit state for adaptive kriging.
  Failure is ``g <= 0``. :func:`four_branch_index` flips the sign so that it reads like the
  platform's instability index (positive = unstable/failed).
- :func:`four_branch_failure_probability`: the exact failure probability of the four-branch
  system under independent standard normal inputs, by one-dimensional quadrature in
  rotated coordinates (the check that our definition matches the literature's 4.4e-3 for k=6).
- :func:`flutter_index` and :func:`flutter_margin`: a 2-DOF friction mode-coupling model
  whose index is a max over modes (signed, kinked), and its smooth closed-form margin.
- :func:`friedman5`: Friedman's #1 function on its five active inputs in ``[0, 1]^5``, a
  smooth 5-D function for fit-time benchmarks.
"""

from __future__ import annotations

import numpy as np
from scipy import integrate, stats

BRANIN_BOUNDS: tuple[tuple[float, float], ...] = ((-5.0, 10.0), (0.0, 15.0))
"""Input domain of :func:`branin`."""

FOUR_BRANCH_BOUNDS: tuple[tuple[float, float], ...] = ((-6.0, 6.0), (-6.0, 6.0))
"""A box for the four-branch system, wide enough to hold all four failure regions."""

FRIEDMAN5_BOUNDS: tuple[tuple[float, float], ...] = ((0.0, 1.0),) * 5
"""Input domain of :func:`friedman5`."""


def _as_2d(x: np.ndarray, d: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    if x.shape[1] != d:
        raise ValueError(f"expected {d} columns, got array of shape {x.shape}")
    return x


def branin(x: np.ndarray) -> np.ndarray:
    """The Branin-Hoo function; shape (n, 2) -> (n,). Global minimum 0.397887 (three places)."""
    x = _as_2d(x, 2)
    x1, x2 = x[:, 0], x[:, 1]
    a, b, c = 1.0, 5.1 / (4.0 * np.pi**2), 5.0 / np.pi
    r, s, t = 6.0, 10.0, 1.0 / (8.0 * np.pi)
    return a * (x2 - b * x1**2 + c * x1 - r) ** 2 + s * (1.0 - t) * np.cos(x1) + s


def four_branch(x: np.ndarray, k: float = 6.0) -> np.ndarray:
    """Limit state g of the four-branch series system; shape (n, 2) -> (n,); failure g <= 0."""
    x = _as_2d(x, 2)
    x1, x2 = x[:, 0], x[:, 1]
    r2 = np.sqrt(2.0)
    branches = np.stack(
        [
            3.0 + 0.1 * (x1 - x2) ** 2 - (x1 + x2) / r2,
            3.0 + 0.1 * (x1 - x2) ** 2 + (x1 + x2) / r2,
            (x1 - x2) + k / r2,
            (x2 - x1) + k / r2,
        ]
    )
    return branches.min(axis=0)


def four_branch_index(x: np.ndarray, k: float = 6.0) -> np.ndarray:
    """``-four_branch(x)``: positive where the system fails, like an instability index."""
    return -four_branch(x, k)


def four_branch_failure_probability(k: float = 6.0) -> float:
    """P(g <= 0) for independent standard normal inputs, by exact 1-D quadrature.

    With ``u = (x1 + x2)/sqrt 2`` and ``v = (x1 - x2)/sqrt 2`` (independent standard normals)
    the branches read ``3 + 0.2 v^2 -/+ u`` and ``k/sqrt 2 +/- sqrt 2 v``, so failure is
    ``|v| >= k/2`` or ``|u| >= 3 + 0.2 v^2``, and
    ``Pf = P(|v| >= k/2) + int_{|v| < k/2} phi(v) * 2 Phi(-(3 + 0.2 v^2)) dv``.
    """
    v_max = k / 2.0
    tail = 2.0 * stats.norm.sf(v_max)

    def integrand(v: float) -> float:
        return stats.norm.pdf(v) * 2.0 * stats.norm.sf(3.0 + 0.2 * v * v)

    inner, _ = integrate.quad(integrand, -v_max, v_max, epsabs=1e-14, epsrel=1e-12)
    return float(tail + inner)


def friedman5(x: np.ndarray) -> np.ndarray:
    """Friedman #1 on its 5 active inputs: ``10 sin(pi x1 x2) + 20 (x3-1/2)^2 + 10 x4 + 5 x5``."""
    x = _as_2d(x, 5)
    return (
        10.0 * np.sin(np.pi * x[:, 0] * x[:, 1])
        + 20.0 * (x[:, 2] - 0.5) ** 2
        + 10.0 * x[:, 3]
        + 5.0 * x[:, 4]
    )


FLUTTER_BOUNDS: tuple[tuple[float, float], ...] = ((0.5, 1.5), (0.0, 0.08), (0.02, 0.3))
"""Domain of :func:`flutter_index`: ``(k2, mu, c)``; about 40 % of it is unstable."""


def flutter_index(x: np.ndarray) -> np.ndarray:
    """Instability index of a 2-DOF friction (mode-coupling) model; shape (n, 3) -> (n,).

    ``x = (k2, mu, c)``: unit mass, stiffness ``K = [[1, mu], [-1, k2]]`` (friction couples
    normal to tangential motion, making K unsymmetric), damping ``c I``. The index is the
    largest real part of the eigenvalues of the state matrix ``[[0, I], [-K, -c I]]``: the
    toy with the structure of the FE index (signed, a max over modes). It equals ``-c/2``
    on the stable side until the two modes merge, then rises like a square root: a kink
    that a stationary GP smooths over. Closed-form boundary: :func:`flutter_margin`.
    """
    x = _as_2d(x, 3)
    k2, mu, c = x[:, 0], x[:, 1], x[:, 2]
    n = len(x)
    a = np.zeros((n, 4, 4))
    a[:, 0, 2] = a[:, 1, 3] = 1.0
    a[:, 2, 0], a[:, 2, 1], a[:, 3, 0], a[:, 3, 1] = -1.0, -mu, 1.0, -k2
    a[:, 2, 2] = a[:, 3, 3] = -c
    return np.linalg.eigvals(a).real.max(axis=1)


def flutter_margin(x: np.ndarray) -> np.ndarray:
    """Smooth companion of :func:`flutter_index`: positive exactly where it is positive.

    The eigenvalues of K are ``s = m +/- sqrt(D)`` with ``m = (1 + k2)/2`` and
    ``D = ((1 - k2)/2)^2 - mu``; each mode solves ``lambda^2 + c lambda + s = 0``, which for
    complex ``s = m + i q`` (D < 0, ``q^2 = -D``) is unstable iff ``q^2 > c^2 m``. So
    ``margin = -D - c^2 m`` is a polynomial (no kink) with the index's sign.
    """
    x = _as_2d(x, 3)
    k2, mu, c = x[:, 0], x[:, 1], x[:, 2]
    return mu - ((1.0 - k2) / 2.0) ** 2 - c**2 * (1.0 + k2) / 2.0


def flutter_evaluator(*, k2: float, mu: float, c: float) -> dict:
    """:func:`flutter_index` in the sweep-evaluator form (keywords in, record out)."""
    x = np.array([[k2, mu, c]], dtype=float)
    return {
        "instability_index": float(flutter_index(x)[0]),
        "flutter_margin": float(flutter_margin(x)[0]),
    }


def four_branch_evaluator(*, x1: float, x2: float) -> dict:
    """:func:`four_branch_index` in the sweep-evaluator form (keywords in, record out)."""
    return {"instability_index": float(four_branch_index(np.array([[x1, x2]]))[0])}
