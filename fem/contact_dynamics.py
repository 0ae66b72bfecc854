"""Time integration of a reduced structure with nonlinear point contacts on a moving glass.

The structure is what the CEA projects on: reduced coordinates ``q`` of a Ritz basis
(``B^T M B = I``), so ``q'' + C q' + K q = G^T (w * phi)``, with ``K`` the frictionless
symmetric stiffness (it contains the linear contact penalty ``k gap gap^T``) and ``C`` the
structural damping. The contact points (one per contact node and Gauss station of the blade,
weight ``w`` per metre) act through rows over ``q``: ``gap`` (along the glass normal, away
from the glass), ``slide`` (along the glass's sliding direction) and, optionally, ``axial``
(across it, in the glass plane). ``phi`` is each point's force *beyond* what the linear
model already holds, the state measured from steady sliding:

* **normal**: the penalty force with separation, ``p = max(N - k gap, 0)`` (``N`` the static
  force, ``k`` the penalty): ``phi_gap = p - (N - k gap)``, zero in contact, ``k gap - N``
  once the tip has lifted off (it cancels the linear penalty: a separated tip feels nothing);
* **friction**: regularised Coulomb friction opposing the tip's velocity relative to the
  glass, ``f = -mu(|v|) p v / sqrt(|v|^2 + eps^2)``, with ``v = slip_sign V + slide q'`` (and
  ``axial q'`` across), minus its steady-sliding value. The friction-velocity law is the
  model's: ``mu(|v|) = max(mu_0 + (dmu/dV) (|v| - V), 0)``, the line through the operating
  point with the model's slope (the CEA uses exactly its value and slope at ``V``), cut at
  zero. Stick is the regularised stick: within ``eps`` of the glass speed the friction force
  is viscous, ``mu p / eps``, and holds the tip up to ``mu(0) p``: that is the static
  coefficient, ``mu_0 - (dmu/dV) V``. ``eps`` is documented where it is chosen
  (``fem.simulation``); the tests check that the stick-slip cycle converges to the exact one.

Linearised at steady sliding these forces are the CEA's: ``s mu k`` from the gap to the
sliding direction, ``N dmu/dV`` on it, ``mu N / V`` across it (``fem.assembly``), to
``O(eps^2 / V^2)`` (a test compares the two).

Integrator (why this one): the implicit midpoint rule in the form ``(v1 - v0)/h = -K q_m
- C v1 + F``, ``q1 - q0 = h v_m`` (the trapezoidal rule for the conservative linear part),
with

* the normal contact force as a **discrete gradient** (Gonzalez 1996): ``p`` averaged
  exactly over the step's gap interval, so that with friction and damping off the discrete
  energy ``1/2 |v|^2 + 1/2 q.Kq - sum w Psi(gap)`` is conserved to the Newton tolerance,
  through separation and impact (``Psi``: the energy the separation takes out of the
  penalty); no numerical damping at any frequency;
* the **dissipative** terms at the end of the step (backward Euler): the damping ``C v1``
  and the friction **direction** (the regularised sign, whose slope is ``1/eps``). The
  midpoint rule is not L-stable: with them at the midpoint, a sticking tip, and every stiff
  overdamped Ritz vector of the rubber (the contact's static corrections, 10-100 kHz with
  damping ratios of 10-100), ring at the Nyquist frequency without decaying (amplification
  -0.9999 per step); at the end of the step they decay by 0.4 per step. The cost is a first-
  order error in the damping rate, ``O(omega h)`` of it (0.7 % of an 11 Hz mode's damping
  at the default step). The friction magnitude (``mu`` at the midpoint velocity, ``p`` as
  above) stays second order, so the linear phase of an undamped model (where the direction
  is constant, ``slip_sign``) is integrated to second order and grows at the CEA's rate (a
  test: the Hoffmann model, 1 %);
* unconditionally stable for the linear part, and the stable/unstable split of its roots is
  kept exactly (the trapezoidal map sends the left half-plane onto the unit disc), whatever
  the step, so a stiff Ritz vector (the contact's static corrections reach 100 kHz) never
  limits the step; accuracy does: the period error is ``(omega h)^2 / 12``.

Each step is one nonlinear system in the contact variables only: with the linear part
``S = 2/h^2 + 2 C/h + K/2`` factorised once, ``y = G q1`` solves ``y = y_lin + H (w * phi(y))``
(``H = G S^-1 G^T``), by Newton's method with a Jacobian kept while it converges (a chord
iteration; refactorised when the contraction is poor, e.g. when a point sticks or lifts off)
and a backtracking line search. Hand-written because no library integrates a nonsmooth
contact on a reduced model with these properties (scipy's ``solve_ivp`` integrators are
neither energy-consistent nor suited to the 1/eps stiffness of stick).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dgetrs as getrs

from chatter import ConvergenceError, InvalidParameter

__all__ = [
    "STICK_FACTOR",
    "PointContacts",
    "ReducedSystem",
    "TimeHistory",
    "contact_force",
    "energy",
    "friction_coefficient_at",
    "growth_rate",
    "integrate",
]

#: A point sticks when its velocity relative to the glass is below this many ``eps``.
#: (While it sticks the regularised law lets it creep at ``eps f / sqrt(1 - f^2)``, ``f`` the
#: share of the static friction used: below ``10 eps`` until 99.5 % of it is used.)
STICK_FACTOR = 10.0
#: Within this many ``eps`` of the glass speed a Newton update is taken in the friction
#: variable, beyond it in the velocity (``_StepLaw.limit``).
STICK_SWITCH = 3.0
_U_MAX = 0.99  # a point leaves stick by at most 7 eps per iteration


@dataclass(frozen=True)
class PointContacts:
    """Point contacts on a moving glass over the reduced coordinates (module docstring).

    Row arrays are ``(n_points, n)``; per-point arrays ``(n_points,)``. ``slip_sign``: the
    direction (+1 or -1 along ``slide``) in which the points slide relative to the glass in
    steady sliding, at ``speed_m_s``. ``axial`` None: friction along ``slide`` only (no
    transverse friction).
    """

    gap: np.ndarray
    slide: np.ndarray
    weight_m: np.ndarray
    stiffness_n_m2: np.ndarray
    force_n_m: np.ndarray
    friction_coefficient: np.ndarray
    friction_slope_s_m: np.ndarray
    speed_m_s: np.ndarray
    slip_sign: int
    regularisation_m_s: float
    axial: np.ndarray | None = None

    def __post_init__(self) -> None:
        gap = np.atleast_2d(np.asarray(self.gap, dtype=float))
        n_p, n = gap.shape
        object.__setattr__(self, "gap", gap)
        for name in ("slide", "axial"):
            rows = getattr(self, name)
            if rows is None:
                continue
            rows = np.atleast_2d(np.asarray(rows, dtype=float))
            if rows.shape != (n_p, n):
                raise InvalidParameter(f"{name}: expected shape {(n_p, n)}, got {rows.shape}")
            object.__setattr__(self, name, rows)
        for name in ("weight_m", "stiffness_n_m2", "force_n_m", "friction_coefficient",
                     "friction_slope_s_m", "speed_m_s"):
            a = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (n_p,)).copy()
            if not np.all(np.isfinite(a)):
                raise InvalidParameter(f"{name}: expected finite values")
            object.__setattr__(self, name, a)
        for name in ("weight_m", "stiffness_n_m2", "force_n_m", "friction_coefficient"):
            if np.any(getattr(self, name) < 0):
                raise InvalidParameter(f"{name}: expected values >= 0")
        if np.any(self.stiffness_n_m2 <= 0):
            raise InvalidParameter("stiffness_n_m2: expected a positive penalty at every point")
        if np.any(self.speed_m_s <= 0):
            raise InvalidParameter("speed_m_s: expected a positive sliding speed at every point")
        if self.slip_sign not in (1, -1):
            raise InvalidParameter(f"slip_sign: expected +1 or -1, got {self.slip_sign!r}")
        if not (np.isfinite(self.regularisation_m_s) and self.regularisation_m_s > 0):
            raise InvalidParameter(
                f"regularisation_m_s: expected a positive speed, got {self.regularisation_m_s}"
            )

    @property
    def n_points(self) -> int:
        return self.gap.shape[0]

    @property
    def separation_gap_m(self) -> np.ndarray:
        """The gap at which each point's normal force reaches zero, ``N / k``."""
        return self.force_n_m / self.stiffness_n_m2

    @property
    def rows(self) -> np.ndarray:
        """``G``: the gap, slide (and axial) rows stacked, ``(n_y, n)``."""
        parts = [self.gap, self.slide] + ([] if self.axial is None else [self.axial])
        return np.vstack(parts)


