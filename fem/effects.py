"""The effect library: physical effects the base FE model leaves out, each with one strength.

Why a library: the reconciliation workflow (``studies/reconcile``, issue 7) tests which
missing physics the measurements support. Each effect is a *nested* extension of the model:
one ``strength`` in a documented bounded range ``[0, max]``, with a physical meaning and a
unit, and strength 0 is the base model exactly (an effect of strength 0 is never applied: the
base code path runs unchanged). Sources and assumptions: docs/model-card.md, "Effect library".

``water_film`` (wet glass only; no effect on dry glass)
    strength = share ``phi`` of the normal load carried by the water film (hydrodynamic
    lift), 0-0.9. The asperity contact carries ``(1 - phi) N``, so the friction force and its
    velocity slope are ``(1 - phi)`` times the dry-contact ones (also in the preload: the lip
    leans less). The film thickness follows from the load it carries (inclined-slider
    lubrication, ``h = b sqrt(6 K eta V / (phi q))``); a normal approach squeezes the film:
    viscous normal damping ``eta b^3 / h^3`` per metre at the contact rows; and the film's
    normal stiffness ``2 phi q / h`` is in series with the rubber's contact stiffness on the
    wetted share.
``stribeck``
    strength = friction excess ``mu_s - mu_k`` of the falling friction curve
    ``mu(V) = mu_k + (mu_s - mu_k) exp(-V / V_s)``, 0-1.5 (dimensionless). The curve is
    anchored at the operating point's coefficient at mid-blade speed (the preload keeps it);
    along the blade the coefficient and the slope ``dmu/dV`` follow the curve at the local
    sliding speed ``V = omega (arm + x)``, and the slope enters the CEA's friction-damping
    term ``N dmu/dV``: negative damping, larger at low speed.
``viscoelastic``
    strength = storage-modulus rise per decade of frequency ``r`` of the rubber, 0-0.5
    (fraction). Power law (fractional-derivative) modulus ``E'(f) = E0 (f / f_ref)^n``,
    ``n = log10(1 + r)``, loss ``tan(n pi / 2)`` (the power law's constant phase), above the
    quasi-static reference ``f_ref = 1 Hz`` at which ``E0`` holds (the preload is static).
    Hysteretic (complex) stiffness at each root's frequency: each root is iterated on its
    own frequency (:func:`complex_modes_frequency_dependent`, full-solve confirmation).
``curved_glass``
    strength = curvature mismatch ``kappa`` (1/m) between the screen along the blade and the
    blade, 0-1 1/m (screen more convex than the blade's free shape). The vertebrae (a free
    beam of the section's bending stiffness) on the rubber foundation (the preload's secant
    stiffness) are pressed by the uniform line load onto the curved glass, with lift-off: the
    contact load per unit length becomes ``q(x)`` instead of uniform
    (:func:`curved_glass_line_load`); the contact forces scale with ``q(x) / q0``.
``rubber_temperature``
    strength = steady temperature rise ``dT`` (K) of the lip at the reference frictional
    power (mu 0.9, 10 N, 1.8 rad/s), 0-40 K; at other operating points the rise scales with
    the friction power ``mu F omega``. The rubber's modulus (preload and dynamics) falls by the
    WLF time-temperature shift of a 10 %-per-decade rubber: ``a_T^n_T``.

Validation: :class:`Effects` refuses an unknown name or a strength out of range with one
line naming the effect and its accepted range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from chatter import InvalidParameter
from fem import layout as L
from fem.materials import RUBBER, VERTEBRA_STEEL
from fem.parameters import check_range

if TYPE_CHECKING:  # pragma: no cover
    from fem.assembly import Assembly, ContactTerms
    from fem.blade import Blade
    from fem.cea import ComplexModes
    from fem.operating import OperatingPoint
    from fem.preload import Preload
    from fem.real_modes import RealModes
    from fem.section_mesh import SectionMesh


@dataclass(frozen=True)
class EffectInfo:
    """What one effect is: range, unit, meaning, where it shows, and its source."""

    name: str
    max_strength: float
    unit: str
    description: str
    signature: str


LIBRARY: dict[str, EffectInfo] = {
    e.name: e
    for e in (
        EffectInfo(
            "water_film", 0.9, "share of the normal load carried by the water film",
            "water film on wet glass: lower effective friction, squeeze-film damping and film "
            "compliance at the contact",
            "wet rows only; weaker chatter (friction and its slope scaled by 1 - phi)",
        ),
        EffectInfo(
            "stribeck", 1.5, "friction excess mu_s - mu_k (dimensionless)",
            "Stribeck falling friction-velocity curve: negative slope damping at the contact",
            "both glasses; more unstable at low speed (slope -(mu_s-mu_k)/V_s exp(-V/V_s))",
        ),
        EffectInfo(
            "viscoelastic", 0.5, "rubber storage-modulus rise per decade of frequency",
            "rubber viscoelasticity: power-law modulus rising with frequency, with loss",
            "every rubber-dominated frequency up, more at higher frequency; more damping",
        ),
        EffectInfo(
            "curved_glass", 1.0, "curvature mismatch screen - blade along the blade, 1/m",
            "curved windscreen: the vertebrae conform and the line load is redistributed",
            "blade ends lift off, the load piles up inboard of them; more at low arm force",
        ),
        EffectInfo(
            "rubber_temperature", 40.0, "lip temperature rise at mu 0.9, 10 N, 1.8 rad/s, K",
            "frictional heating of the rubber: the modulus falls (WLF shift)",
            "rubber softens with friction x force x speed: dry, fast, heavy rows most",
        ),
    )
}


def accepted_ranges() -> str:
    return ", ".join(f"{e.name} (0 to {e.max_strength:g})" for e in LIBRARY.values())


@dataclass(frozen=True)
class Effects:
    """Validated effect strengths (0 = the effect is off). Build with :func:`check_effects`."""

    water_film: float = 0.0
    stribeck: float = 0.0
    viscoelastic: float = 0.0
    curved_glass: float = 0.0
    rubber_temperature: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            info = LIBRARY[f.name]
            value = getattr(self, f.name)
            try:
                x = check_range(f"effects.{f.name}", value, 0.0, info.max_strength)
            except InvalidParameter as exc:
                raise InvalidParameter(f"{exc} ({info.unit})") from None
            object.__setattr__(self, f.name, x)

    @property
    def active(self) -> dict[str, float]:
        """The effects switched on (strength > 0), by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name)}

    def __bool__(self) -> bool:
        return bool(self.active)


