"""The lever tree and the arm as a 3D Euler-Bernoulli frame (``fem.frame``).

Coupling as in the reference (``../shared/reference/README.md``): third lever - second lever
a hinge free about the lateral axis ``y``; second lever - primary lever a tie; primary lever
- arm a rigid connection; the arm pivots about ``y`` at its root against its pressing spring;
the motor linkage holds the stroke angle (rotation about ``z``) through the drive stiffness;
the other pivot DOFs are held. The claws, where the
levers grip the blade's vertebrae, are the nodes returned in :attr:`LeverTree.claw_nodes`; the
blade is tied to them in ``fem.assembly``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fem import layout as L
from fem.frame import BeamMaterial, BeamSection, Frame, FrameBuilder
from fem.materials import REFERENCE_MATERIALS

#: Beam elements per lever segment, by fidelity.
_ELEMENTS = {"coarse": 2, "default": 3, "fine": 5}


def _steel(component: str) -> BeamMaterial:
    m = REFERENCE_MATERIALS[component]
    return BeamMaterial(m.youngs_modulus_pa, m.poisson_ratio, m.density_kg_m3)


@dataclass(frozen=True)
class LeverTree:
    """The frame and the node ids the assembly needs."""

    frame: Frame
    claw_nodes: tuple[int, ...]  # ordered by x
    claw_x_m: tuple[float, ...]
    arm_head_node: int


def _line(b: FrameBuilder, x0: float, x1: float, z: float, n: int, sec, mat) -> list[int]:
    a = b.add_node((x0, 0.0, z))
    c = b.add_node((x1, 0.0, z))
    return b.add_beam_line(a, c, n, sec, mat, orientation=(0.0, 1.0, 0.0))


def _node_at(b: FrameBuilder, ids: list[int], x: float) -> int:
    xs = np.array([b._nodes[i][0] for i in ids])
    i = int(np.argmin(np.abs(xs - x)))
    if abs(xs[i] - x) > 1e-9:
        raise ValueError(f"no node at x={x}")
    return ids[i]


def _split(x0: float, x1: float, stops: list[float], n: int) -> list[float]:
    """Break points from x0 to x1 through every stop, ``n`` elements between stops."""
    pts = sorted({x0, x1, *[s for s in stops if x0 < s < x1]})
    out = [pts[0]]
    for a, c in zip(pts[:-1], pts[1:], strict=True):
        out += list(np.linspace(a, c, n + 1)[1:])
    return out


def _polyline(b: FrameBuilder, xs: list[float], z: float, sec, mat) -> list[int]:
    ids = [b.add_node((x, 0.0, z)) for x in xs]
    for i, j in zip(ids[:-1], ids[1:], strict=True):
        b.add_beam(i, j, sec, mat, orientation=(0.0, 1.0, 0.0))
    return ids


def build_primary_lever(fidelity: str = "default", *, builder: FrameBuilder | None = None):
    """The primary lever alone (for its free-free modes); returns (builder, node ids)."""
    b = builder or FrameBuilder()
    n = _ELEMENTS[fidelity]
    sec = BeamSection.channel(*L.PRIMARY_CHANNEL_M)
    xs = _split(-L.PRIMARY_HALF_SPAN_M, L.PRIMARY_HALF_SPAN_M, [0.0], 2 * n)
    return b, _polyline(b, xs, L.PRIMARY_LEVER_Z_M, sec, _steel("primary_lever"))


def _side_lever(side: int, x_range: tuple[float, float], stop: float, z: float, channel,
                component: str, fidelity: str, builder: FrameBuilder | None):
    """A lever on one side (``side`` = +1 right, -1 left), nodes at its ends and ``stop``."""
    b = builder or FrameBuilder()
    xs = [side * x for x in _split(*x_range, [stop], _ELEMENTS[fidelity])]
    if side < 0:
        xs = xs[::-1]
    return b, _polyline(b, xs, z, BeamSection.channel(*channel), _steel(component))


def build_second_lever(
    side: int, fidelity: str = "default", *, builder: FrameBuilder | None = None
):
    """One second lever: its claw, the primary lever's tie and the hinge; (builder, node ids)."""
    return _side_lever(side, (L.SECOND_CLAW_X_M, L.HINGE_X_M), L.PRIMARY_HALF_SPAN_M,
                       L.SECOND_LEVER_Z_M, L.LEVER_CHANNEL_M, "levers", fidelity, builder)


