"""An inclined elastic lip on a moving belt: the oblique-holder mechanism with closed-form
flutter and divergence boundaries (the oracle of issue 14).

Why this module: the FE model finds friction mode coupling in the chatter band only when the
blade holder is tilted from the glass normal (``holder_tilt_deg``, ``fem.operating``), and
none at the square holder. This is the smallest model with the same ingredients (a head on
its supports, an elastic lip at a lean, a penalty contact with Coulomb friction along a glass
whose normal is turned in the head's frame) whose stability boundaries are known exactly, so
that the FE code path (``fem.assembly.contact_rows`` / ``contact_matrices``, ``fem.cea``) can
be checked against them to rounding, and so that the formulas say *why* the tilt matters.

The model (per metre of blade, SI; the head's (section's) frame: ``y`` lateral, the forward
stroke's direction of motion, ``z`` up along the holder)

* a head of mass ``m`` on support springs ``K_H = [[k_y, k_yz], [k_yz, k_z]]`` (the holder,
  levers and vertebrae; ``k_yz = 0``: supports along the holder's axes);
* a massless elastic lip clamped in the head, root to tip ``l (sin theta, -cos theta)``
  (``theta`` = ``lean_rad``, signed like ``fem.preload``'s attack angle: positive when the tip
  is at ``+y`` of the root), axial stiffness ``k_a`` and bending stiffness ``k_b`` at the tip
  (the tip is pinned on the belt, free to rotate): compliance
  ``C = a a^T / k_a + b b^T / k_b`` with the axis ``a = (-sin theta, cos theta)`` and
  ``b = (cos theta, sin theta)``;
* the belt: normal ``n = (sin gamma, cos gamma)`` (pushing on the lip; ``gamma`` =
  ``belt_tilt_rad`` = ``OperatingPoint.glass_tilt_rad`` = ``-holder_tilt``), sliding direction
  ``e = (cos gamma, -sin gamma)``, exactly ``fem.assembly.ContactLine``'s ``normal_yz`` and
  ``(n_z, -n_y)``; penalty ``k_c`` along ``n``, Coulomb friction ``s mu N`` along ``e``
  (``s`` = ``sliding_sign``, ``fem.assembly``'s convention: the pipeline passes ``-stroke``,
  so ``s = -1`` when the blade moves along ``+y``). The linearised contact force increment on
  the tip is ``-k_c (n + s mu e) n^T v`` (``v`` the tip's displacement), as
  ``fem.assembly.contact_matrices`` writes it.

Exact condensation of the massless tip
    Head ``m u'' + K_H u + K_L (u - v) = 0``, tip ``K_L (v - u) + k_c f n^T v = 0`` with
    ``f = n + s mu e`` and ``K_L = C^-1``. Eliminating ``v`` (Sherman-Morrison) gives

        K_eff(mu) = K_H + kappa(mu) (n + s mu e) n^T,
        kappa(mu) = k_c / D(mu),   D(mu) = 1 + k_c (c_nn + s mu c_ne),

    with ``c_nn = n^T C n = cos^2 psi / k_a + sin^2 psi / k_b`` and
    ``c_ne = n^T C e = sin psi cos psi (1/k_b - 1/k_a)``, ``psi = theta + gamma`` the lip's
    lean from the glass normal (the tip lies ``l sin psi`` along ``e`` from the root's foot).
    The head sees the belt through one rank-one spring along ``n`` whose stiffness depends on
    ``mu``: **the lean enters only through kappa(mu)** (the series spring of lip and contact,
    stiffened or softened by friction). ``D = 0`` is the lip's own sprag,
    ``1 + k (C_zz + s mu C_zy) = 0`` of ``fem.sprag`` at ``gamma = 0``.

In the glass frame (``k_ee = e^T K_H e``, ``k_en = e^T K_H n``, ``k_nn = n^T K_H n``)
``K_eff = [[k_ee, k_en + s mu kappa], [k_en, k_nn + kappa]]`` and ``omega^2`` solves
``m^2 w^2 - m tr w + det = 0`` with

    tr   = k_ee + k_nn + kappa,
    det  = det K_H + kappa (k_ee - s mu k_en),
    disc = tr^2 - 4 det = (k_nn + kappa - k_ee)^2 + 4 k_en (k_en + s mu kappa).

Divergence (a root ``omega^2`` through zero or through infinity)
    ``det`` changes sign where ``Q(mu) = D det = det K_H D(mu) + k_c (k_ee - s mu k_en)``
    (linear in mu) vanishes, or through the pole ``D(mu) = 0`` (the tip's sprag). With
    ``d0 = 1 + k_c c_nn`` and ``d1 = s k_c c_ne`` (``D = d0 + d1 mu``):

        mu_sprag = -d0 / d1,      mu_Q = -(det K_H d0 + k_c k_ee) / (det K_H d1 - s k_c k_en),

    and the divergence boundary is the smallest positive of the two. A stiff contact and an
    inextensible lip sprag at ``mu = |tan psi|`` (Spurr's strut), only a lip *leading* into
    the sliding (``s sin 2 psi < 0``, then ``d1 < 0``) has a pole; a trailing lip's kappa
    falls with mu.

Flutter (the two ``omega^2`` merge into a complex pair)
    ``disc < 0``; times ``D^2 > 0`` it is the quadratic ``P(mu) = p2 mu^2 + p1 mu + p0 < 0``
    with ``delta = k_nn - k_ee``:

        p2 = (delta^2 + 4 k_en^2) d1^2 + 4 s k_c k_en d1,
        p1 = 2 delta d1 (delta d0 + k_c) + 8 k_en^2 d0 d1 + 4 s k_c k_en d0,
        p0 = (delta d0 + k_c)^2 + 4 k_en^2 d0^2,

    the flutter boundary is its smallest positive root (where ``P`` turns negative, before the
    pole). With mass-proportional damping ``C = alpha M`` each ``w`` gives
    ``lambda^2 + alpha lambda + w = 0``, unstable when ``Im(w)^2 > alpha^2 Re(w)``, i.e.
    ``-disc > 2 m alpha^2 tr``; times ``D^2`` still a quadratic,
    ``P_alpha = P + 2 m alpha^2 D (sigma D + k_c)`` with ``sigma = k_ee + k_nn``:
    ``p2 += 2 m alpha^2 sigma d1^2``, ``p1 += 2 m alpha^2 (2 sigma d0 d1 + k_c d1)``,
    ``p0 += 2 m alpha^2 (sigma d0^2 + k_c d0)``. The onset frequency (both cases) is
    ``sqrt(tr / 2m) / 2 pi`` at the boundary.

What the formulas say
    * ``k_en = 0`` (the glass normal a principal direction of the support: a square holder,
      ``gamma = 0``, with supports along its axes) makes ``P = (delta D + k_c)^2``, a perfect
      square: the two frequencies may cross but never merge (``K_eff`` is triangular in the
      glass frame), whatever the lean and the friction. The lean alone cannot make flutter;
      it can only sprag (a leading lip) or move ``kappa``.
    * Flutter needs ``4 s mu kappa k_en < -(delta + kappa)^2 - 4 k_en^2``: ``s k_en < 0``. With
      supports along the holder's axes ``k_en = (k_y - k_z) sin gamma cos gamma``, so the
      destabilising tilt has the sign of ``s (k_z - k_y)``: for a head stiffer laterally than
      vertically, the belt normal turned against the friction force on the tip (``gamma`` of
      the sign of ``-s``; ``holder_tilt_deg`` of the sign of ``s``: the holder's top leaning
      back, against the blade's motion). The opposite tilt never flutters; with a head
      softer laterally than vertically the roles swap, and the tilt that does not flutter
      can diverge through ``Q = 0`` (friction's push along the tilted belt changing the gap).
      The lean does not enter this sign rule (``kappa > 0`` below the sprag).
    * The lean sets ``kappa(mu)``: the threshold is lowest where ``kappa`` tunes the normal
      branch onto the lateral one (``k_nn + kappa ~ k_ee``); a trailing lip
      (``s sin psi > 0``, the tip behind the root; ``d1 > 0``) softens ``kappa`` as mu grows,
      a leading one stiffens it up to its sprag. ``psi = 0`` (the lip square to the belt)
      makes ``kappa`` independent of mu.

The FE code path (:func:`fe_system`): the same head and tip as a 4-DOF structure
(:class:`PointStructure`, a point operator uniform along a 1 m line, so that
``fem.assembly.contact_rows`` integrates the per-metre contact over its Gauss stations), its
contact and friction from ``fem.assembly.contact_rows`` and ``contact_matrices`` unchanged;
:func:`condense_massless_dofs` eliminates the massless tip numerically (a Schur complement:
no library does it for unsymmetric dense blocks) for ``fem.cea.complex_modes_projected``,
and ``fem.cea.complex_modes_full`` solves the uncondensed pencil with its massless rows.
``tests/test_fem_lip_on_belt.py`` checks both against the closed forms.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from chatter import InvalidParameter
from fem.assembly import ContactLine, ContactTerms, contact_matrices, contact_rows
from fem.cea import ComplexModes, complex_modes_full, complex_modes_projected
from fem.extrusion import LineMatrices, line_matrices
from fem.geometry import SectionGeometry
from fem.materials import RUBBER, VERTEBRA_STEEL
from fem.parameters import check_range
from fem.real_modes import real_modes

__all__ = [
    "LipBoundaries",
    "LipOnBelt",
    "PointStructure",
    "baseline_like",
    "condense_massless_dofs",
    "contact_compliances",
    "divergence_polynomial",
    "effective_contact_stiffness_n_m2",
    "effective_stiffness",
    "fe_modes_full",
    "fe_modes_projected",
    "fe_system",
    "fe_system_in_mu",
    "flutter_polynomial",
    "lip_stiffness_n_m2",
    "onset_frequency_hz",
    "section_head_mass_kg_m",
    "stability_boundaries",
    "support_in_glass_frame",
    "vertebra_wave_stiffness_n_m2",
]

#: Largest accepted |lean| and |belt tilt| (rad): beyond it the lip lies on the belt.
MAX_ANGLE_RAD = 1.4
#: Timoshenko shear coefficient of a rectangular section.
SHEAR_COEFFICIENT = 5.0 / 6.0


@dataclass(frozen=True)
class LipOnBelt:
    """The minimal model's parameters (per metre of blade, SI; module docstring).

    ``sliding_sign`` is ``fem.assembly``'s: the friction force on the tip is ``s mu N`` along
    the belt's sliding direction ``e`` (``-stroke`` in the pipeline).
    """

    head_mass_kg_m: float
    support_y_n_m2: float
    support_z_n_m2: float
    lip_axial_n_m2: float
    lip_bending_n_m2: float
    lean_rad: float
    contact_n_m2: float
    belt_tilt_rad: float
    sliding_sign: int
    support_yz_n_m2: float = 0.0

    def __post_init__(self) -> None:
        check_range("head_mass_kg_m", self.head_mass_kg_m, 1e-9, 1e6, "kg/m")
        for name in ("support_y_n_m2", "support_z_n_m2"):
            check_range(name, getattr(self, name), 0.0, 1e15, "N/m2")
        for name in ("lip_axial_n_m2", "lip_bending_n_m2", "contact_n_m2"):
            check_range(name, getattr(self, name), 1e-9, 1e30, "N/m2")
        check_range("support_yz_n_m2", self.support_yz_n_m2, -1e15, 1e15, "N/m2")
        for name in ("lean_rad", "belt_tilt_rad"):
            check_range(name, getattr(self, name), -MAX_ANGLE_RAD, MAX_ANGLE_RAD, "rad")
        if self.sliding_sign not in (1, -1):
            raise InvalidParameter(
                f"sliding_sign: accepted values are 1 and -1, got {self.sliding_sign!r}"
            )
        ky, kz, kyz = self.support_y_n_m2, self.support_z_n_m2, self.support_yz_n_m2
        if kyz * kyz > ky * kz:
            raise InvalidParameter(
                "support_yz_n_m2: the support must be positive semi-definite, "
                f"|k_yz| <= sqrt(k_y k_z) = {math.sqrt(ky * kz):g}, got {kyz:g}"
            )
        k_ee, _, _ = support_in_glass_frame(self)
        if not k_ee > 0:
            raise InvalidParameter(
                "support_y_n_m2: the head needs a support along the belt (e^T K_H e > 0), "
                f"got {k_ee:g} N/m2"
            )

    @property
    def support(self) -> np.ndarray:
        """``K_H`` (2 x 2, head frame ``(y, z)``)."""
        return np.array([[self.support_y_n_m2, self.support_yz_n_m2],
                         [self.support_yz_n_m2, self.support_z_n_m2]])

    @property
    def normal(self) -> np.ndarray:
        """The belt normal ``n`` (pushing on the lip) in the head frame."""
        g = self.belt_tilt_rad
        return np.array([math.sin(g), math.cos(g)])

    @property
    def sliding_direction(self) -> np.ndarray:
        """The belt's sliding direction ``e = (n_z, -n_y)``."""
        ny, nz = self.normal
        return np.array([nz, -ny])

    @property
    def lip_compliance(self) -> np.ndarray:
        """``C = a a^T / k_a + b b^T / k_b`` (m per N/m), head frame."""
        t = self.lean_rad
        a = np.array([-math.sin(t), math.cos(t)])
        b = np.array([math.cos(t), math.sin(t)])
        return np.outer(a, a) / self.lip_axial_n_m2 + np.outer(b, b) / self.lip_bending_n_m2

    @property
    def lean_from_normal_rad(self) -> float:
        """``psi = theta + gamma``: the lip's lean from the belt normal."""
        return self.lean_rad + self.belt_tilt_rad