NO_EFFECTS = Effects()


def check_effects(effects: Mapping[str, Any] | Effects | None) -> Effects:
    """Effects from a mapping ``name -> strength``; unknown names or bad values raise."""
    if effects is None:
        return NO_EFFECTS
    if isinstance(effects, Effects):
        return effects
    if not isinstance(effects, Mapping):
        raise InvalidParameter(
            f"effects: expected a mapping name -> strength, got {type(effects).__name__}; "
            f"accepted: {accepted_ranges()}"
        )
    unknown = sorted(set(effects) - set(LIBRARY))
    if unknown:
        raise InvalidParameter(
            f"effects: unknown effect {unknown[0]!r}; accepted: {accepted_ranges()}"
        )
    return Effects(**{k: v for k, v in effects.items() if v is not None})


# --------------------------------------------------------------------------------------------
# water film

#: Dynamic viscosity of water at 20 C (Pa s).
WATER_VISCOSITY_PA_S = 1.0e-3
#: Load coefficient of an inclined-plane slider at the optimal inlet/outlet ratio 2.2:
#: ``W/L = 6 eta U b^2 K / h^2`` with ``K = ln(a)/(a-1)^2 - 2/(a^2-1)`` (Reynolds equation;
#: e.g. Hamrock, Fundamentals of Fluid Film Lubrication, the fixed-incline slider).
SLIDER_LOAD_COEFFICIENT = math.log(2.2) / 1.2**2 - 2.0 / (2.2**2 - 1.0)
#: Radius of the lip's contact edge (m), for the Hertz line-contact width used when the
#: preload's contact is a single point (a sharp corner): an assumption.
LIP_EDGE_RADIUS_M = 50e-6


def contact_width_m(preload: Preload, line_load_n_m: float) -> float:
    """Contact width ``b``: the preload's contact zone, at least the Hertz line-contact width.

    Hertz (cylinder of radius ``LIP_EDGE_RADIUS_M`` on a rigid flat, plane strain):
    ``b = 2 sqrt(4 q R / (pi E*))``, ``E* = E / (1 - nu^2)``.
    """
    e_star = RUBBER.youngs_modulus_pa / (1 - RUBBER.poisson_ratio**2)
    hertz = 2.0 * math.sqrt(4 * line_load_n_m * LIP_EDGE_RADIUS_M / (math.pi * e_star))
    return max(preload.contact_width_mm * 1e-3, hertz)


