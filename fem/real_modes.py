"""Real (undamped, frictionless) modes of a symmetric system: the projection basis of the CEA.

The complex eigenvalue analysis (``fem.cea``) follows the ABAQUS brake-squeal recipe: first the
real modes of the symmetric, frictionless system ``K phi = omega^2 M phi`` are extracted, then
the full unsymmetric problem is projected onto them.  This module does the first step only and
knows nothing of friction or meshes: it takes sparse (or dense) symmetric ``K`` (positive
semi-definite) and ``M`` (positive definite).

Solver
    Shift-invert Lanczos (``scipy.sparse.linalg.eigsh``) around a shift ``sigma`` that is
    *slightly negative* (``sigma = -(2 pi sigma_hz)^2``).  A negative shift keeps
    ``K - sigma M`` positive definite even when the structure is free-floating (rigid-body
    modes have ``omega^2 = 0``, a shift of exactly zero would make the factorisation singular),
    and it lies below every eigenvalue, so "largest ``1/(lambda - sigma)``" is exactly "lowest
    ``lambda``".  The factorisation of ``K - sigma M`` (sparse LU) is computed once and reused
    when the number of requested modes grows.  The Ritz vectors are cleaned by one dense
    Rayleigh-Ritz step so that the returned shapes are mass-orthonormal to rounding
    (``Phi^T M Phi = I``), which the projected CEA relies on.  Problems with fewer than
    ``dense_max_dofs`` (600) degrees of freedom, or requests for more than a third of all modes,
    go to the dense solver ``scipy.linalg.eigh`` instead (faster and exact there).

Mode counts
    Either a fixed count (``n_modes``) or every mode up to ``f_max_hz``: the count is doubled
    until the highest mode found exceeds ``f_max_hz`` (or the whole spectrum is known).

Rigid-body modes (:func:`rigid_body_count`)
    A mode is counted as rigid when its frequency is below ``max(abs_tol_hz, rel_tol *
    f_elastic)`` with defaults ``abs_tol_hz = 0.01 Hz`` and ``rel_tol = 1e-3``.  The absolute
    rule suits SI models (no wiper mode lies below 0.01 Hz; numerical zero modes of an FE model
    land around 1e-4 to 1e-2 Hz).  The relative rule catches zero modes in any unit system:
    the lowest modes are rigid when they lie more than a factor 1000 below the next one
    (``f_elastic``), a gap that never occurs between elastic modes.

Shift and its check (why the shift is scaled)
    ARPACK converges on ``nu = 1/(lambda - sigma)`` to a tolerance relative to the largest
    ``|nu|``.  With a shift that is tiny against the elastic eigenvalues (e.g. ``sigma = -1`` on
    an SI model with mass entries ~1e-8 kg and stiffness ~1e3 N/m, where the first elastic
    ``omega^2`` is ~1e9), the rigid-body modes have ``nu = 1`` and the elastic ones ~1e-9, so the
    elastic modes come out wrong in the fourth digit without any error from ARPACK.  The shift
    is therefore scaled to the problem: ``-(2 pi f_max_hz / 100)^2`` when ``f_max_hz`` is given,
    else ``-1e-6`` times the median ratio ``K_ii / M_ii`` (an element-level ``omega^2``).  Every
    sparse solve is then checked: the residual ``eta_j = ||K x_j - lambda_j M x_j|| /
    (||M x_j|| max(|lambda_j|, lambda_el))`` (``lambda_el`` the lowest elastic eigenvalue
    found, so that rigid-body modes are judged on the elastic scale) must be below
    ``RESIDUAL_TOL`` (1e-6; the eigenvalue error is of order ``eta^2``).  If not, the solve is
    repeated once with ``sigma = -0.1 lambda_el``, which puts the shift just below the elastic
    spectrum whatever the units; if that fails too, :class:`ConvergenceError` is raised.  The
    largest residual is reported in :attr:`RealModes.max_residual`.

Frequencies are signed: a negative ``frequency_hz`` reports a negative stiffness eigenvalue
(``-sqrt(|omega^2|)/2pi``), i.e. a statically unstable (e.g. buckled) pre-stressed state.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike

from chatter.errors import ConvergenceError, InvalidParameter
from fem.spd_factor import factorize_spd

__all__ = [
    "DENSE_MAX_DOFS",
    "RESIDUAL_TOL",
    "RIGID_ABS_TOL_HZ",
    "RIGID_REL_TOL",
    "RealModes",
    "real_modes",
    "rigid_body_count",
]

logger = logging.getLogger(__name__)

Matrix = np.ndarray | sp.spmatrix | sp.sparray
"""A real square matrix, dense or scipy sparse."""

DENSE_MAX_DOFS = 600
"""Below this many degrees of freedom the dense ``eigh`` is used."""

RIGID_REL_TOL = 1e-3
"""Rigid when more than this factor below the first elastic mode."""

RIGID_ABS_TOL_HZ = 0.01
"""Rigid when below this frequency (SI models)."""

RESIDUAL_TOL = 1e-6
"""Largest accepted scaled residual of a sparse solve (see the module docstring)."""

_INITIAL_K = 20
_SYMMETRY_RTOL = 1e-8
_TWO_PI = 2.0 * np.pi


@dataclass(frozen=True, eq=False)
class RealModes:
    """Real modes sorted by frequency, rigid-body modes first.

    Attributes
    ----------
    frequency_hz : ndarray, shape (n,)
        Natural frequencies in Hz, ascending, signed (negative = negative stiffness eigenvalue).
    shapes : ndarray, shape (ndof, n)
        Mode shapes, mass-normalised (``shapes.T @ M @ shapes = I``), real; each column's largest
        component is positive (deterministic sign).
    n_rigid : int
        Number of leading modes classified as rigid-body modes (see :func:`rigid_body_count`).
    max_residual : float
        Largest scaled residual ``eta_j`` of the modes (module docstring); 0 when not computed.
    """

    frequency_hz: np.ndarray
    shapes: np.ndarray
    n_rigid: int
    max_residual: float = 0.0

    def __post_init__(self) -> None:
        freq = np.array(self.frequency_hz, dtype=float).reshape(-1)
        shapes = np.array(self.shapes, dtype=float)
        if shapes.ndim != 2 or shapes.shape[1] != freq.size:
            raise InvalidParameter(
                f"shapes: expected shape (ndof, {freq.size}) matching frequency_hz, "
                f"got {shapes.shape}"
            )
        if not 0 <= int(self.n_rigid) <= freq.size:
            raise InvalidParameter(f"n_rigid: expected 0..{freq.size}, got {self.n_rigid}")
        freq.setflags(write=False)
        shapes.setflags(write=False)
        object.__setattr__(self, "frequency_hz", freq)
        object.__setattr__(self, "shapes", shapes)
        object.__setattr__(self, "n_rigid", int(self.n_rigid))
        object.__setattr__(self, "max_residual", float(self.max_residual))

    @property
    def n_modes(self) -> int:
        """Number of modes held."""
        return int(self.frequency_hz.size)

    @property
    def omega2(self) -> np.ndarray:
        """Eigenvalues ``omega^2`` in rad^2/s^2 (signed)."""
        w = _TWO_PI * self.frequency_hz
        return np.sign(w) * w * w

    def _subset(self, keep: np.ndarray, n_rigid: int) -> RealModes:
        return RealModes(
            frequency_hz=self.frequency_hz[keep],
            shapes=self.shapes[:, keep],
            n_rigid=n_rigid,
            max_residual=self.max_residual,
        )

    def up_to(self, f_max_hz: float) -> RealModes:
        """The subset of modes with ``frequency_hz <= f_max_hz`` (rigid-body modes included)."""
        keep = self.frequency_hz <= float(f_max_hz)
        return self._subset(keep, min(self.n_rigid, int(keep.sum())))

    def first(self, n_modes: int) -> RealModes:
        """The lowest ``n_modes`` modes (rigid-body modes included)."""
        if not 1 <= int(n_modes) <= self.n_modes:
            raise InvalidParameter(f"n_modes: expected 1..{self.n_modes}, got {n_modes}")
        keep = np.arange(int(n_modes))
        return self._subset(keep, min(self.n_rigid, int(n_modes)))

    def rigid(self) -> RealModes:
        """The rigid-body modes only (zero-frequency motions of a free or partly free body)."""
        return self._subset(np.arange(self.n_rigid), self.n_rigid)

    def elastic(self) -> RealModes:
        """The elastic (deformation) modes only."""
        return self._subset(np.arange(self.n_rigid, self.n_modes), 0)


def rigid_body_count(
    frequency_hz: ArrayLike,
    *,
    rel_tol: float = RIGID_REL_TOL,
    abs_tol_hz: float = RIGID_ABS_TOL_HZ,
) -> int:
    """Count rigid-body (zero-frequency) modes among ascending frequencies.

    A mode is rigid when ``|f| < abs_tol_hz`` or when it lies below ``rel_tol`` times the next
    mode above a gap: the count is the largest ``r`` with ``|f[r-1]| < rel_tol * |f[r]|``
    (or with ``|f[r-1]| < abs_tol_hz``).  Pass ``abs_tol_hz=0`` to use the relative rule alone
    (for models not in SI units).
    """
    if not (rel_tol >= 0 and abs_tol_hz >= 0):
        raise InvalidParameter(f"rel_tol, abs_tol_hz: expected >= 0, got {rel_tol}, {abs_tol_hz}")
    f = np.sort(np.abs(np.asarray(frequency_hz, dtype=float).reshape(-1)))
    if f.size == 0:
        return 0
    n_abs = int(np.count_nonzero(f < abs_tol_hz))
    gaps = np.flatnonzero(f[:-1] < rel_tol * f[1:])
    n_gap = int(gaps[-1] + 1) if gaps.size else 0
    return max(n_abs, n_gap)


def _as_square(name: str, a, n: int | None = None):
    """Real square matrix (sparse as CSC), of size n if given: ``fem.cea``'s validator."""
    from fem.cea import _as_matrix

    a = _as_matrix(name, a, n)
    return a.tocsc() if sp.issparse(a) else a


