"""The wiper assembly: blade + lever tree + arm + windscreen, coupled, with contact and friction.

Coordinates, stacked: the blade's reduced coordinates, the frame's free coordinates (after its
hinges, ties and supports are eliminated), the windscreen's modal coordinates. Couplings:

* **claws** (blade - third/second levers, the reference's "tie"): at each claw station the
  displacement of every vertebra node of the section is tied to the rigid motion of the
  claw node by springs; each claw has the stiffness ``CLAW_STIFFNESS_N_M`` per direction,
  shared equally by the vertebra nodes (the same claw at every mesh). The claw is *not*
  rigid: ten times stiffer claws raise the 297 / 428 Hz assembly modes by 6 / 16 %, so its
  stiffness is a model assumption (docs/model-card.md, section 4). An earlier version put a
  fixed spring on every node, which made the claw stiffer with every refinement of the
  section (the 428 Hz mode rose 428 -> 434 -> 457 -> 464 Hz over four section meshes);
* **contact** (lip tip - glass): the preload's contact points, each a normal penalty spring
  per unit length between the lip's vertical displacement and the glass's, integrated along
  the blade by Gauss quadrature;
* **friction** (linearised steady sliding): the tangential force ``mu N`` follows the normal
  force, so ``d f_t = s mu k_n d(gap)`` (unsymmetric); optional damping from a friction-velocity
  slope ``N dmu/dV`` on the sliding direction, and the transverse term ``mu N / V`` on the
  axial direction (a perturbation velocity across the sliding direction turns the friction
  force). The sliding speed varies along the blade, ``V = omega (ARM_LENGTH + x)``.

Damping (``fem.layout.Damping``): stiffness-proportional per component, modal on the glass.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from fem import layout as L
from fem.blade import Blade, gauss_stations
from fem.glass import PlateModes
from fem.levers import LeverTree
from fem.section_basis import region_dofs
from fem.section_mesh import STEEL, SectionMesh

#: Stiffness of one claw (N/m per direction), shared equally by the section's vertebra nodes.
#: The value is the former per-node penalty (2e6 N/m) times the 12 vertebra nodes of the
#: coarse section, so coarse results are unchanged.
CLAW_STIFFNESS_N_M = 2.4e7


@dataclass(frozen=True)
class ContactLine:
    """Contact points of the preloaded section (per metre of blade, uniform along it)."""

    dofs_z: np.ndarray
    dofs_y: np.ndarray
    stiffness_n_m2: np.ndarray  # normal penalty per metre of blade
    force_n_m: np.ndarray  # normal force per metre of blade


class ContactTerms(NamedTuple):
    """Per-point contact law (one entry per station and contact point, station-major).

    What an effect of ``fem.effects`` returns to :func:`assemble`: normal stiffness ``k``
    (N/m per metre), normal force ``N`` (N/m), friction coefficient ``mu``, friction-velocity
    slope (s/m) and a normal viscous coefficient at the gap rows (N s/m per metre).
    """

    k: np.ndarray
    N: np.ndarray
    mu: np.ndarray
    slope_s_m: np.ndarray
    normal_damping_n_s_m2: np.ndarray


@dataclass(frozen=True)
class Assembly:
    """Assembled matrices of the wiper on the glass (SI)."""

    M: sp.csr_matrix
    K_sym: sp.csr_matrix  # structure + contact springs: symmetric, frictionless
    K_friction: sp.csr_matrix  # unsymmetric friction stiffness (zero at mu = 0)
    C: sp.csr_matrix  # structural damping + friction damping
    slices: dict[str, slice] = field(default_factory=dict)
    #: rows: normal gap, tangential and axial displacement at every contact point and station
    contact_rows: sp.csr_matrix | None = None

    @property
    def contact_stiffness_rows(self) -> sp.csr_matrix | None:
        """The normal-gap and tangential rows of ``contact_rows``: every contact and friction
        *stiffness* term acts through them (the axial rows carry only the transverse friction
        damping)."""
        if self.contact_rows is None:
            return None
        n_points = self.contact_rows.shape[0] // 3
        return self.contact_rows[: 2 * n_points]

    @property
    def K(self) -> sp.csr_matrix:
        return (self.K_sym + self.K_friction).tocsr()

    @property
    def n_dofs(self) -> int:
        return self.M.shape[0]


def claw_coupling(blade: Blade, tree: LeverTree) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Selection operators (blade side, frame side) of the claw ties, same rows."""
    smesh, ops = blade.smesh, blade.ops
    steel = np.nonzero(smesh.material == STEEL)[0]
    vert_nodes = np.unique(smesh.mesh.t[:, steel])
    yz = smesh.mesh.p[:, vert_nodes]  # (2, nv)
    nd = ops.basis.nodal_dofs[:, vert_nodes]  # (3, nv)
    sec_dofs = nd.T.ravel()  # node-major: (ux, uy, uz) of each vertebra node
    rows_b, rows_f = [], []
    frame = tree.frame
    for x, node in zip(tree.claw_x_m, tree.claw_nodes, strict=True):
        rows_b.append(blade.point_operator(np.array([x]), sec_dofs))
        z_node = _node_z(frame, node)
        offsets = np.column_stack(
            [np.zeros(yz.shape[1]), yz[0], _vertebra_z(yz[1], blade) - z_node]
        )
        S = frame.selection_matrix([node] * yz.shape[1], ("ux", "uy", "uz"), offsets_m=offsets)
        rows_f.append(S)
    return sp.vstack(rows_b).tocsr(), sp.vstack(rows_f).tocsr()