@dataclass(frozen=True)
class LipBoundaries:
    """The closed-form stability boundaries in mu of one model (``inf``: none at mu > 0).

    ``flutter``: onset of mode coupling (``P_alpha`` turns negative), ``flutter_end``: where
    it restabilises (``inf`` if it does not before the sprag); ``sprag``: the pole
    ``D(mu) = 0``; ``head_divergence``: the root of ``Q`` (before the pole);
    ``flutter_frequency_hz``: ``sqrt(tr / 2m) / 2 pi`` at the flutter onset (nan without).
    """

    flutter: float
    flutter_end: float
    sprag: float
    head_divergence: float
    flutter_frequency_hz: float

    @property
    def divergence(self) -> float:
        """The first static instability: the smaller of ``sprag`` and ``head_divergence``."""
        return min(self.sprag, self.head_divergence)

    @property
    def critical(self) -> float:
        """The first instability of any kind."""
        return min(self.flutter, self.divergence)

    @property
    def kind(self) -> str:
        """``"flutter"``, ``"divergence"`` (whichever comes first) or ``"none"``."""
        if not math.isfinite(self.critical):
            return "none"
        return "flutter" if self.flutter < self.divergence else "divergence"


# --------------------------------------------------------------------------- closed forms
def support_in_glass_frame(model: LipOnBelt) -> tuple[float, float, float]:
    """``(k_ee, k_en, k_nn)``: the support ``K_H`` in the belt's frame."""
    K, n, e = model.support, model.normal, model.sliding_direction
    return float(e @ K @ e), float(e @ K @ n), float(n @ K @ n)