def film_thickness_m(share: float, line_load_n_m: float, speed_m_s, width_m: float):
    """Hydrodynamic film thickness carrying ``share`` of the line load (slider bearing)."""
    return width_m * np.sqrt(
        6 * SLIDER_LOAD_COEFFICIENT * WATER_VISCOSITY_PA_S * np.asarray(speed_m_s)
        / (share * line_load_n_m)
    )


# --------------------------------------------------------------------------------------------
# Stribeck

#: Stribeck velocity (m/s) of the falling friction curve: an assumption, of the order of the
#: speeds over which rubber-on-wet-glass friction falls in the wiper literature.
STRIBECK_VELOCITY_M_S = 0.5


def mid_blade_speed_m_s(op: OperatingPoint) -> float:
    return op.speed_rad_s * L.ARM_LENGTH_M


# --------------------------------------------------------------------------------------------
# viscoelastic rubber

#: Frequency (Hz) at which the rubber's modulus is the model's ``E0`` (quasi-static: the
#: preload is a static solve); above it the modulus rises by the power law.
VISCOELASTIC_REFERENCE_HZ = 1.0


@dataclass(frozen=True)
class FrequencyDependence:
    """The rubber's power-law modulus as a complex stiffness at frequency ``f``.

    ``K*(f) = K0 + (s(f) - 1 + i s(f) tan(n pi / 2)) R`` with ``R`` the rubber's material
    stiffness in the blade (global DOFs), ``s(f) = (f / f_ref)^n`` above ``f_ref`` (1 below).
    Hysteretic (complex-stiffness) loss, as structural damping in a CEA, rather than an
    equivalent viscous term: a viscous ``(tan delta s / omega) R`` made of the stiffness
    matrix puts hundreds of overdamped roots near ``-omega / tan delta`` that stalled the full
    shift-invert solve (measured: 230 s instead of 1 s). The base Rayleigh damping stays in
    ``C``. Roots are sought with ``Im > 0`` (positive frequency).
    """

    R: sp.csr_matrix
    exponent: float
    reference_hz: float = VISCOELASTIC_REFERENCE_HZ

    def storage_factor(self, f_hz: float) -> float:
        return (max(float(f_hz), self.reference_hz) / self.reference_hz) ** self.exponent

    def coefficient(self, f_hz: float) -> complex:
        """``s(f) - 1 + i s(f) tan(n pi / 2)``: the complex factor on ``R``."""
        s = self.storage_factor(f_hz)
        return complex(s - 1.0, s * math.tan(self.exponent * math.pi / 2))

    def stiffness(self, A: Assembly, f_hz: float) -> sp.csc_matrix:
        """Complex ``K*(f)`` of the assembly."""
        return (A.K.astype(complex) + self.coefficient(f_hz) * self.R).tocsc()


def viscoelastic_exponent(rise_per_decade: float) -> float:
    return math.log10(1.0 + rise_per_decade)


def rubber_stiffness(blade: Blade, preload: Preload, n_total: int, blade_slice: slice,
                     rubber_modulus_scale: float = 1.0):
    """The rubber's material stiffness in the blade, lifted to the global DOFs.

    The section operators are linear in the tangent, so assembling with the *material* part
    of the preload's tangent (the initial-stress term removed: the static stress does not
    change with frequency, ``fem.preload.material_tangent``), zeroed on the steel elements,
    and extruding on the blade's own basis gives exactly the share of ``blade.K`` that a
    frequency-dependent rubber modulus scales.
    """
    from fem.extrusion import extrude
    from fem.preload import material_tangent
    from fem.section import assemble_section
    from fem.section_mesh import STEEL

    rubber = (blade.smesh.material != STEEL).astype(float)
    tangent = material_tangent(blade.smesh, preload, rubber_modulus_scale)
    tangent = tangent * rubber[:, None, None, None]
    ops = assemble_section(blade.smesh, tangent=tangent, basis=blade.ops.basis)
    K, _ = extrude(ops, blade.line, blade.basis.Phi)
    K = sp.coo_matrix(0.5 * (K + K.T))
    s = blade_slice.start
    return sp.csr_matrix((K.data, (K.row + s, K.col + s)), shape=(n_total, n_total))


