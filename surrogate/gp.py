"""The Gaussian-process surrogate: a scikit-learn estimator on numeric arrays.

:class:`GPSurrogate` wraps :class:`sklearn.gaussian_process.GaussianProcessRegressor` so
every study is fitted the same way, with the kernel chosen by the data:

- inputs scaled to the unit cube from ``bounds`` (the parameter space's bounds; the training
  data's range when ``bounds=None``), so the length-scale bounds mean the same thing for every
  parameter whatever its unit;
- kernel ``ConstantKernel * K(one length scale per input) [+ ConstantKernel * DotProduct]
  + WhiteKernel`` where ``K`` is Matern 3/2, Matern 5/2 or the squared exponential (RBF) and
  the ``DotProduct`` term is a linear trend (Bayesian linear regression on the inputs, the
  GP form of universal kriging's linear regression). With ``kernel_family="auto"`` and
  ``trend="auto"`` (the defaults) the three families are fitted with a constant trend
  (``normalize_y``), the one of largest log marginal likelihood (the evidence of ML-II) is
  kept, and the linear trend is added to it when it raises the evidence by more than the
  AIC price of its two extra hyperparameters (2 nats; the BIC's ``log n`` turned down a
  trend that brings Branin at n = 32 from RMSE 0.36 to 0.27). The candidates are screened with one
  optimiser start each and only the winner gets the restarts: ``4 + restarts + 1``
  optimiser starts instead of ``restarts + 1`` (10 against 6; measured in time 2-7x one
  Matern 5/2 fit, since RBF and trend kernels optimise longer; docs/surrogate.md). What
  was fitted and why is in :attr:`GPSurrogate.selection_`. Why not Matern 5/2 alone: on
  Friedman #1 the squared exponential is 10x more accurate at n = 256, while kinked FE
  targets prefer Matern 3/2;
- length scales bounded by ``(1e-2, 1e4)`` unit-cube widths: an input with a linear effect
  is fitted by a long length scale and a large amplitude, and the old upper bound of 100
  clipped it (RMSE 0.0125 instead of 0.0082 on Friedman #1 at n = 256);
  :meth:`GPSurrogate.bound_hits` lists every hyperparameter at a bound with what it means,
  and the validation report carries it;
- ``normalize_y=True``, ``n_restarts_optimizer`` random restarts of L-BFGS-B from a seeded
  ``random_state`` (same data + seed -> same hyperparameters);
- an optional monotone target transform (:mod:`surrogate.transforms`).

On top of scikit-learn's predict it offers the quantities the platform needs:
:meth:`GPSurrogate.latent_predict` (mean/std of the transformed target),
:meth:`GPSurrogate.predict_interval`, :meth:`GPSurrogate.probability_above`, the
closed-form leave-one-out predictions :meth:`GPSurrogate.loo` and posterior sample paths
(:meth:`GPSurrogate.sample_paths`, :mod:`surrogate.paths`) for sensitivity indices that
carry the surrogate's own error.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import warnings
from dataclasses import dataclass
from numbers import Real

import numpy as np
from scipy import linalg, stats
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import (
    RBF,
    ConstantKernel,
    DotProduct,
    Kernel,
    Matern,
    Product,
    Sum,
    WhiteKernel,
)
from sklearn.utils.validation import check_is_fitted, validate_data

from chatter import ConvergenceError, InvalidParameter
from surrogate import transforms

log = logging.getLogger(__name__)

_JITTER = 1e-10

KERNEL_FAMILIES: dict[str, float] = {"matern32": 1.5, "matern52": 2.5, "rbf": np.inf}
"""Stationary kernel families and their Matern smoothness (``inf`` = squared exponential)."""

TRENDS = ("constant", "linear")
"""Trend terms: ``constant`` (the normalised mean) or ``linear`` (a DotProduct term)."""

LENGTH_SCALE_BOUNDS = (1e-2, 1e4)
AMPLITUDE_BOUNDS = (1e-4, 1e7)
NOISE_BOUNDS = (1e-10, 1.0)
TREND_AMPLITUDE_BOUNDS = (1e-4, 1e4)
TREND_OFFSET_BOUNDS = (1e-3, 1e3)

TREND_PRICE_NATS = 2.0
"""Evidence gain the linear trend must bring (AIC: one nat per extra hyperparameter)."""

BOUND_TOL_LOG = 1e-3
"""A hyperparameter within this distance (natural log) of a bound counts as at the bound."""

BLAS_SINGLE_THREAD_BELOW = 1000
"""Training-set size below which GP linear algebra runs on one BLAS thread.

