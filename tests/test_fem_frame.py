"""Verification of the 3D Euler-Bernoulli frame (fem/frame.py) against closed forms.

Every reference number below is an analytic solution (Euler-Bernoulli bending, bars, Saint-Venant
torsion, a mass on a spring), not a value produced by the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

from chatter.errors import InvalidParameter
from fem.frame import (
    Beam,
    BeamMaterial,
    BeamSection,
    Frame,
    FrameBuilder,
    beam_rotation,
    channel_centroid_m,
    dof,
    free_modes,
    penalty_coupling,
    tie_elimination,
)

STEEL = BeamMaterial(youngs_modulus_pa=210e9, poisson_ratio=0.3, density_kg_m3=7850.0)
SECTION = BeamSection.rectangle(width_m=0.010, height_m=0.004)  # bends softly about local y
LENGTH_M = 0.3
N_ELEMENTS = 24

# roots beta*L of the Euler-Bernoulli characteristic equations
FREE_FREE_BETA_L = np.array([4.730040745, 7.853204624, 10.99560784])
CANTILEVER_BETA_L = np.array([1.875104069, 4.694091133, 7.854757438])
PINNED_FREE_BETA_L = np.array([3.926602312, 7.068582745])


def bending_hz(beta_l: np.ndarray, ei: float, length_m: float) -> np.ndarray:
    """Euler-Bernoulli: omega = (beta L)^2 sqrt(EI / (rho A L^4))."""
    rho_a = STEEL.density_kg_m3 * SECTION.area_m2
    return beta_l**2 * np.sqrt(ei / (rho_a * length_m**4)) / (2.0 * np.pi)


def straight_beam(
    direction=(1.0, 0.0, 0.0),
    orientation=(0.0, 1.0, 0.0),
    length_m: float = LENGTH_M,
    n_elements: int = N_ELEMENTS,
    origin=(0.0, 0.0, 0.0),
) -> tuple[FrameBuilder, list[int]]:
    fb = FrameBuilder()
    o = np.asarray(origin, dtype=float)
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    a = fb.add_node(o)
    b = fb.add_node(o + length_m * d)
    ids = fb.add_beam_line(a, b, n_elements, SECTION, STEEL, orientation)
    return fb, ids


def soft_plane_hz(modes) -> np.ndarray:
    """Frequencies of the modes that move mainly along global z (the soft bending plane of a
    beam along x with SECTION): ``uz`` ten times larger than ``uy`` and than ``ux``."""
    ux, uy, uz = (np.abs(modes.shapes[c::6]).sum(axis=0) for c in range(3))
    return modes.frequency_hz[(uz > 10 * uy) & (uz > 10 * ux)]


def nearest(freqs: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The computed frequency nearest to each target."""
    return np.array([freqs[np.argmin(np.abs(freqs - t))] for t in target])


# ------------------------------------------------------------------------------ sections


def test_rectangle_section_closed_forms() -> None:
    s = BeamSection.rectangle(0.02, 0.02)
    assert s.area_m2 == pytest.approx(4e-4)
    assert s.iy_m4 == pytest.approx(0.02**4 / 12)
    # Saint-Venant: square J = 0.140577 a^4; a 10:1 strip tends to (1 - 0.63 b/a) a b^3 / 3
    assert s.j_m4 == pytest.approx(0.140577 * 0.02**4, rel=1e-4)
    strip = BeamSection.rectangle(0.1, 0.01)
    assert strip.j_m4 == pytest.approx(0.1 * 0.01**3 / 3 * (1 - 0.630 * 0.1), rel=2e-3)


def test_channel_section_against_composite_shapes() -> None:
    b, h, t = 0.012, 0.008, 0.001
    s = BeamSection.channel(b, h, t)
    # area and Iz from outer rectangle minus the inner (open) rectangle, both centred in y
    assert s.area_m2 == pytest.approx(b * h - (b - 2 * t) * (h - t))
    assert s.iz_m4 == pytest.approx((h * b**3 - (h - t) * (b - 2 * t) ** 3) / 12.0)
    # Iy about the centroid via the parallel-axis theorem on the same two rectangles
    a_out, a_in = b * h, (b - 2 * t) * (h - t)
    z_out, z_in = h / 2, (h - t) / 2
    zc = (a_out * z_out - a_in * z_in) / (a_out - a_in)
    iy = (b * h**3 / 12 + a_out * (z_out - zc) ** 2) - (
        (b - 2 * t) * (h - t) ** 3 / 12 + a_in * (z_in - zc) ** 2
    )
    assert s.iy_m4 == pytest.approx(iy)
    assert channel_centroid_m(b, h, t) == pytest.approx(h - zc)
    assert s.j_m4 < 0.05 * s.ip_m4  # open sections are torsionally soft
    with pytest.raises(InvalidParameter, match="thickness"):
        BeamSection.channel(0.002, 0.008, 0.001)