def enriched_basis(A: Assembly, fd: FrequencyDependence, basis: RealModes,
                   band_high_hz: float) -> np.ndarray:
    """The projection basis plus the static responses ``K_sym^-1 R phi`` of the in-band modes.

    Why: the basis (real modes of the reference operators) lacks the directions in which the
    stiffened rubber moves the modes; without the enrichment the projected 37 Hz root of the
    coarse baseline fell to 34 Hz at ``r = 0.1`` while the full solve rose to 37.6 Hz.
    M-orthonormal columns (ndof, m').
    """
    from scipy.linalg import eigh

    from fem.spd_factor import factorize_spd

    Phi = basis.shapes
    inband = Phi[:, basis.frequency_hz <= band_high_hz]
    X = factorize_spd(A.K_sym).solve(fd.R @ inband)
    for _ in range(2):
        X = X - Phi @ (Phi.T @ (A.M @ X))
    G = X.T @ (A.M @ X)
    w, U = eigh(0.5 * (G + G.T))
    keep = w > 1e-12 * w.max()
    return np.column_stack([Phi, X @ (U[:, keep] / np.sqrt(w[keep]))])


def complex_modes_frequency_dependent(
    A: Assembly, fd: FrequencyDependence, basis: RealModes, start: ComplexModes,
    *, rtol: float = 1e-6, max_iter: int = 30,
) -> tuple[ComplexModes, int]:
    """Projected complex modes with each root on its own frequency.

    Why: with a frequency-dependent modulus, ``(lambda^2 M + lambda C + K*(f)) phi = 0``
    holds only at ``f = Im(lambda) / 2 pi``. Each oscillatory root of ``start`` (the roots at
    the reference operators) is followed by shifted inverse iteration on the projected
    companion matrix (basis :func:`enriched_basis`), the operators rebuilt at the current
    frequency and the shift moved to the current root at every step, until the root changes
    by less than ``rtol`` (relative): a fixed point ``f = Im(lambda(f)) / 2 pi``. Unstable roots
    are then confirmed by full solves (:func:`confirm_frequency_dependent`). Returns the
    modes and the largest iteration count.
    """
    import scipy.linalg

    from fem.cea import ComplexModes

    band = start.band_hz
    Q = enriched_basis(A, fd, basis, band[1])
    Mq, Kq, Cq, Rq = (Q.T @ (X @ Q) for X in (A.M, A.K, A.C, fd.R))
    lu_m = scipy.linalg.lu_factor(0.5 * (Mq + Mq.T))
    MinvK, MinvC, MinvR = (scipy.linalg.lu_solve(lu_m, X) for X in (Kq, Cq, Rq))
    m = Mq.shape[0]
    w = float(np.sqrt(np.abs(np.diag(MinvK)).max())) or 1.0  # companion scaling
    S0 = np.block([[np.zeros((m, m)), w * np.eye(m)], [-MinvK / w, -MinvC]]).astype(complex)
    eye = np.eye(2 * m)
    out, worst = [], 0
    # oscillatory roots only: overdamped ones (damping ratio > 1) are not modes
    for lam in start.eigenvalues[start.damping_ratio <= 1.0]:
        sigma = complex(lam)
        x = np.ones(2 * m, complex)
        n_it = 0
        for _ in range(max_iter):
            n_it += 1
            S = S0.copy()
            S[m:, :m] -= fd.coefficient(sigma.imag / (2 * math.pi)) * MinvR / w
            lu = scipy.linalg.lu_factor(S - sigma * eye)
            for _ in range(3):
                x = scipy.linalg.lu_solve(lu, x)
                x /= np.linalg.norm(x)
            new = complex(np.vdot(x, S @ x))
            done = abs(new - sigma) <= rtol * abs(sigma)
            sigma = new
            if done:
                break
        worst = max(worst, n_it)
        if band[0] <= sigma.imag / (2 * math.pi) <= band[1]:
            out.append(sigma)
    lam = _dedupe(np.array(out, dtype=complex))
    return ComplexModes(eigenvalues=lam, band_hz=band, max_real_root=start.max_real_root,
                        n_zero_roots=start.n_zero_roots), worst