@dataclass(frozen=True)
class ReducedSystem:
    """``q'' + C q' + K q = G^T (w * phi)`` (unit mass: a Ritz basis).

    ``stiffness``: ``(n,)`` (a diagonal ``K``, the Ritz values ``omega^2``) or ``(n, n)``
    symmetric; ``damping``: ``(n, n)`` or None; ``contacts``: the point contacts.
    """

    stiffness: np.ndarray
    contacts: PointContacts
    damping: np.ndarray | None = None

    def __post_init__(self) -> None:
        K = np.asarray(self.stiffness, dtype=float)
        n = self.contacts.gap.shape[1]
        if K.shape not in ((n,), (n, n)):
            raise InvalidParameter(f"stiffness: expected shape ({n},) or ({n}, {n}), got {K.shape}")
        object.__setattr__(self, "stiffness", K)
        if self.damping is not None:
            C = np.asarray(self.damping, dtype=float)
            if C.shape != (n, n):
                raise InvalidParameter(f"damping: expected shape ({n}, {n}), got {C.shape}")
            object.__setattr__(self, "damping", C)

    @property
    def n_dofs(self) -> int:
        return self.contacts.gap.shape[1]

    def stiffness_matrix(self) -> np.ndarray:
        K = self.stiffness
        return np.diag(K) if K.ndim == 1 else K

    def stiffness_times(self, q: np.ndarray) -> np.ndarray:
        K = self.stiffness
        return K * q if K.ndim == 1 else K @ q