def contact_compliances(model: LipOnBelt) -> tuple[float, float]:
    """``(c_nn, c_ne)``: the lip's compliance along the normal, and normal-to-sliding."""
    psi = model.lean_from_normal_rad
    ka, kb = model.lip_axial_n_m2, model.lip_bending_n_m2
    c_nn = math.cos(psi) ** 2 / ka + math.sin(psi) ** 2 / kb
    c_ne = math.sin(psi) * math.cos(psi) * (1.0 / kb - 1.0 / ka)
    return c_nn, c_ne


def _d0_d1(model: LipOnBelt) -> tuple[float, float]:
    """``D(mu) = d0 + d1 mu`` (module docstring)."""
    c_nn, c_ne = contact_compliances(model)
    kc = model.contact_n_m2
    return 1.0 + kc * c_nn, model.sliding_sign * kc * c_ne


def effective_contact_stiffness_n_m2(model: LipOnBelt, mu: float) -> float:
    """``kappa(mu) = k_c / D(mu)``: lip and contact in series, as the head sees them."""
    d0, d1 = _d0_d1(model)
    return model.contact_n_m2 / (d0 + d1 * mu)


def effective_stiffness(model: LipOnBelt, mu: float) -> np.ndarray:
    """``K_eff(mu) = K_H + kappa(mu) (n + s mu e) n^T`` (2 x 2, head frame, unsymmetric)."""
    n, e = model.normal, model.sliding_direction
    kappa = effective_contact_stiffness_n_m2(model, mu)
    return model.support + kappa * np.outer(n + model.sliding_sign * mu * e, n)