def _nearest_full_root(A: Assembly, K: sp.csc_matrix, target: complex, n: int = 6) -> complex:
    """The root of ``lambda^2 M + lambda C + K`` (K complex) nearest ``target``.

    Shift-invert ARPACK on the state-space pencil, the operator applied by block
    elimination with one complex sparse LU of ``P(sigma)`` (as ``fem.cea.complex_modes_full``,
    which takes real matrices only); fixed start vector.
    """
    from scipy.sparse.linalg import LinearOperator, eigs, splu

    M, C = A.M.tocsc().astype(complex), A.C.tocsc().astype(complex)
    N = M.shape[0]
    sigma = complex(target.real, target.imag) + 1e-4j * abs(target)
    lu = splu((K + sigma * C + sigma * sigma * M).tocsc())
    CsM = (C + sigma * M).tocsr()

    def op(w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, dtype=complex).reshape(2 * N, -1)
        y1 = -lu.solve(np.asarray(M @ w[N:] + CsM @ w[:N]))
        return np.vstack([y1, w[:N] + sigma * y1]).reshape(w.shape if w.shape[1] > 1 else -1)

    lin = LinearOperator((2 * N, 2 * N), matvec=op, matmat=op, dtype=complex)
    nu = eigs(lin, k=n, which="LM", v0=np.ones(2 * N, complex), return_eigenvectors=False)
    lam = sigma + 1.0 / nu
    lam = lam[lam.imag > 0]
    return complex(lam[np.argmin(np.abs(lam - target))])


def confirm_frequency_dependent(
    A: Assembly, fd: FrequencyDependence, cm: ComplexModes, *, max_iter: int = 4,
    rtol: float = 1e-5,
) -> ComplexModes:
    """Each unstable root replaced by the nearest root of the full solve at its own frequency.

    As ``fem.pipeline.confirm_unstable`` (the projection gives spurious unstable roots), with
    the complex stiffness rebuilt at the root's frequency and the full solve repeated until
    the frequency is consistent to ``rtol``.
    """
    from fem.cea import ComplexModes

    lam = cm.eigenvalues.copy()
    for i in np.nonzero(cm.unstable)[0]:
        cur = complex(lam[i])
        for _ in range(max_iter):
            new = _nearest_full_root(A, fd.stiffness(A, cur.imag / (2 * math.pi)), cur)
            done = abs(new.imag - cur.imag) <= rtol * abs(cur.imag)
            cur = new
            if done:
                break
        lam[i] = cur
    lam = _dedupe(lam)
    return ComplexModes(eigenvalues=lam, band_hz=cm.band_hz, max_real_root=cm.max_real_root,
                        n_zero_roots=cm.n_zero_roots)


def _dedupe(lam: np.ndarray) -> np.ndarray:
    """Sorted by frequency, two roots within 1e-6 relative merged (followed onto one root;
    separate iterative solves of one root agree to about 1e-8)."""
    keep = []
    for z in lam[np.argsort(lam.imag)]:
        if not any(abs(z - k) <= 1e-6 * abs(k) for k in keep):
            keep.append(z)
    return np.array(keep, dtype=complex)


# --------------------------------------------------------------------------------------------
# curved glass

#: Hermite beam elements of the vertebra model along the blade.
CURVED_GLASS_ELEMENTS = 120


def vertebra_bending_stiffness_n_m2(smesh: SectionMesh) -> float:
    """Bending stiffness ``EI`` (N m^2) of the section in the vertical plane (about ``y``).

    Modulus-weighted over the section (steel vertebrae and rubber) about the modulus-weighted
    neutral axis, integrated with the section basis' quadrature.
    """
    from fem.section import section_basis
    from fem.section_mesh import STEEL

    basis = section_basis(smesh)
    z = np.asarray(basis.global_coordinates())[1]  # (ne, nq)
    E = np.where(smesh.material == STEEL, VERTEBRA_STEEL.youngs_modulus_pa,
                 RUBBER.youngs_modulus_pa)[:, None] * np.ones_like(z)
    dA = basis.dx
    zc = float((E * z * dA).sum() / (E * dA).sum())
    return float((E * (z - zc) ** 2 * dA).sum())


