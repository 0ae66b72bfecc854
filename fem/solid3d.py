"""A short blade segment in 3D quadratic solids: the check of the extruded-section model.

The platform's blade is a 2D plane-strain section, preloaded on the glass, extruded along
the blade with 1D quadratic elements and reduced on section waves (``fem.section``,
``fem.extrusion``, ``fem.section_basis``). This module builds the same segment as an
ordinary 3D finite element model, written independently of the extrusion algebra: the
section's quadrilaterals are swept along ``x`` into trilinear hexahedra (``skfem.MeshHex``)
carrying triquadratic 27-node elements (``skfem.ElementHex2`` x 3 components), the
stiffness is integrated at the 3D Gauss points (3 x 3 x 3) from the neo-Hookean tangent
``dP/dF`` (with its initial-stress term) evaluated on the 3D displacement gradient, and the
boundary conditions and the contact act on 3D nodes.

What is shared with the section model, on purpose: the preloaded state (the 2D preload is
uniform along the blade, so its displacement is mapped onto every plane of 3D nodes; its
axial gradient, computed by the 3D element, is zero: ``F_xx = 1`` as in plane strain), the
material law (``fem.preload.neo_hookean``) and the contact points with their penalty,
glass normal and friction (``fem.assembly.ContactLine``). What is not: the mesh, the
element, the quadrature, the assembly and the way the contact is discretised along the
blade (a penalty per 3D node with its tributary length, where ``fem.assembly`` integrates
the section's contact points along the blade at Gauss stations).

Why hexahedra swept from the section rather than an independent tetrahedral mesh: the
triquadratic hexahedron on the swept mesh spans exactly the unreduced extruded model's
space (9-node quadrilateral times 3-node line), so the two must agree to rounding where
they discretise the same terms (``tests/test_fem_solid3d.py`` checks the stiffness and
mass matrices entry by entry), and every difference of the *reduced* model is then its
reduction, not a mesh difference. A tetrahedral mesh of this section (nu = 0.49, a 0.5 mm
lip tip next to a steel strip) at a size this machine solves would add its own locking
and mesh error, and the comparison could not tell them apart.

Boundary conditions: every DOF of the steel vertebrae is held (clamped) at every station;
the segment's end faces are free; the glass is rigid and flat and moves at a steady speed
(no windscreen, no levers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import skfem
from scipy.spatial import cKDTree

from chatter import InvalidParameter
from fem.assembly import ContactLine
from fem.materials import RUBBER, VERTEBRA_STEEL
from fem.preload import Preload, neo_hookean
from fem.section import _scatter, section_basis
from fem.section_mesh import STEEL, SectionMesh

#: Quadrature order of the hexahedra: 3 x 3 x 3 Gauss points, the section's 3 x 3
#: (``fem.section.INTORDER``) times the line's 3.
SOLID_INTORDER = 4

_MATCH_TOL_M = 1e-9


@dataclass(frozen=True)
class SolidSegment:
    """The segment's 3D model linearised about the preloaded state (SI, all DOFs).

    ``K`` holds the rubber's and the steel's tangent stiffness (material and initial
    stress) and the preload's shoulder-head contact springs; the glass contact is added by
    :func:`solid_contact_matrices`. ``plane[d]`` and ``section_dof[d]`` say where 3D DOF
    ``d`` sits: the index of its plane of nodes along ``x`` (vertex planes and element
    mid-planes, ascending) and the section DOF at the same ``(y, z)`` and component.
    ``tributary_m[j]`` is plane ``j``'s share of the segment's length (Simpson weights of
    the quadratic elements: ``h/6``, ``4h/6``, ``h/6`` per element).
    """

    mesh: skfem.MeshHex
    basis: skfem.CellBasis
    material: np.ndarray
    K: sp.csr_matrix
    M: sp.csr_matrix
    held_dofs: np.ndarray
    plane: np.ndarray
    section_dof: np.ndarray
    x_planes_m: np.ndarray
    tributary_m: np.ndarray

    @property
    def n_dofs(self) -> int:
        return self.K.shape[0]

    @property
    def free_dofs(self) -> np.ndarray:
        return np.setdiff1d(np.arange(self.n_dofs), self.held_dofs)

    def dofs_of(self, section_dofs: np.ndarray) -> np.ndarray:
        """3D DOFs (n_planes, len(section_dofs)) on the given section DOFs, plane by plane."""
        return _dofs_on(self.plane, self.section_dof, len(self.x_planes_m), section_dofs)


def _dofs_on(plane: np.ndarray, section_dof: np.ndarray, n_planes: int,
             section_dofs: np.ndarray) -> np.ndarray:
    table = np.full((n_planes, int(section_dof.max()) + 1), -1)
    table[plane, section_dof] = np.arange(len(plane))
    out = table[:, np.asarray(section_dofs, dtype=int)]
    if np.any(out < 0):
        raise InvalidParameter("section_dofs: a section DOF has no 3D node")
    return out


def sweep_mesh(smesh: SectionMesh, length_m: float, n_elements: int
               ) -> tuple[skfem.MeshHex, np.ndarray]:
    """The section's quadrilaterals swept along ``x`` from ``-length/2`` to ``+length/2``.

    Returns the hexahedral mesh (coordinates ``x, y, z``) and each hexahedron's material
    (the section element's). Vertex order per hexahedron follows ``skfem.MeshHex``'s
    reference cell with its first axis along ``x`` and the other two the quadrilateral's.
    """
    if not (length_m > 0 and n_elements >= 1):
        raise InvalidParameter(
            f"length_m, n_elements: expected > 0 and >= 1, got {length_m:g}, {n_elements}"
        )
    p2, t2 = smesh.mesh.p, smesh.mesh.t
    nv = p2.shape[1]
    x = np.linspace(-length_m / 2, length_m / 2, n_elements + 1)
    p = np.vstack([np.repeat(x, nv), np.tile(p2[0], len(x)), np.tile(p2[1], len(x))])
    a, b, c, d = t2
    cells = []
    for k in range(n_elements):
        lo, hi = k * nv, (k + 1) * nv
        # reference vertices (x, s, t): 000 001 010 100 011 101 110 111, with the
        # quadrilateral's a = (0, 0), b = (1, 0), c = (1, 1), d = (0, 1)
        cells.append(np.vstack([lo + a, lo + d, lo + b, hi + a, lo + c, hi + d, hi + b, hi + c]))
    t = np.hstack(cells)
    mesh = skfem.MeshHex(p, t)
    return mesh, np.tile(smesh.material, n_elements)


def _dof_components(basis: skfem.CellBasis) -> np.ndarray:
    """Component (0 = x, 1 = y, 2 = z) of every DOF of a vector basis."""
    comp = np.full(basis.N, -1)
    for name in ("nodal_dofs", "edge_dofs", "facet_dofs", "interior_dofs"):
        table = getattr(basis, name, None)
        if table is None or np.size(table) == 0:
            continue
        for c in range(table.shape[0]):
            comp[table[c]] = c
    if np.any(comp < 0):
        raise InvalidParameter("basis: a DOF has no component (expected a 3-vector basis)")
    return comp


def _locate(basis3: skfem.CellBasis, smesh: SectionMesh, x_planes: np.ndarray):
    """(plane, section DOF) of every 3D DOF, by position and component."""
    sbasis = section_basis(smesh)
    sloc = sbasis.doflocs  # (2, n_sec), components interleaved: DOF = 3 * point + component
    points = sloc[:, 0::3].T
    comp3 = _dof_components(basis3)
    loc3 = basis3.doflocs
    dist, idx = cKDTree(points).query(loc3[1:].T)
    if dist.max() > _MATCH_TOL_M:
        raise InvalidParameter(f"mesh: a 3D DOF is {dist.max():.3g} m off every section DOF")
    plane = np.searchsorted(x_planes, loc3[0] - _MATCH_TOL_M)
    if np.abs(x_planes[np.minimum(plane, len(x_planes) - 1)] - loc3[0]).max() > _MATCH_TOL_M:
        raise InvalidParameter("mesh: a 3D DOF lies off the planes of nodes")
    return plane, 3 * idx + comp3


def _local_fields(basis: skfem.CellBasis) -> tuple[np.ndarray, np.ndarray]:
    """Gradients (ne, nq, nloc, 9; flattened ``i*3 + J``) and values (ne, nq, nloc, 3)."""
    nloc = len(basis.basis)
    ne, nq = basis.dx.shape
    B = np.empty((ne, nq, nloc, 9))
    N = np.empty((ne, nq, nloc, 3))
    for a in range(nloc):
        f = basis.basis[a][0]
        B[:, :, a] = np.moveaxis(f.grad, (0, 1), (2, 3)).reshape(ne, nq, 9)
        N[:, :, a] = np.moveaxis(np.asarray(f), 0, 2)
    return B, N


def build_solid_segment(smesh: SectionMesh, preload: Preload, *, length_m: float,
                        n_elements: int) -> SolidSegment:
    """The 3D segment about the preload ``preload`` of the section ``smesh`` (see module)."""
    if smesh.mesh.p.shape[1] == 0:
        raise InvalidParameter("smesh: empty section mesh")
    mesh, material = sweep_mesh(smesh, length_m, n_elements)
    element = skfem.ElementVector(skfem.ElementHex2(), dim=3)
    basis = skfem.Basis(mesh, element, intorder=SOLID_INTORDER)
    xv = np.linspace(-length_m / 2, length_m / 2, n_elements + 1)
    x_planes = np.sort(np.concatenate([xv, (xv[:-1] + xv[1:]) / 2]))
    h = np.diff(xv)
    trib = np.zeros(len(x_planes))
    trib[0:-1:2] += h / 6
    trib[2::2] += h / 6
    trib[1::2] += 4 * h / 6
    plane, sec = _locate(basis, smesh, x_planes)
    # the preloaded state on every plane of nodes: u(x, y, z) = u_section(y, z)
    u = np.asarray(preload.u)[sec]
    F = np.eye(3) + np.moveaxis(basis.interpolate(u).grad, (0, 1), (2, 3))  # (ne, nq, 3, 3)
    steel = material == STEEL
    lr, mr = RUBBER.lame
    ls, ms = VERTEBRA_STEEL.lame
    ne, nq = basis.dx.shape
    lam = np.broadcast_to(np.where(steel, ls, lr)[:, None], (ne, nq))
    mu = np.broadcast_to(np.where(steel, ms, mr)[:, None], (ne, nq))
    _, A = neo_hookean(F, lam, mu)
    B, N = _local_fields(basis)
    dx = basis.dx
    AB = np.einsum("eqij,eqbj->eqib", A * dx[..., None, None], B, optimize=True)
    Ke = np.einsum("eqai,eqib->eab", B, AB, optimize=True)
    rho = np.where(steel, VERTEBRA_STEEL.density_kg_m3, RUBBER.density_kg_m3)
    Me = np.einsum("eqai,eqbi,eq->eab", N, N, dx * rho[:, None], optimize=True)
    K = _scatter(basis, Ke)
    M = _scatter(basis, Me)
    sz, hz = preload.self_contact_dofs
    if len(sz):  # the shoulder-head springs of the preload, per node with its length
        k = (np.asarray(preload.self_contact_stiffness_n_m2)[None, :] * trib[:, None]).ravel()
        a3 = _dofs_on(plane, sec, len(x_planes), sz).ravel()
        b3 = _dofs_on(plane, sec, len(x_planes), hz).ravel()
        Ks = sp.csr_matrix((np.concatenate([k, k, -k, -k]),
                            (np.concatenate([a3, b3, a3, b3]), np.concatenate([a3, b3, b3, a3]))),
                           shape=K.shape)
        K = K + Ks
    K = 0.5 * (K + K.T)
    M = 0.5 * (M + M.T)
    return SolidSegment(mesh=mesh, basis=basis, material=material, K=K.tocsr(), M=M.tocsr(),
                        held_dofs=np.unique(basis.element_dofs[:, steel]), plane=plane,
                        section_dof=sec, x_planes_m=x_planes, tributary_m=trib)


def solid_contact_matrices(seg: SolidSegment, contact: ContactLine, *,
                           friction_coefficient: float, sliding_sign: int
                           ) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """``(K_contact_sym, K_friction)`` of the tip on the rigid glass, per 3D node.

    Every 3D node on one of the section's contact points gets the point's penalty times
    its tributary length, along the glass normal ``n``; the friction force ``s mu N`` along
    the glass's sliding direction ``e`` follows the normal force, so its stiffness is
    ``s mu k e n^T`` (unsymmetric), as in ``fem.assembly.contact_matrices``. Only the
    physical contact (force along the glass normal) is modelled.
    """
    if contact.emulated:
        raise InvalidParameter(
            "contact_direction: the 3D segment models the physical contact (glass) only, "
            "got the lip_face emulation"
        )
    if sliding_sign not in (1, -1):
        raise InvalidParameter(f"sliding_sign: accepted values are +1 and -1, got {sliding_sign}")
    if friction_coefficient < 0:
        raise InvalidParameter(f"friction_coefficient: must be >= 0, got {friction_coefficient:g}")
    gy, gz = contact.normal_yz
    ey, ez = gz, -gy
    dy = seg.dofs_of(contact.dofs_y)  # (n_planes, n_points)
    dz = seg.dofs_of(contact.dofs_z)
    k = seg.tributary_m[:, None] * np.asarray(contact.stiffness_n_m2)[None, :]
    dy, dz, k = dy.ravel(), dz.ravel(), k.ravel()
    n = seg.n_dofs
    # gap rows: g = gy u_y + gz u_z at every contact node
    G = sp.csr_matrix((np.concatenate([np.full(k.size, gy), np.full(k.size, gz)]),
                       (np.tile(np.arange(k.size), 2), np.concatenate([dy, dz]))),
                      shape=(k.size, n))
    E = sp.csr_matrix((np.concatenate([np.full(k.size, ey), np.full(k.size, ez)]),
                       (np.tile(np.arange(k.size), 2), np.concatenate([dy, dz]))),
                      shape=(k.size, n))
    K_sym = G.T @ sp.diags(k) @ G
    K_fric = sliding_sign * friction_coefficient * (E.T @ sp.diags(k) @ G)
    return K_sym.tocsr(), sp.csr_matrix(K_fric)