def flutter_polynomial(model: LipOnBelt, damping_1_s: float = 0.0) -> np.polynomial.Polynomial:
    """``P_alpha(mu) = D(mu)^2 (disc + 2 m alpha^2 tr)``: negative where the model flutters.

    ``damping_1_s`` is ``alpha`` of the mass-proportional damping ``C = alpha M``.
    Coefficients as in the module docstring.
    """
    s, kc, m = model.sliding_sign, model.contact_n_m2, model.head_mass_kg_m
    k_ee, k_en, k_nn = support_in_glass_frame(model)
    d0, d1 = _d0_d1(model)
    delta, sigma = k_nn - k_ee, k_ee + k_nn
    p2 = (delta**2 + 4 * k_en**2) * d1**2 + 4 * s * kc * k_en * d1
    p1 = 2 * delta * d1 * (delta * d0 + kc) + 8 * k_en**2 * d0 * d1 + 4 * s * kc * k_en * d0
    p0 = (delta * d0 + kc) ** 2 + 4 * k_en**2 * d0**2
    if damping_1_s:
        g = 2 * m * damping_1_s**2
        p2 += g * sigma * d1**2
        p1 += g * (2 * sigma * d0 * d1 + kc * d1)
        p0 += g * (sigma * d0**2 + kc * d0)
    return np.polynomial.Polynomial([p0, p1, p2])


def divergence_polynomial(model: LipOnBelt) -> tuple[np.polynomial.Polynomial,
                                                     np.polynomial.Polynomial]:
    """``(Q, D)``: ``det K_eff = Q(mu) / D(mu)``, both linear in mu (module docstring)."""
    s, kc = model.sliding_sign, model.contact_n_m2
    k_ee, k_en, k_nn = support_in_glass_frame(model)
    det_h = k_ee * k_nn - k_en**2
    d0, d1 = _d0_d1(model)
    Q = np.polynomial.Polynomial([det_h * d0 + kc * k_ee, det_h * d1 - s * kc * k_en])
    return Q, np.polynomial.Polynomial([d0, d1])