def curved_glass_line_load(
    curvature_1_m: float, line_load_n_m: float, bending_stiffness_n_m2: float,
    foundation_n_m2: float, x_m: np.ndarray, *, length_m: float = L.BLADE_LENGTH_M,
    n_elements: int = CURVED_GLASS_ELEMENTS,
) -> np.ndarray:
    """Contact load per unit length ``q(x)`` (N/m) of a straight blade on a curved screen.

    Model: the blade is a free Euler-Bernoulli beam (``EI``) loaded by the uniform line load
    ``q0`` (the base model's assumption: the lever tree spreads the arm force evenly) and
    resting on a tensionless Winkler foundation (``k_f``, the rubber under the vertebrae) on
    the glass, whose surface lies ``g(x) = kappa x^2 / 2`` below the blade's centre tangent (a
    screen more convex than the blade). Solved by Hermite beam elements with lumped
    foundation springs and loads and an active set (lift-off where the rubber would pull). At
    ``kappa = 0`` the beam translates rigidly and ``q = q0`` everywhere; the integral of
    ``q`` is ``q0 L`` for every ``kappa`` (equilibrium). Returns ``q`` at ``x_m``.
    """
    ne = int(n_elements)
    le = length_m / ne
    xn = np.linspace(-length_m / 2, length_m / 2, ne + 1)
    nn = 2 * (ne + 1)
    ke = bending_stiffness_n_m2 / le**3 * np.array(
        [[12, 6 * le, -12, 6 * le], [6 * le, 4 * le**2, -6 * le, 2 * le**2],
         [-12, -6 * le, 12, -6 * le], [6 * le, 2 * le**2, -6 * le, 4 * le**2]]
    )
    # lumped nodal loads, consistent with the lumped foundation springs: at kappa = 0 the
    # rigid translation q0 / k_f is then the exact discrete solution (uniform load)
    fe = line_load_n_m * le / 2 * np.array([1.0, 0.0, 1.0, 0.0])
    rows, cols, vals = [], [], []
    f = np.zeros(nn)
    for e in range(ne):
        d = np.arange(2 * e, 2 * e + 4)
        rows.append(np.repeat(d, 4))
        cols.append(np.tile(d, 4))
        vals.append(ke.ravel())
        f[d] += fe
    Kb = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(nn, nn))
    trib = np.full(ne + 1, le)
    trib[[0, -1]] = le / 2
    ks = foundation_n_m2 * trib  # nodal springs (N/m)
    g = 0.5 * curvature_1_m * xn**2
    wdof = np.arange(0, nn, 2)
    active = np.ones(ne + 1, bool)
    from scipy.sparse.linalg import spsolve

    for _ in range(100):
        Kf = sp.csr_matrix((ks * active, (wdof, wdof)), shape=(nn, nn))
        rhs = f.copy()
        rhs[wdof] += ks * active * g
        u = spsolve((Kb + Kf).tocsc(), rhs)
        new = (u[wdof] - g) > 0
        if np.array_equal(new, active):
            break
        active = new
    q_nodes = foundation_n_m2 * np.maximum(u[wdof] - g, 0.0)
    return np.interp(np.asarray(x_m, float), xn, q_nodes)


def station_line_load_n_m(effects: Effects, smesh: SectionMesh, preload: Preload,
                          x_m: np.ndarray) -> np.ndarray:
    """Contact load per unit length at stations ``x_m``: uniform unless ``curved_glass``."""
    q0 = float(preload.contact_force_n_m.sum())
    if not effects.curved_glass:
        return np.full(len(np.atleast_1d(x_m)), q0)
    k_f = q0 / max(preload.vertebra_drop_m, 1e-9)
    return curved_glass_line_load(effects.curved_glass, q0,
                                  vertebra_bending_stiffness_n_m2(smesh), k_f, x_m)


# --------------------------------------------------------------------------------------------
# rubber temperature

#: WLF constants (Williams, Landel & Ferry 1955, the "universal" pair referred to Tg + 50 K),
#: taken at the 20 C reference of the rubber's modulus: an assumption for a wiper rubber with
#: Tg near -30 C.
WLF_C1 = 8.86
WLF_C2_K = 101.6
#: Modulus rise per decade used for the time-temperature shift (10 %): an assumption for a
#: room-temperature wiper rubber (not the ``viscoelastic`` effect's strength).
TEMPERATURE_RISE_PER_DECADE = 0.10
#: Reference frictional power (W): mu 0.9 x 10 N x 1.8 rad/s x 0.5 m.
REFERENCE_FRICTION_POWER_W = 0.9 * 10.0 * 1.8 * L.ARM_LENGTH_M


