"""A reduced basis of section deformation shapes for the extruded-section blade model.

The unreduced blade (every section DOF at every station along the blade) is a full 3D FE
model of the prism and too slow to run hundreds of times a night. Its displacement is
projected on a few section shapes ``Phi`` (columns): a Galerkin reduction of the same 3D
model, whose error is measured against the unreduced model in the tests.

The shapes are the section's own *waves*. A displacement ``u_in-plane = v(y, z) cos(k x)``,
``u_x = w(y, z) sin(k x)`` of wavenumber ``k`` along the blade turns the extruded energy
(``fem.extrusion``) into a symmetric section eigenproblem::

    [K00 + k^2 K11 + k (B + B^T)] z = omega^2 M0 z,   B = P_in (K01 - K01^T) P_axial

(``P`` select the in-plane and axial DOFs; for an isotropic or in-plane-prestressed material
``K00`` and ``K11`` do not couple the two groups). Its lowest modes at a few wavenumbers hold
everything the blade does below 500 Hz: beam bending with the right Poisson contraction and
shear lag (what hand-picked "Poisson" and warping modes approximate, less well: a first
version with those came out 26 % stiff and then 15-40 % stiff on the lip waves), lip
rocking, and the lip's plate-like waves along the blade. Each wave mode is split into its
in-plane and its axial part, because along the blade the two parts vary out of phase; both
go into the basis. This is the idea of the "wave/SAFE" bases of generalised beam theory,
computed here from the section FE matrices, so the geometry enters only through the mesh.

Added to the waves: the six rigid/beam fields (exact rigid-body motion of the extruded
model) and the two static responses of the section, vertebrae held, to a lateral and a
vertical unit force on the lip tip, where contact and friction act (Craig-Bampton's
constraint modes for the contact DOFs).

Wavenumbers ``WAVENUMBERS_RAD_M`` and ``N_WAVE_MODES`` are fixed, not tuned per design:
with them the reduction error on a 0.2 m segment is below 0.1 % on its first ten modes
(test ``test_fem_reduction``); the 1.5 m-wavelength end of the range covers the blade's
lowest bending modes, the 4 cm end its 500 Hz lip waves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from fem.section import SectionOperators
from fem.section_mesh import STEEL, SectionMesh
from fem.spd_factor import factorize_spd

#: Wavenumbers (rad/m) at which section waves are taken into the basis.
WAVENUMBERS_RAD_M = (0.0, 20.0, 60.0, 150.0)
#: Lowest modes taken at each wavenumber.
N_WAVE_MODES = 4


@dataclass(frozen=True)
class SectionBasis:
    """Mass-orthonormal section shapes ``Phi`` (n_dofs x r) and what each column is."""

    Phi: np.ndarray
    kinds: tuple[str, ...]

    @property
    def r(self) -> int:
        return self.Phi.shape[1]


def region_dofs(ops: SectionOperators, elements: np.ndarray) -> np.ndarray:
    """All DOFs of the given elements (vertices, edges and interiors)."""
    return np.unique(ops.basis.element_dofs[:, elements])


def dof_coordinates(ops: SectionOperators) -> np.ndarray:
    """(2, n_dofs) location (y, z) of every DOF."""
    return ops.basis.doflocs


def axial_mask(n_dofs: int) -> np.ndarray:
    """True on axial (``u_x``) DOFs; DOFs interleave the components (x, y, z)."""
    return np.arange(n_dofs) % 3 == 0


def vertebra_center(smesh: SectionMesh, ops: SectionOperators) -> np.ndarray:
    """(y, z) of the vertebrae's centroid: the beam axis the levers hold."""
    held = region_dofs(ops, np.nonzero(smesh.material == STEEL)[0])
    return dof_coordinates(ops)[:, held].mean(axis=1)