@dataclass(frozen=True)
class TimeHistory:
    """What :func:`integrate` records, step by step (``n_steps + 1`` samples at ``time_s``).

    ``displacement``, ``velocity``: ``(n_steps + 1, n_out)`` at the step ends, for the
    ``output_rows``; ``acceleration``: ``(n_steps, n_out)``, the step's mean acceleration
    ``(v1 - v0) / h``, at the step midpoints ``acceleration_time_s``. ``energy``: the
    perturbation energy (:func:`energy`) at the step ends. ``stick_fraction``,
    ``separation_fraction``: per step end, the weighted share of contact points that stick
    (relative speed below ``STICK_FACTOR * eps``) or have lifted off. ``state``: ``(q, v)`` at
    the end.
    """

    time_s: np.ndarray
    displacement: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    energy: np.ndarray
    stick_fraction: np.ndarray
    separation_fraction: np.ndarray
    newton_iterations: int
    factorisations: int
    state: tuple[np.ndarray, np.ndarray]
    time_step_s: float = 0.0
    split_steps: int = 0
    timings_s: dict[str, float] = field(default_factory=dict)
    #: None, or why the run stopped early (the history ends at the failing step)
    failure: str | None = None
    #: the run stopped at its first stick or lift-off (``integrate(stop_at_onset=True)``)
    stopped_at_onset: bool = False

    @property
    def acceleration_time_s(self) -> np.ndarray:
        return self.time_s[:-1] + 0.5 * self.time_step_s


def friction_coefficient_at(contacts: PointContacts, speed_m_s: np.ndarray) -> np.ndarray:
    """The friction-velocity law: ``max(mu_0 + dmu/dV (speed - V), 0)`` per point."""
    c = contacts
    return np.maximum(c.friction_coefficient + c.friction_slope_s_m * (speed_m_s - c.speed_m_s),
                      0.0)


def _psi(contacts: PointContacts, gap: np.ndarray) -> np.ndarray:
    """The energy separation takes out of the linear penalty, ``1/2 k max(gap - N/k, 0)^2``."""
    lift = np.maximum(gap - contacts.separation_gap_m, 0.0)
    return 0.5 * contacts.stiffness_n_m2 * lift * lift


def energy(system: ReducedSystem, q: np.ndarray, v: np.ndarray,
           gap: np.ndarray | None = None) -> float:
    """The perturbation energy ``1/2 |v|^2 + 1/2 q.Kq - sum w Psi(gap)``: conserved by the
    integrator when friction and damping are off (measured from steady sliding). ``gap``:
    ``contacts.gap @ q`` when the caller has it."""
    c = system.contacts
    psi = _psi(c, c.gap @ q if gap is None else gap)
    return float(0.5 * v @ v + 0.5 * q @ system.stiffness_times(q) - c.weight_m @ psi)


