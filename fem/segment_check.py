"""The 3D check of the extruded-section model: one blade segment, several models, same roots?

A short segment of the preloaded blade, vertebrae held, its lip tip sliding on a rigid flat
glass, is modelled three ways, plus a diagnostic fourth:

* ``solid3d``: 3D quadratic solids (``fem.solid3d``), the vertebrae clamped node by node,
  the contact a penalty per node with its tributary length;
* ``extruded``: the unreduced extruded-section model (``fem.extrusion.extrude`` with every
  section DOF: the same space as the solid, assembled through the Kronecker algebra), the
  vertebra DOFs clamped, the contact and friction operators of ``fem.assembly``
  (``contact_rows``, ``contact_matrices``: the section's contact points integrated along
  the blade at Gauss stations);
* ``reduced``: the platform's blade, ``fem.blade.build_blade`` on the segment (section
  waves, r = 40 shapes per station), with the same ``fem.assembly`` contact operators;
* ``enriched``: the same with the contact candidates' constraint modes added to the basis
  (:func:`contact_point_static_modes`): not the platform's model, the check of what the
  reduced one lacks (docs/model-card.md, section 6).

Holding the vertebrae in the reduced model: only two of the basis's 40 shapes (the tip's
static responses, computed with the vertebrae held) vanish on the vertebra DOFs (the other
38 move them: the basis is built for a section held by claws at a few stations, whose
vertebrae move as rigid strips), so a node-by-node clamp leaves it two shapes. What it can
represent exactly is a hold of each vertebra strip's rigid motion (three translations,
three rotations, least squares over the strip's DOFs) at every station: the admissible
coordinates are the null space of those 12 rows of the basis. For the steel strips the two
holds are the same to the reported precision: on the unreduced model they differ by less
than 1e-5 relative on the segment's lowest 20 frequencies (``compare_holds``).

Roots are compared mode by mode, matched by the modal assurance criterion of their shapes
expanded onto the unreduced model's DOFs (plane of nodes times section DOF), not by sorting
frequencies: a model that is some per cent stiff reorders close modes.

The conditions are the ``reference`` setting's (constant friction, no friction-velocity
slope, no damping), so the roots solve ``K x = omega^2 M x`` (:func:`complex_roots`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import eigs, eigsh

from chatter import InvalidParameter
from fem import layout as L
from fem.assembly import ContactLine, ContactTerms, contact_matrices, contact_rows
from fem.blade import Blade, blade_section, build_blade
from fem.cea import UNSTABLE_ABS_TOL, UNSTABLE_REL_TOL, ComplexModes
from fem.extrusion import extrude
from fem.operating import OperatingPoint
from fem.parameters import BladeDesign
from fem.pipeline import contact_line
from fem.preload import Preload, preloaded_operators, solve_preload
from fem.section import SectionOperators
from fem.section_basis import (
    SectionBasis,
    build_section_basis,
    region_dofs,
)
from fem.section_mesh import STEEL, SectionMesh
from fem.solid3d import build_solid_segment, solid_contact_matrices

MODELS = ("solid3d", "extruded", "reduced", "enriched")


@dataclass(frozen=True)
class SegmentModel:
    """One model of the segment with its boundary conditions applied (free coordinates).

    ``K_sym``: stiffness with the normal contact penalty (frictionless, symmetric);
    ``K_friction``: the unsymmetric friction stiffness; ``expand``: the map from the model's
    coordinates to the unreduced layout (``plane * n_section_dofs + section DOF``, planes of
    nodes ascending in ``x``), for comparing shapes.
    """

    name: str
    K_sym: sp.csr_matrix
    K_friction: sp.csr_matrix
    M: sp.csr_matrix
    expand: sp.csr_matrix

    @property
    def n_dofs(self) -> int:
        return self.K_sym.shape[0]


@dataclass(frozen=True)
class SegmentState:
    """The preloaded section the models linearise about."""

    smesh: SectionMesh
    preload: Preload
    ops: SectionOperators
    contact: ContactLine
    operating: OperatingPoint


def preloaded_state(design: BladeDesign, fidelity: str, operating: OperatingPoint
                    ) -> SegmentState:
    """The section preloaded at ``operating`` as ``fem.pipeline.build_wiper`` does it."""
    smesh = blade_section(design, fidelity)
    pre = solve_preload(smesh, operating.arm_force_n / L.BLADE_LENGTH_M,
                        operating.friction_coefficient, sliding_sign=-operating.stroke,
                        penalty_factor=operating.penalty_factor,
                        glass_tilt_rad=operating.glass_tilt_rad,
                        contact_direction=operating.contact_direction)
    if not pre.converged:
        raise InvalidParameter(
            f"preload: did not converge (load fraction {pre.load_fraction:.3g}) for "
            f"friction_coefficient {operating.friction_coefficient:g}, holder_tilt_deg "
            f"{operating.holder_tilt_deg:g}"
        )
    return SegmentState(smesh, pre, preloaded_operators(smesh, pre), contact_line(smesh, pre),
                        operating)


def vertebra_rigid_rows(smesh: SectionMesh, ops: SectionOperators) -> np.ndarray:
    """(6 n_strips, n_section_dofs): each vertebra strip's rigid motion (least squares rows).

    Rows per strip, about its centroid: axial, lateral and vertical translation, twist about
    ``x`` (``u_y = -z, u_z = y``), rotation about ``y`` (``u_x = z``) and about ``z``
    (``u_x = -y``). Strips are the connected groups of steel elements.
    """
    steel = np.nonzero(smesh.material == STEEL)[0]
    t = smesh.mesh.t[:, steel]
    inc = sp.csr_matrix((np.ones(t.size), (np.repeat(np.arange(len(steel)), t.shape[0]),
                                            t.T.ravel())))
    n_strips, label = connected_components(inc @ inc.T, directed=False)
    n = ops.n_dofs
    loc = ops.basis.doflocs
    rows = []
    for s in range(n_strips):
        d = region_dofs(ops, steel[label == s])
        comp = d % 3
        y, z = loc[:, d] - loc[:, d].mean(axis=1, keepdims=True)
        R = np.zeros((6, n))
        for c in range(3):
            R[c, d[comp == c]] = 1.0
        R[3, d[comp == 1]] = -z[comp == 1]
        R[3, d[comp == 2]] = y[comp == 2]
        R[4, d[comp == 0]] = z[comp == 0]
        R[5, d[comp == 0]] = -y[comp == 0]
        rows.append(R)
    return np.vstack(rows)


def _line_order(blade: Blade) -> np.ndarray:
    """Plane index (ascending x) of every line DOF."""
    return np.argsort(np.argsort(blade.line.basis.doflocs[0]))


def _blade_contact(blade: Blade, state: SegmentState) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """The ``fem.assembly`` contact operators on a blade alone (no glass, no frame)."""
    rows = contact_rows(blade, state.contact, None, lambda S, part: sp.csr_matrix(S))
    op = state.operating
    terms = ContactTerms(k=rows.k, N=rows.N, mu=np.full_like(rows.k, op.friction_coefficient),
                         slope_s_m=np.zeros_like(rows.k),
                         normal_damping_n_s_m2=np.zeros_like(rows.k))
    K_sym, K_un, _ = contact_matrices(rows, terms, sliding_sign=-op.stroke,
                                      speed_m_s=np.ones_like(rows.k), transverse_damping=False)
    return K_sym, K_un


def _restrict(name, K, K_c, K_f, M, T, expand) -> SegmentModel:
    def r(A):
        return sp.csr_matrix(T.T @ (A @ T))
    Ks = r(K + K_c)
    return SegmentModel(name, sp.csr_matrix(0.5 * (Ks + Ks.T)), r(K_f), r(M),
                        sp.csr_matrix(expand @ T))


def solid_model(state: SegmentState, length_m: float, n_elements: int) -> SegmentModel:
    """The 3D solid segment, vertebrae clamped node by node."""
    seg = build_solid_segment(state.smesh, state.preload, length_m=length_m,
                              n_elements=n_elements)
    op = state.operating
    K_c, K_f = solid_contact_matrices(seg, state.contact,
                                      friction_coefficient=op.friction_coefficient,
                                      sliding_sign=-op.stroke)
    n_sec = state.ops.n_dofs
    ext = seg.plane * n_sec + seg.section_dof
    P = sp.csr_matrix((np.ones(seg.n_dofs), (ext, np.arange(seg.n_dofs))),
                      shape=(len(seg.x_planes_m) * n_sec, seg.n_dofs))
    free = seg.free_dofs
    T = sp.identity(seg.n_dofs, format="csr")[:, free]
    return _restrict("solid3d", seg.K, K_c, K_f, seg.M, T, P)


def extruded_model(state: SegmentState, length_m: float, n_elements: int, *,
                   hold: str = "clamp") -> SegmentModel:
    """The unreduced extruded-section segment (every section DOF at every station).

    ``hold``: ``clamp`` (every vertebra DOF held) or ``rigid`` (each strip's rigid motion
    held, the reduced model's hold).
    """
    ops, smesh = state.ops, state.smesh
    n = ops.n_dofs
    reduced = build_blade(smesh, ops=ops, length_m=length_m, n_elements=n_elements)
    K, M = extrude(ops, reduced.line)
    K = 0.5 * (K + K.T)
    blade = Blade(smesh=smesh, ops=ops, basis=SectionBasis(np.eye(n), ("dof",) * n),
                  line=reduced.line, K=K.tocsr(), M=M.tocsr())
    K_c, K_f = _blade_contact(blade, state)
    nl = blade.line.n_nodes
    if hold == "clamp":
        held = region_dofs(ops, np.nonzero(smesh.material == STEEL)[0])
        Z = sp.identity(n, format="csr")[:, np.setdiff1d(np.arange(n), held)]
    elif hold == "rigid":
        Z = sp.csr_matrix(scipy.linalg.null_space(vertebra_rigid_rows(smesh, ops)))
    else:
        raise InvalidParameter(f"hold: accepted values are clamp and rigid, got {hold!r}")
    T = sp.kron(sp.identity(nl), Z, format="csr")
    order = _line_order(blade)
    P = sp.kron(sp.identity(nl, format="csr")[:, order], sp.identity(n), format="csr")
    return _restrict("extruded", blade.K, K_c, K_f, blade.M, T, P)


def reduced_model(state: SegmentState, length_m: float, n_elements: int) -> SegmentModel:
    """The platform's reduced blade on the segment, each vertebra strip's rigid motion held."""
    blade = build_blade(state.smesh, ops=state.ops, length_m=length_m, n_elements=n_elements)
    return _held_rigid(blade, state, "reduced")


def _held_rigid(blade: Blade, state: SegmentState, name: str) -> SegmentModel:
    """A reduced blade with each vertebra strip's rigid motion held at every station."""
    K_c, K_f = _blade_contact(blade, state)
    Phi = blade.basis.Phi
    Z = scipy.linalg.null_space(vertebra_rigid_rows(state.smesh, state.ops) @ Phi)
    nl = blade.line.n_nodes
    T = sp.kron(sp.identity(nl), sp.csr_matrix(Z), format="csr")
    order = _line_order(blade)
    P = sp.kron(sp.identity(nl, format="csr")[:, order], sp.csr_matrix(Phi), format="csr")
    return _restrict(name, blade.K, K_c, K_f, blade.M, T, P)


def enriched_model(state: SegmentState, length_m: float, n_elements: int) -> SegmentModel:
    """The reduced blade with the contact candidates' constraint modes added to its basis
    (:func:`contact_point_static_modes`): the check of the diagnosis, not the platform's
    model. Same hold and contact operators as :func:`reduced_model`."""
    ops, smesh = state.ops, state.smesh
    basis = build_section_basis(smesh, ops, contact_point_modes=True)
    line = build_blade(smesh, ops=ops, length_m=length_m, n_elements=n_elements).line
    K, M = extrude(ops, line, basis.Phi)
    blade = Blade(smesh=smesh, ops=ops, basis=basis, line=line,
                  K=(0.5 * (K + K.T)).tocsr(), M=M.tocsr())
    return _held_rigid(blade, state, "enriched")


def real_modes(model: SegmentModel, n_modes: int) -> tuple[np.ndarray, np.ndarray]:
    """Lowest ``n_modes`` frictionless modes: frequencies (Hz) and shapes (unreduced layout)."""
    k = min(n_modes, model.n_dofs - 2)
    d = model.K_sym.diagonal() / model.M.diagonal()
    sigma = -1e-6 * float(np.median(d[d > 0]))
    w, V = eigsh(model.K_sym.tocsc(), k=k, M=model.M.tocsc(), sigma=sigma, which="LM",
                 v0=np.ones(model.n_dofs))
    order = np.argsort(w)
    f = np.sign(w[order]) * np.sqrt(np.abs(w[order])) / (2 * np.pi)
    return f, np.asarray(model.expand @ V[:, order])


def complex_roots(model: SegmentModel, n_roots: int) -> ComplexModes:
    """The lowest ``n_roots`` roots of the undamped sliding segment, shapes expanded.

    With no damping ``(lambda^2 M + K) x = 0`` is linear in ``omega^2 = -lambda^2``:
    ``K x = omega^2 M x`` with the unsymmetric ``K``, solved by shift-invert ``eigs`` about
    a small negative shift in real arithmetic (the lowest ``|omega^2|``). Each eigenvalue
    gives the root ``lambda = i sqrt(omega^2)`` (``Im >= 0``); a complex pair ``omega^2,
    conj(omega^2)`` gives the pair ``-q + i p, q + i p`` of a mode coupling; a negative real
    ``omega^2`` the real root ``+sqrt(-omega^2)`` (static divergence). Half the size of the
    state-space problem of ``fem.cea.complex_modes_full`` and about 50 times faster here
    (``tests/test_fem_solid3d.py`` checks the two agree).
    """
    K = (model.K_sym + model.K_friction).tocsc()
    d = model.K_sym.diagonal() / model.M.diagonal()
    sigma = -1e-6 * float(np.median(d[d > 0]))
    k = min(n_roots, model.n_dofs - 2)
    w2, V = eigs(K, k=k, M=model.M.tocsc(), sigma=sigma, which="LM", v0=np.ones(model.n_dofs))
    lam = 1j * np.sqrt(w2.astype(complex))
    divergent = (w2.real < 0) & (np.abs(w2.imag) <= 1e-12 * np.abs(w2))
    lam[divergent] = np.sqrt(-w2.real[divergent])
    lam = np.where(lam.imag < 0, lam.real + 0j, lam)
    return ComplexModes(lam, np.asarray(model.expand @ V))


def mac(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Modal assurance criterion of every column of ``A`` against every column of ``B``."""
    num = np.abs(A.conj().T @ B) ** 2
    den = np.outer(np.sum(np.abs(A) ** 2, axis=0), np.sum(np.abs(B) ** 2, axis=0))
    return num / den


def match(ref_shapes: np.ndarray, shapes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each reference shape, the index of its partner (one-to-one, by MAC) and the MAC."""
    m = mac(ref_shapes, shapes)
    rows, cols = linear_sum_assignment(-m)
    partner = np.full(ref_shapes.shape[1], -1)
    partner[rows] = cols
    return partner, m[np.arange(len(partner)), partner]


@dataclass(frozen=True)
class CaseResult:
    """The segment's roots in one condition, the solid's lowest ones and their partners."""

    friction_coefficient: float
    holder_tilt_deg: float
    attack_angle_deg: float
    n_contact_points: int
    frequency_hz: dict[str, np.ndarray]
    real_part: dict[str, np.ndarray]
    mac: dict[str, np.ndarray]
    n_dofs: dict[str, int]

    def roots(self, model: str) -> np.ndarray:
        """The roots ``lambda`` (1/s) of ``model``, in the solid's order."""
        return self.real_part[model] + 2j * np.pi * self.frequency_hz[model]

    def max_frequency_error(self, model: str, n: int | None = None) -> float:
        """Largest relative frequency difference against the solid over its first ``n``
        oscillatory roots (real roots, static divergence, have no frequency)."""
        f_ref, f = self.frequency_hz["solid3d"][:n], self.frequency_hz[model][:n]
        osc = f_ref > 0
        return float(np.max(np.abs(f[osc] / f_ref[osc] - 1))) if osc.any() else 0.0

    def max_root_error(self, model: str, n: int | None = None) -> float:
        """Largest ``|lambda - lambda_solid| / |lambda_solid|`` over the first ``n`` roots:
        frequencies and real parts (growth rates) at once, real roots included."""
        ref = self.roots("solid3d")[:n]
        return float(np.max(np.abs(self.roots(model)[:n] - ref) / np.abs(ref)))

    def unstable(self, model: str) -> np.ndarray:
        """Unstable flags (``fem.cea.ComplexModes.unstable``'s rule)."""
        lam = self.roots(model)
        return lam.real > UNSTABLE_REL_TOL * np.abs(lam) + UNSTABLE_ABS_TOL


def compare_case(design: BladeDesign, fidelity: str, *, friction_coefficient: float,
                 holder_tilt_deg: float = 0.0, length_m: float = 0.05, n_elements: int = 4,
                 n_roots: int = 20, real: bool = False,
                 models: tuple[str, ...] = MODELS) -> CaseResult:
    """The solid's lowest ``n_roots`` roots (or real modes, ``real``) and their partners.

    ``reference`` setting, forward stroke, default arm force and penalty.
    """
    op = OperatingPoint(setting="reference", friction_coefficient=friction_coefficient,
                        holder_tilt_deg=holder_tilt_deg)
    state = preloaded_state(design, fidelity, op)
    build = {"solid3d": solid_model, "extruded": extruded_model, "reduced": reduced_model,
             "enriched": enriched_model}
    built = {m: build[m](state, length_m, n_elements) for m in models}
    freq, re, macs = {}, {}, {}
    extra = n_roots + max(10, n_roots // 2)
    if real:
        f_ref, V_ref = real_modes(built["solid3d"], n_roots)
        freq["solid3d"], re["solid3d"] = f_ref, np.zeros(n_roots)
        for m in models[1:]:
            f, V = real_modes(built[m], extra)
            partner, q = match(V_ref, V)
            freq[m], re[m], macs[m] = f[partner], np.zeros(n_roots), q
    else:
        ref = complex_roots(built["solid3d"], n_roots)
        freq["solid3d"], re["solid3d"] = ref.frequency_hz, ref.real_part
        for m in models[1:]:
            cm = complex_roots(built[m], extra)
            partner, q = match(ref.shapes, cm.shapes)
            freq[m], re[m], macs[m] = cm.frequency_hz[partner], cm.real_part[partner], q
    return CaseResult(friction_coefficient, holder_tilt_deg, state.preload.attack_angle_deg,
                      len(state.contact.dofs_z), freq, re, macs,
                      {m: built[m].n_dofs for m in models})


def compare_holds(design: BladeDesign, fidelity: str, *, length_m: float = 0.05,
                  n_elements: int = 4, n_modes: int = 20) -> float:
    """Largest relative difference of the unreduced model's lowest frictionless
    frequencies between the node-by-node clamp and the strips' rigid hold (mu = 0)."""
    op = OperatingPoint(setting="reference", friction_coefficient=0.0)
    state = preloaded_state(design, fidelity, op)
    f_c, _ = real_modes(extruded_model(state, length_m, n_elements, hold="clamp"), n_modes)
    f_r, _ = real_modes(extruded_model(state, length_m, n_elements, hold="rigid"), n_modes)
    return float(np.max(np.abs(f_r / f_c - 1)))