# ------------------------------------------------------------------------------ single beams


def test_free_free_bending_first_three_modes_within_1_percent() -> None:
    fb, _ = straight_beam()
    modes = free_modes(fb.build(), n_modes=12)
    assert modes.n_rigid_body == 6
    soft = bending_hz(FREE_FREE_BETA_L, STEEL.youngs_modulus_pa * SECTION.iy_m4, LENGTH_M)
    stiff = bending_hz(FREE_FREE_BETA_L, STEEL.youngs_modulus_pa * SECTION.iz_m4, LENGTH_M)
    # classify by shape: soft-plane modes move along z, stiff-plane ones along y
    uy = np.abs(modes.shapes[1::6]).sum(axis=0)
    uz = np.abs(modes.shapes[2::6]).sum(axis=0)
    np.testing.assert_allclose(modes.frequency_hz[uz > 10 * uy][:3], soft, rtol=1e-2)
    np.testing.assert_allclose(modes.frequency_hz[uy > 10 * uz][:3], stiff, rtol=1e-2)
    np.testing.assert_allclose(nearest(modes.frequency_hz, soft), soft, rtol=1e-4)


def test_cantilever_bending_converges_to_euler_bernoulli() -> None:
    errors = []
    for n_el in (4, 8, 16):
        fb, ids = straight_beam(n_elements=n_el)
        fb.add_support(ids[0])
        modes = free_modes(fb.build(), n_modes=6)
        assert modes.n_rigid_body == 0
        exact = bending_hz(CANTILEVER_BETA_L, STEEL.youngs_modulus_pa * SECTION.iy_m4, LENGTH_M)
        errors.append(np.abs(soft_plane_hz(modes)[:3] / exact - 1.0))
    errors = np.array(errors)
    assert np.all(errors[-1] < 1e-3)  # well inside 1 % at 16 elements
    assert np.all(errors[1:] <= errors[:-1] + 1e-12)  # monotone convergence
    # cubic Hermite: frequency error O(h^4); halving h cuts the third mode's error >= 8x
    assert errors[1, 2] / errors[2, 2] > 8.0


def test_axial_and_torsional_modes_of_a_cantilever() -> None:
    fb, ids = straight_beam()
    fb.add_support(ids[0])
    modes = free_modes(fb.build(), n_modes=40)
    c = np.sqrt(STEEL.youngs_modulus_pa / STEEL.density_kg_m3)
    axial = np.array([1, 3]) * c / (4 * LENGTH_M)
    ct = np.sqrt(STEEL.shear_modulus_pa * SECTION.j_m4 / (STEEL.density_kg_m3 * SECTION.ip_m4))
    torsion = np.array([1, 3]) * ct / (4 * LENGTH_M)
    # identify by mode shape: the dominant component of an axial mode is ux, of torsion rx
    full = modes.shapes
    ux = np.abs(full[0::6]).sum(axis=0)
    rx = np.abs(full[3::6]).sum(axis=0) * 0.004  # rotations scaled by a section size
    lateral = np.abs(full[1::6]).sum(axis=0) + np.abs(full[2::6]).sum(axis=0)
    axial_found = modes.frequency_hz[(ux > lateral) & (ux > rx)][:2]
    torsion_found = modes.frequency_hz[(rx > lateral) & (rx > ux)][:2]
    np.testing.assert_allclose(axial_found, axial, rtol=2e-3)
    np.testing.assert_allclose(torsion_found, torsion, rtol=2e-3)