def onset_frequency_hz(model: LipOnBelt, mu: float) -> float:
    """``sqrt(tr K_eff / 2m) / 2 pi``: the merged frequency at a flutter boundary."""
    tr = float(np.trace(effective_stiffness(model, mu)))
    return math.sqrt(tr / (2 * model.head_mass_kg_m)) / (2 * math.pi)


def _linear_root(p: np.polynomial.Polynomial) -> float:
    c0, c1 = (list(p.coef) + [0.0, 0.0])[:2]
    if c1 == 0.0:
        return math.inf
    r = float(-c0 / c1)
    return r if r > 0 else math.inf


def _negative_interval(P: np.polynomial.Polynomial, upper: float) -> tuple[float, float]:
    """The first interval of ``0 < mu < upper`` where the quadratic ``P < 0``.

    ``(inf, inf)`` if there is none. The roots by the quadratic formula (in its cancellation-
    free form); a discriminant below ``1e-12`` of its terms is a double root (the perfect
    square of ``k_en = 0``), at which ``P`` touches zero without turning negative.
    """
    p0, p1, p2 = (float(c) for c in (list(P.coef) + [0.0, 0.0, 0.0])[:3])
    if p2 == 0.0:
        if p1 == 0.0:
            return (0.0, math.inf) if p0 < 0 else (math.inf, math.inf)
        roots = [-p0 / p1]
    else:
        dq = p1 * p1 - 4.0 * p0 * p2
        if dq <= 1e-12 * (p1 * p1 + abs(4.0 * p0 * p2)):
            roots = []
        else:
            q = -0.5 * (p1 + math.copysign(math.sqrt(dq), p1))
            roots = sorted([q / p2, p0 / q])
    cuts = [0.0] + [r for r in roots if 0.0 < r < upper] + [upper]
    for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
        mid = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * lo + 1.0
        if hi > lo and P(mid) < 0:
            return lo, (hi if hi < upper else math.inf)
    return math.inf, math.inf


def stability_boundaries(model: LipOnBelt, damping_1_s: float = 0.0) -> LipBoundaries:
    """The closed-form flutter and divergence boundaries in mu (:class:`LipBoundaries`).

    The flutter interval is sought below the sprag pole only (beyond it the condensed model
    describes a sprung-over lip, not steady sliding).
    """
    check_range("damping_1_s", damping_1_s, 0.0, 1e9, "1/s")
    Q, D = divergence_polynomial(model)
    sprag = _linear_root(D)
    head = _linear_root(Q)
    if head > sprag:  # past the pole the sign change of det is not a new boundary
        head = math.inf
    on, end = _negative_interval(flutter_polynomial(model, damping_1_s), sprag)
    f_hz = onset_frequency_hz(model, on) if math.isfinite(on) else math.nan
    return LipBoundaries(flutter=on, flutter_end=end, sprag=sprag, head_divergence=head,
                         flutter_frequency_hz=f_hz)


# --------------------------------------------------------------------------- parameters
def lip_stiffness_n_m2(youngs_modulus_pa: float, poisson_ratio: float, length_m: float,
                       tip_width_m: float, root_width_m: float | None = None,
                       shear_coefficient: float = SHEAR_COEFFICIENT) -> tuple[float, float]:
    """``(k_a, k_b)`` per metre of blade of a straight lip clamped at its root.

    A plane-strain strip (modulus ``E / (1 - nu^2)``: the lip is a plate along the blade)
    whose width tapers linearly from ``tip_width_m`` to ``root_width_m`` (equal when None):
    axial ``1/k_a = int dx / (E' t)``, bending at the tip with the tip free to rotate
    (Timoshenko: Euler-Bernoulli plus shear) ``1/k_b = int x^2 dx / (E' t^3 / 12) +
    int dx / (kappa_s G t)``, integrated in closed form. Why Timoshenko: the baseline's lip is
    stubby (2.5 mm long, 0.5-1.2 mm wide): shear is 18 % of its bending compliance.
    """
    E = check_range("youngs_modulus_pa", youngs_modulus_pa, 1.0, 1e13, "Pa")
    nu = check_range("poisson_ratio", poisson_ratio, 0.0, 0.4999)
    L = check_range("length_m", length_m, 1e-6, 1.0, "m")
    t0 = check_range("tip_width_m", tip_width_m, 1e-7, 1.0, "m")
    t1 = t0 if root_width_m is None else check_range("root_width_m", root_width_m, 1e-7, 1.0, "m")
    ks = check_range("shear_coefficient", shear_coefficient, 0.1, 1.0)
    Ep, G = E / (1.0 - nu * nu), E / (2.0 * (1.0 + nu))
    beta = (t1 - t0) / t0  # t(x) = t0 (1 + beta x / L), x from the tip
    inv_t = L / t0 * (math.log1p(beta) / beta if beta else 1.0)  # int dx / t
    x2_t3 = L**3 / t0**3 * _taper_moment(beta)  # int x^2 dx / t^3
    k_a = Ep / inv_t
    k_b = 1.0 / (12.0 * x2_t3 / Ep + inv_t / (ks * G))
    return k_a, k_b


