"""Posterior sample paths of a fitted GP, cheap to evaluate at tens of thousands of points.

Why: Sobol' indices of the GP *mean* leave out the surrogate's own error (on the G-function
the true total index of x4, 0.0105, lay outside the interval 0.0076 +/- 0.0003 computed on the
mean). The indices of the simulator are a function of the unknown simulator; the GP's
posterior is a distribution over it, so the honest interval is that of the indices over
posterior sample paths (Le Gratiet, Cannamela & Iooss 2014; Marrel et al. 2009).

A Sobol' design has ``N (D + 2)`` rows (57 344 for N = 8192, D = 5): a joint draw at all of
them through a factor of their covariance is out of reach. So each path is drawn exactly at
``M`` space-filling **anchor** points (a joint draw from the posterior given the training
data, by an eigen-factor of the anchors' posterior covariance ``C_AA``) and extended to any
``x`` by conditioning on those draws:

    ``f(x) = mu(x) + C(x, A) C_AA^+ (f_A - mu_A)``

(conditional simulation by kriging of the residual; ``C`` the posterior covariance given
the training points, ``C_AA^+`` its pseudo-inverse on the eigenvalues above 1e-12 of the
largest). Each path is a fixed smooth function, exact at the anchors and at the data; its
variance at ``x`` is the part of the posterior variance the anchors explain, a lower bound
that reaches the posterior variance wherever the anchors are dense compared with the length
scales. :attr:`PosteriorPaths.variance_captured` measures that share on 256 random points
(a diagnostic the sensitivity report carries). Random Fourier features were tried first and
dropped: with the long length scales and large amplitudes of near-linear inputs the prior's
feature error (``amplitude / sqrt(n_features)``) exceeded the posterior variance itself, and
the sampled std came out 0.2-5x the true one (tests/test_surrogate_paths.py checks the mean
and variance against the closed-form posterior). scikit-learn's ``sample_y`` factorises the
joint covariance of all query points, which is what does not scale.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg
from scipy.stats import qmc

from chatter import InvalidParameter
from surrogate import transforms

BATCH_ROWS = 4096
"""Query rows per block (bounds the cross-covariance blocks at BATCH_ROWS x (n + M))."""

N_ANCHORS = 1024
"""Default number of anchor points (an eigen-decomposition of M x M: about 1 s at 1024)."""

_EIG_CUTOFF = 1e-12


class PosteriorPaths:
    """``n_paths`` sample paths of one fitted :class:`~surrogate.gp.GPSurrogate`.

    Call with raw inputs ``X`` (shape (m, n_features_in_)); returns the target (after the
    inverse transform) with shape (m, n_paths). The same object always returns the same
    functions. ``anchors`` (raw inputs, shape (M, n_features_in_)) replaces the default
    scrambled Sobol' points in the model's input box (pass valid encoded points when some
    inputs are one-hot, so no anchor is wasted off the design space).
    """

    def __init__(self, model, n_paths: int, *, seed: int = 0, anchors=None,
                 n_anchors: int = N_ANCHORS):
        if not isinstance(n_paths, int | np.integer) or n_paths < 1:
            raise InvalidParameter(f"n_paths must be an integer >= 1; got {n_paths!r}")
        self.model = model
        self.n_paths = int(n_paths)
        d = model.n_features_in_
        rng = np.random.default_rng(seed)
        if anchors is None:
            if not isinstance(n_anchors, int | np.integer) or n_anchors < 2:
                raise InvalidParameter(f"n_anchors must be an integer >= 2; got {n_anchors!r}")
            m = 2 ** int(np.ceil(np.log2(n_anchors)))
            unit = qmc.Sobol(d, scramble=True, seed=rng).random(m)[: int(n_anchors)]
        else:
            anchors = np.asarray(anchors, dtype=float)
            if anchors.ndim != 2 or anchors.shape[1] != d or len(anchors) < 1:
                raise InvalidParameter(f"anchors must have shape (M, {d}); got {anchors.shape}")
            unit = model._unit(anchors)
        gp = model.gp_
        kernel = gp.kernel_
        self._U = gp.X_train_
        self._A = unit
        # posterior covariance of the latent function at the anchors (normalised units)
        k_ua = kernel(self._U, unit)
        g = linalg.cho_solve((gp.L_, True), k_ua, check_finite=False)  # K^-1 k(U, A)
        c_aa = kernel(unit, unit) - k_ua.T @ g
        c_aa = 0.5 * (c_aa + c_aa.T)
        lam, q = linalg.eigh(c_aa, check_finite=False)
        keep = lam > _EIG_CUTOFF * max(float(lam[-1]), np.finfo(float).tiny)
        b = q[:, keep] / np.sqrt(lam[keep])  # C_AA^+ (f_A - mu_A) = b xi, xi ~ N(0, I)
        xi = rng.standard_normal((int(keep.sum()), self.n_paths))
        self._w = b @ xi  # (M, n_paths)
        alpha = np.asarray(gp.alpha_, dtype=float).reshape(-1)
        self._h = alpha[:, None] - g @ self._w  # f(x) = k(x, A) w + k(x, U) h
        self.rank_ = int(keep.sum())
        self.variance_captured = self._variance_captured(rng, g, b)

    def latent(self, X) -> np.ndarray:
        """Paths of the normalised latent function at raw inputs X, shape (m, n_paths)."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.model.n_features_in_:
            raise InvalidParameter(
                f"expected an array of shape (m, {self.model.n_features_in_}); got {X.shape}"
            )
        return self._latent_unit(self.model._unit(X))

    def _latent_unit(self, U: np.ndarray) -> np.ndarray:
        out = np.empty((len(U), self.n_paths))
        kernel = self.model.gp_.kernel_
        for start in range(0, len(U), BATCH_ROWS):
            block = U[start:start + BATCH_ROWS]
            out[start:start + BATCH_ROWS] = (kernel(block, self._A) @ self._w
                                             + kernel(block, self._U) @ self._h)
        return out

    def _variance_captured(self, rng: np.random.Generator, g: np.ndarray,
                           b: np.ndarray) -> float:
        """Share of the posterior variance the anchor draws carry, over 256 random points.

        ``g = K^-1 k(U, A)`` and ``b`` the factor with ``C_AA^+ = b b^T`` (from __init__).
        """
        gp = self.model.gp_
        lo, hi = self._A.min(0), self._A.max(0)
        U = lo + rng.random((256, self._U.shape[1])) * (hi - lo)
        kernel = gp.kernel_
        k_xu = kernel(U, self._U)
        c_xa = kernel(U, self._A) - k_xu @ g
        v = linalg.cho_solve((gp.L_, True), k_xu.T, check_finite=False)
        post = np.maximum(np.diag(kernel(U, U)) - np.einsum("ij,ji->i", k_xu, v), 0.0)
        carried = np.sum((c_xa @ b) ** 2, axis=1)
        total = float(np.sum(post))
        return float(np.sum(np.minimum(carried, post)) / total) if total > 0 else 1.0

    def __call__(self, X) -> np.ndarray:
        m = self.model
        z = m.z_mean_ + m.z_std_ * self.latent(X)
        return transforms.inverse(m.target_transform, z, m.transform_scale_)


def posterior_paths(model, n_paths: int, *, seed: int = 0, anchors=None,
                    n_anchors: int = N_ANCHORS) -> PosteriorPaths:
    """:class:`PosteriorPaths` of a fitted GPSurrogate (see the module docstring)."""
    return PosteriorPaths(model, n_paths, seed=seed, anchors=anchors, n_anchors=n_anchors)