def test_free_free_axial_and_torsion_modes() -> None:
    fb, _ = straight_beam(n_elements=30)
    modes = free_modes(fb.build(), n_modes=30, rigid_body_hz=1.0)
    c = np.sqrt(STEEL.youngs_modulus_pa / STEEL.density_kg_m3)
    ct = np.sqrt(STEEL.shear_modulus_pa * SECTION.j_m4 / (STEEL.density_kg_m3 * SECTION.ip_m4))
    for target in (c / (2 * LENGTH_M), ct / (2 * LENGTH_M), 2 * ct / (2 * LENGTH_M)):
        assert np.min(np.abs(modes.frequency_hz / target - 1.0)) < 2e-3


def test_rotation_invariance_skewed_beam() -> None:
    fb, _ = straight_beam()
    ref = free_modes(fb.build(), n_modes=10).frequency_hz
    rng = np.random.default_rng(7)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    fb2, _ = straight_beam(direction=q[:, 0], orientation=q[:, 1], origin=(0.1, -0.2, 0.3))
    frame2 = fb2.build()
    skew = free_modes(frame2, n_modes=10)
    assert skew.n_rigid_body == 6
    np.testing.assert_allclose(skew.frequency_hz, ref, rtol=1e-8)
    # and the mode shapes are the same motions, rotated
    R = beam_rotation(frame2.nodes_m[0], frame2.nodes_m[1], frame2.beams[0].orientation)
    assert np.allclose(R[0], q[:, 0]) and np.allclose(R[1], q[:, 1])


# ------------------------------------------------------------------------------ joints


def test_clamped_ends_with_hinges_give_a_pinned_pinned_beam() -> None:
    """Clamp, hinge about the soft bending axis, beam, hinge, clamp: a simply supported beam
    in that plane, (n pi)^2, instead of the clamped-clamped 4.730^2."""
    fb2 = FrameBuilder()
    a = fb2.add_node((0.0, 0.0, 0.0))
    b = fb2.add_node((LENGTH_M, 0.0, 0.0))
    line = fb2.add_beam_line(a, b, N_ELEMENTS, SECTION, STEEL)
    ga = fb2.add_node((0.0, 0.0, 0.0))
    gb = fb2.add_node((LENGTH_M, 0.0, 0.0))
    fb2.add_support(ga)
    fb2.add_support(gb)
    fb2.add_hinge(ga, axis=(0.0, 1.0, 0.0), node_b=line[0])
    fb2.add_hinge(gb, axis=(0.0, 1.0, 0.0), node_b=line[-1])
    modes = free_modes(fb2.build(), n_modes=6)
    assert modes.n_rigid_body == 0
    pinned = bending_hz(np.pi * np.arange(1, 4), STEEL.youngs_modulus_pa * SECTION.iy_m4, LENGTH_M)
    np.testing.assert_allclose(soft_plane_hz(modes)[:3], pinned, rtol=1e-3)


def test_two_free_beams_hinged_at_the_middle() -> None:
    """Symmetric modes: each half free-free; antisymmetric: each half pinned-free."""
    half = LENGTH_M / 2
    fb = FrameBuilder()
    a = fb.add_node((0.0, 0.0, 0.0))
    m1 = fb.add_node((half, 0.0, 0.0))
    fb.add_beam_line(a, m1, 16, SECTION, STEEL)
    m2 = fb.add_hinge(m1, axis=(0.0, 1.0, 0.0))
    b = fb.add_node((LENGTH_M, 0.0, 0.0))
    fb.add_beam_line(m2, b, 16, SECTION, STEEL)
    frame = fb.build()
    assert frame.n_free == frame.n_dofs - 6 + 1
    modes = free_modes(frame, n_modes=10)
    assert modes.n_rigid_body == 7  # 6 rigid-body motions + the hinge mechanism
    ei = STEEL.youngs_modulus_pa * SECTION.iy_m4
    expected = np.sort(
        np.concatenate(
            [bending_hz(FREE_FREE_BETA_L[:2], ei, half), bending_hz(PINNED_FREE_BETA_L, ei, half)]
        )
    )
    np.testing.assert_allclose(soft_plane_hz(modes)[:4], expected, rtol=1e-3)
    # the stiff plane is welded: there the pair is one free-free beam of the full length
    stiff = bending_hz(FREE_FREE_BETA_L[:2], STEEL.youngs_modulus_pa * SECTION.iz_m4, LENGTH_M)
    np.testing.assert_allclose(nearest(modes.frequency_hz, stiff), stiff, rtol=1e-3)


