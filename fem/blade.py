"""The rubber blade along its length: the extruded section, reduced, and its point operators.

``build_blade`` turns a design into the blade's section mesh, its section operators (linear,
or linearised about a preloaded state) and the reduced extruded matrices (``fem.extrusion``
with the basis of ``fem.section_basis``). ``point_operator`` gives the linear map from the
blade's coordinates to the displacement of chosen section DOFs at chosen stations ``x``:
what the claws, the contact and the friction act through.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from fem import layout as L
from fem.extrusion import LineMatrices, extrude, line_matrices
from fem.geometry import SectionGeometry
from fem.parameters import BladeDesign, check_fidelity
from fem.section import SectionOperators, assemble_section
from fem.section_basis import SectionBasis, build_section_basis
from fem.section_mesh import SectionMesh, build_section_mesh

#: Quadratic elements along the blade, by fidelity (element length 25, 12.5, 8.3 mm: the
#: lip's plate waves near 500 Hz have wavelengths of about 40 mm).
LINE_ELEMENTS = {"coarse": 24, "default": 48, "fine": 72}


@dataclass(frozen=True)
class Blade:
    """The blade's reduced model; DOF ``node * r + k`` (line node, section shape k)."""

    smesh: SectionMesh
    ops: SectionOperators
    basis: SectionBasis
    line: LineMatrices
    K: sp.csr_matrix
    M: sp.csr_matrix

    @property
    def n_dofs(self) -> int:
        return self.K.shape[0]

    def point_operator(self, x_m: np.ndarray, section_dofs: np.ndarray) -> sp.csr_matrix:
        """Rows ``(i, j)`` = displacement of section DOF ``section_dofs[j]`` at ``x_m[i]``."""
        Lx = self.line.shape_values(np.asarray(x_m, dtype=float)).tocsr()  # (nx, n_nodes)
        Phi = sp.csr_matrix(self.basis.Phi[np.asarray(section_dofs)])  # (nd, r)
        return sp.kron(Lx, Phi, format="csr")


def blade_section(design: BladeDesign, fidelity: str = "default") -> SectionMesh:
    check_fidelity(fidelity)
    return build_section_mesh(SectionGeometry(design), fidelity)


def build_blade(
    smesh: SectionMesh,
    *,
    ops: SectionOperators | None = None,
    length_m: float = L.BLADE_LENGTH_M,
    n_elements: int | None = None,
) -> Blade:
    """Reduced extruded blade from ``-length/2`` to ``+length/2`` (free ends)."""
    ops = assemble_section(smesh) if ops is None else ops
    basis = build_section_basis(smesh, ops)
    ne = LINE_ELEMENTS[smesh.fidelity] if n_elements is None else n_elements
    line = line_matrices(-length_m / 2, length_m / 2, ne)
    K, M = extrude(ops, line, basis.Phi)
    K = 0.5 * (K + K.T)
    return Blade(smesh=smesh, ops=ops, basis=basis, line=line, K=K.tocsr(), M=M.tocsr())


def gauss_stations(line: LineMatrices, n_per_element: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Gauss points and weights along the blade: the quadrature of line contact terms."""
    xg, wg = np.polynomial.legendre.leggauss(n_per_element)
    nodes = np.sort(line.basis.mesh.p[0])
    a, b = nodes[:-1, None], nodes[1:, None]
    x = (a + b) / 2 + (b - a) / 2 * xg[None, :]
    w = (b - a) / 2 * wg[None, :]
    return x.ravel(), w.ravel()