def _taper_moment(beta: float) -> float:
    """``int_0^1 u^2 / (1 + beta u)^3 du`` in closed form; the series near ``beta = 0``,
    where the closed form cancels (its numerator is O(beta^3))."""
    if abs(beta) < 0.05:  # 30 terms: the remainder is below 0.05^30
        return sum((-beta) ** k * (k + 1) * (k + 2) / 2 / (k + 3) for k in range(30))
    return (math.log1p(beta) - beta * (2 + 3 * beta) / (2 * (1 + beta) ** 2)) / beta**3


def section_head_mass_kg_m(geometry: SectionGeometry | None = None) -> float:
    """Mass per metre of the section above the lip: shoulder, neck, head and vertebrae.

    From the geometry's rectangles (the vertebrae replace the rubber in their grooves) and
    the densities of ``fem.materials``; the shoulder edge's ridge is left out (0 at the
    baseline). Equals the FE section mesh's mass less the lip's (a test checks it).
    """
    g = SectionGeometry() if geometry is None else geometry
    mm2 = 1e-6
    steel = 2 * (g.vertebra_insert_mm + g.vertebra_outside_mm) * g.vertebra_thickness_mm
    grooves = 2 * g.vertebra_insert_mm * g.vertebra_thickness_mm
    rubber = (g.shoulder_width_mm * g.shoulder_height_mm
              + g.design.neck_width_mm * g.design.neck_height_mm
              + g.head_width_mm * g.head_height_mm - grooves)
    return (rubber * RUBBER.density_kg_m3 + steel * VERTEBRA_STEEL.density_kg_m3) * mm2


def vertebra_wave_stiffness_n_m2(half_wavelength_m: float,
                                 geometry: SectionGeometry | None = None) -> tuple[float, float]:
    """``(k_y, k_z)``: the vertebrae's bending stiffness per metre for one bending wave.

    A uniform blade bending in a wave ``sin(pi x / l)`` along its length is, per metre, a head
    on springs ``EI (pi / l)^4`` laterally and vertically (mass and stiffness per metre of a
    sine wave share the factor 1/2). The two steel strips are taken to bend each about its
    own axis: the rubber head (shear modulus 2.4 MPa) cannot carry the shear flow that would
    make them act as one section for waves shorter than about 1 m (partial-interaction
    parameter ~7 1/m against pi / l = 31 1/m at l = 0.1 m). The rubber's own bending is
    negligible (E 7.1 MPa against 206 GPa).
    """
    lw = check_range("half_wavelength_m", half_wavelength_m, 1e-3, 10.0, "m")
    g = SectionGeometry() if geometry is None else geometry
    w = (g.vertebra_insert_mm + g.vertebra_outside_mm) * 1e-3  # strip width, along y
    t = g.vertebra_thickness_mm * 1e-3  # strip thickness, along z
    E = VERTEBRA_STEEL.youngs_modulus_pa
    q = (math.pi / lw) ** 4
    return E * 2 * t * w**3 / 12 * q, E * 2 * w * t**3 / 12 * q