def test_hinge_spring_stiffens_and_welds_in_the_limit() -> None:
    def build(k: float) -> Frame:
        fb = FrameBuilder()
        a = fb.add_node((0.0, 0.0, 0.0))
        m = fb.add_node((LENGTH_M / 2, 0.0, 0.0))
        fb.add_beam_line(a, m, 12, SECTION, STEEL)
        m2 = fb.add_hinge(m, axis=(0.0, 1.0, 0.0), stiffness_n_m_per_rad=k)
        b = fb.add_node((LENGTH_M, 0.0, 0.0))
        fb.add_beam_line(m2, b, 12, SECTION, STEEL)
        fb.add_support(a)
        return fb.build()

    assert free_modes(build(0.0), n_modes=1).n_rigid_body == 1  # the hinge mechanism
    f1 = [free_modes(build(k), n_modes=1).frequency_hz[0] for k in (1.0, 100.0, 1e3, 1e9)]
    assert np.all(np.diff(f1) > 0.0)
    cantilever = bending_hz(CANTILEVER_BETA_L[:1], STEEL.youngs_modulus_pa * SECTION.iy_m4,
                            LENGTH_M)[0]
    assert f1[0] < 0.5 * cantilever
    assert f1[-1] == pytest.approx(cantilever, rel=1e-4)


def test_rigid_tie_with_offset_point_mass() -> None:
    """Nearly massless cantilever carrying a mass on a rigid arm of length r beyond its tip:
    k = EI / (L^3/3 + r L^2 + r^2 L) at the mass, omega = sqrt(k/m)."""
    light = BeamMaterial(210e9, 0.3, density_kg_m3=1e-3)
    fb = FrameBuilder()
    a = fb.add_node((0.0, 0.0, 0.0))
    tip = fb.add_node((LENGTH_M, 0.0, 0.0))
    fb.add_beam_line(a, tip, 8, SECTION, light)
    r = 0.05
    p = fb.add_node((LENGTH_M + r, 0.0, 0.0))
    fb.add_tie(tip, p, rotations=True)
    mass = 0.2
    fb.add_point_mass(p, mass)
    fb.add_support(a)
    modes = free_modes(fb.build(), n_modes=1)
    ei = 210e9 * SECTION.iy_m4
    k = ei / (LENGTH_M**3 / 3 + r * LENGTH_M**2 + r**2 * LENGTH_M)
    assert modes.frequency_hz[0] == pytest.approx(np.sqrt(k / mass) / (2 * np.pi), rel=1e-4)