def claw_node_stiffness_n_m(smesh: SectionMesh) -> float:
    """Spring per vertebra node and direction: the claw's stiffness over the node count."""
    n_nodes = len(np.unique(smesh.mesh.t[:, smesh.material == STEEL]))
    return CLAW_STIFFNESS_N_M / n_nodes


def _node_z(frame, node: int) -> float:
    return float(frame.nodes_m[node][2])


def _vertebra_z(z_section: np.ndarray, blade: Blade) -> np.ndarray:
    """Height of section points relative to the vertebra axis (frame's ``z = 0``)."""
    smesh, ops = blade.smesh, blade.ops
    steel = np.nonzero(smesh.material == STEEL)[0]
    held = region_dofs(ops, steel)
    z_axis = ops.basis.doflocs[1, held].mean()
    return z_section - z_axis


def _contact_operators(blade: Blade, contact: ContactLine, screen: PlateModes | None):
    """Gap and tangential operators at Gauss stations x contact points, and the weights."""
    xq, wq = gauss_stations(blade.line)
    n_c = len(contact.dofs_z)
    Gz = blade.point_operator(xq, contact.dofs_z)  # rows (q, c)
    Gy = blade.point_operator(xq, contact.dofs_y)
    Gx = blade.point_operator(xq, contact.dofs_z - 2)  # axial DOF of the same point
    if screen is not None:
        cx, cy = L.BLADE_ON_SCREEN_M
        pts = np.column_stack([cx + xq, np.full_like(xq, cy)])
        psi = screen.displacement_at(pts)  # (nq, n_modes)
        Gw = sp.csr_matrix(np.repeat(psi, n_c, axis=0))
    else:
        Gw = None
    w = np.repeat(wq, n_c)
    k = np.tile(contact.stiffness_n_m2, len(xq))
    N = np.tile(contact.force_n_m, len(xq))
    x = np.repeat(xq, n_c)
    return Gz, Gy, Gx, Gw, w, k, N, x