def rigid_fields(ops: SectionOperators, center: np.ndarray) -> np.ndarray:
    """The six rigid/beam fields about ``center`` (y_c, z_c), as columns.

    Order: axial, lateral, vertical translation, twist about x, rotation about y
    (``u_x = z theta_y``), rotation about z (``u_x = -y theta_z``).
    """
    n = ops.n_dofs
    y, z = dof_coordinates(ops) - center[:, None]
    comp = np.arange(n) % 3
    R = np.zeros((n, 6))
    R[comp == 0, 0] = 1.0
    R[comp == 1, 1] = 1.0
    R[comp == 2, 2] = 1.0
    R[comp == 1, 3] = -z[comp == 1]
    R[comp == 2, 3] = y[comp == 2]
    R[comp == 0, 4] = z[comp == 0]
    R[comp == 0, 5] = -y[comp == 0]
    return R


def wave_stiffness(ops: SectionOperators, k: float) -> sp.csr_matrix:
    """Section stiffness of a wave of wavenumber ``k`` (rad/m), see the module docstring."""
    ax = axial_mask(ops.n_dofs).astype(float)
    P_in, P_ax = sp.diags(1.0 - ax), sp.diags(ax)
    B = P_in @ (ops.K01 - ops.K01.T) @ P_ax
    return (ops.K00 + k * k * ops.K11 + k * (B + B.T)).tocsr()