def test_tie_of_two_pieces_equals_one_beam() -> None:
    fb, _ = straight_beam()
    ref = free_modes(fb.build(), n_modes=8).frequency_hz
    fb = FrameBuilder()
    a = fb.add_node((0.0, 0.0, 0.0))
    m1 = fb.add_node((LENGTH_M / 2, 0.0, 0.0))
    fb.add_beam_line(a, m1, N_ELEMENTS // 2, SECTION, STEEL)
    m2 = fb.add_node((LENGTH_M / 2, 0.0, 0.0))
    b = fb.add_node((LENGTH_M, 0.0, 0.0))
    fb.add_beam_line(m2, b, N_ELEMENTS // 2, SECTION, STEEL)
    fb.add_tie(m1, m2)
    modes = free_modes(fb.build(), n_modes=8)
    assert modes.n_rigid_body == 6
    np.testing.assert_allclose(modes.frequency_hz, ref, rtol=1e-9)


def test_tie_without_rotations_is_a_ball_joint() -> None:
    """Two free halves joined by a translations-only tie: three mechanisms, and in each
    bending plane the hinged-pair frequencies (free-free and pinned-free halves)."""
    half = LENGTH_M / 2
    fb = FrameBuilder()
    a = fb.add_node((0.0, 0.0, 0.0))
    m1 = fb.add_node((half, 0.0, 0.0))
    fb.add_beam_line(a, m1, 16, SECTION, STEEL)
    m2 = fb.add_node((half, 0.0, 0.0))
    b = fb.add_node((LENGTH_M, 0.0, 0.0))
    fb.add_beam_line(m2, b, 16, SECTION, STEEL)
    fb.add_tie(m1, m2, rotations=False)
    modes = free_modes(fb.build(), n_modes=30)
    assert modes.n_rigid_body == 9
    ei = STEEL.youngs_modulus_pa * SECTION.iy_m4
    expected = np.sort(np.concatenate(
        [bending_hz(FREE_FREE_BETA_L[:2], ei, half), bending_hz(PINNED_FREE_BETA_L, ei, half)]
    ))
    np.testing.assert_allclose(soft_plane_hz(modes)[:4], expected, rtol=1e-3)


def test_spring_and_point_mass() -> None:
    fb = FrameBuilder()
    n = fb.add_node((0.0, 0.0, 0.0))
    fb.add_point_mass(n, 0.5)
    fb.add_spring(n, "uz", 2.0e4)
    fb.add_support(n, ("ux", "uy", "rx", "ry", "rz"))
    modes = free_modes(fb.build(), n_modes=1)
    assert modes.frequency_hz[0] == pytest.approx(np.sqrt(2.0e4 / 0.5) / (2 * np.pi), rel=1e-10)
    # two masses joined by a spring: one rigid translation and sqrt(k (1/m1 + 1/m2))
    fb = FrameBuilder()
    n1, n2 = fb.add_node((0, 0, 0)), fb.add_node((0.1, 0, 0))
    fb.add_point_mass(n1, 0.5)
    fb.add_point_mass(n2, 1.5)
    fb.add_spring(n1, "ux", 3.0e4, node_b=n2)
    for n in (n1, n2):
        fb.add_support(n, ("uy", "uz", "rx", "ry", "rz"))
    modes = free_modes(fb.build(), n_modes=1)
    assert modes.n_rigid_body == 1
    expected = np.sqrt(3.0e4 * (1 / 0.5 + 1 / 1.5)) / (2 * np.pi)
    assert modes.frequency_hz[0] == pytest.approx(expected, rel=1e-10)


def test_free_3d_frame_has_six_rigid_body_modes_carrying_the_total_mass() -> None:
    fb = FrameBuilder()
    pts = [(0, 0, 0), (0.2, 0, 0), (0.2, 0.1, 0), (0.2, 0.1, 0.15)]
    ids = [fb.add_node(p) for p in pts]
    sec = BeamSection.channel(0.012, 0.008, 0.001)
    fb.add_beam_line(ids[0], ids[1], 6, sec, STEEL, orientation=(0, 0, 1))
    fb.add_beam_line(ids[1], ids[2], 4, sec, STEEL, orientation=(0, 0, 1))
    fb.add_beam_line(ids[2], ids[3], 5, sec, STEEL, orientation=(1, 0, 0))
    fb.add_point_mass(ids[3], 0.05, (1e-6, 2e-6, 3e-6))
    # a spring joins two coincident nodes (a global-component spring between distant nodes
    # would resist rigid rotation)
    extra = fb.add_node(pts[3])
    fb.add_point_mass(extra, 0.01, (1e-7, 1e-7, 1e-7))
    for c in ("ux", "uy", "uz"):
        fb.add_spring(ids[3], c, 1e3, node_b=extra)
    for c in ("rx", "ry", "rz"):
        fb.add_spring(ids[3], c, 1.0, node_b=extra)
    frame = fb.build()
    modes = free_modes(frame, n_modes=5)
    assert modes.n_rigid_body == 6
    assert np.all(modes.frequency_hz > 10.0)
    sparse = free_modes(frame, n_modes=5, dense_max_dofs=0)  # eigsh path, same answer
    assert sparse.n_rigid_body == 6
    np.testing.assert_allclose(sparse.frequency_hz, modes.frequency_hz, rtol=1e-6)
    # the rigid-body space contains the three translations: K r = 0 and r^T M r = total mass
    K, M = frame.matrices()
    for c in range(3):
        r = np.zeros(frame.n_dofs)
        r[c::6] = 1.0
        assert np.abs(K @ r).max() < 1e-6 * abs(K).max()
        assert r @ (M @ r) == pytest.approx(frame.total_mass_kg(), rel=1e-12)
        Phi = modes.rigid_body_shapes
        coef = np.linalg.lstsq(Phi, r, rcond=None)[0]
        assert np.linalg.norm(Phi @ coef - r) < 1e-6 * np.linalg.norm(r)


def test_modes_are_mass_normalised_and_reproducible() -> None:
    fb, ids = straight_beam(n_elements=40)  # 246 free dofs: the sparse (eigsh) path
    fb.add_support(ids[0])
    frame = fb.build()
    assert frame.n_free > 200
    m1 = free_modes(frame, n_modes=6)
    m2 = free_modes(frame, n_modes=6)
    np.testing.assert_array_equal(m1.shapes, m2.shapes)
    K, M = frame.matrices()
    Phi = m1.shapes
    np.testing.assert_allclose(Phi.T @ (M @ Phi), np.eye(6), atol=1e-8)
    np.testing.assert_allclose(
        np.diag(Phi.T @ (K @ Phi)), (2 * np.pi * m1.frequency_hz) ** 2, rtol=1e-8
    )
    dense = free_modes(frame, n_modes=6, dense_max_dofs=1000)
    np.testing.assert_allclose(dense.frequency_hz, m1.frequency_hz, rtol=1e-9)


# ------------------------------------------------------------------------------ coupling


def _half_beams() -> tuple[Frame, Frame]:
    fa, _ = straight_beam(length_m=LENGTH_M / 2, n_elements=N_ELEMENTS // 2)
    fb, _ = straight_beam(length_m=LENGTH_M / 2, n_elements=N_ELEMENTS // 2,
                          origin=(LENGTH_M / 2, 0.0, 0.0))
    return fa.build(), fb.build()


def _generalised_hz(K: sp.spmatrix, M: sp.spmatrix, n: int) -> np.ndarray:
    lam = scipy.linalg.eigh(K.toarray(), M.toarray(), eigvals_only=True, driver="gv")
    lam = lam[lam > (2 * np.pi * 20.0) ** 2]  # drop rigid-body round-off (first mode 236 Hz)
    return np.sqrt(lam[:n]) / (2 * np.pi)


def test_penalty_and_elimination_coupling_reproduce_one_beam() -> None:
    fb, _ = straight_beam()
    ref = free_modes(fb.build(), n_modes=6).frequency_hz
    a, b = _half_beams()
    Sa = a.selection_matrix([1])  # right end of the left half (node 1, see straight_beam)
    Sb = b.selection_matrix([0])
    assert Sa.shape == (6, a.n_free)
    Ka, Ma = a.reduced_matrices()
    Kb, Mb = b.reduced_matrices()
    K = sp.block_diag([Ka, Kb]).tocsr()
    M = sp.block_diag([Ma, Mb]).tocsr()

    T, kept = tie_elimination(Sa, b.n_free, b.free_index(0, "ux") + np.arange(6))
    assert kept.size == b.n_free - 6
    f_tie = _generalised_hz(T.T @ K @ T, T.T @ M @ T, 6)
    np.testing.assert_allclose(f_tie, ref, rtol=1e-9)

    # penalty: translations scaled by EA/h, rotations by EI/h of the joined elements; the
    # error falls like 1/k (a spring in series with the joint)
    h = LENGTH_M / N_ELEMENTS
    k_local = np.array([STEEL.youngs_modulus_pa * SECTION.area_m2 / h] * 3
                       + [STEEL.youngs_modulus_pa * SECTION.iz_m4 / h] * 3)
    err = []
    for factor in (1e2, 1e3):
        f_pen = _generalised_hz(K + penalty_coupling(Sa, Sb, factor * k_local), M, 6)
        err.append(np.max(np.abs(f_pen / ref - 1.0)))
    assert err[1] < 1e-4
    assert 5.0 < err[0] / err[1] < 20.0


def test_selection_with_offset_is_rigid_body_kinematics() -> None:
    fb, ids = straight_beam(n_elements=4)
    frame = fb.build()
    node = ids[2]
    offset = np.array([[0.0, 0.01, -0.02]])
    S = frame.selection_matrix([node], ("ux", "uy", "uz"), offsets_m=offset, reduced=False)
    u = np.zeros(frame.n_dofs)
    theta = np.array([0.01, -0.02, 0.03])
    u[dof(node, "rx"): dof(node, "rz") + 1] = theta
    u[dof(node, "ux")] = 1e-3
    np.testing.assert_allclose(S @ u, np.array([1e-3, 0, 0]) + np.cross(theta, offset[0]))
    assert frame.selection_matrix([node], reduced=False).shape == (6, frame.n_dofs)


def test_penalty_spring_to_external_mass_gives_sqrt_k_over_m() -> None:
    """External one-dof model (a mass) coupled by a soft penalty spring to a clamped node."""
    fb = FrameBuilder()
    a = fb.add_node((0.0, 0.0, 0.0))
    b = fb.add_node((0.1, 0.0, 0.0))
    fb.add_beam(a, b, SECTION, STEEL)
    fb.add_support(a)
    fb.add_support(b)
    frame = fb.build()
    # the frame is fully clamped: n_free == 0 would make selection empty; use the full numbering
    S_frame = frame.selection_matrix([b], "uz", reduced=False)
    S_mass = sp.csr_matrix(np.ones((1, 1)))
    Kc = penalty_coupling(S_mass, S_frame, 1.0e3)
    T = frame.constraint_matrix()
    assert T.shape[1] == 0
    Z = sp.block_diag([sp.identity(1), T]).tocsr()  # external dof, then the (empty) frame q
    Kr = Z.T @ Kc @ Z
    assert Kr.shape == (1, 1)
    assert np.sqrt(Kr.toarray()[0, 0] / 0.1) / (2 * np.pi) == pytest.approx(
        np.sqrt(1.0e3 / 0.1) / (2 * np.pi)
    )


# ------------------------------------------------------------------------------ bad input


def test_bad_input_raises_invalid_parameter() -> None:
    with pytest.raises(InvalidParameter, match="youngs_modulus_pa"):
        BeamMaterial(-1.0, 0.3, 7850.0)
    with pytest.raises(InvalidParameter, match="poisson_ratio"):
        BeamMaterial(210e9, 0.5, 7850.0)
    with pytest.raises(InvalidParameter, match="width_m"):
        BeamSection.rectangle(0.0, 0.01)
    with pytest.raises(InvalidParameter, match="parallel"):
        Frame(np.array([[0, 0, 0], [1, 0, 0.0]]),
              beams=(Beam(0, 1, SECTION, STEEL, (1.0, 0.0, 0.0)),))
    with pytest.raises(InvalidParameter, match="coincide"):
        fb = FrameBuilder()
        n0, n1 = fb.add_node((0, 0, 0)), fb.add_node((0.1, 0, 0))
        fb.add_hinge(n0, (0, 1, 0), node_b=n1)
        fb.build()
    with pytest.raises(InvalidParameter, match="component"):
        dof(0, "uw")
    with pytest.raises(InvalidParameter, match="stiffness"):
        penalty_coupling(sp.identity(2), sp.identity(2), [-1.0, 1.0])
    with pytest.raises(InvalidParameter, match="slave_dofs"):
        tie_elimination(sp.identity(2), 3, [0, 0])
    fb, _ = straight_beam(n_elements=2)
    with pytest.raises(InvalidParameter, match="node"):
        fb.build().selection_matrix([99])
    with pytest.raises(InvalidParameter, match="loop"):
        fb = FrameBuilder()
        n0, n1 = fb.add_node((0, 0, 0)), fb.add_node((0.1, 0, 0))
        fb.add_beam(n0, n1, SECTION, STEEL)
        fb.add_tie(n0, n1)
        fb.add_tie(n1, n0)
        fb.build().constraint_matrix()


def test_rigid_body_count_on_a_fine_mesh_sparse_path() -> None:
    """400 elements (2406 dofs, eigsh): round-off of the six zero modes grows with the
    stiffness contrast, the classifier must still find exactly six."""
    fb, _ = straight_beam(length_m=0.5, n_elements=400)
    modes = free_modes(fb.build(), n_modes=3)
    assert modes.n_rigid_body == 6
    exact = bending_hz(FREE_FREE_BETA_L[:1], STEEL.youngs_modulus_pa * SECTION.iy_m4, 0.5)
    assert modes.frequency_hz[0] == pytest.approx(exact[0], rel=1e-6)
