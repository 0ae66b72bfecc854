"""Verification of the blade's FE: closed forms and the unreduced model as references."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import skfem
from scipy.sparse.linalg import eigsh

from fem.extrusion import extrude, line_matrices
from fem.geometry import SectionGeometry
from fem.materials import RUBBER
from fem.parameters import BladeDesign, preset
from fem.section import assemble_section
from fem.section_basis import build_section_basis
from fem.section_mesh import RUBBER as RUBBER_ID
from fem.section_mesh import build_section_mesh


@dataclass
class _BarSection:
    mesh: skfem.MeshQuad
    material: np.ndarray


def _lowest(K, M, k, shift_hz=2.0):
    w, _ = eigsh(K.tocsc(), k=k, M=M.tocsc(), sigma=-(2 * np.pi * shift_hz) ** 2, which="LM",
                 v0=np.ones(K.shape[0]))
    f = np.sqrt(np.abs(np.sort(w))) / (2 * np.pi)
    return f


def test_rubber_bar_matches_euler_bernoulli():
    """A free-free 10 x 10 mm rubber bar, 0.6 m: first three bending modes within 2 % of EB.

    Same section element (ElementQuad2), same section assembly, same extrusion as the blade;
    2 x 2 section elements, 30 quadratic elements along the bar ("default" density).
    """
    a, length = 0.01, 0.6
    mesh = skfem.MeshQuad.init_tensor(np.linspace(-a / 2, a / 2, 3), np.linspace(0, a, 3))
    bar = _BarSection(mesh, np.full(mesh.t.shape[1], RUBBER_ID))
    ops = assemble_section(bar)
    K, M = extrude(ops, line_matrices(0.0, length, 30))
    f = _lowest(K, M, 16)
    elastic = f[f > 0.5]
    E, rho = RUBBER.youngs_modulus_pa, RUBBER.density_kg_m3
    I, A = a**4 / 12, a * a
    beta_l = np.array([4.730041, 7.853205, 10.995608])
    f_eb = beta_l**2 / (2 * np.pi * length**2) * np.sqrt(E * I / (rho * A))
    # two bending planes: each EB frequency appears twice (square section)
    bending = np.sort(elastic)[[0, 2, 4]]
    np.testing.assert_allclose(bending, f_eb, rtol=0.02)
    assert np.all(np.isclose(np.sort(elastic)[[1, 3, 5]], bending, rtol=1e-6))


def test_reduced_blade_segment_matches_unreduced():
    """Reduced vs unreduced (every section DOF at every station): 0.2 m segment, 10 modes, 3 %."""
    smesh = build_section_mesh(SectionGeometry(preset("baseline")), "coarse")
    ops = assemble_section(smesh)
    line = line_matrices(0.0, 0.2, 10)
    K, M = extrude(ops, line)
    f_full = _lowest(K, M, 18, shift_hz=10.0)
    f_full = f_full[f_full > 1.0][:10]
    basis = build_section_basis(smesh, ops)
    Kr, Mr = extrude(ops, line, basis.Phi)
    f_red = _lowest(Kr, Mr, 18, shift_hz=10.0)
    f_red = f_red[f_red > 1.0][:10]
    err = np.abs(f_red / f_full - 1)
    assert err.max() < 0.03, (f_full, f_red)
    assert basis.r < 0.15 * ops.n_dofs  # it is a reduction


def test_reduction_without_waves_is_measurably_worse():
    """The check can fail: rigid fields and tip modes alone miss the section's deformation."""
    smesh = build_section_mesh(SectionGeometry(preset("baseline")), "coarse")
    ops = assemble_section(smesh)
    line = line_matrices(0.0, 0.2, 10)
    K, M = extrude(ops, line)
    f_full = _lowest(K, M, 12, shift_hz=10.0)
    f_full = f_full[f_full > 1.0][:5]
    poor = build_section_basis(smesh, ops, wavenumbers_rad_m=(), n_wave_modes=0)
    Kr, Mr = extrude(ops, line, poor.Phi)
    f_red = _lowest(Kr, Mr, 12, shift_hz=10.0)
    f_red = f_red[f_red > 1.0][:5]
    assert np.abs(f_red / f_full - 1).max() > 0.05


def _lip_rotational_stiffness(design: BladeDesign) -> float:
    """Moment per unit rotation of the lip about the neck, vertebrae held (linear, in-plane)."""
    from scipy.sparse.linalg import spsolve

    from fem.section_basis import region_dofs
    from fem.section_mesh import STEEL

    smesh = build_section_mesh(SectionGeometry(design), "default")
    ops = assemble_section(smesh)
    n = ops.n_dofs
    held = region_dofs(ops, np.nonzero(smesh.material == STEEL)[0])
    free = np.setdiff1d(np.nonzero(np.arange(n) % 3 != 0)[0], held)
    nd = ops.basis.nodal_dofs
    tipnodes = np.array(smesh.lip_axis_nodes[2:])
    f = np.zeros(n)
    force = 1.0  # N per m of blade, lateral, shared by the two tip corners
    f[nd[1, tipnodes]] = force / 2
    u = np.zeros(n)
    u[free] = spsolve(ops.K00[free][:, free].tocsc(), f[free])
    p = smesh.mesh.p
    # the neck bends like a short beam between the held head and the shoulder: its rotation is
    # the lateral displacement of the neck's bottom over the neck height; the moment is the
    # tip force times the height of the neck's bottom above the tip
    z_neck = p[1, smesh.neck_bottom_nodes].mean()
    theta = u[nd[1, smesh.neck_bottom_nodes]].mean() / (design.neck_height_mm * 1e-3)
    moment = force * (z_neck - p[1, tipnodes].mean())
    return moment / theta


def test_neck_acts_as_a_hinge():
    """From the mesh alone: lip rotational stiffness rises with neck width, falls with height."""
    k_w = [_lip_rotational_stiffness(BladeDesign(w, 1.0, 0.0)) for w in (0.6, 1.0, 1.6)]
    k_h = [_lip_rotational_stiffness(BladeDesign(1.0, h, 0.0)) for h in (0.5, 1.0, 1.6)]
    assert k_w[0] < k_w[1] < k_w[2], k_w
    assert k_h[0] > k_h[1] > k_h[2], k_h
    # a hinge: roughly cubic in width (bending of a short neck)
    assert k_w[2] / k_w[0] > (1.6 / 0.6) ** 2


@pytest.mark.parametrize("fidelity", ["coarse", "default", "fine"])
def test_mesh_topology_is_fixed_across_designs(fidelity):
    """Moving nodes, not remeshing: the same node and element counts for every design."""
    a = build_section_mesh(SectionGeometry(BladeDesign(0.4, 0.4, 0.0)), fidelity)
    b = build_section_mesh(SectionGeometry(BladeDesign(2.0, 1.8, 0.8)), fidelity)
    assert a.mesh.p.shape == b.mesh.p.shape and np.array_equal(a.mesh.t, b.mesh.t)