def mass_orthonormalise(
    V: np.ndarray, M: sp.spmatrix, tol: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Columns made M-orthonormal in order (Gram-Schmidt, twice); dependent ones dropped.

    A column is dependent when less than ``tol`` of its M-norm survives the projection on the
    columns before it. Returns the basis and the indices of the columns kept.
    """
    out: list[np.ndarray] = []
    Mout: list[np.ndarray] = []
    kept: list[int] = []
    for j in range(V.shape[1]):
        v = V[:, j].astype(float).copy()
        norm0 = np.sqrt(v @ (M @ v))
        if norm0 == 0:
            continue
        for _ in range(2):
            if out:
                v -= np.column_stack(out) @ (np.column_stack(Mout).T @ v)
        Mv = M @ v
        norm = np.sqrt(v @ Mv)
        if norm > tol * norm0:
            out.append(v / norm)
            Mout.append(Mv / norm)
            kept.append(j)
    return np.column_stack(out), np.array(kept)


def _lowest_modes(K: sp.spmatrix, M: sp.spmatrix, n: int) -> np.ndarray:
    """Lowest ``n`` modes of (K, M) by shift-invert about a small negative shift.

    The shift is scaled to the problem (a fraction of the smallest diagonal ratio): with SI
    section matrices (mass entries ~1e-8) an O(1) shift gives spurious modes.
    """
    d = K.diagonal() / M.diagonal()
    sigma = -1e-3 * float(np.min(d[d > 0]))
    # a fixed start vector: ARPACK starts from a random one otherwise, and the basis (hence
    # every result) must be the same for the same inputs
    w, V = eigsh(K.tocsc(), k=n, M=M.tocsc(), sigma=sigma, which="LM", v0=np.ones(K.shape[0]))
    return V[:, np.argsort(w)]


def _held_inplane_factor(smesh: SectionMesh, ops: SectionOperators):
    """The in-plane freedoms with the vertebrae held, their positions in the full vector
    (-1 elsewhere) and the factor of their stiffness: what the static modes solve with."""
    n = ops.n_dofs
    held = region_dofs(ops, np.nonzero(smesh.material == STEEL)[0])
    inplane = np.setdiff1d(np.nonzero(~axial_mask(n))[0], held)
    pos = np.full(n, -1)
    pos[inplane] = np.arange(len(inplane))
    return inplane, pos, factorize_spd(ops.K00[inplane][:, inplane])


def tip_static_modes(smesh: SectionMesh, ops: SectionOperators) -> np.ndarray:
    """In-plane response, vertebrae held, to unit lateral and vertical forces on the lip tip."""
    n = ops.n_dofs
    inplane, pos, lu = _held_inplane_factor(smesh, ops)
    tip = ops.basis.nodal_dofs[:, smesh.tip_nodes]
    X = np.zeros((n, 2))
    for c, comp in enumerate((1, 2)):
        f = np.zeros(len(inplane))
        f[pos[tip[comp]]] = 1.0
        X[inplane, c] = lu.solve(f)
    return X


def contact_point_static_modes(smesh: SectionMesh, ops: SectionOperators) -> np.ndarray:
    """In-plane responses, vertebrae held, to a unit lateral and a unit vertical force at
    each contact candidate of the lip tip (``fem.preload.contact_points``), as columns.

    The constraint modes of the individual contact freedoms (Craig-Bampton's). With the stiff
    contact penalty the one to three points the lip rests on are held, and a basis that has
    only the responses to forces spread over the whole tip (:func:`tip_static_modes`) can
    hold them only by stiffening the lip: the 3D check of a held 50 mm segment (model card,
    section 6) found the 40-shape basis 7-25 % stiff on its modes and wrong about the
    stability of 4 of 6 conditions; with these shapes the segment's roots come within
    1.4-8.7 % and its unstable pairs are found. The count is fixed per fidelity (11 candidate
    points at coarse, 17 at default), so the basis's size does not change with the design.
    """
    from fem.preload import contact_points

    n = ops.n_dofs
    inplane, pos, lu = _held_inplane_factor(smesh, ops)
    ty, tz, _, _ = contact_points(smesh, ops.basis)
    dofs = np.concatenate([ty, tz])
    F = np.zeros((len(inplane), len(dofs)))
    F[pos[dofs], np.arange(len(dofs))] = 1.0
    X = np.zeros((n, len(dofs)))
    X[inplane] = lu.solve(F)
    return X


#: Whether the section basis carries the constraint modes of every contact candidate
#: (:func:`contact_point_static_modes`) rather than the two responses to forces spread over
#: the tip (:func:`tip_static_modes`). Off by default (18 Dec), measured: in the assembly's
#: band they move the baseline's roots by less than 0.1 Hz and its chatter index by 0.6 %
#: (20.90 -> 20.78 1/s; 54.17 -> 54.41 1/s with the holder leaning back 3 deg) while the
#: blade's reduced DOFs grow from 40 to 72 shapes per station and an evaluation takes about
#: twice as long (default fidelity). Where they matter is the held segment's kHz modes and the
#: strongly unstable contact roots near the sprag threshold (model card, section 6: the 3D
#: check); ``build_section_basis(..., contact_point_modes=True)`` turns them on.
CONTACT_POINT_MODES = False


def build_section_basis(
    smesh: SectionMesh,
    ops: SectionOperators,
    *,
    wavenumbers_rad_m: tuple[float, ...] = WAVENUMBERS_RAD_M,
    n_wave_modes: int = N_WAVE_MODES,
    tip_static: bool = True,
    contact_point_modes: bool | None = None,
) -> SectionBasis:
    """Rigid fields + split section waves + tip constraint modes, mass-orthonormalised.

    ``contact_point_modes`` (default :data:`CONTACT_POINT_MODES`): the tip's constraint modes
    are those of every contact candidate, else the two spread-force responses.
    """
    per_point = CONTACT_POINT_MODES if contact_point_modes is None else contact_point_modes
    n = ops.n_dofs
    ax = axial_mask(n)
    cols = [rigid_fields(ops, vertebra_center(smesh, ops))]
    kinds = ["rigid"] * 6
    for k in wavenumbers_rad_m:
        # at k = 0 the four rigid motions of the free section come first: skip them
        n_rigid = 4 if k == 0 else 0
        V = _lowest_modes(wave_stiffness(ops, k), ops.M0, n_wave_modes + n_rigid)[:, n_rigid:]
        V_in, V_ax = V.copy(), V.copy()
        V_in[ax] = 0.0
        V_ax[~ax] = 0.0
        cols += [V_in, V_ax]
        kinds += [f"wave_in_{k:g}"] * n_wave_modes + [f"wave_axial_{k:g}"] * n_wave_modes
    if tip_static:
        X = contact_point_static_modes(smesh, ops) if per_point else tip_static_modes(smesh, ops)
        cols.append(X)
        kinds += ["tip_static"] * X.shape[1]
    Phi, kept = mass_orthonormalise(np.column_stack(cols), ops.M0)
    return SectionBasis(Phi=Phi, kinds=tuple(kinds[j] for j in kept))
