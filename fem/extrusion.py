"""Extrusion of section operators along the blade: 1D quadratic elements in ``x``.

With ``u(x, y, z) = sum_j L_j(x) Phi(y, z) q_j`` the 3D stiffness and mass are Kronecker
sums of 1D matrices and (projected) section matrices::

    K = A0 (x) k00 + A1 (x) k01 + A1^T (x) k01^T + A2 (x) k11,   M = A0 (x) m0

with ``A0 = ∫ L_i L_j``, ``A1 = ∫ L_i L_j'``, ``A2 = ∫ L_i' L_j`` and ``k = Phi^T K Phi``.
With ``Phi`` the identity this *is* the 3D finite element model of the prism (hexahedra,
quadratic in every direction): the unreduced reference. With a few section modes it is the
reduced model, a Galerkin projection of that same 3D model, so the reduction error is
measurable against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import skfem
from skfem.helpers import dot

from fem.section import SectionOperators


@dataclass(frozen=True)
class LineMatrices:
    """1D matrices of quadratic Lagrange elements along the blade."""

    A0: sp.csr_matrix
    A1: sp.csr_matrix
    A2: sp.csr_matrix
    basis: skfem.CellBasis

    @property
    def n_nodes(self) -> int:
        return self.A0.shape[0]

    def shape_values(self, x: np.ndarray) -> sp.csr_matrix:
        """Interpolation matrix (len(x), n_nodes): values of every L_j at the points ``x``."""
        return self.basis.probes(np.atleast_2d(np.asarray(x, dtype=float)))


@skfem.BilinearForm
def _a0(u, v, w):
    return u * v


@skfem.BilinearForm
def _a1(u, v, w):
    return v * u.grad[0]


@skfem.BilinearForm
def _a2(u, v, w):
    return dot(u.grad, v.grad)


def line_matrices(x_start_m: float, x_end_m: float, n_elements: int) -> LineMatrices:
    """A0, A1, A2 on ``n_elements`` equal quadratic elements from ``x_start_m`` to ``x_end_m``."""
    mesh = skfem.MeshLine(np.linspace(x_start_m, x_end_m, n_elements + 1))
    basis = skfem.Basis(mesh, skfem.ElementLineP2())
    return LineMatrices(
        A0=_a0.assemble(basis).tocsr(),
        A1=_a1.assemble(basis).tocsr(),
        A2=_a2.assemble(basis).tocsr(),
        basis=basis,
    )


def project(ops: SectionOperators, Phi: np.ndarray | None):
    """Section matrices projected on the basis ``Phi`` (dense), or unprojected (sparse)."""
    if Phi is None:
        return ops.K00, ops.K01, ops.K11, ops.M0
    return tuple(Phi.T @ (X @ Phi) for X in (ops.K00, ops.K01, ops.K11, ops.M0))


_IDENTITY_TOL = 1e-12
"""Largest deviation of a projected section mass from the identity that is rounding."""


def extrude(ops: SectionOperators, line: LineMatrices, Phi: np.ndarray | None = None):
    """Global (K, M) of the prism; DOF ``node * r + k`` (node along x, section DOF or mode k)."""
    k00, k01, k11, m0 = project(ops, Phi)
    if Phi is not None and np.abs(m0 - np.eye(m0.shape[0])).max() <= _IDENTITY_TOL:
        # a mass-orthonormal basis (fem.section_basis) projects m0 to the identity up to
        # rounding (1e-19 against 1.7e-3 on the diagonal); storing it as exactly the
        # identity makes M = A0 (x) I, 5 non-zeros per row instead of 5 r, and the mass
        # products of the eigen solver and the basis enrichment about 15x cheaper
        m0 = sp.identity(m0.shape[0], format="csr")
    kron = sp.kron
    K = kron(line.A0, k00) + kron(line.A1, k01) + kron(line.A1.T, k01.T) + kron(line.A2, k11)
    M = kron(line.A0, m0)
    return K.tocsr(), M.tocsr()
