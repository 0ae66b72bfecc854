"""Sparse factorisation of symmetric matrices with diagonal pivots; eigenvalue counts.

Every real-mode solve of the pipeline (shift-invert Lanczos on ``K - sigma M``, the static
responses ``K_sym^-1 F`` of the projection basis) factorises a symmetric positive definite
matrix. scipy's ``splu`` (SuperLU) pivots by rows by default (``diag_pivot_thresh=1``): on
the wiper assembly that throws away the fill-reducing column order, and the factors came out
3.4-5.5 million non-zeros against 0.76 million with diagonal pivots and a symmetric
minimum-degree order (default fidelity, 4148 DOFs; one solve 2.96 -> 0.55 ms, the
factorisation 0.16 -> 0.03 s; ``benchmarks/bench_fem.py``). For a symmetric positive
definite matrix Gaussian elimination without pivoting is backward stable (every pivot is
positive), so nothing is lost.

Why not a library Cholesky: scipy has none for sparse matrices, and CHOLMOD
(scikit-sparse) needs SuiteSparse installed on the system, which a plain ``pip install``
cannot promise. This module is the small piece that remains: the right SuperLU options and
a check.

The check: a preloaded tangent stiffness can be indefinite (a buckled or spragging state),
and then unpivoted elimination can be inaccurate. After factorising, one solve with a
fixed right-hand side is checked; if its backward error exceeds ``BACKWARD_ERROR_TOL`` the
matrix is factorised again with SuperLU's default row pivoting (what the code did before),
and that is logged.

Eigenvalue counts (:func:`eigenvalue_count_below`): the same factorisation of the
indefinite ``K - s M`` is an ``L D L^T`` in disguise (symmetric order, no row pivots: the
diagonal of ``U`` is ``D``), and by Sylvester's law of inertia the number of negative
entries of ``D`` is the number of eigenvalues of ``(K, M)`` below ``s``. The real-mode
solver uses it to ask Lanczos for exactly the modes below its cutoff in one run (it used to
guess a count and run again when the guess fell short). On the wiper the count matched the
computed modes exactly at every fidelity and preset tried (102 coarse, 110-122 default,
133 fine, below 1.5 kHz) and costs one factorisation (0.03 s at default fidelity).
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from chatter.errors import ConvergenceError

__all__ = ["BACKWARD_ERROR_TOL", "eigenvalue_count_below", "factorize_spd"]

logger = logging.getLogger(__name__)

BACKWARD_ERROR_TOL = 1e-12
"""Largest accepted normwise backward error of the check solve before falling back to pivoting.

The backward error ``||A x - b|| / (||A|| ||x|| + ||b||)`` (infinity norms), not the relative
residual: the contact penalty makes the assembly ill-conditioned, and a stable solve of the
wiper's matrices has a relative residual of 1e-7 with either pivoting but a backward error of
3e-20; an unstable elimination shows up as a large backward error (element growth)."""


def _splu_diagonal_pivots(A: sp.csc_matrix) -> spla.SuperLU:
    """SuperLU on the diagonal, in a symmetric minimum-degree order (raises on a zero pivot)."""
    return spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True})


def _backward_error(A: sp.csc_matrix, lu) -> float:
    n = A.shape[0]
    # deterministic, and not special to any structure (a constant vector can be)
    b = np.cos(np.arange(n) * 0.7) + 1.5
    x = lu.solve(b)
    if not np.all(np.isfinite(x)):
        return np.inf
    norm_a = float(abs(A).sum(axis=1).max())
    r = np.abs(A @ x - b).max()
    return float(r / (norm_a * np.abs(x).max() + np.abs(b).max()))


def factorize_spd(A) -> spla.SuperLU:
    """SuperLU factors of a symmetric (positive definite) sparse matrix; ``.solve(b)`` solves.

    Diagonal pivots and a minimum-degree order on ``A + A^T``; falls back to row pivoting when
    the check solve is inaccurate (module docstring). Raises :class:`ConvergenceError` when
    the matrix is singular.
    """
    A = sp.csc_matrix(A)
    try:
        lu = _splu_diagonal_pivots(A)
        eta = _backward_error(A, lu)
    except RuntimeError:  # an exactly zero pivot
        eta = np.inf
    if eta <= BACKWARD_ERROR_TOL:
        return lu
    logger.info("factorize_spd: check backward error %.3g with diagonal pivots; row pivoting", eta)
    try:
        return spla.splu(A)
    except RuntimeError as exc:
        raise ConvergenceError(
            f"factorising a {A.shape[0]}-DOF symmetric matrix failed ({exc}): it is singular; "
            "check for unsupported rigid-body motion or massless degrees of freedom"
        ) from exc


def eigenvalue_count_below(K, M, shift: float) -> int | None:
    """Number of eigenvalues of the symmetric pencil ``(K, M)`` (M positive definite) below
    ``shift``, by Sylvester's law of inertia; None when the count cannot be trusted.

    Untrusted: the factorisation needed a row pivot (then ``U``'s diagonal is not the
    ``D`` of a congruence), a pivot is zero or not finite (``shift`` on an eigenvalue), or
    the check solve's backward error exceeds ``BACKWARD_ERROR_TOL`` (unstable elimination,
    the signs may be wrong). Callers fall back to not knowing the count.
    """
    A = sp.csc_matrix(K - shift * M)
    try:
        lu = _splu_diagonal_pivots(A)
    except RuntimeError:
        return None
    d = lu.U.diagonal()
    if not np.array_equal(lu.perm_r, lu.perm_c) or not np.all(np.isfinite(d)) or np.any(d == 0):
        return None
    if _backward_error(A, lu) > BACKWARD_ERROR_TOL:
        return None
    return int(np.count_nonzero(d < 0))