def baseline_like(*, lean_rad: float = math.radians(-12.6), belt_tilt_rad: float = 0.0,
                  sliding_sign: int = -1, half_wavelength_m: float = 0.1,
                  geometry: SectionGeometry | None = None) -> LipOnBelt:
    """A parameter set in the baseline's physical range.

    * head: the baseline section's mass above the lip (:func:`section_head_mass_kg_m`,
      0.0514 kg/m), on the vertebrae's bending for a wave of half-wavelength
      ``half_wavelength_m`` (:func:`vertebra_wave_stiffness_n_m2`; 0.1 m, about the claw
      spacing: k_y 4.7e5, k_z 6.1e4 N/m2, 481 / 173 Hz with the head's mass);
    * lip: the geometry's 2.5 mm, tapered 0.5 -> 1.2 mm, rubber E 7.1 MPa, nu 0.49
      (:func:`lip_stiffness_n_m2`: k_a 3.0e6, k_b 1.15e5 N/m2), leaning like the FE
      baseline's preloaded lip (``fem.preload.solve_preload``'s attack angle at mu 0.9, 10 N,
      default fidelity: -12.55 deg, 18 Dec; an input, to re-read when the FE preload
      changes; trailing on the forward stroke, ``sliding_sign = -1``): kappa(0) = 1.36e6 N/m2;
    * contact: the FE's penalty law over the tip's width
      (``fem.preload.PENALTY_FACTOR * E / PENALTY_LENGTH_M * 0.5 mm``, 3.6e9 N/m2: stiff
      against the lip, so kappa is the lip's).

    The supports are an interpretation (one wave of a uniform blade, no levers), so the
    model's coupled frequencies are the section's (hundreds of Hz), not the FE assembly's
    chatter band, whose modes carry the levers' and arm's mass.
    """
    from fem.preload import PENALTY_FACTOR, PENALTY_LENGTH_M

    g = SectionGeometry() if geometry is None else geometry
    k_a, k_b = lip_stiffness_n_m2(RUBBER.youngs_modulus_pa, RUBBER.poisson_ratio,
                                  g.lip_length_mm * 1e-3, g.lip_tip_width_mm * 1e-3,
                                  g.lip_root_width_mm * 1e-3)
    k_y, k_z = vertebra_wave_stiffness_n_m2(half_wavelength_m, g)
    k_c = PENALTY_FACTOR * RUBBER.youngs_modulus_pa / PENALTY_LENGTH_M * g.lip_tip_width_mm * 1e-3
    return LipOnBelt(head_mass_kg_m=section_head_mass_kg_m(g), support_y_n_m2=k_y,
                     support_z_n_m2=k_z, lip_axial_n_m2=k_a, lip_bending_n_m2=k_b,
                     lean_rad=lean_rad, contact_n_m2=k_c, belt_tilt_rad=belt_tilt_rad,
                     sliding_sign=sliding_sign)


# --------------------------------------------------------------------------- the FE path
#: The 4 DOFs of :func:`fe_system`: head (y, z), tip (y, z).
HEAD_DOFS = np.array([0, 1])
TIP_DOFS = np.array([2, 3])
#: Section-DOF numbering of :class:`PointStructure`, node-major ``(x, y, z)`` like the FE
#: section: the head node's DOFs 0-2, the tip node's 3-5 (the axial ones carry nothing).
TIP_SECTION_Y, TIP_SECTION_Z = 4, 5


@dataclass(frozen=True)
class PointStructure:
    """A structure that is the same at every station of a 1 m line (per metre of blade).

    What ``fem.assembly.contact_rows`` needs of a blade: ``line`` (for its Gauss stations)
    and ``point_operator(x_m, section_dofs)``, the displacement of section DOFs at stations
    ``x_m`` as rows over the structure's DOFs; here uniform along the line.
    ``section_to_dofs[i]`` maps section DOF ``i`` to the structure's DOFs.
    """

    line: LineMatrices
    section_to_dofs: np.ndarray

    def point_operator(self, x_m: np.ndarray, section_dofs: np.ndarray) -> sp.csr_matrix:
        ones = np.ones((np.size(x_m), 1))
        return sp.kron(ones, self.section_to_dofs[np.asarray(section_dofs)], format="csr")


def _point_structure() -> PointStructure:
    S = np.zeros((6, 4))
    S[1, 0] = S[2, 1] = 1.0  # head y, z
    S[TIP_SECTION_Y, 2] = S[TIP_SECTION_Z, 3] = 1.0  # tip y, z
    return PointStructure(line=line_matrices(0.0, 1.0, 1), section_to_dofs=S)