def temperature_rise_k(strength_k: float, op: OperatingPoint) -> float:
    """Lip temperature rise: proportional to the friction power ``mu F omega r_arm``."""
    power = op.friction_coefficient * op.arm_force_n * op.speed_rad_s * L.ARM_LENGTH_M
    return strength_k * power / REFERENCE_FRICTION_POWER_W


def rubber_modulus_scale(effects: Effects, op: OperatingPoint) -> float:
    """Factor on the rubber's modulus (1 without ``rubber_temperature``)."""
    if not effects.rubber_temperature:
        return 1.0
    dT = temperature_rise_k(effects.rubber_temperature, op)
    log_aT = -WLF_C1 * dT / (WLF_C2_K + dT)
    return float(10.0 ** (viscoelastic_exponent(TEMPERATURE_RISE_PER_DECADE) * log_aT))


# --------------------------------------------------------------------------------------------
# hooks used by fem.pipeline.build_wiper


def water_film_share(effects: Effects, op: OperatingPoint) -> float:
    """The film's load share: the strength on wet glass, 0 on dry glass."""
    return effects.water_film if op.glass == "wet" else 0.0


def preload_friction(effects: Effects, op: OperatingPoint) -> float:
    """Friction coefficient of the preload: the asperities carry ``1 - phi`` of the load."""
    phi = water_film_share(effects, op)
    return op.friction_coefficient * (1.0 - phi) if phi else op.friction_coefficient


def contact_law(effects: Effects, op: OperatingPoint, smesh: SectionMesh, preload: Preload):
    """The contact modification of the active effects, for ``fem.assembly.assemble``.

    ``None`` when no contact effect is active (the assembly then runs its base code path).
    Otherwise a function of the per-point arrays at every (station, contact point) that
    returns :class:`fem.assembly.ContactTerms`.
    """
    phi = water_film_share(effects, op)
    if not (phi or effects.stribeck or effects.curved_glass):
        return None
    from fem.assembly import ContactTerms

    q0 = float(preload.contact_force_n_m.sum())
    width = contact_width_m(preload, q0)
    v_mid = mid_blade_speed_m_s(op)

    def law(*, x_m, w_m, k, N, speed_m_s, n_points) -> ContactTerms:
        mu = np.full(len(x_m), op.friction_coefficient)
        slope = np.full(len(x_m), op.friction_slope_s_m)
        c_n = np.zeros(len(x_m))
        if effects.curved_glass:
            xs, ws = x_m[::n_points], w_m[::n_points]
            scale = station_line_load_n_m(effects, smesh, preload, xs) / q0
            # the quadrature of the stations carries exactly the arm force
            scale = np.repeat(scale * ws.sum() / (ws * scale).sum(), n_points)
            N = N * scale
            k = np.where(scale > 0, k, 0.0)
        if effects.stribeck:
            dmu = effects.stribeck
            vs = STRIBECK_VELOCITY_M_S
            mu = mu + dmu * (np.exp(-speed_m_s / vs) - math.exp(-v_mid / vs))
            slope = slope - dmu / vs * np.exp(-speed_m_s / vs)
        if phi:
            mu = (1.0 - phi) * mu
            slope = (1.0 - phi) * slope
            q = np.repeat(N.reshape(-1, n_points).sum(axis=1), n_points)  # line load, station
            ok = N > 0
            h = np.full(len(x_m), np.inf)
            h[ok] = film_thickness_m(phi, q[ok], speed_m_s[ok], width)
            k_film = np.where(ok, 2 * phi * N / h, 0.0)
            wet = phi * k
            with np.errstate(divide="ignore", invalid="ignore"):
                series = np.where(ok, wet * k_film / (wet + k_film), 0.0)
            k = (1.0 - phi) * k + series
            # squeeze film eta b^3 / h^3 per metre, shared by the points in proportion to load
            c_n = np.where(ok, WATER_VISCOSITY_PA_S * width**3 / h**3 * N / np.where(
                q > 0, q, 1.0), 0.0)
        return ContactTerms(k=k, N=N, mu=mu, slope_s_m=slope, normal_damping_n_s_m2=c_n)

    return law