Measured on 2 cores: at n = 60 a multi-threaded OpenBLAS makes a fit ~8x *slower* (thread
start-up dominates the small Cholesky solves and L-BFGS-B's vector operations); threads pay
off only for large matrices (see benchmarks/bench_surrogate.py).
"""


@functools.cache
def _controller():
    """One threadpoolctl controller per process: building one scans the loaded libraries
    (about 1-20 ms), which per ``predict`` call was the fixed cost of a point-by-point use."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _blas_threads(n: int):
    if n < BLAS_SINGLE_THREAD_BELOW:
        return _controller().limit(limits=1, user_api="blas")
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


def build_kernel(
    family: str,
    trend: str,
    n_features: int,
    *,
    noise="fit",
    length_scale_bounds=LENGTH_SCALE_BOUNDS,
    amplitude_bounds=AMPLITUDE_BOUNDS,
    noise_bounds=NOISE_BOUNDS,
) -> Kernel:
    """The platform's kernel: ``C * K(ARD) [+ C * DotProduct] [+ White]``.

    ``family`` is a key of :data:`KERNEL_FAMILIES`, ``trend`` one of :data:`TRENDS`;
    ``noise`` is ``"fit"``, a fixed variance, or 0 (no white term).
    """
    ls = np.full(n_features, 0.5)
    nu = KERNEL_FAMILIES[family]
    stationary = (
        RBF(length_scale=ls, length_scale_bounds=length_scale_bounds)
        if np.isinf(nu)
        else Matern(length_scale=ls, length_scale_bounds=length_scale_bounds, nu=nu)
    )
    kernel = ConstantKernel(1.0, amplitude_bounds) * stationary
    if trend == "linear":
        kernel = kernel + ConstantKernel(1.0, TREND_AMPLITUDE_BOUNDS) * DotProduct(
            sigma_0=1.0, sigma_0_bounds=TREND_OFFSET_BOUNDS
        )
    if noise == "fit":
        kernel = kernel + WhiteKernel(1e-4, noise_bounds)
    elif noise > 0:
        kernel = kernel + WhiteKernel(float(noise), "fixed")
    return kernel


def kernel_parts(kernel: Kernel) -> dict[str, object]:
    """The platform kernel's pieces by role, read from the kernel tree.

    Returns ``stationary`` (the Matern/RBF leaf), ``amplitude`` (its ConstantKernel),
    ``trend`` (the DotProduct leaf or None), ``trend_amplitude``, ``white`` (or None), each
    as ``(path, kernel)`` with the scikit-learn parameter path prefix (``"k1__k2"``...).
    """
    parts: dict[str, object] = {
        "stationary": None, "amplitude": None, "trend": None, "trend_amplitude": None,
        "white": None,
    }

    def walk(k: Kernel, path: str) -> None:
        if isinstance(k, Product):
            a, b = (k.k1, path + "k1"), (k.k2, path + "k2")
            leaves = {type(a[0]), type(b[0])}
            const = a if isinstance(a[0], ConstantKernel) else b
            other = b if const is a else a
            if isinstance(other[0], DotProduct):
                parts["trend_amplitude"], parts["trend"] = const, other
            elif ConstantKernel in leaves:
                parts["amplitude"], parts["stationary"] = const, other
            return
        if isinstance(k, Sum):
            walk(k.k1, path + "k1__")
            walk(k.k2, path + "k2__")
            return
        if isinstance(k, WhiteKernel):
            parts["white"] = (k, path.rstrip("_"))
        elif isinstance(k, Matern | RBF):
            parts["stationary"] = (k, path.rstrip("_"))
        elif isinstance(k, DotProduct):
            parts["trend"] = (k, path.rstrip("_"))

    walk(kernel, "")
    return parts


def kernel_family_of(kernel: Kernel) -> str:
    """``matern32``, ``matern52``, ``rbf`` or ``matern(nu=...)`` of a platform kernel."""
    leaf = kernel_parts(kernel)["stationary"]
    if leaf is None:
        return "none"
    k = leaf[0]
    if isinstance(k, RBF) and not isinstance(k, Matern):
        return "rbf"
    for name, nu in KERNEL_FAMILIES.items():
        if k.nu == nu:
            return name
    return f"matern(nu={k.nu:g})"


class GPSurrogate(RegressorMixin, BaseEstimator):
    """Gaussian-process regressor with unit-cube inputs and a kernel chosen by evidence.

    Parameters
    ----------
    bounds : array-like of shape (n_features, 2) or None
        ``(low, high)`` per input used to scale inputs to ``[0, 1]``. ``None`` uses the
        training data's range.
    kernel_family : "auto", "matern32", "matern52" or "rbf"
        Stationary kernel; ``"auto"`` fits all three and keeps the largest log marginal
        likelihood.
    trend : "auto", "constant" or "linear"
        ``"auto"`` adds the linear trend to the chosen family when the evidence gain exceeds
        2 nats (the AIC price of its two hyperparameters).
    noise : "fit" or float
        ``"fit"``: a WhiteKernel whose level (variance, in normalised target units) is fitted
        within ``noise_bounds``; a number: a fixed white-noise variance; ``0``: no white term
        (the GP then interpolates its training points).
    n_restarts_optimizer : int
        Random restarts of the marginal-likelihood optimiser, beyond the first start (per
        candidate kernel).
    target_transform : {"none", "signed_log", "asinh"}
        Monotone target transform (see :mod:`surrogate.transforms`).
    target_transform_scale : float or None
        Knee of the transform; ``None`` = median of ``|y|``.
    length_scale_bounds, amplitude_bounds, noise_bounds : (float, float)
        Hyperparameter bounds; length scales are in unit-cube units.
    kernel : sklearn Kernel or None
        Replace the chosen kernel (e.g. a fitted ``kernel_`` with ``optimizer=None`` to
        condition on new data without re-optimising); no selection then.
    optimizer : "fmin_l_bfgs_b" or None
        ``None`` keeps the kernel's hyperparameters as given.
    random_state : int, RandomState or None
        Seed of the optimiser restarts; stored untouched.
    """

    def __init__(
        self,
        *,
        bounds=None,
        kernel_family: str = "auto",
        trend: str = "auto",
        noise="fit",
        n_restarts_optimizer: int = 5,
        target_transform: str = "none",
        target_transform_scale: float | None = None,
        length_scale_bounds: tuple[float, float] = LENGTH_SCALE_BOUNDS,
        amplitude_bounds: tuple[float, float] = AMPLITUDE_BOUNDS,
        noise_bounds: tuple[float, float] = NOISE_BOUNDS,
        kernel: Kernel | None = None,
        optimizer: str | None = "fmin_l_bfgs_b",
        random_state=0,
    ):
        self.bounds = bounds
        self.kernel_family = kernel_family
        self.trend = trend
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
        if self.kernel_family != "auto" and self.kernel_family not in KERNEL_FAMILIES:
            raise InvalidParameter(
                f"kernel_family must be auto, {', '.join(KERNEL_FAMILIES)}; "
                f"got {self.kernel_family!r}"
            )
        if self.trend != "auto" and self.trend not in TRENDS:
            raise InvalidParameter(
                f"trend must be auto, {', '.join(TRENDS)}; got {self.trend!r}"
            )
        if not (self.noise == "fit" or (isinstance(self.noise, Real) and self.noise >= 0)):
            raise InvalidParameter(f"noise must be 'fit' or a number >= 0; got {self.noise!r}")
        for name in ("length_scale_bounds", "amplitude_bounds", "noise_bounds"):
            lo, hi = getattr(self, name)
            if not (0 < lo < hi < np.inf):
                raise InvalidParameter(f"{name} must be 0 < low < high < inf; got {(lo, hi)}")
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

    def _kernel(self, family: str, trend: str, n_features: int) -> Kernel:
        return build_kernel(
            family, trend, n_features, noise=self.noise,
            length_scale_bounds=self.length_scale_bounds,
            amplitude_bounds=self.amplitude_bounds, noise_bounds=self.noise_bounds,
        )

    def _fit_one(self, kernel: Kernel, U: np.ndarray, z: np.ndarray, restarts: int | None = None):
        gp = GaussianProcessRegressor(
            kernel=kernel,
            alpha=_JITTER,
            optimizer=self.optimizer,
            n_restarts_optimizer=int(self.n_restarts_optimizer if restarts is None else restarts),
            normalize_y=True,
            random_state=self.random_state,
        )
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            try:
                gp.fit(U, z)
            except np.linalg.LinAlgError as exc:
                raise ConvergenceError(
                    f"GP fit failed: covariance matrix not positive definite ({exc}); "
                    "remove duplicate inputs or use noise='fit' or a noise level > 0"
                ) from exc
        return gp, [str(w.message) for w in caught]

    def fit(self, X, y):
        """Fit the hyperparameters by maximum marginal likelihood; returns self.

        Without an explicit ``kernel`` the kernel family and trend are chosen as the class
        docstring says; :attr:`selection_` lists every candidate with its log marginal
        likelihood, :attr:`kernel_family_` and :attr:`trend_` the choice.
        """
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
        U = self._unit(X)
        d = X.shape[1]
        selection: list[dict] = []
        with _blas_threads(len(z)):
            if self.kernel is not None:
                gp, caught = self._fit_one(clone(self.kernel), U, z)
                selection.append(_candidate(gp, "given"))
            else:
                families = list(KERNEL_FAMILIES) if self.kernel_family == "auto" else [
                    self.kernel_family]
                first_trend = "linear" if self.trend == "linear" else "constant"
                keys = [(fam, first_trend) for fam in families]
                # screening: one optimiser start per candidate; the winner then gets the
                # restarts (with one candidate there is nothing to screen)
                screen = 0 if len(keys) > 1 or self.trend == "auto" else None
                fits = {key: self._fit_one(self._kernel(*key, d), U, z, screen) for key in keys}
                best = max(fits, key=lambda k: fits[k][0].log_marginal_likelihood_value_)
                if self.trend == "auto":
                    key = (best[0], "linear")
                    fits[key] = self._fit_one(self._kernel(*key, d), U, z, screen)
                    gain = (fits[key][0].log_marginal_likelihood_value_
                            - fits[best][0].log_marginal_likelihood_value_)
                    if gain > TREND_PRICE_NATS:
                        best = key
                how = "evidence, one start each" if screen == 0 else "evidence"
                for key, (g, _) in fits.items():
                    selection.append({**_candidate(g, how), "chosen": key == best})
                gp, caught = fits[best]
                if screen == 0 and self.n_restarts_optimizer > 0 and self.optimizer:
                    # its first start is the screening's, so the evidence can only rise
                    gp, caught = self._fit_one(self._kernel(*best, d), U, z)
        if len(selection) == 1:
            selection[0]["chosen"] = True
        self.selection_ = selection
        self.optimizer_warnings_ = caught
        for msg in caught:
            log.debug("GP optimiser: %s", msg)
        self.gp_ = gp
        self.X_train_raw_, self.y_train_raw_ = X, np.asarray(y, dtype=float)
        self.kernel_ = gp.kernel_
        self.kernel_family_ = kernel_family_of(gp.kernel_)
        self.trend_ = "linear" if kernel_parts(gp.kernel_)["trend"] is not None else "constant"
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
        # no thread-limit context here: even with a cached controller it cost ~0.2 ms per
        # call, and a prediction is one triangular solve that BLAS sizes itself
        with warnings.catch_warnings():
            # round-off can make a variance at a training point slightly negative; sklearn
            # clips it to 0 and says so, which is expected for an interpolating GP
            warnings.filterwarnings("ignore", "Predicted variances smaller than 0")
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

    def sample_paths(self, n_paths: int, *, seed: int = 0, anchors=None, n_anchors: int = 1024):
        """``n_paths`` posterior sample paths of the target (noise-free latent function).

        Returns a callable ``paths(X) -> array (m, n_paths)`` whose columns are functions:
        the same draw evaluated anywhere (a Sobol' design, a grid) is one consistent sample
        of what the simulator might be, given the data and the kernel (conditional simulation
        by exact draws at ``n_anchors`` anchor points; :mod:`surrogate.paths`).
        """
        from surrogate.paths import posterior_paths

        check_is_fitted(self, "gp_")
        return posterior_paths(self, n_paths, seed=seed, anchors=anchors, n_anchors=n_anchors)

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
        """Kernel family, trend, amplitude, per-input length scales and noise variance.

        Amplitude and noise are in normalised-target units (variance), so
        ``noise_fraction = noise / (amplitude + noise)`` is the share of the target's variance
        the GP explains as noise: near 0 for a smooth deterministic simulator, large when the
        target is rough (kinks where the dominant mode switches) or noisy. Length scales are
        in unit-cube widths.
        """
        check_is_fitted(self, "gp_")
        parts = kernel_parts(self.kernel_)
        amplitude = float(parts["amplitude"][0].constant_value) if parts["amplitude"] else 1.0
        length_scale = np.full(self.n_features_in_, np.nan)
        if parts["stationary"] is not None:
            length_scale = np.broadcast_to(
                np.asarray(parts["stationary"][0].length_scale, float), (self.n_features_in_,)
            )
        noise = float(parts["white"][0].noise_level) if parts["white"] else 0.0
        out: dict[str, object] = {
            "kernel_family": kernel_family_of(self.kernel_),
            "trend": "linear" if parts["trend"] is not None else "constant",
            "amplitude": amplitude,
            "length_scale": [float(v) for v in length_scale],
            "noise_level": noise,
            "noise_fraction": noise / (amplitude + noise) if amplitude + noise > 0 else np.nan,
        }
        if parts["trend"] is not None:
            out["trend_amplitude"] = (
                float(parts["trend_amplitude"][0].constant_value)
                if parts["trend_amplitude"] else 1.0
            )
            out["trend_offset"] = float(parts["trend"][0].sigma_0)
        return out

    def bound_hits(self, feature_names=None) -> list[dict]:
        """Every fitted hyperparameter at (within 0.1 % of) one of its bounds, explained.

        One dict per hit: ``hyperparameter`` (``length_scale``, ``amplitude``,
        ``noise_level``, ``trend_amplitude``, ``trend_offset``), ``feature`` (the input of a
        length scale), ``value``, ``bound`` (``lower``/``upper``), ``limit``, ``severity``
        (``info`` for the noise floor of an interpolating GP, ``warning`` otherwise) and
        ``meaning``. ``feature_names`` names the inputs (default ``x0, x1, ...``).
        """
        check_is_fitted(self, "gp_")
        names = list(feature_names) if feature_names is not None else list(
            getattr(self, "feature_names_in_", [f"x{i}" for i in range(self.n_features_in_)]))
        parts = kernel_parts(self.kernel_)
        roles = {}
        for role in ("stationary", "amplitude", "trend", "trend_amplitude", "white"):
            if parts[role] is not None:
                roles[parts[role][1]] = role
        hits: list[dict] = []
        theta = self.kernel_.theta
        i = 0
        for hp in self.kernel_.hyperparameters:
            if hp.fixed:
                continue
            k = hp.n_elements
            values, bounds = theta[i:i + k], np.log(np.atleast_2d(hp.bounds))
            i += k
            prefix, _, param = hp.name.rpartition("__")
            role = {"stationary": "length_scale", "amplitude": "amplitude",
                    "trend": "trend_offset", "trend_amplitude": "trend_amplitude",
                    "white": "noise_level"}.get(roles.get(prefix, ""), param)
            for j, v in enumerate(values):
                lo, hi = bounds[j] if len(bounds) > 1 else bounds[0]
                side = "lower" if v - lo < BOUND_TOL_LOG else (
                    "upper" if hi - v < BOUND_TOL_LOG else None)
                if side is None:
                    continue
                feature = names[j] if role == "length_scale" and j < len(names) else None
                if role == "length_scale" and k == 1:
                    feature = "all inputs"
                severity = "info" if (role, side) == ("noise_level", "lower") else "warning"
                meaning = _BOUND_MEANING.get((role, side), "a bound limits the fit")
                if (role, side) == ("length_scale", "upper") and parts["trend"] is not None:
                    severity, meaning = "info", (
                        "no effect along this input beyond the linear trend (the trend "
                        "carries it)")
                hits.append({
                    "hyperparameter": role,
                    "feature": feature,
                    "value": float(np.exp(v)),
                    "bound": side,
                    "limit": float(np.exp(lo if side == "lower" else hi)),
                    "severity": severity,
                    "meaning": meaning,
                })
        return hits


_BOUND_MEANING = {
    ("length_scale", "upper"): (
        "the GP sees no variation along this input within the bound: either it has no "
        "effect, or its effect is linear/smooth beyond what the bound allows (a clipped "
        "linear effect costs accuracy: widen length_scale_bounds or use trend='linear')"
    ),
    ("length_scale", "lower"): (
        "the target varies along this input faster than the design resolves (a kink or a "
        "jump): more points there, or a smoother companion target"
    ),
    ("amplitude", "upper"): (
        "the signal variance is capped: a large smooth (trend-like) effect; widen "
        "amplitude_bounds or use trend='linear'"
    ),
    ("amplitude", "lower"): "almost no signal: the target is explained as noise or a trend",
    ("noise_level", "lower"): (
        "the white-noise term is at its floor: the GP interpolates its points (expected for "
        "a smooth deterministic simulator)"
    ),
    ("noise_level", "upper"): (
        "the GP explains the target as noise: no structure found at this sample size"
    ),
    ("trend_amplitude", "upper"): "the linear trend's variance is capped by its bound",
    ("trend_amplitude", "lower"): "the linear trend is switched off by the data",
    ("trend_offset", "upper"): "the trend's offset variance is capped by its bound",
    ("trend_offset", "lower"): "the trend's offset is negligible",
}


def _candidate(gp: GaussianProcessRegressor, how: str) -> dict:
    parts = kernel_parts(gp.kernel_)
    return {
        "kernel_family": kernel_family_of(gp.kernel_),
        "trend": "linear" if parts["trend"] is not None else "constant",
        "log_marginal_likelihood": float(gp.log_marginal_likelihood_value_),
        "n_hyperparameters": int(len(gp.kernel_.theta)),
        "chosen_by": how,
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
    costs one Cholesky factorisation (used by the kriging-believer batch selection and by
    :func:`frozen_copy` users such as model loading).
    """
    check_is_fitted(surrogate, "gp_")
    return frozen_copy(surrogate).fit(X, y)


def frozen_copy(surrogate: GPSurrogate) -> GPSurrogate:
    """An unfitted copy of a fitted surrogate with its kernel, scaling and transform frozen."""
    check_is_fitted(surrogate, "gp_")
    return clone(surrogate).set_params(
        kernel=surrogate.kernel_,
        optimizer=None,
        n_restarts_optimizer=0,
        bounds=surrogate.bounds_,
        target_transform_scale=surrogate.transform_scale_,
    )