def fe_system(model: LipOnBelt, mu: float, damping_1_s: float = 0.0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(M, C, K)`` of the head and the massless tip (4 DOFs, :data:`HEAD_DOFS`,
    :data:`TIP_DOFS`) with the contact from ``fem.assembly``'s own operators.

    The structure: ``K_H`` on the head, the lip ``K_L = C^-1`` between head and tip; the
    contact: a ``ContactLine`` with the belt normal and ``contact_rows`` /
    ``contact_matrices`` (penalty ``k_c`` per metre, friction ``mu``, the sliding sign; no
    friction-velocity slope, no transverse damping). ``C = alpha M`` (zero on the tip).
    """
    check_range("friction_coefficient", mu, 0.0, 1e3)
    KL = np.linalg.inv(model.lip_compliance)
    K = np.zeros((4, 4))
    h, t = np.ix_(HEAD_DOFS, HEAD_DOFS), np.ix_(TIP_DOFS, TIP_DOFS)
    K[h] += model.support + KL
    K[t] += KL
    K[np.ix_(HEAD_DOFS, TIP_DOFS)] -= KL
    K[np.ix_(TIP_DOFS, HEAD_DOFS)] -= KL
    n = tuple(float(x) for x in model.normal)
    line = ContactLine(dofs_z=np.array([TIP_SECTION_Z]), dofs_y=np.array([TIP_SECTION_Y]),
                       stiffness_n_m2=np.array([model.contact_n_m2]),
                       force_n_m=np.array([1.0]), normal_yz=n, force_direction_yz=n)
    rows = contact_rows(_point_structure(), line, None, lambda S, part: sp.csr_matrix(S))
    terms = ContactTerms(k=rows.k, N=rows.N, mu=np.full_like(rows.k, mu),
                         slope_s_m=np.zeros_like(rows.k),
                         normal_damping_n_s_m2=np.zeros_like(rows.k))
    Kc, Kf, Cc = contact_matrices(rows, terms, sliding_sign=model.sliding_sign,
                                  speed_m_s=np.ones_like(rows.k), transverse_damping=False)
    K = K + Kc.toarray() + Kf.toarray()
    M = np.zeros((4, 4))
    M[h] = model.head_mass_kg_m * np.eye(2)
    C = damping_1_s * M + Cc.toarray()
    return M, C, K


def condense_massless_dofs(M: np.ndarray, C: np.ndarray, K: np.ndarray,
                           massless: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact static condensation of DOFs without mass and damping (dense, unsymmetric K).

    ``K_rr - K_rm K_mm^-1 K_mr`` on the retained DOFs ``r``; refused when ``M`` or ``C`` has
    entries on the massless DOFs (the elimination would then depend on the eigenvalue).
    """
    M, C, K = (np.asarray(a, dtype=float) for a in (M, C, K))
    m = np.asarray(massless)
    r = np.setdiff1d(np.arange(K.shape[0]), m)
    for name, A in (("M", M), ("C", C)):
        if np.any(A[m, :]) or np.any(A[:, m]):
            raise InvalidParameter(f"{name}: has entries on the DOFs to condense {m.tolist()}")
    Krm, Kmr, Kmm = K[np.ix_(r, m)], K[np.ix_(m, r)], K[np.ix_(m, m)]
    Kc = K[np.ix_(r, r)] - Krm @ np.linalg.solve(Kmm, Kmr)
    return M[np.ix_(r, r)], C[np.ix_(r, r)], Kc


def fe_system_in_mu(model: LipOnBelt, damping_1_s: float = 0.0
                    ) -> Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``mu -> (M, C, K)`` of :func:`fe_system`, assembled once at mu = 0 and 1.

    ``contact_matrices`` is linear in mu (its friction stiffness is ``s mu k e gap^T``), so
    ``K(mu) = K(0) + mu (K(1) - K(0))`` exactly; a bisection then costs no reassembly.
    """
    M, C, K0 = fe_system(model, 0.0, damping_1_s)
    dK = fe_system(model, 1.0, damping_1_s)[2] - K0
    return lambda mu: (M, C, K0 + mu * dK)


#: Band of the FE path's mode lists (Hz): wide enough for every root of the model.
FE_BAND_HZ = (0.0, 1e5)


def fe_modes_projected(model: LipOnBelt, damping_1_s: float = 0.0
                       ) -> Callable[[float], ComplexModes]:
    """``mu -> ComplexModes`` by ``fem.cea.complex_modes_projected``: the FE system with its
    tip condensed exactly, on the real modes of its frictionless (mu = 0, symmetric) part.

    Reports real roots (``max_real_root``): the path for divergence as well as flutter.
    """
    system = fe_system_in_mu(model, damping_1_s)
    Mh, _, Kh = condense_massless_dofs(*system(0.0), TIP_DOFS)
    basis = real_modes(0.5 * (Kh + Kh.T), Mh, n_modes=2)

    def modes_at(mu: float) -> ComplexModes:
        Mh, Ch, Kh = condense_massless_dofs(*system(mu), TIP_DOFS)
        return complex_modes_projected(Mh, Ch if damping_1_s else None, Kh, basis,
                                       band_hz=FE_BAND_HZ)

    return modes_at


def fe_modes_full(model: LipOnBelt, near_hz: float, damping_1_s: float = 0.0
                  ) -> Callable[[float], ComplexModes]:
    """``mu -> ComplexModes`` by ``fem.cea.complex_modes_full`` on the uncondensed pencil
    (the tip's rows massless): the two roots nearest ``near_hz``. It drops real roots, so
    it sees flutter only.
    """
    system = fe_system_in_mu(model, damping_1_s)

    def modes_at(mu: float) -> ComplexModes:
        M, C, K = system(mu)
        return complex_modes_full(M, C if damping_1_s else None, K, near_hz=near_hz, n=2)

    return modes_at