def _asymmetry(a) -> float:
    if sp.issparse(a):
        d = abs(a - a.T)
        scale = abs(a).max()
        return float(d.max() / scale) if scale > 0 else 0.0
    scale = np.abs(a).max()
    return float(np.abs(a - a.T).max() / scale) if scale > 0 else 0.0


def _sign_fix(shapes: np.ndarray) -> np.ndarray:
    idx = np.argmax(np.abs(shapes), axis=0)
    signs = np.sign(shapes[idx, np.arange(shapes.shape[1])])
    signs[signs == 0] = 1.0
    return shapes * signs


def _frequency_hz(vals: np.ndarray) -> np.ndarray:
    return np.sign(vals) * np.sqrt(np.abs(vals)) / _TWO_PI


def _residuals(K, M, vals: np.ndarray, vecs: np.ndarray) -> np.ndarray:
    """Scaled residuals ``eta_j`` (module docstring); rigid modes judged on the elastic scale."""
    if vals.size == 0:
        return np.zeros(0)
    mx = np.asarray(M @ vecs)
    r = np.asarray(K @ vecs) - mx * vals
    n_rigid = rigid_body_count(_frequency_hz(vals))
    elastic = np.abs(vals[n_rigid:])
    lam_el = float(elastic.min()) if elastic.size else float(np.abs(vals).max())
    scale = np.maximum(np.abs(vals), lam_el) * np.linalg.norm(mx, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return np.linalg.norm(r, axis=0) / scale


def _dense_eigh(K, M) -> tuple[np.ndarray, np.ndarray]:
    Kd = K.toarray() if sp.issparse(K) else K
    Md = M.toarray() if sp.issparse(M) else M
    try:
        return scipy.linalg.eigh(Kd, Md)
    except np.linalg.LinAlgError as exc:
        raise ConvergenceError(
            f"dense eigh of (K, M) with {Kd.shape[0]} dofs failed ({exc}); "
            "M must be positive definite: check for massless degrees of freedom"
        ) from exc


def _rayleigh_ritz(K, M, vecs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Kr = vecs.T @ (K @ vecs)
    Mr = vecs.T @ (M @ vecs)
    Kr = 0.5 * (Kr + Kr.T)
    Mr = 0.5 * (Mr + Mr.T)
    vals, q = scipy.linalg.eigh(Kr, Mr)
    return vals, vecs @ q


class _ShiftInvert:
    """Shift-invert Lanczos with a reusable factorisation and one rescue re-shift."""

    def __init__(self, K, M, sigma: float, maxiter: int | None, v0: np.ndarray) -> None:
        self.K, self.M, self.maxiter, self.v0 = K, M, maxiter, v0
        self._factor(sigma)

    def _factor(self, sigma: float) -> None:
        try:
            lu = factorize_spd(self.K - sigma * self.M)
        except ConvergenceError as exc:
            raise ConvergenceError(
                f"factorising K - sigma M failed (sigma={sigma:.4g} rad^2/s^2): {exc}; "
                "M must be positive definite; try another sigma_hz"
            ) from exc
        n = self.K.shape[0]
        self.sigma = sigma
        self.op = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
        self.rescued = False

    def _eigsh(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        n = self.K.shape[0]
        try:
            vals, vecs = spla.eigsh(
                self.K,
                k=k,
                M=self.M,
                sigma=self.sigma,
                which="LM",
                OPinv=self.op,
                maxiter=self.maxiter,
                v0=self.v0,
            )
        except spla.ArpackNoConvergence as exc:
            raise ConvergenceError(
                f"shift-invert eigsh did not converge for k={k} modes (sigma={self.sigma:.4g} "
                f"rad^2/s^2, {n} dofs): {len(exc.eigenvalues)} converged; try fewer modes, a "
                "larger maxiter, or sigma_hz closer to the lowest modes of interest"
            ) from exc
        except spla.ArpackError as exc:
            raise ConvergenceError(
                f"shift-invert eigsh failed for k={k} modes (sigma={self.sigma:.4g} rad^2/s^2, "
                f"{n} dofs): {exc}; try another sigma_hz or fewer modes"
            ) from exc
        vals, vecs = _rayleigh_ritz(self.K, self.M, vecs)
        return vals, vecs

    def solve(self, k: int) -> tuple[np.ndarray, np.ndarray, float]:
        vals, vecs = self._eigsh(k)
        eta = float(_residuals(self.K, self.M, vals, vecs).max())
        if eta <= RESIDUAL_TOL:
            return vals, vecs, eta
        n_rigid = rigid_body_count(_frequency_hz(vals))
        elastic = np.abs(vals[n_rigid:])
        lam_el = float(elastic.min()) if elastic.size else 0.0
        new_sigma = -0.1 * lam_el
        if self.rescued or not lam_el > 0 or abs(np.log10(new_sigma / self.sigma)) < 0.5:
            raise ConvergenceError(
                f"shift-invert eigsh: residual {eta:.3g} above {RESIDUAL_TOL:g} for k={k} modes "
                f"(sigma={self.sigma:.4g} rad^2/s^2); try sigma_hz near a tenth of the lowest "
                "elastic frequency, or a larger maxiter"
            )
        logger.info(
            "real_modes: residual %.3g with sigma=%.4g; re-shifting to %.4g rad^2/s^2",
            eta,
            self.sigma,
            new_sigma,
        )
        self._factor(new_sigma)
        self.rescued = True
        vals, vecs = self._eigsh(k)
        eta = float(_residuals(self.K, self.M, vals, vecs).max())
        if eta > RESIDUAL_TOL:
            raise ConvergenceError(
                f"shift-invert eigsh: residual {eta:.3g} above {RESIDUAL_TOL:g} for k={k} modes "
                f"even after re-shifting to sigma={new_sigma:.4g} rad^2/s^2; try a larger "
                "maxiter or check K and M"
            )
        return vals, vecs, eta


def real_modes(
    K: Matrix,
    M: Matrix,
    *,
    n_modes: int | None = None,
    f_max_hz: float | None = None,
    sigma_hz: float | None = None,
    min_modes: int = 1,
    dense_max_dofs: int = DENSE_MAX_DOFS,
    maxiter: int | None = None,
    seed: int = 0,
) -> RealModes:
    """Lowest real modes of the symmetric pencil ``K phi = omega^2 M phi``.

    Parameters
    ----------
    K, M : sparse or dense (ndof, ndof)
        Symmetric stiffness (positive semi-definite) and mass (positive definite).  Pass the
        frictionless / symmetric part of the stiffness; an unsymmetric ``K`` is rejected.
    n_modes : int, optional
        Return exactly this many lowest modes (rigid-body modes included).
    f_max_hz : float, optional
        Return every mode with frequency ``<= f_max_hz`` (at least ``min_modes`` modes).
        Exactly one of ``n_modes`` / ``f_max_hz`` must be given.
    sigma_hz : float, optional
        Magnitude of the negative shift, ``sigma = -(2 pi sigma_hz)^2``.  Default: ``f_max_hz /
        100`` when ``f_max_hz`` is given, else derived from the stiffness-to-mass diagonal
        ratio (``sigma = -1e-6 * median(diag K / diag M)``).  A shift that turns out badly
        scaled is corrected once automatically (module docstring).
    min_modes : int
        Minimum number of modes returned with ``f_max_hz`` (the lowest ones).
    dense_max_dofs : int
        Use the dense solver below this size.
    maxiter : int, optional
        ARPACK iteration limit (default: scipy's).
    seed : int
        Seed of the ARPACK start vector (same inputs + seed -> same modes).

    Raises
    ------
    InvalidParameter
        Bad sizes, counts or an unsymmetric ``K``/``M``.
    ConvergenceError
        ARPACK did not converge, the residual check failed, or the shifted matrix could not
        be factorised.
    """
    K = _as_square("K", K)
    n = K.shape[0]
    M = _as_square("M", M, n)
    if (n_modes is None) == (f_max_hz is None):
        raise InvalidParameter(
            f"n_modes / f_max_hz: give exactly one, got n_modes={n_modes}, f_max_hz={f_max_hz}"
        )
    if n_modes is not None and not 1 <= int(n_modes) <= n:
        raise InvalidParameter(f"n_modes: expected 1..{n}, got {n_modes}")
    if f_max_hz is not None and not (np.isfinite(f_max_hz) and f_max_hz > 0):
        raise InvalidParameter(f"f_max_hz: expected a positive finite number, got {f_max_hz}")
    if not 0 <= int(min_modes) <= n:
        raise InvalidParameter(f"min_modes: expected 0..{n}, got {min_modes}")
    if sigma_hz is not None and not (np.isfinite(sigma_hz) and sigma_hz > 0):
        raise InvalidParameter(f"sigma_hz: expected a positive finite number, got {sigma_hz}")
    for name, a in (("K", K), ("M", M)):
        asym = _asymmetry(a)
        if asym > _SYMMETRY_RTOL:
            raise InvalidParameter(
                f"{name}: expected a symmetric matrix (relative asymmetry <= {_SYMMETRY_RTOL}), "
                f"got {asym:.3g}; pass the frictionless/symmetric part for the real modes"
            )

    want = int(n_modes) if n_modes is not None else None
    if n < dense_max_dofs or (want is not None and want > n // 3):
        vals, vecs = _dense_eigh(K, M)
        path = "dense"
    else:
        vals, vecs, path = _sparse_path(K, M, want, f_max_hz, sigma_hz, min_modes, maxiter, seed)

    order = np.argsort(vals)
    vals, vecs = vals[order], vecs[:, order]
    if want is not None:
        keep = np.arange(want)
    else:
        n_keep = max(int(np.count_nonzero(_frequency_hz(vals) <= f_max_hz)), int(min_modes))
        keep = np.arange(min(n_keep, vals.size))
    vals, vecs = vals[keep], vecs[:, keep]
    freq = _frequency_hz(vals)
    # exact mass normalisation (eigh already does it; eigsh+Rayleigh-Ritz to rounding)
    mnorm = np.sqrt(np.einsum("ij,ij->j", vecs, np.asarray(M @ vecs)))
    vecs = _sign_fix(vecs / mnorm)
    eta = float(_residuals(K, M, vals, vecs).max()) if vals.size else 0.0
    n_rigid = rigid_body_count(freq)
    if freq.size and freq[0] < -RIGID_ABS_TOL_HZ and n_rigid == 0:
        logger.warning(
            "negative stiffness eigenvalue: lowest mode at %.4g Hz (statically unstable state)",
            freq[0],
        )
    logger.debug(
        "real_modes: %d modes via %s path, %d rigid, residual %.2g", freq.size, path, n_rigid, eta
    )
    return RealModes(frequency_hz=freq, shapes=vecs, n_rigid=n_rigid, max_residual=eta)


def _default_sigma(K, M, f_max_hz: float | None, sigma_hz: float | None) -> float:
    if sigma_hz is not None:
        return -((_TWO_PI * sigma_hz) ** 2)
    if f_max_hz is not None:
        return -((_TWO_PI * f_max_hz / 100.0) ** 2)
    dk = np.abs(K.diagonal())
    dm = np.abs(M.diagonal())
    ratio = dk[dm > 0] / dm[dm > 0]
    ratio = ratio[ratio > 0]
    return -1e-6 * float(np.median(ratio)) if ratio.size else -1.0


def _sparse_path(K, M, want, f_max_hz, sigma_hz, min_modes, maxiter, seed):
    n = K.shape[0]
    Ks = sp.csc_matrix(K)
    Ms = sp.csc_matrix(M)
    sigma = _default_sigma(Ks, Ms, f_max_hz, sigma_hz)
    v0 = np.random.default_rng(seed).standard_normal(n)
    solver = _ShiftInvert(Ks, Ms, sigma, maxiter, v0)
    k = want if want is not None else min(max(int(min_modes), _INITIAL_K), n - 1)
    while True:
        if k > n // 3:
            logger.debug("real_modes: %d of %d modes requested, switching to dense eigh", k, n)
            vals, vecs = _dense_eigh(K, M)
            return vals, vecs, "dense"
        vals, vecs, _ = solver.solve(k)
        if want is not None:
            return vals, vecs, "eigsh"
        top_hz = np.sqrt(max(vals.max(), 0.0)) / _TWO_PI
        if top_hz > f_max_hz:
            return vals, vecs, "eigsh"
        k = min(2 * k, n - 1)
