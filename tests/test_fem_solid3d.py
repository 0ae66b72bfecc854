"""The 3D check of the extruded-section model: a preloaded blade segment in 3D solids.

Coarse section, a 50 mm segment with two quadratic elements along it (25 mm: the coarse
fidelity's element length), the baseline preloaded in the ``reference`` setting.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from fem.cea import complex_modes_full
from fem.extrusion import extrude, line_matrices
from fem.operating import OperatingPoint
from fem.parameters import preset
from fem.section import assemble_section
from fem.segment_check import (
    compare_case,
    complex_roots,
    enriched_model,
    extruded_model,
    match,
    preloaded_state,
    real_modes,
    reduced_model,
    solid_model,
)
from fem.solid3d import build_solid_segment

LENGTH_M, N_ELEMENTS = 0.05, 2


@pytest.fixture(scope="module")
def sliding_state():
    """mu 1.2 on the oblique holder (-3 deg): friction, tilted normal, one contact point.

    (At mu 0.6 on this holder the clamped segment is past its sprag threshold: four real
    roots, whose values are differences of the stiffness and the friction's.)"""
    op = OperatingPoint(setting="reference", friction_coefficient=1.2, holder_tilt_deg=-3.0)
    return preloaded_state(preset("baseline"), "coarse", op)


@pytest.fixture(scope="module")
def resting_state():
    """mu 0: the upright lip on three contact points."""
    op = OperatingPoint(setting="reference", friction_coefficient=0.0)
    return preloaded_state(preset("baseline"), "coarse", op)


def test_solid_matrices_are_the_unreduced_extrusion(sliding_state):
    """Same space (27-node hexahedra = 9-node quadrilateral x 3-node line), same geometry,
    same Gauss points: the independently assembled 3D tangent (material and initial stress,
    from the 3D gradient of the mapped preload) and mass equal the Kronecker extrusion of the
    section operators entry by entry, to rounding (measured 8e-16; bound 1e-12)."""
    st = sliding_state
    seg = build_solid_segment(st.smesh, st.preload, length_m=LENGTH_M, n_elements=N_ELEMENTS)
    assert seg.basis.dx.min() > 0
    np.testing.assert_allclose(seg.basis.dx.sum(), st.ops.basis.dx.sum() * LENGTH_M, rtol=1e-12)
    line = line_matrices(-LENGTH_M / 2, LENGTH_M / 2, N_ELEMENTS)
    K, M = extrude(st.ops, line)
    line_dof = np.argsort(line.basis.doflocs[0])  # the line DOF of each plane of nodes
    rows = line_dof[seg.plane] * st.ops.n_dofs + seg.section_dof
    P = sp.csr_matrix((np.ones(seg.n_dofs), (rows, np.arange(seg.n_dofs))))
    K3, M3 = P @ seg.K @ P.T, P @ seg.M @ P.T
    K = 0.5 * (K + K.T)
    assert abs(K3 - K).max() <= 1e-12 * abs(K).max()
    assert abs(M3 - M).max() <= 1e-12 * abs(M).max()
    # the preloaded tangent, not the unloaded one (the check would pass on a zero state):
    # on the rubber's DOFs (the steel dominates the largest entries) they differ by percents
    K0, _ = extrude(assemble_section(st.smesh), line)
    rubber = np.setdiff1d(np.arange(seg.n_dofs), seg.held_dofs)
    R = sp.csr_matrix((np.ones(rubber.size), (rows[rubber], np.arange(rubber.size))),
                      shape=(seg.n_dofs, rubber.size))
    d = R.T @ (K - K0) @ R
    assert abs(d).max() > 1e-2 * abs(R.T @ K0 @ R).max()


def test_solid_roots_match_the_extruded_section_model(sliding_state):
    """The lowest 16 roots with friction: solid and unreduced extrusion agree mode by mode.

    The two differ only in the contact's quadrature along the blade: the solid lumps the
    penalty on its nodes (Simpson weights), ``fem.assembly`` integrates it at three Gauss
    points per element, exactly for the quadratic gap. Simpson's error on the quartic
    ``k gap^2`` is ``(k_x h)^4 / 480`` of the contact energy for an axial wavenumber
    ``k_x``; the lowest roots of the segment have ``k_x h < 1`` (two elements), so 2e-3 on
    frequencies and real parts (over |lambda|) is the bound (measured 1e-4)."""
    st = sliding_state
    solid = solid_model(st, LENGTH_M, N_ELEMENTS)
    ext = extruded_model(st, LENGTH_M, N_ELEMENTS)
    a, b = complex_roots(solid, 16), complex_roots(ext, 24)
    partner, q = match(a.shapes, b.shapes)
    assert q.min() > 0.99, q
    lam_a, lam_b = a.eigenvalues, b.eigenvalues[partner]
    np.testing.assert_allclose(lam_b.imag, lam_a.imag, rtol=2e-3)
    assert np.max(np.abs(lam_b.real - lam_a.real) / np.abs(lam_a)) < 2e-3
    assert np.array_equal(a.unstable, b.unstable[partner])
    assert a.unstable.sum() == 1  # friction couples a pair of the segment's lip modes


def test_undamped_roots_equal_the_state_space_solve(sliding_state):
    """``complex_roots`` (``K x = omega^2 M x``) against ``fem.cea.complex_modes_full``
    (state space, the platform's full solve) on the reduced segment: the same roots."""
    model = reduced_model(sliding_state, LENGTH_M, N_ELEMENTS)
    mine = complex_roots(model, 16)
    f_low = mine.frequency_hz.min()
    full = complex_modes_full(model.M, None, (model.K_sym + model.K_friction).tocsr(),
                              near_hz=0.5 * f_low, n=24, return_shapes=False)
    for lam in mine.eigenvalues:
        assert np.min(np.abs(full.eigenvalues - lam)) < 1e-7 * abs(lam)


def test_reduced_blade_is_an_upper_bound_and_the_contact_constraint_modes_close_the_gap(
        resting_state):
    """Frictionless modes of the segment (mu 0, three contact points).

    * Rayleigh-Ritz: the reduced blades are subspaces of the unreduced model with the same
      hold, so their i-th frequency is never below its i-th (Poincare separation).
    * With the contact candidates' constraint modes in the basis the lowest six modes are
      within 1.5 % of the solid (measured 0.05-0.4 %): what remains is the section waves'
      error on a held vertebra (the same basis on the segment without contact: 0.1-1.4 %
      on its lowest six at four elements), not the contact's.
    """
    st = resting_state
    f_solid, _ = real_modes(solid_model(st, LENGTH_M, N_ELEMENTS), 6)
    f_rigid, _ = real_modes(extruded_model(st, LENGTH_M, N_ELEMENTS, hold="rigid"), 6)
    np.testing.assert_allclose(f_rigid, f_solid, rtol=1e-4)  # the two holds: steel strips
    for build in (reduced_model, enriched_model):
        f, _ = real_modes(build(st, LENGTH_M, N_ELEMENTS), 6)
        assert np.all(f >= f_rigid * (1 - 1e-9)), (build.__name__, f, f_rigid)
    f_enr, _ = real_modes(enriched_model(st, LENGTH_M, N_ELEMENTS), 6)
    assert np.max(f_enr / f_solid - 1) < 0.015, f_enr / f_solid - 1


@pytest.mark.xfail(strict=True, reason="known, kept for speed: the default section basis has "
                   "no per-contact-point constraint modes (fem.section_basis."
                   "CONTACT_POINT_MODES off) and is 7-25 % stiff on the held segment's kHz "
                   "lip modes; in the assembly's band they move the roots < 0.1 Hz "
                   "(docs/model-card.md, section 6, 3D check)")
def test_platform_reduced_blade_matches_the_solid(resting_state):
    """The platform's blade (``fem.blade.build_blade``) on the same segment, within 3 % (twice
    the enriched basis's bound). Fails today (10 % on the lowest mode); strict, so a basis
    that gets fixed turns it red and the marker must go."""
    st = resting_state
    f_solid, _ = real_modes(solid_model(st, LENGTH_M, N_ELEMENTS), 6)
    f_red, _ = real_modes(reduced_model(st, LENGTH_M, N_ELEMENTS), 6)
    assert np.max(f_red / f_solid - 1) < 0.03, f_red / f_solid - 1


@pytest.mark.slow
def test_default_fidelity_segment_roots():
    """Default section, 50 mm, four elements (12.5 mm: the default's along-blade element),
    mu 0.6, lip trailing: the solid and the unreduced extrusion give the same lowest 20
    roots (bound as in the coarse test) and the same unstable one (a coupled pair of lip
    modes near 4.4 kHz); the basis with the contact constraint modes is within 3 % on the
    lowest ten (measured 1.9 %) and finds the unstable root."""
    r = compare_case(preset("baseline"), "default", friction_coefficient=0.6,
                     holder_tilt_deg=0.0, length_m=0.05, n_elements=4, n_roots=20)
    assert r.mac["extruded"].min() > 0.99
    assert r.max_root_error("extruded") < 2e-3
    assert np.array_equal(r.unstable("extruded"), r.unstable("solid3d"))
    assert r.unstable("solid3d").any()
    assert r.max_frequency_error("enriched", n=10) < 0.03
    assert np.all(r.unstable("enriched")[r.unstable("solid3d")])


def test_the_solid_carries_the_shoulder_head_springs():
    """NBM2's lip rests on its shoulder (one shoulder-head pair in contact): the solid puts
    the preload's spring on every plane of nodes with its length, the extrusion through
    ``A0``; the lowest frictionless modes agree (as the contact, 2e-3), and without the
    spring they would not (the check can fail)."""
    import dataclasses

    op = OperatingPoint(setting="reference", friction_coefficient=0.6)
    st = preloaded_state(preset("NBM2"), "coarse", op)
    assert len(st.preload.self_contact_dofs[0]) >= 1
    f_ext, _ = real_modes(extruded_model(st, LENGTH_M, N_ELEMENTS), 8)
    f_sol, _ = real_modes(solid_model(st, LENGTH_M, N_ELEMENTS), 8)
    np.testing.assert_allclose(f_sol, f_ext, rtol=2e-3)
    none = (np.zeros(0, int), np.zeros(0, int))
    bare = dataclasses.replace(st, preload=dataclasses.replace(st.preload,
                                                               self_contact_dofs=none))
    f_bare, _ = real_modes(solid_model(bare, LENGTH_M, N_ELEMENTS), 8)
    assert np.max(np.abs(f_bare / f_ext - 1)) > 1e-2
