"""The Gaussian-process surrogate: a scikit-learn estimator on numeric arrays.

:class:`GPSurrogate` wraps :class:`sklearn.gaussian_process.GaussianProcessRegressor` with
the platform's fixed choices, so every study is fitted the same way:

- inputs scaled to the unit cube from ``bounds`` (the parameter space's bounds; the training
  data's range when ``bounds=None``), so the length-scale bounds mean the same thing for every
  parameter whatever its unit;
- kernel ``ConstantKernel * Matern(nu=5/2, one length scale per input) + WhiteKernel``:
  Matern 5/2 is twice differentiable (FE outputs are smooth between mode switches, but not
  analytic the way the RBF kernel assumes), per-input length scales let irrelevant inputs
  flatten out, and the white term absorbs the FE model's numerical noise and small kinks;
- ``normalize_y=True``, ``n_restarts_optimizer`` random restarts of L-BFGS-B from a seeded
  ``random_state`` (same data + seed -> same hyperparameters);
- an optional monotone target transform (:mod:`surrogate.transforms`).

On top of scikit-learn's predict it offers the quantities the platform needs:
:meth:`GPSurrogate.latent_predict` (mean/std of the transformed target),
:meth:`GPSurrogate.predict_interval`, :meth:`GPSurrogate.probability_above` and the
closed-form leave-one-out predictions :meth:`GPSurrogate.loo`.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from dataclasses import dataclass
from numbers import Real

import numpy as np
from scipy import linalg, stats
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Kernel, Matern, WhiteKernel
from sklearn.utils.validation import check_is_fitted, validate_data
from threadpoolctl import threadpool_limits

from chatter import ConvergenceError, InvalidParameter
from surrogate import transforms

log = logging.getLogger(__name__)

_JITTER = 1e-10

BLAS_SINGLE_THREAD_BELOW = 1000
"""Training-set size below which GP linear algebra runs on one BLAS thread.

