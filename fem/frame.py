"""3D Euler–Bernoulli frames for the wiper's lever tree (primary lever, second and third levers,
yokes, claws) and the wiper arm.

Why a frame model: the measured chatter (about 11 Hz) involves the blade along its whole length
together with the levers and the arm, so the blade model needs the structure that holds it. The
levers are slender folded-steel channels; two-node beams with six degrees of freedom per node
capture their bending and torsion cheaply, and hinges (the rivets between levers) release one
rotation each.

Conventions
-----------
* Global degrees of freedom: six per node, in the order ``ux, uy, uz, rx, ry, rz``; the global
  number of component ``c`` of node ``n`` is ``6 * n + c`` (see :func:`dof`). Translations in m,
  rotations in rad (small, so a rotation is a vector).
* Element local axes: ``x`` runs from node ``i`` to node ``j``; the element's ``orientation``
  vector gives the approximate direction of the section's local ``y`` axis (it is made
  orthogonal to ``x``); ``z = x × y``. ``iy_m4`` is the second moment about local ``y``
  (deflection along local ``z``), ``iz_m4`` about local ``z`` (deflection along local ``y``).
  The node line is the centroid line; shear-centre offset, shear deformation, warping torsion
  and the rotary inertia of bending are neglected (Euler–Bernoulli, Saint-Venant torsion).
* Element matrices (local, then ``K = Tᵀ K_loc T`` with ``T = diag(R, R, R, R)`` and ``R`` the
  3×3 matrix whose rows are the local axes in global components):
  axial ``EA/L [[1,-1],[-1,1]]``; torsion ``GJ/L [[1,-1],[-1,1]]``; bending the cubic-Hermite
  ``EI/L³ [[12, 6L, -12, 6L], [6L, 4L², -6L, 2L²], ...]`` in each plane (the sign of the
  rotation–deflection coupling flips in the x–z plane because ``ry = -dw/dx``).
  Consistent mass: axial ``ρAL/6 [[2,1],[1,2]]``; torsional rotary inertia
  ``ρ Ip L/6 [[2,1],[1,2]]`` (diagonal ``ρ Ip L/3``) with ``Ip = Iy + Iz`` the polar second
  moment about the centroid (not the torsion constant ``J``, which for an open channel is much
  smaller); bending ``ρAL/420 [[156, 22L, 54, -13L], [22L, 4L², 13L, -3L²], ...]``.

Constraints
-----------
Hinges, rigid ties and supports are imposed by elimination through a transformation matrix
``T`` (``n_dofs × n_free``): every admissible displacement is ``u = T q`` with ``q`` the free
coordinates, and the reduced matrices are ``K_r = Tᵀ K T``, ``M_r = Tᵀ M T``. ``q`` holds, in
this order, every global dof that is neither slaved nor supported (ascending global number),
then one relative rotation per hinge, then (only when a support falls on a combination of free
coordinates) null-space combinations; :meth:`Frame.free_dof_labels` names each column.

* A :class:`Hinge` joins two coincident nodes ``a`` (master) and ``b`` (slave):
  ``u_b = u_a`` and ``θ_b = θ_a + n α`` with ``n`` the unit hinge axis and ``α`` a new free
  coordinate (the relative rotation), so it releases exactly one dof compared with a weld. An
  optional rotational stiffness adds ``½ k (n·(θ_b − θ_a))²`` to the strain energy.
* A :class:`RigidTie` slaves node ``b`` to node ``a`` by linearised rigid-body kinematics:
  ``u_b = u_a + θ_a × (x_b − x_a)`` and, when ``rotations`` is true, ``θ_b = θ_a`` (with
  ``rotations=False`` node ``b`` keeps its own rotations: a ball joint at the end of a rigid arm;
  for coincident nodes simply ``u_b = u_a``).
* A :class:`Support` fixes chosen global dofs to zero.

Chains are allowed (a slave may be the master of another constraint); a node may be the slave
of at most one hinge or tie.

Coupling to another model
-------------------------
To couple another model (the rubber blade's vertebra points) to frame nodes (the lever
claws): :meth:`Frame.selection_matrix` gives the sparse operator from the frame's free
coordinates ``q`` (or the full numbering) to the displacements of chosen nodes, optionally of
points rigidly offset from them. Then either add springs with :func:`penalty_coupling`
(compliant joints; ``Gᵀ diag(k) G`` over the stacked coordinates) or slave the other model's
dofs exactly with :func:`tie_elimination` (``z = T z_reduced``). Both are tested against one
continuous beam cut in two.

Frequencies: :func:`free_modes` (Jacobi-scaled shift-invert, dense ``eigh`` up to 200 free
coordinates, else ``eigsh`` followed by Rayleigh–Ritz), rigid-body modes and mechanisms
counted separately.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from chatter.errors import ConvergenceError, InvalidParameter

logger = logging.getLogger(__name__)

COMPONENTS: tuple[str, ...] = ("ux", "uy", "uz", "rx", "ry", "rz")
"""Names of the six dofs of a node, in their order within the node."""

DOFS_PER_NODE = 6

__all__ = [
    "COMPONENTS",
    "DOFS_PER_NODE",
    "Beam",
    "BeamMaterial",
    "BeamSection",
    "Frame",
    "FrameBuilder",
    "FrameModes",
    "Hinge",
    "PointMass",
    "RigidTie",
    "Spring",
    "Support",
    "beam_matrices_local",
    "beam_rotation",
    "channel_centroid_m",
    "component_index",
    "dof",
    "free_modes",
    "penalty_coupling",
    "tie_elimination",
]


# --------------------------------------------------------------------------------------------
# small validation helpers


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0.0:
        raise InvalidParameter(f"{name} must be a finite number > 0; got {value!r}")
    return value


def _non_negative(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value < 0.0:
        raise InvalidParameter(f"{name} must be a finite number >= 0; got {value!r}")
    return value


def _unit_vector(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InvalidParameter(f"{name} must be 3 finite numbers; got {value!r}")
    norm = float(np.linalg.norm(v))
    if norm == 0.0:
        raise InvalidParameter(f"{name} must be a non-zero vector; got {value!r}")
    v = v / norm
    return (float(v[0]), float(v[1]), float(v[2]))


def component_index(component: str | int) -> int:
    """Index 0..5 of a node component given as a name (``"ux"`` … ``"rz"``) or an integer."""
    if isinstance(component, str):
        try:
            return COMPONENTS.index(component)
        except ValueError:
            raise InvalidParameter(
                f"component must be one of {COMPONENTS} or 0..5; got {component!r}"
            ) from None
    if isinstance(component, int | np.integer) and 0 <= int(component) < DOFS_PER_NODE:
        return int(component)
    raise InvalidParameter(f"component must be one of {COMPONENTS} or 0..5; got {component!r}")


def dof(node: int, component: str | int) -> int:
    """Global dof number of ``component`` of ``node`` in the full numbering: ``6 node + c``."""
    if not isinstance(node, int | np.integer) or int(node) < 0:
        raise InvalidParameter(f"node must be an integer >= 0; got {node!r}")
    return DOFS_PER_NODE * int(node) + component_index(component)


# --------------------------------------------------------------------------------------------
# sections and materials


def _rectangle_torsion_constant(a: float, b: float) -> float:
    """Saint-Venant torsion constant of a solid a×b rectangle (exact series, Timoshenko).

    ``J = a b³/3 [1 − (192/π⁵)(b/a) Σ_{n odd} tanh(nπa/(2b))/n⁵]`` with ``a ≥ b``; the series
    converges like ``n⁻⁵``, 50 terms are far below double precision for any aspect ratio.
    """
    a, b = max(a, b), min(a, b)
    n = np.arange(1, 100, 2, dtype=float)
    series = np.sum(np.tanh(n * np.pi * a / (2.0 * b)) / n**5)
    return a * b**3 / 3.0 * (1.0 - 192.0 / np.pi**5 * (b / a) * series)


def channel_centroid_m(width_m: float, height_m: float, thickness_m: float) -> float:
    """Distance of a U-channel's centroid below the outer face of its web, in m.

    Geometry as in :meth:`BeamSection.channel`: the web (width ``width_m`` along local y) is at
    the top (+z) and the two flanges hang down (−z) to a total height ``height_m``. Use it to
    place the frame's node line (the centroid line) relative to the lever's top face.
    """
    b = _positive("width_m", width_m)
    h = _positive("height_m", height_m)
    t = _positive("thickness_m", thickness_m)
    _check_thin_wall(b, h, t)
    a_web = b * t
    a_flange = (h - t) * t
    z_c = (a_web * (h - t / 2.0) + 2.0 * a_flange * (h - t) / 2.0) / (a_web + 2.0 * a_flange)
    return h - z_c


def _check_thin_wall(b: float, h: float, t: float) -> None:
    if not (2.0 * t < b and t < h):
        raise InvalidParameter(
            f"thickness_m must satisfy 2*thickness < width and thickness < height; got "
            f"thickness={t!r}, width={b!r}, height={h!r}"
        )


@dataclass(frozen=True)
class BeamSection:
    """Cross-section properties of a beam (SI units).

    ``iy_m4`` bends about local y (deflection along local z), ``iz_m4`` about local z
    (deflection along local y); ``j_m4`` is the Saint-Venant torsion constant; ``polar_m4`` the
    polar second moment about the centroid used for torsional rotary inertia (``None`` means
    ``iy_m4 + iz_m4``).
    """

    area_m2: float
    iy_m4: float
    iz_m4: float
    j_m4: float
    polar_m4: float | None = None

    def __post_init__(self) -> None:
        for name in ("area_m2", "iy_m4", "iz_m4", "j_m4"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if self.polar_m4 is not None:
            object.__setattr__(self, "polar_m4", _positive("polar_m4", self.polar_m4))

    @property
    def ip_m4(self) -> float:
        """Polar second moment used for the torsional rotary inertia ``ρ Ip``."""
        return self.polar_m4 if self.polar_m4 is not None else self.iy_m4 + self.iz_m4

    @classmethod
    def rectangle(cls, width_m: float, height_m: float) -> BeamSection:
        """Solid rectangle, ``width_m`` along local y and ``height_m`` along local z.

        The torsion constant is the exact Saint-Venant series (square: ``0.1406 a⁴``).
        """
        b = _positive("width_m", width_m)
        h = _positive("height_m", height_m)
        return cls(
            area_m2=b * h,
            iy_m4=b * h**3 / 12.0,
            iz_m4=h * b**3 / 12.0,
            j_m4=_rectangle_torsion_constant(b, h),
        )

    @classmethod
    def hollow_rectangle(cls, width_m: float, height_m: float, wall_m: float) -> BeamSection:
        """Closed rectangular tube of outer ``width_m`` (local y) × ``height_m`` (local z).

        Second moments are exact (outer minus inner rectangle). The torsion constant is Bredt's
        thin-walled formula for a closed cell, ``J = 4 A_m² t / s_m`` with ``A_m`` the area and
        ``s_m`` the perimeter enclosed by the wall's mid-line: accurate for ``wall_m`` ≪ the
        outer sizes (a few per cent at wall = size/10).
        """
        b = _positive("width_m", width_m)
        h = _positive("height_m", height_m)
        t = _positive("wall_m", wall_m)
        if not (2.0 * t < b and 2.0 * t < h):
            raise InvalidParameter(
                f"wall_m must be < half of width_m and height_m; got wall={t!r}, "
                f"width={b!r}, height={h!r}"
            )
        bi, hi = b - 2.0 * t, h - 2.0 * t
        a_m = (b - t) * (h - t)
        s_m = 2.0 * ((b - t) + (h - t))
        return cls(
            area_m2=b * h - bi * hi,
            iy_m4=(b * h**3 - bi * hi**3) / 12.0,
            iz_m4=(h * b**3 - hi * bi**3) / 12.0,
            j_m4=4.0 * a_m**2 * t / s_m,
        )

    @classmethod
    def channel(cls, width_m: float, height_m: float, thickness_m: float) -> BeamSection:
        """Thin open U-channel (folded steel sheet, the usual wiper-lever section).

        The web spans ``width_m`` along local y at the top (+z); two flanges hang down (−z) to
        a total height ``height_m``; the sheet is ``thickness_m`` thick everywhere. Area and
        second moments are exact for this three-rectangle shape, about the centroid (see
        :func:`channel_centroid_m`). The torsion constant is the thin open-section formula
        ``J = Σ bᵢ tᵢ³ / 3`` over the wall mid-lines, ``J = t³/3 [(b − t) + 2 (h − t/2)]``: open
        sections are torsionally soft, ``J`` is orders of magnitude below ``Ip``. Warping
        stiffness and the shear-centre offset of the channel are not modelled.
        """
        b = _positive("width_m", width_m)
        h = _positive("height_m", height_m)
        t = _positive("thickness_m", thickness_m)
        _check_thin_wall(b, h, t)
        hf = h - t  # flange height below the web
        a_web, a_fl = b * t, hf * t
        area = a_web + 2.0 * a_fl
        z_web, z_fl = h - t / 2.0, hf / 2.0
        z_c = (a_web * z_web + 2.0 * a_fl * z_fl) / area
        iy = (
            b * t**3 / 12.0
            + a_web * (z_web - z_c) ** 2
            + 2.0 * (t * hf**3 / 12.0 + a_fl * (z_fl - z_c) ** 2)
        )
        iz = t * b**3 / 12.0 + 2.0 * (hf * t**3 / 12.0 + a_fl * ((b - t) / 2.0) ** 2)
        j = t**3 / 3.0 * ((b - t) + 2.0 * (h - t / 2.0))
        return cls(area_m2=area, iy_m4=iy, iz_m4=iz, j_m4=j)


@dataclass(frozen=True)
class BeamMaterial:
    """Isotropic linear-elastic material of a beam (SI units)."""

    youngs_modulus_pa: float
    poisson_ratio: float
    density_kg_m3: float

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "youngs_modulus_pa", _positive("youngs_modulus_pa", self.youngs_modulus_pa)
        )
        object.__setattr__(self, "density_kg_m3", _positive("density_kg_m3", self.density_kg_m3))
        nu = float(self.poisson_ratio)
        if not (-1.0 < nu < 0.5):
            raise InvalidParameter(f"poisson_ratio must be in (-1, 0.5); got {nu!r}")
        object.__setattr__(self, "poisson_ratio", nu)

    @property
    def shear_modulus_pa(self) -> float:
        """``G = E / (2 (1 + ν))``."""
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))


# --------------------------------------------------------------------------------------------
# element matrices

_S_XZ = np.diag([1.0, -1.0, 1.0, -1.0])  # ry = -dw/dx flips the coupling signs in the x-z plane
_BEND_XY = np.array([1, 5, 7, 11])  # v1, rz1, v2, rz2
_BEND_XZ = np.array([2, 4, 8, 10])  # w1, ry1, w2, ry2
_AXIAL = np.array([0, 6])
_TORSION = np.array([3, 9])


def _hermite_stiffness(length: np.ndarray) -> np.ndarray:
    """Cubic-Hermite bending stiffness divided by EI, shape (n, 4, 4)."""
    L = length[:, None, None]
    unit = np.array(
        [[12.0, 6.0, -12.0, 6.0], [6.0, 4.0, -6.0, 2.0], [-12.0, -6.0, 12.0, -6.0],
         [6.0, 2.0, -6.0, 4.0]]
    )
    powers = np.array([[3, 2, 3, 2], [2, 1, 2, 1], [3, 2, 3, 2], [2, 1, 2, 1]])
    return unit / L**powers


def _hermite_mass(length: np.ndarray) -> np.ndarray:
    """Consistent cubic-Hermite mass divided by ρA, shape (n, 4, 4)."""
    L = length[:, None, None]
    unit = np.array(
        [[156.0, 22.0, 54.0, -13.0], [22.0, 4.0, 13.0, -3.0], [54.0, 13.0, 156.0, -22.0],
         [-13.0, -3.0, -22.0, 4.0]]
    )
    powers = np.array([[0, 1, 0, 1], [1, 2, 1, 2], [0, 1, 0, 1], [1, 2, 1, 2]])
    return unit * L ** (powers + 1) / 420.0


def beam_matrices_local(
    length_m: np.ndarray | float,
    section: BeamSection | Sequence[BeamSection],
    material: BeamMaterial | Sequence[BeamMaterial],
) -> tuple[np.ndarray, np.ndarray]:
    """Local 12×12 stiffness and consistent mass of Euler–Bernoulli beams.

    ``length_m`` of shape (n,) (or a scalar) with one section and material per element (or one
    for all). Local dof order ``[u, v, w, θx, θy, θz]`` at node i then node j. Returns arrays of
    shape (n, 12, 12) (or (12, 12) for a scalar length).
    """
    scalar = np.ndim(length_m) == 0
    L = np.atleast_1d(np.asarray(length_m, dtype=float))
    n = L.size
    secs = [section] * n if isinstance(section, BeamSection) else list(section)
    mats = [material] * n if isinstance(material, BeamMaterial) else list(material)
    if len(secs) != n or len(mats) != n:
        raise InvalidParameter(
            f"section and material must be one or one per element ({n}); got "
            f"{len(secs)} and {len(mats)}"
        )
    A = np.array([s.area_m2 for s in secs])
    Iy = np.array([s.iy_m4 for s in secs])
    Iz = np.array([s.iz_m4 for s in secs])
    J = np.array([s.j_m4 for s in secs])
    Ip = np.array([s.ip_m4 for s in secs])
    E = np.array([m.youngs_modulus_pa for m in mats])
    G = np.array([m.shear_modulus_pa for m in mats])
    rho = np.array([m.density_kg_m3 for m in mats])

    k = np.zeros((n, 12, 12))
    m = np.zeros((n, 12, 12))
    bar_k = np.array([[1.0, -1.0], [-1.0, 1.0]])
    bar_m = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0
    k[np.ix_(np.arange(n), _AXIAL, _AXIAL)] = (E * A / L)[:, None, None] * bar_k
    k[np.ix_(np.arange(n), _TORSION, _TORSION)] = (G * J / L)[:, None, None] * bar_k
    m[np.ix_(np.arange(n), _AXIAL, _AXIAL)] = (rho * A * L)[:, None, None] * bar_m
    m[np.ix_(np.arange(n), _TORSION, _TORSION)] = (rho * Ip * L)[:, None, None] * bar_m
    kb = _hermite_stiffness(L)
    mb = _hermite_mass(L)
    k[np.ix_(np.arange(n), _BEND_XY, _BEND_XY)] = (E * Iz)[:, None, None] * kb
    k[np.ix_(np.arange(n), _BEND_XZ, _BEND_XZ)] = (E * Iy)[:, None, None] * (_S_XZ @ kb @ _S_XZ)
    m[np.ix_(np.arange(n), _BEND_XY, _BEND_XY)] = (rho * A)[:, None, None] * mb
    m[np.ix_(np.arange(n), _BEND_XZ, _BEND_XZ)] = (rho * A)[:, None, None] * (_S_XZ @ mb @ _S_XZ)
    if scalar:
        return k[0], m[0]
    return k, m


def beam_rotation(
    xi_m: Sequence[float], xj_m: Sequence[float], orientation: Sequence[float]
) -> np.ndarray:
    """3×3 rotation whose rows are the element's local x, y, z axes in global components.

    ``x`` runs from ``xi_m`` to ``xj_m``; ``y`` is ``orientation`` made orthogonal to ``x``.
    """
    d = np.asarray(xj_m, dtype=float) - np.asarray(xi_m, dtype=float)
    length = float(np.linalg.norm(d))
    if length == 0.0:
        raise InvalidParameter("beam length must be > 0; its two nodes coincide")
    ex = d / length
    v = np.asarray(orientation, dtype=float)
    v = v / np.linalg.norm(v)
    y = v - np.dot(v, ex) * ex
    ny = float(np.linalg.norm(y))
    if ny < 1e-6:
        raise InvalidParameter(
            f"beam orientation {tuple(v)} is (nearly) parallel to the beam axis {tuple(ex)}; "
            "pass an orientation vector across the beam (the section's local y direction)"
        )
    ey = y / ny
    ez = np.cross(ex, ey)
    return np.vstack([ex, ey, ez])


# --------------------------------------------------------------------------------------------
# model items


@dataclass(frozen=True)
class Beam:
    """A two-node beam element from ``node_i`` to ``node_j``.

    ``orientation`` is the approximate direction of the section's local y axis (for
    :meth:`BeamSection.rectangle` and :meth:`BeamSection.channel`, the width direction).
    """

    node_i: int
    node_j: int
    section: BeamSection
    material: BeamMaterial
    orientation: tuple[float, float, float] = (0.0, 1.0, 0.0)

    def __post_init__(self) -> None:
        if self.node_i == self.node_j:
            raise InvalidParameter(f"beam node_i and node_j must differ; got {self.node_i}")
        object.__setattr__(self, "orientation", _unit_vector("orientation", self.orientation))


@dataclass(frozen=True)
class PointMass:
    """Lumped mass (kg) and rotary inertia (kg m², about the node, global axes) at a node.

    ``inertia_kg_m2`` is three principal values along the global axes or a full symmetric 3×3.
    """

    node: int
    mass_kg: float
    inertia_kg_m2: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass_kg", _non_negative("mass_kg", self.mass_kg))
        inertia = np.asarray(self.inertia_kg_m2, dtype=float)
        if inertia.shape == (3,):
            inertia = np.diag(inertia)
        if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
            raise InvalidParameter(
                f"inertia_kg_m2 must be 3 values or a 3x3 matrix; got {self.inertia_kg_m2!r}"
            )
        if not np.allclose(inertia, inertia.T) or np.linalg.eigvalsh(inertia).min() < 0.0:
            raise InvalidParameter("inertia_kg_m2 must be symmetric positive semi-definite")
        object.__setattr__(self, "inertia_kg_m2", tuple(map(tuple, inertia)))


@dataclass(frozen=True)
class Spring:
    """Linear spring on one component: to ground (``node_b=None``) or between two nodes.

    ``stiffness`` in N/m for translations, N m/rad for rotations (e.g. the arm's pressing
    spring as a rotational spring at the arm hinge). It acts on one *global* component, so a
    spring between two nodes is meant for coincident nodes (a compliant joint): between
    distant nodes it would resist a rigid rotation of the whole frame.
    """

    node: int
    component: str | int
    stiffness: float
    node_b: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "component", component_index(self.component))
        object.__setattr__(self, "stiffness", _non_negative("stiffness", self.stiffness))
        if self.node_b is not None and self.node_b == self.node:
            raise InvalidParameter(f"spring node_b must differ from node; got {self.node}")


@dataclass(frozen=True)
class Hinge:
    """Revolute joint between coincident nodes ``node_a`` (master) and ``node_b`` (slave).

    Ties all translations and the rotations across ``axis`` (global components); the rotation
    about ``axis`` is released and becomes a free coordinate. ``stiffness_n_m_per_rad`` adds an
    optional torsional spring on the released rotation.
    """

    node_a: int
    node_b: int
    axis: tuple[float, float, float]
    stiffness_n_m_per_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.node_a == self.node_b:
            raise InvalidParameter(f"hinge node_a and node_b must differ; got {self.node_a}")
        object.__setattr__(self, "axis", _unit_vector("axis", self.axis))
        object.__setattr__(
            self,
            "stiffness_n_m_per_rad",
            _non_negative("stiffness_n_m_per_rad", self.stiffness_n_m_per_rad),
        )


@dataclass(frozen=True)
class RigidTie:
    """Rigid link slaving ``node_b`` to ``node_a`` (all six dofs, or translations only)."""

    node_a: int
    node_b: int
    rotations: bool = True

    def __post_init__(self) -> None:
        if self.node_a == self.node_b:
            raise InvalidParameter(f"tie node_a and node_b must differ; got {self.node_a}")


@dataclass(frozen=True)
class Support:
    """Fixes the listed components of ``node`` to zero (default: all six, a clamp)."""

    node: int
    components: tuple = COMPONENTS

    def __post_init__(self) -> None:
        comps = (self.components,) if isinstance(self.components, str | int) else self.components
        idx = tuple(sorted({component_index(c) for c in comps}))
        if not idx:
            raise InvalidParameter("support components must name at least one dof")
        object.__setattr__(self, "components", idx)


# --------------------------------------------------------------------------------------------
# the frame


def _frozen_array(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Frame:
    """An assembled-on-demand frame model (immutable).

    ``nodes_m`` is (n_nodes, 3) in metres. Matrices are computed once on first use and returned
    as copies. Use :class:`FrameBuilder` for a convenient incremental construction.
    """

    nodes_m: np.ndarray
    beams: tuple[Beam, ...] = ()
    point_masses: tuple[PointMass, ...] = ()
    springs: tuple[Spring, ...] = ()
    hinges: tuple[Hinge, ...] = ()
    ties: tuple[RigidTie, ...] = ()
    supports: tuple[Support, ...] = ()
    coincidence_tol_m: float = field(default=1e-9)

    def __post_init__(self) -> None:
        nodes = np.asarray(self.nodes_m, dtype=float)
        if nodes.ndim != 2 or nodes.shape[1] != 3 or nodes.shape[0] == 0:
            raise InvalidParameter(f"nodes_m must have shape (n_nodes>=1, 3); got {nodes.shape}")
        if not np.all(np.isfinite(nodes)):
            raise InvalidParameter("nodes_m must be finite")
        object.__setattr__(self, "nodes_m", _frozen_array(nodes))
        for name in ("beams", "point_masses", "springs", "hinges", "ties", "supports"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        n = nodes.shape[0]

        def check(what: str, node: int | None) -> None:
            if node is not None and not (isinstance(node, int | np.integer) and 0 <= node < n):
                raise InvalidParameter(f"{what} must be a node index in [0, {n - 1}]; got {node!r}")

        for k, b in enumerate(self.beams):
            check(f"beams[{k}].node_i", b.node_i)
            check(f"beams[{k}].node_j", b.node_j)
            beam_rotation(nodes[b.node_i], nodes[b.node_j], b.orientation)  # validates
        for k, p in enumerate(self.point_masses):
            check(f"point_masses[{k}].node", p.node)
        for k, s in enumerate(self.springs):
            check(f"springs[{k}].node", s.node)
            check(f"springs[{k}].node_b", s.node_b)
        slaved: dict[int, str] = {}
        for kind, items in (("hinges", self.hinges), ("ties", self.ties)):
            for k, c in enumerate(items):
                check(f"{kind}[{k}].node_a", c.node_a)
                check(f"{kind}[{k}].node_b", c.node_b)
                if c.node_b in slaved:
                    raise InvalidParameter(
                        f"{kind}[{k}].node_b={c.node_b} is already the slave of {slaved[c.node_b]};"
                        " a node can be the slave (node_b) of one hinge or tie only"
                    )
                slaved[c.node_b] = f"{kind}[{k}]"
        tol = _positive("coincidence_tol_m", self.coincidence_tol_m)
        for k, h in enumerate(self.hinges):
            gap = float(np.linalg.norm(nodes[h.node_b] - nodes[h.node_a]))
            if gap > tol:
                raise InvalidParameter(
                    f"hinges[{k}] nodes {h.node_a} and {h.node_b} must coincide (tolerance "
                    f"{tol} m); they are {gap} m apart"
                )
        for k, s in enumerate(self.supports):
            check(f"supports[{k}].node", s.node)

    # ---------------------------------------------------------------- sizes and numbering
    @property
    def n_nodes(self) -> int:
        return int(self.nodes_m.shape[0])

    @property
    def n_dofs(self) -> int:
        """Number of dofs in the full numbering (6 per node)."""
        return DOFS_PER_NODE * self.n_nodes

    @property
    def n_free(self) -> int:
        """Number of free coordinates ``q`` (columns of :meth:`constraint_matrix`)."""
        return int(self._constraint[0].shape[1])

    @staticmethod
    def dof(node: int, component: str | int) -> int:
        """Global dof number in the full numbering (same as the module's :func:`dof`)."""
        return dof(node, component)

    def free_dof_labels(self) -> tuple[tuple, ...]:
        """One label per column of ``T``: ``("node", node, "uz")``, ``("hinge", k, "rotation")``
        or ``("combination", j, "")``."""
        return self._constraint[1]

    def free_index(self, node: int, component: str | int) -> int | None:
        """Column of ``T`` (index in ``q``) of a physical dof kept as a free coordinate, or
        ``None`` if that dof is slaved or supported."""
        return self._free_lookup.get(("node", int(node), COMPONENTS[component_index(component)]))

    def hinge_free_index(self, hinge: int) -> int | None:
        """Column of ``T`` of the relative rotation of ``hinges[hinge]`` (``None`` if fixed)."""
        return self._free_lookup.get(("hinge", int(hinge), "rotation"))

    @functools.cached_property
    def _free_lookup(self) -> dict:
        return {label: i for i, label in enumerate(self._constraint[1])}

    # ---------------------------------------------------------------- matrices
    def matrices(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Global stiffness K (N/m, N/rad, N m/rad) and mass M (kg, kg m, kg m²) in the full
        6-dof-per-node numbering, without constraints (springs and hinge springs included)."""
        K, M = self._matrices
        return K.copy(), M.copy()

    def constraint_matrix(self) -> sp.csr_matrix:
        """``T`` (n_dofs × n_free) with ``u = T q`` for every admissible displacement."""
        return self._constraint[0].copy()

    def reduced_matrices(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """``(Tᵀ K T, Tᵀ M T)`` in the free coordinates ``q``."""
        K, M = self._matrices
        T = self._constraint[0]
        Kr = (T.T @ K @ T).tocsr()
        Mr = (T.T @ M @ T).tocsr()
        return _symmetrise(Kr), _symmetrise(Mr)

    def node_dofs(self, node: int) -> np.ndarray:
        """The six global dof numbers ``6 node + (0..5)`` of ``node`` in the full numbering."""
        if not (isinstance(node, int | np.integer) and 0 <= int(node) < self.n_nodes):
            raise InvalidParameter(
                f"node must be a node index in [0, {self.n_nodes - 1}]; got {node!r}"
            )
        return DOFS_PER_NODE * int(node) + np.arange(DOFS_PER_NODE)

    def selection_matrix(
        self,
        nodes: Sequence[int],
        components: Sequence[str | int] = COMPONENTS,
        *,
        offsets_m: np.ndarray | Sequence | None = None,
        reduced: bool = True,
    ) -> sp.csr_matrix:
        """Sparse operator from the frame's coordinates to chosen physical dofs.

        Why: another model (the rubber blade's vertebra points) is coupled to frame nodes (the
        lever claws) through the displacements there, and those are linear in the frame's
        coordinates. Row ``r = i * len(components) + k`` gives component ``components[k]`` of
        the point attached to ``nodes[i]``. With ``reduced`` (default) the columns are the free
        coordinates ``q`` (rows of :meth:`constraint_matrix`, so hinges, ties and supports are
        honoured); otherwise the full numbering (identity rows, for use with
        :meth:`matrices`).

        ``offsets_m`` (len(nodes), 3), optional: the point sits rigidly at ``x_node + offset``
        (a claw below the lever's centroid line), so its translation is
        ``u + θ × offset``; rotations are the node's.
        """
        nodes = [int(n) for n in np.atleast_1d(np.asarray(nodes))]
        comps = [component_index(c) for c in (
            (components,) if isinstance(components, str | int) else components
        )]
        if not comps:
            raise InvalidParameter("components must name at least one of ux..rz")
        for n in nodes:
            self.node_dofs(n)  # validates
        if offsets_m is None:
            offsets = np.zeros((len(nodes), 3))
        else:
            offsets = np.asarray(offsets_m, dtype=float)
            if offsets.shape != (len(nodes), 3) or not np.all(np.isfinite(offsets)):
                raise InvalidParameter(
                    f"offsets_m must be finite with shape ({len(nodes)}, 3); got "
                    f"{offsets.shape}"
                )
        rows, cols, vals = [], [], []
        for i, (n, r) in enumerate(zip(nodes, offsets, strict=True)):
            lever = np.array([[0.0, r[2], -r[1]], [-r[2], 0.0, r[0]], [r[1], -r[0], 0.0]])
            for k, c in enumerate(comps):
                row = i * len(comps) + k
                rows.append(row)
                cols.append(6 * n + c)
                vals.append(1.0)
                if c < 3:
                    for j in range(3):
                        if lever[c, j] != 0.0:
                            rows.append(row)
                            cols.append(6 * n + 3 + j)
                            vals.append(float(lever[c, j]))
        S = sp.csr_matrix(
            (vals, (rows, cols)), shape=(len(nodes) * len(comps), self.n_dofs)
        )
        if reduced:
            S = (S @ self._constraint[0]).tocsr()
        S.eliminate_zeros()
        return S

    def total_mass_kg(self) -> float:
        """Beams ``Σ ρ A L`` plus point masses: what any rigid translation must carry."""
        total = sum(p.mass_kg for p in self.point_masses)
        for b in self.beams:
            length = np.linalg.norm(self.nodes_m[b.node_j] - self.nodes_m[b.node_i])
            total += b.material.density_kg_m3 * b.section.area_m2 * length
        return float(total)

    @functools.cached_property
    def _matrices(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        n = self.n_dofs
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        kv: list[np.ndarray] = []
        mv: list[np.ndarray] = []
        if self.beams:
            xi = self.nodes_m[[b.node_i for b in self.beams]]
            xj = self.nodes_m[[b.node_j for b in self.beams]]
            length = np.linalg.norm(xj - xi, axis=1)
            k_loc, m_loc = beam_matrices_local(
                length, [b.section for b in self.beams], [b.material for b in self.beams]
            )
            R = np.stack([beam_rotation(a, c, b.orientation) for a, c, b in zip(xi, xj, self.beams,
                                                                                 strict=True)])
            T = np.zeros((len(self.beams), 12, 12))
            for blk in range(4):
                T[:, 3 * blk : 3 * blk + 3, 3 * blk : 3 * blk + 3] = R
            k_gl = np.einsum("eji,ejk,ekl->eil", T, k_loc, T)
            m_gl = np.einsum("eji,ejk,ekl->eil", T, m_loc, T)
            base = np.arange(DOFS_PER_NODE)
            edofs = np.array(
                [np.concatenate([6 * b.node_i + base, 6 * b.node_j + base]) for b in self.beams]
            )
            rows.append(np.repeat(edofs, 12, axis=1).ravel())
            cols.append(np.tile(edofs, (1, 12)).ravel())
            kv.append(k_gl.ravel())
            mv.append(m_gl.ravel())
        for p in self.point_masses:
            d = 6 * p.node + np.arange(6)
            block = np.zeros((6, 6))
            block[:3, :3] = p.mass_kg * np.eye(3)
            block[3:, 3:] = np.asarray(p.inertia_kg_m2)
            rows.append(np.repeat(d, 6))
            cols.append(np.tile(d, 6))
            mv.append(block.ravel())
            kv.append(np.zeros(36))
        for s in self.springs:
            da = 6 * s.node + s.component
            if s.node_b is None:
                rows.append(np.array([da]))
                cols.append(np.array([da]))
                kv.append(np.array([s.stiffness]))
            else:
                db = 6 * s.node_b + s.component
                rows.append(np.array([da, da, db, db]))
                cols.append(np.array([da, db, da, db]))
                kv.append(s.stiffness * np.array([1.0, -1.0, -1.0, 1.0]))
            mv.append(np.zeros_like(kv[-1]))
        for h in self.hinges:
            if h.stiffness_n_m_per_rad == 0.0:
                continue
            g_idx = np.concatenate([6 * h.node_a + np.arange(3, 6), 6 * h.node_b + np.arange(3, 6)])
            g = np.concatenate([-np.asarray(h.axis), np.asarray(h.axis)])
            rows.append(np.repeat(g_idx, 6))
            cols.append(np.tile(g_idx, 6))
            kv.append(h.stiffness_n_m_per_rad * np.outer(g, g).ravel())
            mv.append(np.zeros(36))
        if rows:
            r = np.concatenate(rows)
            c = np.concatenate(cols)
            K = sp.coo_matrix((np.concatenate(kv), (r, c)), shape=(n, n)).tocsr()
            M = sp.coo_matrix((np.concatenate(mv), (r, c)), shape=(n, n)).tocsr()
        else:
            K = sp.csr_matrix((n, n))
            M = sp.csr_matrix((n, n))
        K.sum_duplicates()
        M.sum_duplicates()
        return _symmetrise(K), _symmetrise(M)

    @functools.cached_property
    def _constraint(self) -> tuple[sp.csr_matrix, tuple[tuple, ...]]:
        return _build_constraint(self)


def _symmetrise(A: sp.spmatrix) -> sp.csr_matrix:
    return ((A + A.T) * 0.5).tocsr()


def _build_constraint(frame: Frame) -> tuple[sp.csr_matrix, tuple[tuple, ...]]:
    """Master–slave elimination of hinges and ties, then removal of supported coordinates."""
    n_phys = frame.n_dofs
    n_h = len(frame.hinges)
    # dependency of each slaved extended dof on other extended dofs (hinge k -> n_phys + k)
    depends: dict[int, dict[int, float]] = {}
    for k, h in enumerate(frame.hinges):
        a, b = 6 * h.node_a, 6 * h.node_b
        for c in range(3):
            depends[b + c] = {a + c: 1.0}
        for c in range(3):
            row = {a + 3 + c: 1.0}
            if h.axis[c] != 0.0:
                row[n_phys + k] = h.axis[c]
            depends[b + 3 + c] = row
    for t in frame.ties:
        a, b = 6 * t.node_a, 6 * t.node_b
        r = frame.nodes_m[t.node_b] - frame.nodes_m[t.node_a]
        # u_b = u_a + theta_a x r, i.e. u_b[c] += sum_j cross-coefficients * theta_a[j]
        lever = np.array([[0.0, r[2], -r[1]], [-r[2], 0.0, r[0]], [r[1], -r[0], 0.0]])
        for c in range(3):
            row = {a + c: 1.0}
            for j in range(3):
                if lever[c, j] != 0.0:
                    row[a + 3 + j] = float(lever[c, j])
            depends[b + c] = row
        if t.rotations:
            for c in range(3):
                depends[b + 3 + c] = {a + 3 + c: 1.0}

    resolved: dict[int, dict[int, float]] = {}
    visiting: set[int] = set()

    def resolve(d: int) -> dict[int, float]:
        if d not in depends:
            return {d: 1.0}
        if d in resolved:
            return resolved[d]
        if d in visiting:
            node = d // 6
            raise InvalidParameter(
                f"hinges/ties form a closed loop through node {node}; a loop of joints cannot be "
                "eliminated master-to-slave (open the loop with a spring or a single tie)"
            )
        visiting.add(d)
        out: dict[int, float] = {}
        for m, coef in depends[d].items():
            for e, ce in resolve(m).items():
                out[e] = out.get(e, 0.0) + coef * ce
        visiting.discard(d)
        out = {e: v for e, v in out.items() if v != 0.0}
        resolved[d] = out
        return out

    rows = [resolve(d) for d in range(n_phys)]
    independent = [d for d in range(n_phys + n_h) if d not in depends]

    # supports: fix coordinates; iterate while a supported row has a single surviving entry
    fixed_rows = sorted({6 * s.node + c for s in frame.supports for c in s.components})
    removed: set[int] = set()
    pending = list(fixed_rows)
    changed = True
    while changed:
        changed = False
        still = []
        for d in pending:
            live = {e: v for e, v in rows[d].items() if e not in removed and abs(v) > 0.0}
            if len(live) == 0:
                continue
            if len(live) == 1:
                removed.add(next(iter(live)))
                changed = True
            else:
                still.append(d)
        pending = still
    keep = [e for e in independent if e not in removed]
    labels: list[tuple] = []
    for e in keep:
        if e < n_phys:
            labels.append(("node", e // 6, COMPONENTS[e % 6]))
        else:
            labels.append(("hinge", e - n_phys, "rotation"))
    col_of = {e: i for i, e in enumerate(keep)}
    r_idx, c_idx, vals = [], [], []
    for d, row in enumerate(rows):
        for e, v in row.items():
            if e in col_of:
                r_idx.append(d)
                c_idx.append(col_of[e])
                vals.append(v)
    T0 = sp.csr_matrix((vals, (r_idx, c_idx)), shape=(n_phys, len(keep)))
    if not pending:
        return T0, tuple(labels)

    # general case: supports on combinations of free coordinates -> null space of those rows
    C = T0[pending, :].toarray()
    involved = np.flatnonzero(np.any(C != 0.0, axis=0))
    N = scipy.linalg.null_space(C[:, involved])
    others = np.setdiff1d(np.arange(len(keep)), involved)
    P = sp.lil_matrix((len(keep), others.size + N.shape[1]))
    for i, col in enumerate(others):
        P[col, i] = 1.0
    P[np.ix_(involved, others.size + np.arange(N.shape[1]))] = N
    T = (T0 @ P.tocsr()).tocsr()
    T.data[np.abs(T.data) < 1e-14] = 0.0
    T.eliminate_zeros()
    labels = [labels[i] for i in others] + [("combination", j, "") for j in range(N.shape[1])]
    logger.debug("supports on combined coordinates: %d null-space coordinates", N.shape[1])
    return T, tuple(labels)


# --------------------------------------------------------------------------------------------
# coupling to other models


def _as_csr(name: str, A) -> sp.csr_matrix:
    A = sp.csr_matrix(A, dtype=float)
    if not np.all(np.isfinite(A.data)):
        raise InvalidParameter(f"{name} must be finite")
    return A


def penalty_coupling(
    selection_a: sp.spmatrix,
    selection_b: sp.spmatrix,
    stiffness: float | np.ndarray,
) -> sp.csr_matrix:
    """Stiffness of penalty springs joining two models, over the stacked coordinates.

    Why: the lead couples the blade's vertebra points to the lever claws without merging the
    two numberings. With ``S_a`` (m, n_a) and ``S_b`` (m, n_b) giving the m coupled
    displacements of each model (e.g. :meth:`Frame.selection_matrix`), the springs store
    ``½ Σ k_r ((S_a z_a − S_b z_b)_r)²``, so the returned (n_a + n_b)² matrix is
    ``Gᵀ diag(k) G`` with ``G = [S_a, −S_b]``; add it to ``block_diag(K_a, K_b)``.
    ``stiffness`` (N/m or N m/rad) is one value or one per row. The frequency error of a stiff
    penalty against a rigid joint falls like ``1/k``: with ``k`` = 10³ × the joined elements'
    ``EA/h`` (translations) and ``EI/h`` (rotations) it is below 10⁻⁴ (tested, two half
    beams); beyond about 10⁵ × the round-off of the rigid-body modes grows (the same ``k`` on
    rotations as on translations is far too stiff). Prefer :func:`tie_elimination` for truly
    rigid joints, penalties for compliant ones (a claw with its own stiffness).
    """
    Sa = _as_csr("selection_a", selection_a)
    Sb = _as_csr("selection_b", selection_b)
    if Sa.shape[0] != Sb.shape[0]:
        raise InvalidParameter(
            f"selection_a and selection_b must have the same number of rows; got "
            f"{Sa.shape[0]} and {Sb.shape[0]}"
        )
    k = np.asarray(stiffness, dtype=float).ravel()
    if k.size == 1:
        k = np.full(Sa.shape[0], k[0])
    if k.size != Sa.shape[0] or not np.all(np.isfinite(k)) or np.any(k < 0.0):
        raise InvalidParameter(
            f"stiffness must be one finite value >= 0 or {Sa.shape[0]} of them; got "
            f"{np.asarray(stiffness)!r}"
        )
    G = sp.hstack([Sa, -Sb]).tocsr()
    return _symmetrise(G.T @ sp.diags(k) @ G)


def tie_elimination(
    master_selection: sp.spmatrix, n_slave: int, slave_dofs: Sequence[int]
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Transformation that slaves dofs of one model to displacements of another (rigid tie).

    Why: the exact (penalty-free) alternative to :func:`penalty_coupling`. Over the stacked
    coordinates ``z = [z_a; z_b]`` (``z_a`` the master model's n_a coordinates, ``z_b`` the
    slave model's ``n_slave``), impose ``z_b[slave_dofs[r]] = (S_a z_a)_r``. Returns ``T``
    (n_a + n_slave, n_a + n_slave − m) with ``z = T [z_a; z_b[kept]]`` and ``kept``, the
    slave model's dofs that stay free (ascending). Reduce with ``Tᵀ K T`` and ``Tᵀ M T``
    (``K``, ``M`` the block-diagonal stacked matrices).
    """
    Sa = _as_csr("master_selection", master_selection)
    if not isinstance(n_slave, int | np.integer) or n_slave < 1:
        raise InvalidParameter(f"n_slave must be an integer >= 1; got {n_slave!r}")
    slaves = np.asarray(slave_dofs, dtype=int).ravel()
    if slaves.size != Sa.shape[0]:
        raise InvalidParameter(
            f"slave_dofs must have one entry per row of master_selection ({Sa.shape[0]}); "
            f"got {slaves.size}"
        )
    if np.unique(slaves).size != slaves.size or np.any(slaves < 0) or np.any(slaves >= n_slave):
        raise InvalidParameter(
            f"slave_dofs must be distinct integers in [0, {n_slave - 1}]; got {slaves.tolist()}"
        )
    n_a = Sa.shape[1]
    kept = np.setdiff1d(np.arange(n_slave), slaves)
    top = sp.hstack([sp.identity(n_a, format="csr"), sp.csr_matrix((n_a, kept.size))])
    keep_rows = sp.csr_matrix(
        (np.ones(kept.size), (kept, np.arange(kept.size))), shape=(n_slave, kept.size)
    )
    pick = sp.csr_matrix(
        (np.ones(slaves.size), (slaves, np.arange(slaves.size))), shape=(n_slave, slaves.size)
    )
    bottom = sp.hstack([pick @ Sa, keep_rows])
    return sp.vstack([top, bottom]).tocsr(), kept


# --------------------------------------------------------------------------------------------
# builder


class FrameBuilder:
    """Mutable helper that accumulates nodes and items, then :meth:`build` s a frozen
    :class:`Frame`. Every ``add_*`` returns the index of what it added (node ids for nodes)."""

    def __init__(self) -> None:
        self._nodes: list[tuple[float, float, float]] = []
        self._beams: list[Beam] = []
        self._masses: list[PointMass] = []
        self._springs: list[Spring] = []
        self._hinges: list[Hinge] = []
        self._ties: list[RigidTie] = []
        self._supports: list[Support] = []

    @property
    def n_nodes(self) -> int:
        return len(self._nodes)

    def add_node(self, xyz_m: Sequence[float]) -> int:
        """Add a node at ``xyz_m`` (m, global axes); returns its id."""
        p = np.asarray(xyz_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InvalidParameter(f"xyz_m must be 3 finite numbers; got {xyz_m!r}")
        self._nodes.append((float(p[0]), float(p[1]), float(p[2])))
        return len(self._nodes) - 1

    def add_beam(
        self,
        node_i: int,
        node_j: int,
        section: BeamSection,
        material: BeamMaterial,
        orientation: Sequence[float] = (0.0, 1.0, 0.0),
    ) -> int:
        """Add one beam element between existing nodes (see :class:`Beam`); returns its index."""
        self._beams.append(Beam(node_i, node_j, section, material, tuple(orientation)))
        return len(self._beams) - 1

    def add_beam_line(
        self,
        node_i: int,
        node_j: int,
        n_elements: int,
        section: BeamSection,
        material: BeamMaterial,
        orientation: Sequence[float] = (0.0, 1.0, 0.0),
    ) -> list[int]:
        """Straight beam from existing ``node_i`` to existing ``node_j`` in ``n_elements`` equal
        elements (new interior nodes); returns all node ids along the line, ends included."""
        if not isinstance(n_elements, int | np.integer) or n_elements < 1:
            raise InvalidParameter(f"n_elements must be an integer >= 1; got {n_elements!r}")
        a = np.asarray(self._nodes[node_i])
        b = np.asarray(self._nodes[node_j])
        ids = [node_i]
        for s in np.linspace(0.0, 1.0, n_elements + 1)[1:-1]:
            ids.append(self.add_node(a + s * (b - a)))
        ids.append(node_j)
        for p, q in zip(ids[:-1], ids[1:], strict=True):
            self.add_beam(p, q, section, material, orientation)
        return ids

    def add_point_mass(
        self, node: int, mass_kg: float, inertia_kg_m2: Sequence = (0.0, 0.0, 0.0)
    ) -> int:
        """Lumped mass and rotary inertia at ``node`` (see :class:`PointMass`)."""
        self._masses.append(PointMass(node, mass_kg, tuple(np.asarray(inertia_kg_m2).tolist())))
        return len(self._masses) - 1

    def add_spring(
        self, node: int, component: str | int, stiffness: float, node_b: int | None = None
    ) -> int:
        """Spring on one global component, to ground or to ``node_b`` (see :class:`Spring`)."""
        self._springs.append(Spring(node, component, stiffness, node_b))
        return len(self._springs) - 1

    def add_hinge(
        self,
        node_a: int,
        axis: Sequence[float],
        node_b: int | None = None,
        stiffness_n_m_per_rad: float = 0.0,
    ) -> int:
        """Hinge at ``node_a`` about ``axis``; creates the coincident slave node when
        ``node_b`` is None. Returns the slave node id."""
        if node_b is None:
            node_b = self.add_node(self._nodes[node_a])
        self._hinges.append(Hinge(node_a, node_b, tuple(axis), stiffness_n_m_per_rad))
        return node_b

    def add_tie(self, node_a: int, node_b: int, rotations: bool = True) -> int:
        """Slave ``node_b`` rigidly to ``node_a`` (see :class:`RigidTie`); returns its index."""
        self._ties.append(RigidTie(node_a, node_b, rotations))
        return len(self._ties) - 1

    def add_support(self, node: int, components: Iterable = COMPONENTS) -> int:
        """Fix ``components`` of ``node`` (default: clamp all six); returns its index."""
        comps = (components,) if isinstance(components, str | int) else tuple(components)
        self._supports.append(Support(node, comps))
        return len(self._supports) - 1

    def build(self) -> Frame:
        """The immutable :class:`Frame` of everything added so far (validated here)."""
        return Frame(
            nodes_m=np.asarray(self._nodes, dtype=float).reshape(-1, 3),
            beams=tuple(self._beams),
            point_masses=tuple(self._masses),
            springs=tuple(self._springs),
            hinges=tuple(self._hinges),
            ties=tuple(self._ties),
            supports=tuple(self._supports),
        )


# --------------------------------------------------------------------------------------------
# modes


@dataclass(frozen=True, eq=False)
class FrameModes:
    """Elastic modes of a frame, rigid-body (zero-frequency) modes separated out.

    ``shapes`` (n_dofs, n_modes) are in the full 6-dof-per-node numbering, ``reduced_shapes``
    (n_free, n_modes) in ``q``; both mass-normalised (``φᵀ M φ = 1``, M in kg) and signed so
    that the entry of largest magnitude is positive. ``rigid_body_shapes`` (n_dofs,
    n_rigid_body) span the zero-frequency space (rigid-body motions and mechanisms).
    """

    frequency_hz: np.ndarray
    shapes: np.ndarray
    reduced_shapes: np.ndarray
    n_rigid_body: int
    rigid_body_shapes: np.ndarray


_ROUNDOFF_FACTOR = 10.0  # rigid-body test: |lambda| below this many round-off floors


def _largest_entry_signs(X: np.ndarray) -> np.ndarray:
    """Per column, +1 or -1 so that the entry of largest magnitude becomes positive."""
    if X.size == 0:
        return np.ones(X.shape[1])
    idx = np.argmax(np.abs(X), axis=0)
    signs = np.sign(X[idx, np.arange(X.shape[1])])
    signs[signs == 0] = 1.0
    return signs


def free_modes(
    frame: Frame,
    n_modes: int = 10,
    *,
    shift_hz: float = 1.0,
    rigid_body_hz: float | None = None,
    dense_max_dofs: int = 200,
) -> FrameModes:
    """Lowest ``n_modes`` elastic modes of ``frame`` (with its supports and joints).

    The pencil is shifted, ``σ = −(2π shift_hz)²`` (``K − σM`` is positive definite even for a
    free structure), and solved in shift-invert form: ``scipy.sparse.linalg.eigsh(K, M,
    sigma=σ)`` with a seeded start vector followed by a Rayleigh–Ritz step on the returned
    subspace, or dense ``scipy.linalg.eigh(M, K − σM)`` for at most ``dense_max_dofs`` free
    coordinates. Both work on the Jacobi-scaled pencil (``diag(K − σM) = 1``): without it, a
    ball-jointed beam's frequencies came out 0.1–2 % off through the sparse LU. Keep
    ``shift_hz`` below the first elastic mode of interest (1 Hz suits wiper structures); modes
    are returned in ascending frequency anyway. A ~100-node lever tree (540 free coordinates)
    takes about 0.07 s on one core.

    Rigid-body modes (and mechanisms) have a zero eigenvalue that round-off turns into a small
    number of either sign whose size grows with the mesh's stiffness contrast (up to ~1 rad²/s²
    for millimetre elements of steel). A mode ``φ`` is therefore classed as rigid-body when
    ``|λ| < 10 ε |φ|ᵀ|K||φ| / φᵀMφ``, ten times the round-off floor of its own Rayleigh
    quotient (measured: rigid modes sit at 0.01–0.3 of the floor, elastic ones ≥ 10⁵ above it,
    even with 400 elements on a 0.5 m beam). Pass ``rigid_body_hz`` to use a plain frequency
    threshold instead. The count is returned as ``n_rigid_body``.
    """
    if not isinstance(n_modes, int | np.integer) or n_modes < 1:
        raise InvalidParameter(f"n_modes must be an integer >= 1; got {n_modes!r}")
    shift_hz = _positive("shift_hz", shift_hz)
    if rigid_body_hz is not None:
        rigid_body_hz = _positive("rigid_body_hz", rigid_body_hz)
    Kr, Mr = frame.reduced_matrices()
    n = Kr.shape[0]
    if n == 0:
        raise InvalidParameter("frame has no free coordinates (everything is supported)")
    sigma = -((2.0 * np.pi * shift_hz) ** 2)
    abs_k = abs(Kr)

    def classify(lam: np.ndarray, X: np.ndarray) -> np.ndarray:
        if rigid_body_hz is not None:
            return np.sqrt(np.clip(lam, 0.0, None)) / (2.0 * np.pi) < rigid_body_hz
        ax = np.abs(X)
        floor = (
            _ROUNDOFF_FACTOR
            * np.finfo(float).eps
            * np.einsum("ij,ij->j", ax, abs_k @ ax)
            / np.einsum("ij,ij->j", X, Mr @ X)
        )
        return np.abs(lam) < floor

    # Jacobi scaling: rotations (rad) and translations (m) differ in stiffness by ~10 decades;
    # unscaled, SuperLU's solves of K - sigma M lost 5 digits on a ball-jointed beam and eigsh
    # returned frequencies 0.1-2 % off (residuals 6-40 %); scaled, residuals are ~1e-6
    diag = (Kr - sigma * Mr).diagonal()
    if np.any(diag <= 0.0):
        bad = frame.free_dof_labels()[int(np.flatnonzero(diag <= 0.0)[0])]
        raise ConvergenceError(
            f"frame coordinate {bad} has neither stiffness nor mass (a node not attached to "
            "any beam, spring or mass?); support it or give it mass"
        )
    scale = sp.diags(1.0 / np.sqrt(diag))
    Ks = (scale @ Kr @ scale).tocsc()
    Ms = (scale @ Mr @ scale).tocsc()
    if n <= dense_max_dofs:
        try:
            # driver "gv" (QR): divide-and-conquer ("gvd") measured 40x slower on beam
            # pencils, whose mass entries span 20 decades (round-off dust down to 1e-22)
            mu, Y = scipy.linalg.eigh(
                Ms.toarray(), (Ks - sigma * Ms).toarray(), driver="gv"
            )
        except np.linalg.LinAlgError as exc:
            raise ConvergenceError(
                f"frame eigen solve failed ({exc}); K - sigma*M is not positive definite: a dof "
                "with neither stiffness nor mass (a node not attached to any beam or mass?)"
            ) from exc
        keep = mu > 0.0
        lam = sigma + 1.0 / mu[keep]
        X = scale @ Y[:, keep]
        order = np.argsort(lam)
        lam, X = lam[order], X[:, order]
        rigid = classify(lam, X)
    else:
        rng = np.random.default_rng(0)
        k = min(n - 1, n_modes + 12)
        while True:
            try:
                lam, Y = spla.eigsh(
                    Ks, k=k, M=Ms, sigma=sigma, which="LM", v0=rng.standard_normal(n),
                )
            except (spla.ArpackNoConvergence, RuntimeError) as exc:
                raise ConvergenceError(
                    f"frame eigsh failed ({exc}); try another shift_hz or check that every "
                    "node carries stiffness and mass"
                ) from exc
            # Rayleigh-Ritz on the converged subspace: cheap (k x k) and it squares the
            # remaining eigenvector error in the frequencies
            Y = Y / np.sqrt(np.einsum("ij,ij->j", Y, Ms @ Y))
            lam, Z = scipy.linalg.eigh(Y.T @ (Ks @ Y), Y.T @ (Ms @ Y))
            X = scale @ (Y @ Z)
            rigid = classify(lam, X)
            if np.count_nonzero(~rigid) >= n_modes or k >= n - 1:
                break
            k = min(n - 1, 2 * k)

    n_rigid = int(np.count_nonzero(rigid))
    elastic = np.flatnonzero(~rigid)[:n_modes]
    if elastic.size < n_modes:
        logger.warning("frame has only %d elastic modes of %d requested", elastic.size, n_modes)
    Xe = X[:, elastic]
    Xe = Xe / np.sqrt(np.einsum("ij,ij->j", Xe, Mr @ Xe))
    Xr = X[:, rigid]
    Xr = Xr / np.sqrt(np.einsum("ij,ij->j", Xr, Mr @ Xr))
    T = frame.constraint_matrix()
    full = np.asarray(T @ Xe)
    signs = _largest_entry_signs(full)
    full, Xe = full * signs, Xe * signs
    freq = np.sqrt(np.clip(lam[elastic], 0.0, None)) / (2.0 * np.pi)
    logger.debug("frame modes: %d rigid-body, %d elastic returned", n_rigid, elastic.size)
    return FrameModes(
        frequency_hz=_frozen_array(freq),
        shapes=_frozen_array(full),
        reduced_shapes=_frozen_array(Xe),
        n_rigid_body=n_rigid,
        rigid_body_shapes=_frozen_array(np.asarray(T @ Xr)),
    )