def assemble(
    blade: Blade,
    tree: LeverTree,
    screen: PlateModes | None,
    contact: ContactLine | None,
    *,
    friction_coefficient: float = 0.0,
    sliding_sign: int = 1,
    speed_rad_s: float = 1.8,
    friction_slope_s_m: float = 0.0,
    transverse_damping: bool = True,
    damping: L.Damping | None = None,
    contact_law: Callable[..., ContactTerms] | None = None,
) -> Assembly:
    """Couple the components; ``contact=None`` leaves the wiper off the glass (free blade).

    ``contact_law`` (from ``fem.effects.contact_law``; None = the base model) maps the
    per-point arrays ``x_m, w_m`` (station, quadrature weight), ``k, N, speed_m_s`` and
    ``n_points`` (contact points per station) to :class:`ContactTerms`: the
    effects that change the contact (water film, Stribeck curve, curved glass).
    """
    damping = L.Damping() if damping is None else damping
    Kf, Mf = tree.frame.reduced_matrices()
    nb, nf = blade.n_dofs, Kf.shape[0]
    ng = 0 if screen is None else screen.n_modes
    n = nb + nf + ng
    sl = {"blade": slice(0, nb), "frame": slice(nb, nb + nf), "glass": slice(nb + nf, n)}

    def pad(A: sp.spmatrix, s: slice) -> sp.csr_matrix:
        A = sp.coo_matrix(A)
        return sp.csr_matrix((A.data, (A.row + s.start, A.col + s.start)), shape=(n, n))

    def lift(S: sp.spmatrix, s: slice) -> sp.csr_matrix:
        S = sp.coo_matrix(S)
        return sp.csr_matrix((S.data, (S.row, S.col + s.start)), shape=(S.shape[0], n))

    w_ref = 2 * np.pi * damping.reference_hz
    K = pad(blade.K, sl["blade"]) + pad(Kf, sl["frame"])
    M = pad(blade.M, sl["blade"]) + pad(Mf, sl["frame"])
    C = pad(damping.rubber_loss_factor / w_ref * blade.K, sl["blade"])
    C = C + pad(2 * damping.steel_damping_ratio / w_ref * Kf, sl["frame"])
    if screen is not None:
        om = screen.angular_frequency_rad_s
        K = K + pad(sp.diags(om**2), sl["glass"])
        M = M + pad(sp.identity(ng), sl["glass"])
        C = C + pad(sp.diags(2 * damping.glass_damping_ratio * om), sl["glass"])
    # claws
    Sb, Sf = claw_coupling(blade, tree)
    G = lift(Sb, sl["blade"]) - lift(Sf, sl["frame"])
    K = K + claw_node_stiffness_n_m(blade.smesh) * (G.T @ G)
    Kfric = sp.csr_matrix((n, n))
    rows = None
    if contact is not None:
        Gz, Gy, Gx, Gw, w, k, N, x = _contact_operators(blade, contact, screen)
        gap = lift(Gz, sl["blade"])
        if Gw is not None:
            gap = gap - lift(Gw, sl["glass"])
        Gt = lift(Gy, sl["blade"])
        Gax = lift(Gx, sl["blade"])
        rows = sp.vstack([gap, Gt, Gax]).tocsr()
        if contact_law is not None:
            K, Kfric, C = _contact_with_law(
                contact_law, K, C, gap, Gt, Gax, w, k, N, x, len(contact.dofs_z),
                sliding_sign=sliding_sign, speed_rad_s=speed_rad_s,
                transverse_damping=transverse_damping,
            )
            return _finish(K, M, Kfric, C, sl, rows)
        K = K + gap.T @ sp.diags(w * k) @ gap
        # friction on the lip: f_y = s mu N, N = -k gap  ->  K[t, .] = s mu k gap
        Kfric = (sliding_sign * friction_coefficient) * (Gt.T @ sp.diags(w * k) @ gap)
        speed = speed_rad_s * (L.ARM_LENGTH_M + x)
        if friction_slope_s_m:
            C = C + Gt.T @ sp.diags(w * N * friction_slope_s_m) @ Gt
        if transverse_damping and friction_coefficient > 0:
            C = C + Gax.T @ sp.diags(w * friction_coefficient * N / speed) @ Gax
    return _finish(K, M, Kfric, C, sl, rows)


def _finish(K, M, Kfric, C, sl, rows) -> Assembly:
    K = 0.5 * (K + K.T)
    M = 0.5 * (M + M.T)
    return Assembly(M=M.tocsr(), K_sym=K.tocsr(), K_friction=sp.csr_matrix(Kfric), C=C.tocsr(),
                    slices=sl, contact_rows=rows)


def _contact_with_law(law, K, C, gap, Gt, Gax, w, k, N, x, n_points, *, sliding_sign,
                      speed_rad_s, transverse_damping):
    """The contact, friction and friction-damping terms with per-point values from ``law``.

    Same terms as the base path with ``mu``, the slope and ``k``, ``N`` per point, plus the
    normal viscous term on the gap rows.
    """
    speed = speed_rad_s * (L.ARM_LENGTH_M + x)
    t = law(x_m=x, w_m=w, k=k, N=N, speed_m_s=speed, n_points=n_points)
    K = K + gap.T @ sp.diags(w * t.k) @ gap
    Kfric = sliding_sign * (Gt.T @ sp.diags(w * t.k * t.mu) @ gap)
    C = C + Gt.T @ sp.diags(w * t.N * t.slope_s_m) @ Gt
    if transverse_damping:
        C = C + Gax.T @ sp.diags(w * t.mu * t.N / speed) @ Gax
    if np.any(t.normal_damping_n_s_m2):
        C = C + gap.T @ sp.diags(w * t.normal_damping_n_s_m2) @ gap
    return K, Kfric, C