Measured on 2 cores: at n = 60 a multi-threaded OpenBLAS makes a fit ~8x *slower* (thread
start-up dominates the small Cholesky solves and L-BFGS-B's vector operations); threads pay
off only for large matrices (see benchmarks/bench_surrogate.py).
"""


def _blas_threads(n: int):
    if n < BLAS_SINGLE_THREAD_BELOW:
        return threadpool_limits(limits=1, user_api="blas")
    return contextlib.nullcontext()


@dataclass(frozen=True)
class LOOResult:
    """Closed-form leave-one-out predictions at the training points (arrays of shape (n,)).

    ``mean``/``std``/``lower``/``upper`` are in the target's units (``lower``/``upper`` the
    95 % interval); ``latent_mean``/``latent_std`` are those of the transformed target, and
    ``standardized`` is ``(T(y_i) - latent_mean_i) / latent_std_i``, which should look like
    N(0, 1) draws for a well-calibrated GP.
    """

    y: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    latent_mean: np.ndarray
    latent_std: np.ndarray
    standardized: np.ndarray


class GPSurrogate(RegressorMixin, BaseEstimator):
    """Gaussian-process regressor with unit-cube inputs, Matern 5/2 ARD + white noise.

    Parameters
    ----------
    bounds : array-like of shape (n_features, 2) or None
        ``(low, high)`` per input used to scale inputs to ``[0, 1]``. ``None`` uses the
        training data's range.
    nu : float
        Matern smoothness (2.5 = Matern 5/2).
    noise : "fit" or float
        ``"fit"``: a WhiteKernel whose level (variance, in normalised target units) is fitted
        within ``noise_bounds``; a number: a fixed white-noise variance; ``0``: no white term
        (the GP then interpolates its training points).
    n_restarts_optimizer : int
        Random restarts of the marginal-likelihood optimiser, beyond the first start.
    target_transform : {"none", "signed_log", "asinh"}
        Monotone target transform (see :mod:`surrogate.transforms`).
    target_transform_scale : float or None
        Knee of the transform; ``None`` = median of ``|y|``.
    length_scale_bounds, amplitude_bounds, noise_bounds : (float, float)
        Hyperparameter bounds; length scales are in unit-cube units.
    kernel : sklearn Kernel or None
        Replace the default kernel (e.g. a fitted ``kernel_`` with ``optimizer=None`` to
        condition on new data without re-optimising).
    optimizer : "fmin_l_bfgs_b" or None
        ``None`` keeps the kernel's hyperparameters as given.
    random_state : int, RandomState or None
        Seed of the optimiser restarts; stored untouched.
    """

    def __init__(
        self,
        *,
        bounds=None,
        nu: float = 2.5,
        noise="fit",
        n_restarts_optimizer: int = 5,
        target_transform: str = "none",
        target_transform_scale: float | None = None,
        length_scale_bounds: tuple[float, float] = (1e-2, 1e2),
        amplitude_bounds: tuple[float, float] = (1e-3, 1e5),
        noise_bounds: tuple[float, float] = (1e-10, 1.0),
        kernel: Kernel | None = None,
        optimizer: str | None = "fmin_l_bfgs_b",
        random_state=0,
    ):
        self.bounds = bounds
        self.nu = nu
        self.noise = noise
        self.n_restarts_optimizer = n_restarts_optimizer
        self.target_transform = target_transform
        self.target_transform_scale = target_transform_scale
        self.length_scale_bounds = length_scale_bounds
        self.amplitude_bounds = amplitude_bounds
        self.noise_bounds = noise_bounds
        self.kernel = kernel
        self.optimizer = optimizer
        self.random_state = random_state

    # ------------------------------------------------------------------ fitting
    def _check_params(self, n_features: int) -> None:
        if not isinstance(self.n_restarts_optimizer, int | np.integer) or (
            self.n_restarts_optimizer < 0
        ):
            raise InvalidParameter(
                f"n_restarts_optimizer must be an integer >= 0; got {self.n_restarts_optimizer!r}"
            )
        if not (isinstance(self.nu, Real) and self.nu > 0):
            raise InvalidParameter(f"nu must be > 0; got {self.nu!r}")
        if not (self.noise == "fit" or (isinstance(self.noise, Real) and self.noise >= 0)):
            raise InvalidParameter(f"noise must be 'fit' or a number >= 0; got {self.noise!r}")
        transforms.check_transform(self.target_transform)
        if self.target_transform_scale is not None and not (
            isinstance(self.target_transform_scale, Real) and self.target_transform_scale > 0
        ):
            raise InvalidParameter(
                f"target_transform_scale must be > 0 or None; got {self.target_transform_scale!r}"
            )

    def _scaling(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.bounds is None:
            low, high = X.min(axis=0), X.max(axis=0)
        else:
            b = np.asarray(self.bounds, dtype=float)
            if b.shape != (X.shape[1], 2) or not np.all(np.isfinite(b)):
                raise InvalidParameter(
                    f"bounds must be finite with shape ({X.shape[1]}, 2); got shape {b.shape}"
                )
            low, high = b[:, 0], b[:, 1]
            if np.any(high < low):
                raise InvalidParameter("bounds must have low <= high for every input")
        width = high - low
        width = np.where(width > 0, width, 1.0)
        return low, width

    def _default_kernel(self, n_features: int) -> Kernel:
        kernel = ConstantKernel(1.0, self.amplitude_bounds) * Matern(
            length_scale=np.full(n_features, 0.5),
            length_scale_bounds=self.length_scale_bounds,
            nu=self.nu,
        )
        if self.noise == "fit":
            kernel = kernel + WhiteKernel(1e-4, self.noise_bounds)
        elif self.noise > 0:
            kernel = kernel + WhiteKernel(float(self.noise), "fixed")
        return kernel

    def fit(self, X, y):
        """Fit the hyperparameters by maximum marginal likelihood; returns self."""
        X, y = validate_data(self, X, y, y_numeric=True, dtype=np.float64)
        self._check_params(X.shape[1])
        self.scale_low_, self.scale_width_ = self._scaling(X)
        self.bounds_ = np.column_stack([self.scale_low_, self.scale_low_ + self.scale_width_])
        self.transform_scale_ = (
            float(self.target_transform_scale)
            if self.target_transform_scale is not None
            else transforms.default_scale(y)
        )
        z = transforms.forward(self.target_transform, y, self.transform_scale_)
        kernel = self._default_kernel(X.shape[1]) if self.kernel is None else clone(self.kernel)
        gp = GaussianProcessRegressor(
            kernel=kernel,
            alpha=_JITTER,
            optimizer=self.optimizer,
            n_restarts_optimizer=int(self.n_restarts_optimizer),
            normalize_y=True,
            random_state=self.random_state,
        )
        with warnings.catch_warnings(record=True) as caught, _blas_threads(len(z)):
            warnings.simplefilter("always", ConvergenceWarning)
            try:
                gp.fit(self._unit(X), z)
            except np.linalg.LinAlgError as exc:
                raise ConvergenceError(
                    f"GP fit failed: covariance matrix not positive definite ({exc}); "
                    "remove duplicate inputs or use noise='fit' or a noise level > 0"
                ) from exc
        self.optimizer_warnings_ = [str(w.message) for w in caught]
        for msg in self.optimizer_warnings_:
            log.debug("GP optimiser: %s", msg)
        self.gp_ = gp
        self.kernel_ = gp.kernel_
        self.z_train_ = z
        # The normalisation GaussianProcessRegressor(normalize_y=True) applies (same formula).
        self.z_mean_ = float(np.mean(z))
        z_std = float(np.std(z))
        self.z_std_ = z_std if z_std > 10 * np.finfo(float).eps else 1.0
        self.log_marginal_likelihood_ = float(gp.log_marginal_likelihood_value_)
        return self

    def _unit(self, X: np.ndarray) -> np.ndarray:
        return (X - self.scale_low_) / self.scale_width_

    # --------------------------------------------------------------- prediction
    def latent_predict(self, X, *, include_noise: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of the transformed target ``z = T(y)`` at X.

        ``include_noise=True`` (intervals, coverage) includes the fitted white-noise
        variance, which for a deterministic model stands for what the smooth kernel cannot
        follow (kinks); ``False`` gives the std of the smooth latent function alone, which
        shrinks to ~0 near training points (what the adaptive sampler's U needs, or it
        could never reach its stopping level next to the boundary).
        """
        check_is_fitted(self, "gp_")
        X = validate_data(self, X, reset=False, dtype=np.float64)
        with _blas_threads(len(self.z_train_)):
            mu, sd = self.gp_.predict(self._unit(X), return_std=True)
        sd = np.asarray(sd, dtype=float)
        if not include_noise:
            noise_var = self.hyperparameters()["noise_level"] * self.z_std_**2
            sd = np.sqrt(np.maximum(sd**2 - noise_var, 0.0))
        return np.asarray(mu, dtype=float), sd

    def predict(self, X, return_std: bool = False):
        """Predicted target (the predictive median under a transform) and optionally its std.

        With a transform the std is the delta-method ``|dT^-1/dz| * sd_z``; use
        :meth:`predict_interval` for exact intervals.
        """
        mu, sd = self.latent_predict(X)
        mean = transforms.inverse(self.target_transform, mu, self.transform_scale_)
        if not return_std:
            return mean
        return mean, transforms.inverse_slope(self.target_transform, mu, self.transform_scale_) * sd

    def predict_interval(self, X, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Central predictive interval of the target at ``level`` (exact under the transform)."""
        if not 0 < level < 1:
            raise InvalidParameter(f"level must be in (0, 1); got {level!r}")
        mu, sd = self.latent_predict(X)
        q = stats.norm.ppf(0.5 + level / 2)
        inv = transforms.inverse
        return (
            inv(self.target_transform, mu - q * sd, self.transform_scale_),
            inv(self.target_transform, mu + q * sd, self.transform_scale_),
        )

    def probability_above(self, X, threshold: float = 0.0) -> np.ndarray:
        """``P(y > threshold)`` under the GP predictive distribution (exact under the transform).

        For the instability index with ``threshold=0`` this is the probability of instability
        ``Phi(mean/std)``.
        """
        mu, sd = self.latent_predict(X)
        return latent_probability_above(
            mu,
            sd,
            float(transforms.forward(self.target_transform, threshold, self.transform_scale_)),
        )

    # ------------------------------------------------------------ leave-one-out
    def loo(self) -> LOOResult:
        """Closed-form leave-one-out predictions (Rasmussen & Williams 2006, eq. 5.12).

        With ``K`` the fitted covariance of the training targets (signal + white noise +
        jitter) in normalised units and ``alpha = K^-1 y``, the prediction at ``x_i`` from all
        other points is ``mu_-i = y_i - alpha_i / [K^-1]_ii`` with variance
        ``1 / [K^-1]_ii``. The hyperparameters are those fitted on all points (not re-fitted
        per fold), which makes LOO slightly optimistic; the k-fold CV in
        :mod:`surrogate.validation` re-fits them.
        """
        check_is_fitted(self, "gp_")
        L = self.gp_.L_
        n = L.shape[0]
        L_inv = linalg.solve_triangular(L, np.eye(n), lower=True, check_finite=False)
        k_inv_diag = np.einsum("ij,ij->j", L_inv, L_inv)
        alpha = np.asarray(self.gp_.alpha_, dtype=float).reshape(n)
        latent_std = self.z_std_ / np.sqrt(k_inv_diag)
        latent_mean = self.z_train_ - self.z_std_ * alpha / k_inv_diag
        standardized = alpha / np.sqrt(k_inv_diag)
        t, s = self.target_transform, self.transform_scale_
        q = stats.norm.ppf(0.975)
        return LOOResult(
            y=transforms.inverse(t, self.z_train_, s),
            mean=transforms.inverse(t, latent_mean, s),
            std=transforms.inverse_slope(t, latent_mean, s) * latent_std,
            lower=transforms.inverse(t, latent_mean - q * latent_std, s),
            upper=transforms.inverse(t, latent_mean + q * latent_std, s),
            latent_mean=latent_mean,
            latent_std=latent_std,
            standardized=standardized,
        )

    # ---------------------------------------------------------------- reporting
    def hyperparameters(self) -> dict[str, object]:
        """Fitted amplitude, per-input length scales (unit-cube units) and noise variance.

        Amplitude and noise are in normalised-target units (variance), so
        ``noise_fraction = noise / (amplitude + noise)`` is the share of the target's variance
        the GP explains as noise: near 0 for a smooth deterministic simulator, large when the
        target is rough (kinks where the dominant mode switches) or noisy.
        """
        check_is_fitted(self, "gp_")
        amplitude, length_scale, noise = np.nan, np.full(self.n_features_in_, np.nan), 0.0
        for name, value in self.kernel_.get_params().items():
            if name.endswith("constant_value"):
                amplitude = float(value)
            elif name.endswith("length_scale") and not name.endswith("bounds"):
                length_scale = np.broadcast_to(np.asarray(value, float), (self.n_features_in_,))
            elif name.endswith("noise_level"):
                noise = float(value)
        return {
            "amplitude": amplitude,
            "length_scale": [float(v) for v in length_scale],
            "noise_level": noise,
            "noise_fraction": noise / (amplitude + noise) if amplitude + noise > 0 else np.nan,
        }


def latent_probability_above(mu: np.ndarray, sd: np.ndarray, level: float) -> np.ndarray:
    """``P(z > level)`` for ``z ~ N(mu, sd^2)``; a step function where ``sd == 0``."""
    mu, sd = np.asarray(mu, float), np.asarray(sd, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = stats.norm.cdf((mu - level) / sd)
    return np.where(sd > 0, p, (mu > level).astype(float))


def refit_fixed(surrogate: GPSurrogate, X, y) -> GPSurrogate:
    """A copy of a fitted surrogate conditioned on ``(X, y)`` with its hyperparameters frozen.

    Same kernel hyperparameters, input scaling and transform scale; no optimisation, so this
    costs one Cholesky factorisation (used by the kriging-believer batch selection).
    """
    check_is_fitted(surrogate, "gp_")
    fixed = clone(surrogate).set_params(
        kernel=surrogate.kernel_,
        optimizer=None,
        n_restarts_optimizer=0,
        bounds=surrogate.bounds_,
        target_transform_scale=surrogate.transform_scale_,
    )
    return fixed.fit(X, y)
