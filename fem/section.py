"""Cross-section operators of the semi-analytical (extruded-section) finite element method.

The blade is a prism along ``x``. Its displacement ``u = (u_x, u_y, u_z)`` is discretised
with quadratic shape functions on the section mesh (in ``y, z``) times 1D shape functions
along ``x``. The material gradient then splits into an in-plane part, linear in the section
shape functions' gradients, and an axial part, linear in ``du/dx``::

    H(u) = G0(u) + G1(du/dx),   G0 = [0 | du/dy | du/dz],   G1 = [du/dx | 0 | 0]

and the second variation of the strain energy, for any tangent modulus tensor ``A``
(``A_iJkL``, material gradient in, first Piola stress increment out), becomes four section
matrices: ``K00 = ∫ G0:A:G0``, ``K01 = ∫ G0:A:G1``, ``K11 = ∫ G1:A:G1`` and the mass
``M0 = ∫ rho u.v``. The same code serves the unloaded blade (``A`` = linear elasticity) and
the blade preloaded on the glass (``A`` = the neo-Hookean tangent with the initial-stress
term ``delta_ik S_JL`` about the deformed state): one code path, so the linear case checks
the prestressed one.

The element kernels are vectorised numpy over (element, quadrature point) using
scikit-fem's bases, quadrature and DOF maps: scikit-fem's form decorator calls a Python
function per pair of local DOFs (27 x 27 here), which is slower for a 9 x 9 tangent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import skfem

from fem.materials import RUBBER, VERTEBRA_STEEL, Material
from fem.section_mesh import STEEL, SectionMesh

INTORDER = 4  # 3 x 3 Gauss points on quadratic quads


@dataclass(frozen=True)
class SectionOperators:
    """Section matrices (sparse, ``n_dofs x n_dofs``) of the extruded-section method."""

    K00: sp.csr_matrix
    K01: sp.csr_matrix
    K11: sp.csr_matrix
    M0: sp.csr_matrix
    basis: skfem.CellBasis

    @property
    def n_dofs(self) -> int:
        return self.K00.shape[0]


def section_basis(smesh: SectionMesh) -> skfem.CellBasis:
    """Vector (u_x, u_y, u_z) quadratic basis on the section; DOFs interleave the components."""
    element = skfem.ElementVector(skfem.ElementQuad2(), dim=3)
    return skfem.Basis(smesh.mesh, element, intorder=INTORDER)


def linear_tangent(material: Material) -> np.ndarray:
    """Isotropic linear-elastic modulus as a 9 x 9 matrix over flattened gradients (i*3+J)."""
    lam, mu = material.lame
    d = np.eye(3)
    A = (
        lam * np.einsum("ij,kl->ijkl", d, d)
        + mu * (np.einsum("ik,jl->ijkl", d, d) + np.einsum("il,jk->ijkl", d, d))
    )
    return A.reshape(9, 9)


def material_fields(smesh: SectionMesh, basis: skfem.CellBasis):
    """Per-element density and linear tangent (rubber or vertebra steel)."""
    steel = smesh.material == STEEL
    rho = np.where(steel, VERTEBRA_STEEL.density_kg_m3, RUBBER.density_kg_m3)
    A = np.where(steel[:, None, None], linear_tangent(VERTEBRA_STEEL), linear_tangent(RUBBER))
    nq = basis.dx.shape[1]
    return rho, np.broadcast_to(A[:, None], (A.shape[0], nq, 9, 9))


def _gradients(basis: skfem.CellBasis) -> tuple[np.ndarray, np.ndarray]:
    """B0 (ne, nq, nloc, 9): G0 of each local function; N (ne, nq, nloc, 3): its value."""
    nloc = len(basis.basis)
    ne, nq = basis.dx.shape
    B0 = np.zeros((ne, nq, nloc, 3, 3))
    N = np.zeros((ne, nq, nloc, 3))
    for a in range(nloc):
        f = basis.basis[a][0]
        B0[:, :, a, :, 1:] = np.moveaxis(f.grad, (0, 1), (2, 3))  # (3, 2, ne, nq)
        N[:, :, a, :] = np.moveaxis(np.asarray(f), 0, 2)
    return B0.reshape(ne, nq, nloc, 9), N


def _scatter(basis: skfem.CellBasis, Ke: np.ndarray) -> sp.csr_matrix:
    dofs = basis.element_dofs  # (nloc, ne)
    rows = np.broadcast_to(dofs.T[:, :, None], Ke.shape)
    cols = np.broadcast_to(dofs.T[:, None, :], Ke.shape)
    n = basis.N
    return sp.coo_matrix((Ke.ravel(), (rows.ravel(), cols.ravel())), shape=(n, n)).tocsr()


def assemble_section(
    smesh: SectionMesh,
    tangent: np.ndarray | None = None,
    basis: skfem.CellBasis | None = None,
) -> SectionOperators:
    """The section operators for a tangent ``A`` of shape (ne, nq, 9, 9), or linear elasticity.

    ``A`` holds ``dP_iJ / dF_kL`` flattened as ``[i*3 + J, k*3 + L]`` with index 0 the axial
    direction ``x``, 1 lateral ``y``, 2 vertical ``z``.
    """
    basis = section_basis(smesh) if basis is None else basis
    rho, A_lin = material_fields(smesh, basis)
    A = A_lin if tangent is None else tangent
    B0, N = _gradients(basis)
    # G1 of local function a: column J = 0 holds its value: flattened index i*3 + 0
    B1 = np.zeros_like(B0)
    B1[..., 0::3] = N
    dx = basis.dx
    AB0 = np.einsum("eqij,eqbj->eqib", A, B0)
    AB1 = np.einsum("eqij,eqbj->eqib", A, B1)
    K00 = np.einsum("eqai,eqib,eq->eab", B0, AB0, dx)
    K01 = np.einsum("eqai,eqib,eq->eab", B0, AB1, dx)
    K11 = np.einsum("eqai,eqib,eq->eab", B1, AB1, dx)
    M0 = np.einsum("eqai,eqbi,eq->eab", N, N, dx * rho[:, None])
    return SectionOperators(
        K00=_scatter(basis, K00),
        K01=_scatter(basis, K01),
        K11=_scatter(basis, K11),
        M0=_scatter(basis, M0),
        basis=basis,
    )