def build_third_lever(
    side: int, fidelity: str = "default", *, builder: FrameBuilder | None = None
):
    """One third lever (yoke): two claws and the hinge in the middle; (builder, node ids)."""
    return _side_lever(side, L.THIRD_CLAW_X_M, L.HINGE_X_M, L.THIRD_LEVER_Z_M,
                       L.THIRD_CHANNEL_M, "levers", fidelity, builder)


def build_lever_tree(
    fidelity: str = "default",
    *,
    arm_spring_n_m_per_rad: float = L.ARM_SPRING_N_M_PER_RAD,
    drive_stiffness_n_m_per_rad: float = L.DRIVE_STIFFNESS_N_M_PER_RAD,
) -> LeverTree:
    """Primary lever, both second and third levers, the arm, joined as the reference did."""
    b, prim = build_primary_lever(fidelity)
    claws: list[tuple[float, int]] = []
    for side in (-1, 1):
        _, sec_ids = build_second_lever(side, fidelity, builder=b)
        _, thr_ids = build_third_lever(side, fidelity, builder=b)
        # primary end -> second lever (tie with rotations: a riveted joint)
        p_end = _node_at(b, prim, side * L.PRIMARY_HALF_SPAN_M)
        s_mid = _node_at(b, sec_ids, side * L.PRIMARY_HALF_SPAN_M)
        b.add_tie(p_end, s_mid, rotations=True)
        # second lever end -> third lever middle: hinge about y (the rivet)
        s_end = _node_at(b, sec_ids, side * L.HINGE_X_M)
        t_mid = _node_at(b, thr_ids, side * L.HINGE_X_M)
        hinge_node = b.add_hinge(s_end, (0.0, 1.0, 0.0))
        b.add_tie(hinge_node, t_mid, rotations=True)
        claws.append((side * L.SECOND_CLAW_X_M, _node_at(b, sec_ids, side * L.SECOND_CLAW_X_M)))
        for xc in L.THIRD_CLAW_X_M:
            claws.append((side * xc, _node_at(b, thr_ids, side * xc)))
    # arm: from the pivot (x = -ARM_LENGTH) to the head above the primary lever's centre
    E, nu, rho = L.ARM_STEEL
    arm_sec = BeamSection.channel(*L.ARM_CHANNEL_M)
    n_arm = 2 * _ELEMENTS[fidelity]
    pivot = b.add_node((-L.ARM_LENGTH_M, 0.0, L.ARM_Z_M))
    head = b.add_node((0.0, 0.0, L.ARM_Z_M))
    b.add_beam_line(pivot, head, n_arm, arm_sec, BeamMaterial(E, nu, rho), (0.0, 1.0, 0.0))
    b.add_point_mass(head, L.ARM_HEAD_MASS_KG)
    b.add_tie(head, _node_at(b, prim, 0.0), rotations=True)
    # pivot: a hinge about y with the pressing spring; the rest held
    pivot_free = b.add_hinge(pivot, (0.0, 1.0, 0.0), stiffness_n_m_per_rad=arm_spring_n_m_per_rad)
    # the motor linkage holds the stroke angle (rotation about the glass normal z) elastically
    b.add_support(pivot, ("ux", "uy", "uz", "rx", "ry"))
    b.add_spring(pivot, "rz", drive_stiffness_n_m_per_rad)
    # the arm beam must start at the hinge's slave node: rebuild its first element's end
    frame = _rewire_pivot(b, pivot, pivot_free)
    claws.sort()
    return LeverTree(
        frame=frame,
        claw_nodes=tuple(n for _, n in claws),
        claw_x_m=tuple(x for x, _ in claws),
        arm_head_node=head,
    )


def _rewire_pivot(b: FrameBuilder, pivot: int, free_node: int) -> Frame:
    """Attach the arm beam to the hinge's free node so that the pivot's support holds only
    the ground side of the hinge."""
    beams = b._beams
    for k, beam in enumerate(beams):
        if beam.node_i == pivot:
            beams[k] = type(beam)(free_node, beam.node_j, beam.section, beam.material,
                                  beam.orientation)
        elif beam.node_j == pivot:
            beams[k] = type(beam)(beam.node_i, free_node, beam.section, beam.material,
                                  beam.orientation)
    return b.build()
