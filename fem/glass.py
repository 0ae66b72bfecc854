"""The windscreen as a flat rectangular Kirchhoff plate, clamped or simply supported on its edges.

Why: the blade slides on the glass, and the glass's own modes (first measured at 219 Hz, fixed
edges) sit in the band where the blade's modes couple; the reference study modelled the screen
flat. The plate enters the wiper model through its mass-normalised modes evaluated at the blade's
contact points (:meth:`PlateModes.displacement_at`): with modal coordinates ``η``, the glass
displacement at points ``P`` is ``w(P) = Φ(P) η`` and ``η̈ + ω² η = Φ(P)ᵀ f``.

Discretisation (scikit-fem)
---------------------------
Kirchhoff plate, bending energy ``½ ∫ D [(1 − ν) ∇²w : ∇²w + ν (Δw)²] dA`` with
``D = E h³ / (12 (1 − ν²))``, kinetic energy ``½ ∫ ρ h ẇ² dA`` (no rotary inertia).

* ``element="bfs"`` (default): ``ElementQuadBFS``, the Bogner–Fox–Schmit bicubic Hermite
  rectangle (dofs ``u, u_x, u_y, u_xy`` per vertex). It is C¹-conforming on the rectangular
  tensor meshes a rectangular screen needs, so frequencies converge from above at ``O(h⁴)``
  and boundary conditions are nodal: clamped fixes all four dofs on edge nodes; simply
  supported fixes ``u`` and the tangential slope (``u_y`` on edges x = const, ``u_x`` on
  edges y = const). Chosen over the suggested alternatives after measuring them on the
  1.4 m × 0.9 m simply supported plate: Morley (non-conforming P2) is still 0.6–3 % low on the
  first six modes at 28×18 cells; Argyris (conforming P5) is as accurate but needs twice the
  dofs and time of BFS for the same accuracy.
* ``element="argyris"``: ``ElementTriArgyris`` on the same grid cut into triangles, kept as an
  independent cross-check (and for later non-rectangular outlines). Its vertex dofs include
  second derivatives, so a clamped edge fixes ``u``, both slopes, the tangential second
  derivative and the cross derivative, and leaves the normal curvature free.

The mesh is built on coordinates scaled by the plate length (ξ = x / length) to keep scikit-fem's
global-polynomial bases well conditioned for any size, with ``K = (D / length²) K̂`` and
``M = ρ h length² M̂`` so that all returned quantities are in SI units.

Mode normalisation: each mode ``φ`` (a dof vector) satisfies ``φᵀ M φ = 1`` with ``M`` the
plate's consistent mass matrix in kg, i.e. ``∫ ρ h w_φ² dA = 1``: modal displacements are in
m per √kg and the modal mass is 1 kg. Signs are fixed (the largest nodal displacement is
positive) so results are reproducible; modes of repeated frequencies (a square plate) are an
arbitrary orthonormal basis of their eigenspace.

The plate occupies ``[0, length_m] × [0, width_m]``, origin at a corner.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse.linalg as spla
from skfem import (
    Basis,
    BilinearForm,
    ElementQuadBFS,
    ElementTriArgyris,
    MeshQuad,
    MeshTri,
    condense,
)
from skfem.helpers import dd, ddot, trace

from chatter.errors import ConvergenceError, InvalidParameter

logger = logging.getLogger(__name__)

__all__ = [
    "BOUNDARIES",
    "ELEMENTS",
    "PlateModes",
    "calibrate_thickness_for_fundamental",
    "clear_plate_cache",
    "flexural_rigidity_n_m",
    "glass_plate_modes",
]

BOUNDARIES = ("clamped", "simply_supported")
ELEMENTS = ("bfs", "argyris")
BASE_ELEMENTS_LONG_SIDE = 12
"""Cells along the longer side at ``refine=0``; each refine level doubles it."""


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0.0:
        raise InvalidParameter(f"{name} must be a finite number > 0; got {value!r}")
    return value


def _poisson(value: float) -> float:
    value = float(value)
    if not (-1.0 < value < 0.5):
        raise InvalidParameter(f"poisson_ratio must be in (-1, 0.5); got {value!r}")
    return value


def flexural_rigidity_n_m(youngs_modulus_pa: float, poisson_ratio: float,
                          thickness_m: float) -> float:
    """Plate bending stiffness ``D = E h³ / (12 (1 − ν²))`` in N m."""
    return youngs_modulus_pa * thickness_m**3 / (12.0 * (1.0 - poisson_ratio**2))


@BilinearForm
def _bending(u, v, w):
    nu = w["nu"]
    return (1.0 - nu) * ddot(dd(u), dd(v)) + nu * trace(dd(u)) * trace(dd(v))


@BilinearForm
def _mass(u, v, _):
    return u * v


@dataclass(frozen=True, eq=False)
class PlateModes:
    """Mass-normalised transverse modes of a rectangular plate.

    ``frequency_hz`` (n_modes,) ascending. ``modal_vectors`` (n_dofs, n_modes) are the
    scikit-fem dof vectors of ``basis`` (built on coordinates scaled by ``length_m``; use
    :meth:`displacement_at` rather than the basis directly).
    """

    frequency_hz: np.ndarray
    length_m: float
    width_m: float
    thickness_m: float
    density_kg_m3: float
    boundary: str
    element: str
    basis: Any = field(repr=False)
    modal_vectors: np.ndarray = field(repr=False)

    @property
    def n_modes(self) -> int:
        return int(self.frequency_hz.size)

    @property
    def angular_frequency_rad_s(self) -> np.ndarray:
        """``ω = 2π f`` (n_modes,): with unit modal masses, the modal stiffnesses are ``ω²``."""
        return 2.0 * np.pi * self.frequency_hz

    @property
    def mass_kg(self) -> float:
        """Plate mass ``ρ h length width``."""
        return self.density_kg_m3 * self.thickness_m * self.length_m * self.width_m

    def displacement_at(self, points_xy: np.ndarray) -> np.ndarray:
        """Modal transverse displacement (m/√kg) at points (n_points, 2) in metres.

        Returns (n_points, n_modes): entry ``[p, k]`` is mode ``k`` at point ``p``, from the
        finite-element interpolation itself (scikit-fem ``Basis.probes``), so it is exactly the
        field that is mass-normalised. Points must lie in ``[0, length_m] × [0, width_m]``.
        """
        pts = np.asarray(points_xy, dtype=float)
        if pts.ndim == 1 and pts.size == 2:
            pts = pts[None, :]
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise InvalidParameter(
                f"points_xy must be finite with shape (n_points, 2); got shape {pts.shape}"
            )
        tol = 1e-9 * self.length_m
        inside = (
            (pts[:, 0] >= -tol)
            & (pts[:, 0] <= self.length_m + tol)
            & (pts[:, 1] >= -tol)
            & (pts[:, 1] <= self.width_m + tol)
        )
        if not np.all(inside):
            bad = pts[~inside][0]
            raise InvalidParameter(
                f"points_xy must lie in [0, {self.length_m}] x [0, {self.width_m}] m; got "
                f"{tuple(bad)}"
            )
        if pts.shape[0] == 0:
            return np.zeros((0, self.n_modes))
        clipped = np.column_stack(
            [np.clip(pts[:, 0], 0.0, self.length_m), np.clip(pts[:, 1], 0.0, self.width_m)]
        )
        probes = self.basis.probes(clipped.T / self.length_m)
        return np.asarray(probes @ self.modal_vectors)


def _validate_common(length_m, width_m, youngs_modulus_pa, poisson_ratio, density_kg_m3,
                     boundary, refine, element):
    a = _positive("length_m", length_m)
    b = _positive("width_m", width_m)
    E = _positive("youngs_modulus_pa", youngs_modulus_pa)
    nu = _poisson(poisson_ratio)
    rho = _positive("density_kg_m3", density_kg_m3)
    if boundary not in BOUNDARIES:
        raise InvalidParameter(f"boundary must be one of {BOUNDARIES}; got {boundary!r}")
    if element not in ELEMENTS:
        raise InvalidParameter(f"element must be one of {ELEMENTS}; got {element!r}")
    if not isinstance(refine, int | np.integer) or not 0 <= refine <= 6:
        raise InvalidParameter(f"refine must be an integer in [0, 6]; got {refine!r}")
    return a, b, E, nu, rho


def _mesh_and_basis(aspect: float, refine: int, element: str):
    """Tensor mesh of [0, 1] × [0, aspect] with near-square cells, and its basis."""
    n_long = BASE_ELEMENTS_LONG_SIDE * 2**refine
    long_side = max(1.0, aspect)
    nx = max(2, int(round(n_long * 1.0 / long_side)))
    ny = max(2, int(round(n_long * aspect / long_side)))
    x = np.linspace(0.0, 1.0, nx + 1)
    y = np.linspace(0.0, aspect, ny + 1)
    # a fresh element instance per basis: scikit-fem's global elements cache their
    # Vandermonde inverses on the instance, for the mesh they first met
    if element == "bfs":
        mesh = MeshQuad.init_tensor(x, y)
        basis = Basis(mesh, ElementQuadBFS(), intorder=6)  # exact for bicubic products
    else:
        mesh = MeshTri.init_tensor(x, y)
        basis = Basis(mesh, ElementTriArgyris())
    return mesh, basis


def _boundary_dofs(mesh, basis, aspect: float, boundary: str, element: str) -> np.ndarray:
    vertical = mesh.facets_satisfying(
        lambda p: np.isclose(p[0], 0.0) | np.isclose(p[0], 1.0), boundaries_only=True
    )
    horizontal = mesh.facets_satisfying(
        lambda p: np.isclose(p[1], 0.0) | np.isclose(p[1], aspect), boundaries_only=True
    )
    if element == "bfs":
        if boundary == "clamped":
            names_v = names_h = ["u", "u_x", "u_y", "u_xy"]
        else:
            names_v, names_h = ["u", "u_y"], ["u", "u_x"]
    else:
        if boundary == "clamped":
            names_v = ["u", "u_x", "u_y", "u_xy", "u_yy", "u_n"]
            names_h = ["u", "u_x", "u_y", "u_xy", "u_xx", "u_n"]
        else:
            names_v, names_h = ["u", "u_y", "u_yy"], ["u", "u_x", "u_xx"]
    dofs = np.concatenate(
        [basis.get_dofs(vertical).all(names_v), basis.get_dofs(horizontal).all(names_h)]
    )
    return np.unique(dofs)


def glass_plate_modes(
    length_m: float,
    width_m: float,
    thickness_m: float,
    youngs_modulus_pa: float,
    poisson_ratio: float,
    density_kg_m3: float,
    *,
    n_modes: int = 6,
    boundary: str = "clamped",
    refine: int = 0,
    element: str = "bfs",
) -> PlateModes:
    """Lowest ``n_modes`` transverse modes of a flat rectangular Kirchhoff plate (cached).

    ``boundary`` is ``"clamped"`` (the fixed windscreen) or ``"simply_supported"``. The mesh
    has ``12 · 2**refine`` near-square cells along the longer side (default: 12 × 8 for a
    1.4 m × 0.9 m screen, about 0.1 s; against closed forms the simply supported plate's first
    six modes are within 0.07 % and the clamped square's fundamental within 0.005 % of
    Leissa's converged value at that mesh). Solved with scipy's shift-invert ``eigsh``
    (σ = 0, seeded start vector) on the system condensed by ``skfem.condense``.

    Why cached: the glass is the same for every blade design of a sweep, so identical inputs
    (after conversion to float) return the same immutable :class:`PlateModes` object from a
    small in-process LRU cache (:func:`clear_plate_cache` empties it).
    """
    return _plate_modes_cached(
        float(length_m), float(width_m), float(thickness_m), float(youngs_modulus_pa),
        float(poisson_ratio), float(density_kg_m3), n_modes, boundary, refine, element,
    )


def clear_plate_cache() -> None:
    """Empty the cache of :func:`glass_plate_modes` (e.g. to measure a cold solve)."""
    _plate_modes_cached.cache_clear()


@functools.lru_cache(maxsize=16)
def _plate_modes_cached(length_m, width_m, thickness_m, youngs_modulus_pa, poisson_ratio,
                        density_kg_m3, n_modes, boundary, refine, element) -> PlateModes:
    return _solve_plate_modes(
        length_m, width_m, thickness_m, youngs_modulus_pa, poisson_ratio, density_kg_m3,
        n_modes=n_modes, boundary=boundary, refine=refine, element=element,
    )


def _solve_plate_modes(
    length_m: float,
    width_m: float,
    thickness_m: float,
    youngs_modulus_pa: float,
    poisson_ratio: float,
    density_kg_m3: float,
    *,
    n_modes: int = 6,
    boundary: str = "clamped",
    refine: int = 0,
    element: str = "bfs",
) -> PlateModes:
    a, b, E, nu, rho = _validate_common(
        length_m, width_m, youngs_modulus_pa, poisson_ratio, density_kg_m3, boundary, refine,
        element,
    )
    h = _positive("thickness_m", thickness_m)
    if not isinstance(n_modes, int | np.integer) or n_modes < 1:
        raise InvalidParameter(f"n_modes must be an integer >= 1; got {n_modes!r}")
    aspect = b / a
    mesh, basis = _mesh_and_basis(aspect, refine, element)
    D = flexural_rigidity_n_m(E, nu, h)
    K = _bending.assemble(basis, nu=nu) * (D / a**2)
    M = _mass.assemble(basis) * (rho * h * a**2)
    fixed = _boundary_dofs(mesh, basis, aspect, boundary, element)
    Kc, Mc, _, interior = condense(K, M, D=fixed, expand=True)
    n_free = Kc.shape[0]
    if n_modes >= n_free:
        raise InvalidParameter(
            f"n_modes must be < {n_free} (free dofs of this mesh); got {n_modes}; raise refine"
        )
    v0 = np.random.default_rng(0).standard_normal(n_free)
    try:
        lam, X = spla.eigsh(Kc.tocsc(), k=n_modes, M=Mc.tocsc(), sigma=0.0, which="LM", v0=v0)
    except (spla.ArpackNoConvergence, RuntimeError) as exc:
        raise ConvergenceError(
            f"plate eigsh did not converge for {n_modes} modes ({exc}); try fewer modes"
        ) from exc
    order = np.argsort(lam)
    lam, X = lam[order], X[:, order]
    X = X / np.sqrt(np.einsum("ij,ij->j", X, Mc @ X))
    vectors = np.zeros((basis.N, n_modes))
    vectors[interior] = X
    u_dofs = basis.nodal_dofs[0]
    idx = np.argmax(np.abs(vectors[u_dofs]), axis=0)
    signs = np.sign(vectors[u_dofs][idx, np.arange(n_modes)])
    signs[signs == 0] = 1.0
    vectors = vectors * signs
    vectors.setflags(write=False)
    freq = np.sqrt(np.clip(lam, 0.0, None)) / (2.0 * np.pi)
    freq.setflags(write=False)
    logger.debug(
        "plate %s/%s %gx%gx%g m: %d dofs, f1=%.2f Hz", element, boundary, a, b, h, basis.N,
        freq[0],
    )
    return PlateModes(
        frequency_hz=freq,
        length_m=a,
        width_m=b,
        thickness_m=h,
        density_kg_m3=rho,
        boundary=boundary,
        element=element,
        basis=basis,
        modal_vectors=vectors,
    )


def calibrate_thickness_for_fundamental(
    target_hz: float,
    length_m: float,
    width_m: float,
    youngs_modulus_pa: float,
    poisson_ratio: float,
    density_kg_m3: float,
    *,
    mode: int = 1,
    boundary: str = "clamped",
    refine: int = 0,
    element: str = "bfs",
    reference_thickness_m: float = 0.005,
) -> float:
    """Plate thickness (m) that puts mode number ``mode`` (1 = fundamental) at ``target_hz``.

    No root finder is needed: with the mesh fixed, ``K ∝ h³`` and ``M ∝ h``, so every
    discrete Kirchhoff frequency is exactly proportional to ``h`` (ω² = h² × const). One solve at
    ``reference_thickness_m`` gives ``h = h_ref · target / f(h_ref)``; the result is exact to
    round-off for the same ``refine`` and ``element`` (tested by re-solving).
    """
    target = _positive("target_hz", target_hz)
    h_ref = _positive("reference_thickness_m", reference_thickness_m)
    if not isinstance(mode, int | np.integer) or mode < 1:
        raise InvalidParameter(f"mode must be an integer >= 1; got {mode!r}")
    modes = glass_plate_modes(
        length_m, width_m, h_ref, youngs_modulus_pa, poisson_ratio, density_kg_m3,
        n_modes=int(mode), boundary=boundary, refine=refine, element=element,
    )
    return float(h_ref * target / modes.frequency_hz[mode - 1])