def _steady_friction(c: PointContacts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steady sliding: the relative speed (regularised), mu there, the slide force."""
    eps = c.regularisation_m_s
    ve = c.slip_sign * c.speed_m_s
    r = np.sqrt(ve * ve + eps * eps)
    mu = friction_coefficient_at(c, r)
    return r, mu, -mu * c.force_n_m * ve / r


def contact_force(contacts: PointContacts, gap: np.ndarray, slide_velocity: np.ndarray,
                  axial_velocity: np.ndarray | None = None) -> np.ndarray:
    """The continuous-time law ``phi`` (module docstring) per point: ``(n_y,)`` stacked as
    the rows (gap, slide, axial). Inputs are the perturbations from steady sliding."""
    c = contacts
    eps = c.regularisation_m_s
    p = np.maximum(c.force_n_m - c.stiffness_n_m2 * gap, 0.0)
    phi_g = p - (c.force_n_m - c.stiffness_n_m2 * gap)
    ve = c.slip_sign * c.speed_m_s + slide_velocity
    vx = np.zeros_like(ve) if axial_velocity is None or c.axial is None else axial_velocity
    r = np.sqrt(ve * ve + vx * vx + eps * eps)
    mu = friction_coefficient_at(c, r)
    _, _, f_ss = _steady_friction(c)
    parts = [phi_g, -mu * p * ve / r - f_ss]
    if c.axial is not None:
        parts.append(-mu * p * vx / r)
    return np.concatenate(parts)


class _StepLaw:
    """The discrete contact force of one step and its Jacobian in ``y1 = G q1``.

    Written for a small per-call overhead (it runs two or three times per step): constants
    are formed once, and the common case (every point in contact over the whole step) skips
    the separation branch.
    """

    def __init__(self, c: PointContacts, h: float) -> None:
        self.h, self.n = h, c.n_points
        self.axial = c.axial is not None
        self.k, self.N = c.stiffness_n_m2, c.force_n_m
        self.gs = c.separation_gap_m
        self.mu0, self.slope, self.V = c.friction_coefficient, c.friction_slope_s_m, c.speed_m_s
        self.base = c.slip_sign * c.speed_m_s
        self.eps = c.regularisation_m_s
        self.eps2 = self.eps**2
        self.f_ss = _steady_friction(c)[2]
        self.half_k = 0.5 * self.k
        self.zeros = np.zeros(self.n)
        self.no_lift = np.zeros(self.n, dtype=bool)
        self.stick = self.lifted = self.no_lift

    def begin(self, y0: np.ndarray, yd0: np.ndarray) -> None:
        """State at the step's start: contact-space displacements and velocities."""
        n = self.n
        self.g0 = y0[:n]
        self.s0 = y0[n:2 * n]
        self.sd0 = yd0[n:2 * n]
        if self.axial:
            self.a0 = y0[2 * n:]
            self.ad0 = yd0[2 * n:]

    def normal(self, g1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``phi_gap``, ``p_bar`` (the normal force averaged exactly over the step's gap
        interval: the discrete gradient), ``d p_bar / d g1`` and the lift-off flags."""
        g0, gs, k = self.g0, self.gs, self.k
        hi = np.maximum(g0, g1)
        gm = 0.5 * (g0 + g1)
        if (hi <= gs).all():  # every point in contact over the whole step
            return self.zeros, self.N - k * gm, -self.half_k, self.no_lift
        lo = np.minimum(g0, g1)
        both_in = hi <= gs
        cross = (lo < gs) & ~both_in
        pbar = np.where(both_in, self.N - k * gm, 0.0)
        dp = np.where(both_in, -self.half_k, 0.0)
        if cross.any():
            d = (hi - lo)[cross]
            kc, gc, g1c = k[cross], gs[cross], g1[cross]
            a = 0.5 * kc * (gc - lo[cross]) ** 2  # the integral of p over the contact part
            pbar[cross] = a / d
            lifting = g1c >= g0[cross]
            dp[cross] = np.where(lifting, -a / d**2, (a - kc * (gc - g1c) * d) / d**2)
        return pbar - (self.N - k * gm), pbar, dp, g1 > gs

    def start(self, y1: np.ndarray) -> np.ndarray:
        """The predictor with every point whose relative velocity it reverses (against the
        step's start), and every point that sticks at the step's start, put at zero
        relative velocity, i.e. at stick: from there Newton takes it to either side through
        the mild stick law (``limit``). Started on the far side of a reversal it followed
        the flat slip law the wrong way; started off stick, a few iterations went to
        finding stick again."""
        h, n = self.h, self.n
        v0e = self.base + self.sd0
        v1e = self.base + 2.0 * (y1[n:2 * n] - self.s0) / h - self.sd0
        turned = v0e * v1e < 0
        stuck = np.abs(v0e) < STICK_SWITCH * self.eps
        if self.axial:
            v0x = self.ad0
            v1x = 2.0 * (y1[2 * n:] - self.a0) / h - self.ad0
            turned = (v0e * v1e + v0x * v1x) < 0
            stuck = v0e * v0e + v0x * v0x < (STICK_SWITCH * self.eps) ** 2
        turned |= stuck  # a sticking point starts the step stuck
        if not turned.any():
            return y1
        y1 = y1.copy()
        # v1 = 0: s1 = s0 + h/2 (sd0 - base); a1 = a0 + h/2 ad0
        y1[n:2 * n][turned] = (self.s0 + 0.5 * h * (self.sd0 - self.base))[turned]
        if self.axial:
            y1[2 * n:][turned] = (self.a0 + 0.5 * h * self.ad0)[turned]
        return y1

    def limit(self, y1: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """A Newton update of the contact variables, taken point by point in the variable
        in which the friction law is mild.

        The regularised direction ``u = v / sqrt(|v|^2 + eps^2)`` (``v`` the relative
        velocity in the glass plane) is steep (slope ``1/eps``) near stick and flat in
        slip. A sliding point takes the update in its velocity (the law is flat there), but
        is stopped at its closest approach to zero if the update would carry it past zero
        (through the steep part). A point within ``STICK_SWITCH eps`` of the glass speed
        takes it in ``u`` (the linearised change of its friction direction), mapped back to
        the velocity exactly, ``v = eps u / sqrt(1 - |u|^2)``, with ``|u| <= 0.99``: there
        the inverse law is the mild one. Without it a point leaving stick
        within a step gained only a factor 1.5 in speed per Newton iteration (the tangent
        of the saturating sign), 15-20 iterations per stick release.
        """
        h, n, eps = self.h, self.n, self.eps
        dy = dy.copy()
        ve = self.base + 2.0 * (y1[n:2 * n] - self.s0) / h - self.sd0
        dve = 2.0 * dy[n:2 * n] / h
        if self.axial:
            vx = 2.0 * (y1[2 * n:] - self.a0) / h - self.ad0
            dvx = 2.0 * dy[2 * n:] / h
        else:
            vx = dvx = np.zeros(n)
        speed2 = ve * ve + vx * vx
        stick = speed2 < (STICK_SWITCH * eps) ** 2
        # sliding points: stopped at the closest approach to zero relative velocity
        along = ve * dve + vx * dvx
        cross = ~stick & (along < -speed2)  # the update would carry v past zero
        if cross.any():
            t = -speed2[cross] / along[cross]
            dve[cross] *= t
            dvx[cross] *= t
        if stick.any():  # the update in u = v / sqrt(|v|^2 + eps^2), mapped back exactly
            a, b, da, db = ve[stick], vx[stick], dve[stick], dvx[stick]
            r = np.sqrt(a * a + b * b + eps * eps)
            ua = a / r + (da / r - a * (a * da + b * db) / r**3)
            ub = b / r + (db / r - b * (a * da + b * db) / r**3)
            norm = np.sqrt(ua * ua + ub * ub)
            shrink = np.where(norm > _U_MAX, _U_MAX / np.maximum(norm, 1e-300), 1.0)
            ua, ub = ua * shrink, ub * shrink
            f = eps / np.sqrt(1.0 - (ua * ua + ub * ub))
            dve[stick] = f * ua - a
            dvx[stick] = f * ub - b
        dy[n:2 * n] = 0.5 * h * dve
        if self.axial:
            dy[2 * n:] = 0.5 * h * dvx
        return dy

    def __call__(self, y1: np.ndarray, jacobian: bool = False):
        """``phi`` (n_y,), and with ``jacobian`` the per-point blocks ``d phi_i / d y_j``
        as an array ``(n_points, n_blocks, n_blocks)`` (blocks: gap, slide, axial)."""
        h, n = self.h, self.n
        phi_g, pbar, dp, self.lifted = self.normal(y1[:n])
        ds = y1[n:2 * n] - self.s0
        vme = self.base + ds / h
        v1e = self.base + 2.0 * ds / h - self.sd0
        if self.axial:
            da = y1[2 * n:] - self.a0
            vmx = da / h
            v1x = 2.0 * da / h - self.ad0
            rm = np.sqrt(vme * vme + vmx * vmx + self.eps2)
            v1sq = v1e * v1e + v1x * v1x
        else:
            rm = np.sqrt(vme * vme + self.eps2)
            v1sq = v1e * v1e
        r1 = np.sqrt(v1sq + self.eps2)
        mu_raw = self.mu0 + self.slope * (rm - self.V)
        mu = np.maximum(mu_raw, 0.0)
        mp = mu * pbar
        de = v1e / r1
        self.stick = v1sq < (STICK_FACTOR * self.eps) ** 2
        if self.axial:
            dx = v1x / r1
            phi = np.concatenate([phi_g, -mp * de - self.f_ss, -mp * dx])
        else:
            phi = np.concatenate([phi_g, -mp * de - self.f_ss])
        if not jacobian:
            return phi, None
        slope = np.where(mu_raw > 0, self.slope, 0.0)
        dmu_ds = slope * (vme / rm) / h
        r3 = r1**3
        dde_de = (1.0 / r1 - v1e * v1e / r3) * (2.0 / h)
        nb = 3 if self.axial else 2
        D = np.zeros((n, nb, nb))  # D[:, i, j] = d phi_i / d y_j at each point (g, s, a)
        D[:, 0, 0] = dp + self.half_k
        D[:, 1, 0] = -mu * de * dp
        D[:, 1, 1] = -pbar * (de * dmu_ds + mu * dde_de)
        if self.axial:
            dmu_da = slope * (vmx / rm) / h
            dde_dx = (-v1e * v1x / r3) * (2.0 / h)
            ddx_dx = (1.0 / r1 - v1x * v1x / r3) * (2.0 / h)
            D[:, 1, 2] = -pbar * (de * dmu_da + mu * dde_dx)
            D[:, 2, 0] = -mu * dx * dp
            D[:, 2, 1] = -pbar * (dx * dmu_ds + mu * dde_dx)
            D[:, 2, 2] = -pbar * (dx * dmu_da + mu * ddx_dx)
        return phi, D


#: Newton iterations of one step before it is split in two halves (recursively).
_ITERATIONS_BEFORE_SPLIT = 25
#: Inexact Newton: GMRES's relative accuracy on each Newton direction, its most iterations
#: before the preconditioner is refactorised on the spot, and beyond how many iterations it
#: is refactorised at the next direction (``_JacobianSolver``).
_GMRES_RTOL = 1e-3
_GMRES_MAX = 30
_GMRES_REFRESH = 12
#: Deepest split: a step of ``h / 2**_MAX_SPLIT_DEPTH``; and the most Newton iterations one
#: step may spend over all its splits.
_MAX_SPLIT_DEPTH = 8
_STEP_ITERATION_BUDGET = 1000


class _NoConvergence(Exception):
    pass


class _JacobianSolver:
    """Newton directions ``J^-1 r`` for ``J = I - HW D(y)`` (``D``: per-point blocks).

    Two economies, both measured on the default-fidelity wiper (432 contact unknowns):

    * **the friction rows only**: while every point is in contact, the normal correction
      ``phi_gap`` is zero and so are its rows of ``D``; then ``J = I - HW_F D_F`` (``F``: the
      slide and axial rows) and, by the Woodbury identity, ``J^-1 r = r + HW_F z`` with
      ``(I - D_F HW_F) z = D_F r``: a system of the friction rows alone (288 unknowns, a
      third of the LU's cost). With a point lifted off, every row takes part.
    * **GMRES with old factors**: in a limit cycle every point's blocks change from step to
      step (the friction coefficient with the sliding speed multiplies the stiff normal
      coupling ``k``), so a kept LU contracted poorly, and an exact Newton refactorised
      about twice per step. GMRES on the current system, preconditioned by the LU formed at
      an earlier iterate, reaches ``_GMRES_RTOL`` in a few products (an inexact Newton
      method); the LU is formed again when GMRES needs more than ``_GMRES_MAX`` iterations
      (then the direction comes from it) or more than ``_GMRES_REFRESH`` (at the next call).

    Hand-written GMRES (30 lines, :func:`_gmres`): scipy's changed its tolerance keywords
    across the supported versions, and the system is small and dense.
    """

    def __init__(self, HW: np.ndarray, n_p: int, scale: np.ndarray) -> None:
        self.HW, self.n_p = HW, n_p
        self.nb = HW.shape[0] // n_p
        self.factorisations = self.gmres_iterations = 0
        self.reset()

    def reset(self) -> None:
        self.lu = None
        self.blocks: tuple[int, ...] = ()

    def _rows(self, blocks: tuple[int, ...]) -> np.ndarray:
        n_p = self.n_p
        return np.concatenate([np.arange(b * n_p, (b + 1) * n_p) for b in blocks])

    def _DF_times(self, D_sel: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``D_F w`` for a full-length vector ``w``, with ``D_sel = D[:, blocks, :]``: per
        point a small block product (a sparse matrix's construction and per-product overhead
        cost more than this arithmetic; measured: 0.7 ms per direction to build it)."""
        return np.einsum("pij,jp->ip", D_sel, w.reshape(self.nb, self.n_p)).reshape(-1)

    def _select(self, blocks: tuple[int, ...]) -> None:
        if blocks != self.blocks:
            self.blocks = blocks
            self.F = self._rows(blocks)
            self.HW_F = self.HW[:, self.F]
            self.lu = None

    def _factorise(self, D: np.ndarray) -> None:
        """LU of ``C = I - D_F HW_F`` (formed explicitly only here)."""
        n_p, nb, HW_F = self.n_p, self.nb, self.HW_F
        C = np.eye(len(self.F))
        for r, i in enumerate(self.blocks):
            rows = C[r * n_p:(r + 1) * n_p]
            for j in range(nb):
                d = D[:, i, j]
                if np.any(d):
                    rows -= d[:, None] * HW_F[j * n_p:(j + 1) * n_p]
        self.lu = scipy.linalg.lu_factor(C, check_finite=False)
        self.factorisations += 1

    def solve(self, D: np.ndarray, r: np.ndarray) -> np.ndarray:
        """``J(D)^-1 r``."""
        self._select(tuple(range(self.nb)) if np.any(D[:, 0, :]) else tuple(range(1, self.nb)))
        D_sel = np.ascontiguousarray(D[:, list(self.blocks), :])
        b = self._DF_times(D_sel, r)
        if self.lu is None:
            self._factorise(D)
            return r + self.HW_F @ getrs(*self.lu, b)[0]
        lu, HW_F = self.lu, self.HW_F

        def apply(u):  # C C_ref^-1 u, with C z = z - D_F (HW_F z) never formed
            z = getrs(*lu, u)[0]
            return z - self._DF_times(D_sel, HW_F @ z)

        u, its, ok = _gmres(apply, b, _GMRES_RTOL, _GMRES_MAX)
        self.gmres_iterations += its
        if not ok:
            self._factorise(D)
            return r + self.HW_F @ getrs(*self.lu, b)[0]
        if its > _GMRES_REFRESH:
            self.lu = None
        return r + HW_F @ getrs(*lu, u)[0]


def _gmres(apply, b: np.ndarray, rtol: float, maxit: int) -> tuple[np.ndarray, int, bool]:
    """GMRES for ``apply(u) = b`` from zero: ``(u, iterations, converged)``; classical
    Gram-Schmidt twice, Givens rotations."""
    beta = float(np.linalg.norm(b))
    if beta == 0.0:
        return np.zeros_like(b), 0, True
    n = b.size
    V = np.empty((maxit + 1, n))
    H = np.zeros((maxit + 1, maxit))
    cs, sn = np.zeros(maxit), np.zeros(maxit)
    g = np.zeros(maxit + 1)
    g[0] = beta
    V[0] = b / beta
    k_done = maxit
    for k in range(maxit):
        w = apply(V[k])
        for _ in range(2):
            h = V[:k + 1] @ w
            w = w - h @ V[:k + 1]
            H[:k + 1, k] += h
        H[k + 1, k] = np.linalg.norm(w)
        breakdown = not H[k + 1, k] > 1e-14 * beta  # the Krylov space is invariant: exact
        if not breakdown:
            V[k + 1] = w / H[k + 1, k]
        for j in range(k):
            a, c = H[j, k], H[j + 1, k]
            H[j, k], H[j + 1, k] = cs[j] * a + sn[j] * c, -sn[j] * a + cs[j] * c
        rho = np.hypot(H[k, k], H[k + 1, k])
        cs[k], sn[k] = H[k, k] / rho, H[k + 1, k] / rho
        H[k, k], H[k + 1, k] = rho, 0.0
        g[k + 1] = -sn[k] * g[k]
        g[k] = cs[k] * g[k]
        if abs(g[k + 1]) <= rtol * beta or breakdown:
            k_done = k + 1
            break
    m = k_done
    yk = scipy.linalg.solve_triangular(H[:m, :m], g[:m])
    return yk @ V[:m], m, bool(abs(g[m]) <= rtol * beta or m < maxit)


class _Stepper:
    """One step of size ``h``: the factorised linear part and Newton in the contact variables."""

    def __init__(self, system: ReducedSystem, h: float, tolerance: float,
                 scale_step_s: float | None = None) -> None:
        c = system.contacts
        n = system.n_dofs
        C = np.zeros((n, n)) if system.damping is None else system.damping
        K = system.stiffness_matrix()
        # (v1 - v0)/h + C v1 + K (q0 + q1)/2 = G^T w phi with v1 = 2 (q1 - q0)/h - v0
        S = (2.0 / h**2) * np.eye(n) + (2.0 / h) * C + 0.5 * K
        P = (2.0 / h**2) * np.eye(n) + (2.0 / h) * C - 0.5 * K
        lu_S = scipy.linalg.lu_factor(S)
        self.G = c.rows
        n_y = self.G.shape[0]
        self.n_p = c.n_points
        self.w = np.tile(c.weight_m, n_y // self.n_p)
        self.SinvGt = scipy.linalg.lu_solve(lu_S, self.G.T)  # (n, n_y)
        self.HW = (self.G @ self.SinvGt) * self.w[None, :]
        self.AB = scipy.linalg.lu_solve(lu_S, np.hstack([P, (2.0 / h) * np.eye(n) + C]))
        self.law = _StepLaw(c, h)
        self.scale = np.concatenate(
            [np.maximum(c.separation_gap_m, 1e-15)]
            + [np.full(self.n_p, c.regularisation_m_s * (scale_step_s or h))]
            * (n_y // self.n_p - 1)
        )
        self.h, self.tolerance, self.n_y = h, tolerance, n_y
        self.jacobian = _JacobianSolver(self.HW, self.n_p, self.scale)
        self.iterations = 0

    @property
    def factorisations(self) -> int:
        return self.jacobian.factorisations

    def step(self, q, v, y, yd, phi_prev, phi_pred):
        """``(q1, v1, y1, yd1, phi)`` after one step; raises ``_NoConvergence``."""
        law, HW, scale, tol, h = self.law, self.HW, self.scale, self.tolerance, self.h
        q_lin = self.AB @ np.concatenate([q, v])
        y_lin = self.G @ q_lin
        law.begin(y, yd)
        y1 = law.start(y_lin + HW @ phi_pred)  # predictor: the contact force extrapolated
        phi, _ = law(y1)
        res = y1 - y_lin - HW @ phi
        norm = (np.abs(res) / scale).max()
        merit = np.linalg.norm(res / scale)
        k_it = 0
        while norm > tol:
            newton = -self.jacobian.solve(law(y1, jacobian=True)[1], res)
            # the update mapped point by point (``_StepLaw.limit``) first; if that is no
            # descent, Newton's own direction (always one, for an exact Jacobian)
            for dy, halvings in ((law.limit(y1, newton), 6), (newton, 30)):
                lam = 1.0
                for _ in range(halvings):  # backtracking on the scaled residual's l2 norm
                    y_try = y1 + lam * dy
                    phi_try, _ = law(y_try)
                    res_try = y_try - y_lin - HW @ phi_try
                    merit_try = np.linalg.norm(res_try / scale)
                    if merit_try < merit:
                        break
                    lam *= 0.5
                if merit_try < merit:
                    break
            k_it += 1
            small_step = lam == 1.0 and (np.abs(dy) / scale).max() <= tol
            y1, phi, res, merit = y_try, phi_try, res_try, merit_try
            norm = (np.abs(res) / scale).max()
            if small_step:
                break
            if k_it >= _ITERATIONS_BEFORE_SPLIT:
                self.iterations += k_it
                self.jacobian.reset()
                law(y1)
                raise _NoConvergence(norm)
        self.iterations += k_it
        # (the last call of ``law`` was at the converged y1: its stick / lift-off flags hold)
        q1 = q_lin + self.SinvGt @ (self.w * phi)
        v1 = 2.0 * (q1 - q) / h - v
        return q1, v1, self.G @ q1, self.G @ v1, phi


def integrate(
    system: ReducedSystem,
    q0: np.ndarray,
    v0: np.ndarray,
    *,
    time_step_s: float,
    n_steps: int,
    output_rows: np.ndarray | None = None,
    tolerance: float = 1e-6,
    progress: Callable[[int, int], None] | None = None,
    partial: bool = False,
    stop_at_onset: bool = False,
) -> TimeHistory:
    """Integrate from ``(q0, v0)`` (perturbations from steady sliding) for ``n_steps``.

    ``output_rows`` ``(n_out, n)``: physical quantities recorded (e.g. the accelerometer's
    three axes); default none. ``tolerance``: Newton's stopping test on the contact
    variables' residual, scaled per point by the separation gap ``N/k`` (normal) and by
    ``eps h`` (tangential: the displacement that changes the end velocity by ``eps``).
    A step whose Newton iteration has not converged after 25 iterations (a stick or a
    lift-off inside it, typically) is replaced by two half steps, recursively down to
    ``h / 256``; the record stays on the uniform grid (the acceleration recorded is the
    step's mean). Raises :class:`chatter.ConvergenceError` naming the step when even that
    fails, or, with ``partial``, returns the history up to that step with ``failure`` set
    (a run that blows up, e.g. from a sliding state that is itself statically unstable).
    A step gets at most ``_STEP_ITERATION_BUDGET`` Newton iterations over all its splits.
    ``progress(done, n_steps)``: called after every step (a progress display).
    ``stop_at_onset``: end the run at the first step after which some contact point sticks
    or has lifted off (the end of the linear phase; the history ends there,
    ``stopped_at_onset`` set). What the linear phase says (its growth rate) is the same as in
    the full run, bit for bit; the stick-slip and lift-off that follow are what costs (many
    Newton iterations per step), so a study of growth rates need not pay for them.
    """
    import time

    t_start = time.perf_counter()
    h = float(time_step_s)
    if not (np.isfinite(h) and h > 0):
        raise InvalidParameter(f"time_step_s: expected a positive step, got {time_step_s}")
    if int(n_steps) < 1:
        raise InvalidParameter(f"n_steps: expected >= 1, got {n_steps}")
    n_steps = int(n_steps)
    c = system.contacts
    n = system.n_dofs
    n_p = c.n_points
    q = np.array(q0, dtype=float).reshape(n)
    v = np.array(v0, dtype=float).reshape(n)
    steppers: dict[int, _Stepper] = {0: _Stepper(system, h, tolerance)}
    out = np.zeros((0, n)) if output_rows is None else np.atleast_2d(output_rows)
    wsum = max(float(c.weight_m.sum()), 1e-300)
    G = c.rows

    disp = np.empty((n_steps + 1, out.shape[0]))
    vel = np.empty((n_steps + 1, out.shape[0]))
    acc = np.empty((n_steps, out.shape[0]))
    en = np.empty(n_steps + 1)
    stick = np.zeros(n_steps + 1)
    sep = np.zeros(n_steps + 1)
    disp[0], vel[0], en[0] = out @ q, out @ v, energy(system, q, v)
    y, yd = G @ q, G @ v
    sep[0] = c.weight_m @ (y[:n_p] > c.separation_gap_m) / wsum
    phi = phi_old = np.zeros(G.shape[0])
    splits = 0

    budget = [0]

    def advance(level, q, v, y, yd, phi, index, phi_pred):
        """One step at ``h / 2**level``, split on failure; returns the state and the law
        that ran last (its flags describe the end state)."""
        nonlocal splits
        st = steppers.get(level)
        if st is None:
            st = steppers[level] = _Stepper(system, h / 2**level, tolerance, scale_step_s=h)
        before = st.iterations
        try:
            return (*st.step(q, v, y, yd, phi, phi_pred), st.law)
        except _NoConvergence as exc:
            budget[0] += st.iterations - before
            if level >= _MAX_SPLIT_DEPTH or budget[0] > _STEP_ITERATION_BUDGET:
                raise ConvergenceError(
                    f"contact Newton did not converge at step {index + 1} (t = "
                    f"{(index + 1) * h:.6g} s) with the step split up to {2**level} times "
                    f"({budget[0]} iterations): scaled residual {exc.args[0]:.3g}; try a "
                    "smaller time_step_s"
                ) from None
        splits += 1
        state = advance(level + 1, q, v, y, yd, phi, index, phi)
        return advance(level + 1, *state[:5], index, state[4])

    failure = None
    stopped = False
    done = n_steps
    for step in range(n_steps):
        # predictor: the contact force extrapolated linearly from the last two steps
        budget[0] = 0
        try:
            q1, v1, y, yd, phi_new, law = advance(0, q, v, y, yd, phi, step,
                                                  2.0 * phi - phi_old)
        except ConvergenceError as exc:
            if not partial:
                raise
            failure, done = str(exc), step
            break
        phi_old, phi = phi, phi_new
        acc[step] = out @ ((v1 - v) / h)
        q, v = q1, v1
        disp[step + 1], vel[step + 1] = out @ q, out @ v
        en[step + 1] = energy(system, q, v, y[:n_p])
        stick[step + 1] = c.weight_m @ law.stick / wsum
        sep[step + 1] = c.weight_m @ law.lifted / wsum
        if not np.all(np.isfinite(q1)):
            raise ConvergenceError(f"the state became non-finite at step {step + 1}")
        if progress is not None:
            progress(step + 1, n_steps)
        if stop_at_onset and (law.stick.any() or law.lifted.any()):
            stopped, done = True, step + 1
            break
    if done < n_steps:  # the history up to the failing step, or to the onset
        disp, vel, en = disp[:done + 1], vel[:done + 1], en[:done + 1]
        stick, sep, acc = stick[:done + 1], sep[:done + 1], acc[:done]
    return TimeHistory(
        time_s=np.arange(done + 1) * h, displacement=disp, velocity=vel, acceleration=acc,
        energy=en, stick_fraction=stick, separation_fraction=sep, failure=failure,
        newton_iterations=sum(st.iterations for st in steppers.values()),
        factorisations=sum(st.factorisations for st in steppers.values()), state=(q, v),
        time_step_s=h, split_steps=splits,
        timings_s={"integrate_s": time.perf_counter() - t_start}, stopped_at_onset=stopped,
    )


def growth_rate(time_s: np.ndarray, energy: np.ndarray, end: int | None = None
                ) -> tuple[float | None, tuple[float, float]]:
    """Growth rate (1/s) of a linear response from its energy: half the least-squares slope
    of ``log energy`` over the second half of ``[0, end]`` (default: the whole run), and
    that window. In the linear phase the energy is a sum of ``exp(2 Re(lambda) t)`` terms
    (times oscillations at the roots' frequency differences), so the rate tends to the
    largest real part; the second half lets the faster-decaying roots die out. None with
    fewer than 20 samples.
    """
    end = len(time_s) - 1 if end is None else int(end)
    lo = end // 2
    t, e = np.asarray(time_s)[lo:end + 1], np.asarray(energy)[lo:end + 1]
    ok = e > 0
    if ok.sum() < 20:
        return None, (float(time_s[lo]), float(time_s[end]))
    slope = np.polyfit(t[ok], np.log(e[ok]), 1)[0]
    return float(0.5 * slope), (float(t[0]), float(t[-1]))
