"""The inclined elastic lip on a moving belt (fem.lip_on_belt): closed-form flutter and
divergence boundaries, reproduced through the FE code path (fem.assembly's contact operators,
fem.cea's solvers and stability_boundary) to 1e-6 relative.

The FE path: ``fe_system`` builds the head and the massless tip as a 4-DOF structure whose
contact comes from ``fem.assembly.contact_rows`` / ``contact_matrices``; the projected path
condenses the tip exactly (``condense_massless_dofs``) and solves with
``complex_modes_projected``; the full path solves the uncondensed pencil (massless rows) with
``complex_modes_full``. ``complex_modes_full`` drops real roots, so divergence is checked on
the projected path only.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import quad

from chatter import InvalidParameter
from fem import lip_on_belt as lb
from fem.cea import stability_boundary


def _deg(x: float) -> float:
    return math.radians(x)


def _model(tilt_deg: float, lean_deg: float = -12.6, sliding_sign: int = -1, **changes):
    base = lb.baseline_like(lean_rad=_deg(lean_deg), belt_tilt_rad=_deg(tilt_deg),
                            sliding_sign=sliding_sign)
    return dataclasses.replace(base, **changes) if changes else base


# --------------------------------------------------------------------------- the operators
@pytest.mark.parametrize(("tilt", "lean", "s"), [(0, -12.6, -1), (5, -12.6, -1),
                                                 (-8, 10.0, 1), (12, 0.0, 1)])
def test_the_fe_operators_condense_to_the_closed_form_effective_stiffness(tilt, lean, s):
    model = _model(tilt, lean, s)
    n, e = model.normal, model.sliding_direction
    for mu in (0.0, 0.3, 0.9):
        M, C, K = lb.fe_system(model, mu)
        _, _, Kh = lb.condense_massless_dofs(M, C, K, lb.TIP_DOFS)
        K_eff = lb.effective_stiffness(model, mu)
        np.testing.assert_allclose(Kh, K_eff, rtol=0, atol=1e-11 * np.abs(K_eff).max())
        # the head sees one rank-one spring along n: nothing acts on a head motion along e
        extra = K_eff - model.support
        assert np.abs(extra @ e).max() <= 1e-12 * np.abs(extra).max()
        np.testing.assert_allclose(extra @ n, lb.effective_contact_stiffness_n_m2(model, mu)
                                   * (n + s * mu * e), rtol=1e-12)
    # linear in mu, as fe_system_in_mu assumes
    in_mu = lb.fe_system_in_mu(model)
    np.testing.assert_allclose(in_mu(0.7)[2], lb.fe_system(model, 0.7)[2], rtol=0,
                               atol=1e-12 * np.abs(in_mu(0.0)[2]).max())
    # the contact operator itself: k_c (n + s mu e) n^T on the tip (fem.assembly's rows)
    K0 = lb.fe_system(model, 0.0)[2]
    K1 = lb.fe_system(model, 1.0)[2]
    tip = np.ix_(lb.TIP_DOFS, lb.TIP_DOFS)
    np.testing.assert_allclose(K1[tip] - K0[tip], model.contact_n_m2 * s * np.outer(e, n),
                               rtol=0, atol=1e-12 * model.contact_n_m2)


@pytest.mark.parametrize("damping", [0.0, 600.0])
def test_the_polynomials_are_the_discriminant_and_the_determinant(damping):
    model = _model(7.0, -15.0, -1)
    m = model.head_mass_kg_m
    P = lb.flutter_polynomial(model, damping)
    Q, D = lb.divergence_polynomial(model)
    assert P.degree() == 2 and Q.degree() == 1 and D.degree() == 1
    for mu in (0.0, 0.37, 1.1, 2.9):
        K = lb.effective_stiffness(model, mu)
        tr, det = np.trace(K), np.linalg.det(K)
        disc = tr**2 - 4 * det
        assert P(mu) == pytest.approx(D(mu) ** 2 * (disc + 2 * m * damping**2 * tr), rel=1e-9)
        assert Q(mu) / D(mu) == pytest.approx(det, rel=1e-9)
        assert D(mu) == pytest.approx(model.contact_n_m2
                                      / lb.effective_contact_stiffness_n_m2(model, mu),
                                      rel=1e-14)


# --------------------------------------------------------------------------- boundaries
FLUTTER_CASES = [  # (belt tilt deg, lean deg, damping 1/s): trailing lip, forward stroke
    (2.0, -12.6, 0.0),
    (5.0, -12.6, 0.0),
    (10.0, -12.6, 0.0),
    (5.0, -20.0, 0.0),
    (5.0, -25.0, 0.0),
    (5.0, -12.6, 600.0),
    (10.0, -16.0, 500.0),
]


@pytest.mark.parametrize(("tilt", "lean", "damping"), FLUTTER_CASES)
@pytest.mark.parametrize("path", ["projected", "full"])
def test_the_flutter_boundary_of_the_fe_path_is_the_closed_form(tilt, lean, damping, path):
    model = _model(tilt, lean, -1)
    b = lb.stability_boundaries(model, damping)
    assert b.kind == "flutter" and 0.1 < b.flutter < 3.0  # a physical friction coefficient
    if path == "projected":
        modes_at = lb.fe_modes_projected(model, damping)
    else:
        modes_at = lb.fe_modes_full(model, b.flutter_frequency_hz, damping)
    inside = b.flutter * 1.05 if not math.isfinite(b.flutter_end) else \
        0.5 * (b.flutter + min(b.flutter_end, 1.1 * b.flutter))
    mu = stability_boundary(modes_at, 0.0, inside, rtol=1e-10)
    assert mu == pytest.approx(b.flutter, rel=1e-6)
    # at the onset the merged root sits at the closed-form frequency, on the axis
    at = modes_at(b.flutter * (1 + 1e-9))
    root = at.eigenvalues[np.argmax(at.real_part)]
    assert root.imag / (2 * np.pi) == pytest.approx(b.flutter_frequency_hz, rel=1e-4)
    assert abs(root.real) < 1e-3 * root.imag


def test_the_flutter_interval_closes_where_the_closed_form_says():
    model = _model(2.0)
    b = lb.stability_boundaries(model)
    assert b.flutter < b.flutter_end < 5.0 and math.isinf(b.divergence)
    modes_at = lb.fe_modes_projected(model)
    mid = 0.5 * (b.flutter + b.flutter_end)
    end = stability_boundary(modes_at, 2.0 * b.flutter_end, mid, rtol=1e-10)
    assert end == pytest.approx(b.flutter_end, rel=1e-6)
    assert modes_at(mid).unstable_count == 1 and modes_at(1.2 * b.flutter_end).unstable_count == 0


def test_damping_raises_the_threshold_by_the_closed_form_amount_and_can_remove_it():
    model = _model(5.0)
    onsets = [lb.stability_boundaries(model, a).flutter for a in (0.0, 300.0, 600.0, 1000.0)]
    assert np.all(np.diff(onsets) > 0)
    assert math.isinf(lb.stability_boundaries(model, 1500.0).flutter)
    modes_at = lb.fe_modes_projected(model, 1500.0)
    assert all(modes_at(mu).unstable_count == 0 for mu in np.linspace(0.0, 5.0, 26))


@pytest.mark.parametrize(("tilt", "lean"), [(0.0, -12.6), (5.0, -12.6), (-5.0, -12.6),
                                            (0.0, -25.0)])
def test_the_sprag_of_a_leading_lip_is_the_closed_form(tilt, lean):
    """The return stroke with the forward stroke's lean: the lip leads into the sliding."""
    model = _model(tilt, lean, +1)
    b = lb.stability_boundaries(model)
    assert b.kind == "divergence" and b.divergence == b.sprag and 0.2 < b.sprag < 1.0
    modes_at = lb.fe_modes_projected(model)
    mu = stability_boundary(modes_at, 0.0, 1.5 * b.sprag, rtol=1e-10)
    assert mu == pytest.approx(b.sprag, rel=1e-6)
    past = modes_at(b.sprag * (1 + 1e-6))
    assert past.unstable_count == 0 and past.max_real_root > 0  # static, not flutter
    # a stiff contact on an inextensible lip: Spurr's strut, mu = |tan psi|
    strut = dataclasses.replace(model, lip_axial_n_m2=1e20, contact_n_m2=1e20)
    assert lb.stability_boundaries(strut).sprag == pytest.approx(
        abs(math.tan(model.lean_from_normal_rad)), rel=1e-6)


@pytest.mark.parametrize("tilt", [5.0, 10.0])
def test_the_head_divergence_of_a_soft_sway_is_the_closed_form(tilt):
    """A head soft along the stroke on a tilted belt diverges where det K_eff = 0."""
    model = _model(tilt, support_y_n_m2=5e3)
    b = lb.stability_boundaries(model)
    assert b.kind == "divergence" and b.divergence == b.head_divergence < b.sprag
    modes_at = lb.fe_modes_projected(model)
    mu = stability_boundary(modes_at, 0.0, 1.5 * b.head_divergence, rtol=1e-10)
    assert mu == pytest.approx(b.head_divergence, rel=1e-6)
    past = modes_at(b.head_divergence * 1.01)
    assert past.unstable_count == 0 and past.max_real_root > 0


# --------------------------------------------------------------------------- the mechanism
@pytest.mark.parametrize("lean", [-25.0, -12.6, -5.0, 0.0])
def test_a_square_holder_never_flutters_whatever_the_lean(lean):
    """gamma = 0, supports along the holder's axes: P is a perfect square, K_eff triangular."""
    for s in (-1, 1):
        model = _model(0.0, lean, s)
        P = lb.flutter_polynomial(model)
        p0, p1, p2 = P.coef
        assert abs(p1 * p1 - 4 * p0 * p2) <= 1e-12 * p1 * p1
        b = lb.stability_boundaries(model)
        assert math.isinf(b.flutter)
        modes_at = lb.fe_modes_projected(model)
        top = min(3.0, 0.999 * b.sprag)
        for mu in np.linspace(0.0, top, 31):
            assert modes_at(mu).unstable_count == 0
        if math.isfinite(b.sprag):  # leading: only the static sprag
            assert s * math.sin(2 * model.lean_from_normal_rad) < 0
            assert modes_at(b.sprag * 1.001).max_real_root > 0


def test_the_tilt_against_the_friction_destabilises_and_the_other_never():
    """k_y > k_z: flutter needs s k_en < 0, k_en = (k_y - k_z) sin gamma cos gamma.

    The lip trails (leans 20 deg against the sliding) at both tilts, so it never sprags.
    """
    for tilt in (2.0, 5.0, 10.0):
        for s in (-1, 1):
            trailing = 20.0 * s
            bad = lb.stability_boundaries(_model(-s * tilt, trailing, s))
            good = _model(s * tilt, trailing, s)
            assert bad.kind == "flutter" and math.isfinite(bad.flutter)
            assert math.isinf(lb.stability_boundaries(good).critical)
            modes_at = lb.fe_modes_projected(good)
            assert all(modes_at(mu).unstable_count == 0 for mu in np.linspace(0, 3, 13))


@pytest.mark.parametrize(("tilt", "lean", "s"), [(5.0, -12.6, -1), (-3.0, 8.0, 1),
                                                 (5.0, -12.6, 1)])
def test_the_mirror_image_has_the_same_boundaries(tilt, lean, s):
    """y -> -y turns lean, tilt and sliding sign together: the same physics."""
    a = lb.stability_boundaries(_model(tilt, lean, s), 300.0)
    b = lb.stability_boundaries(_model(-tilt, -lean, -s), 300.0)
    for name in ("flutter", "flutter_end", "sprag", "head_divergence"):
        x, y = getattr(a, name), getattr(b, name)
        assert (math.isinf(x) and math.isinf(y)) or x == pytest.approx(y, rel=1e-12)
    m1, m2 = _model(tilt, lean, s), _model(-tilt, -lean, -s)
    crit = a.critical
    if math.isfinite(crit):
        f1 = lb.fe_modes_projected(m1, 300.0)
        f2 = lb.fe_modes_projected(m2, 300.0)
        for mu in (0.5 * crit, 1.01 * crit):
            c1, c2 = f1(mu), f2(mu)
            r1, r2 = c1.eigenvalues, c2.eigenvalues
            assert len(r1) == len(r2) >= 1  # past a sprag one root is real, not listed
            gap = np.abs(r1[:, None] - r2[None, :]).min(axis=1)
            assert np.all(gap <= 1e-9 * np.abs(r1))
            if c1.max_real_root is not None:
                assert c1.max_real_root == pytest.approx(c2.max_real_root, rel=1e-9)


@pytest.mark.parametrize("damping", [0.0, 40.0])
def test_a_rigid_lip_is_hoffmanns_model(damping):
    """C = 0: kappa = k_c, and the boundary is Hoffmann et al. (2002)'s closed form
    ``(((a - d)/2)^2 + b^2 + alpha^2 m (a + d)/2) / (-s b k_c)`` with ``a = k_ee``,
    ``b = k_en``, ``d = k_nn + k_c`` (an inclined support, the square holder)."""
    ks = np.zeros((2, 2))
    for k, ang in ((1e4, 135.0), (5e3, 30.0)):
        u = np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang))])
        ks += k * np.outer(u, u)
    model = lb.LipOnBelt(head_mass_kg_m=0.1, support_y_n_m2=ks[0, 0], support_z_n_m2=ks[1, 1],
                         support_yz_n_m2=ks[0, 1], lip_axial_n_m2=1e30, lip_bending_n_m2=1e30,
                         lean_rad=0.3, contact_n_m2=5e3, belt_tilt_rad=0.0, sliding_sign=1)
    a, b, d = ks[0, 0], ks[0, 1], ks[1, 1] + 5e3
    hoffmann = (((a - d) / 2) ** 2 + b**2 + damping**2 * 0.1 * (a + d) / 2) / (-b * 5e3)
    assert lb.stability_boundaries(model, damping).flutter == pytest.approx(hoffmann, rel=1e-12)


# --------------------------------------------------------------------------- parameters
def test_lip_stiffness_closed_forms():
    E, nu, L = 7.1e6, 0.49, 2.5e-3
    Ep, G = E / (1 - nu**2), E / (2 * (1 + nu))
    t = 0.8e-3
    ka, kb = lb.lip_stiffness_n_m2(E, nu, L, t)
    assert ka == pytest.approx(Ep * t / L, rel=1e-14)
    assert 1 / kb == pytest.approx(4 * L**3 / (Ep * t**3) + L / (5 / 6 * G * t), rel=1e-14)
    t0, t1 = 0.5e-3, 1.2e-3
    ka, kb = lb.lip_stiffness_n_m2(E, nu, L, t0, t1)

    def width(x):
        return t0 + (t1 - t0) * x / L

    axial = quad(lambda x: 1 / (Ep * width(x)), 0, L, epsabs=0, epsrel=1e-13)[0]
    bend = quad(lambda x: 12 * x**2 / (Ep * width(x) ** 3) + 1 / (5 / 6 * G * width(x)),
                0, L, epsabs=0, epsrel=1e-13)[0]
    assert 1 / ka == pytest.approx(axial, rel=1e-10)
    assert 1 / kb == pytest.approx(bend, rel=1e-10)
    # continuous at the uniform limit
    near = lb.lip_stiffness_n_m2(E, nu, L, t, t * (1 + 1e-7))
    assert near == pytest.approx(lb.lip_stiffness_n_m2(E, nu, L, t), rel=1e-6)


def test_the_head_mass_is_the_fe_section_above_the_lip():
    from fem.blade import blade_section
    from fem.geometry import SectionGeometry
    from fem.materials import RUBBER
    from fem.section import assemble_section

    ops = assemble_section(blade_section(SectionGeometry().design, "coarse"))
    lateral = np.zeros(ops.M0.shape[0])
    lateral[1::3] = 1.0
    total = lateral @ (ops.M0 @ lateral)
    g = SectionGeometry()
    lip = 0.5 * (g.lip_tip_width_mm + g.lip_root_width_mm) * g.lip_length_mm * 1e-6
    assert lb.section_head_mass_kg_m(g) + lip * RUBBER.density_kg_m3 == pytest.approx(
        total, rel=1e-9)


def test_the_baseline_like_set_is_in_the_physical_range():
    model = lb.baseline_like(belt_tilt_rad=_deg(5.0))
    assert 0.04 < model.head_mass_kg_m < 0.07
    kappa = lb.effective_contact_stiffness_n_m2(model, 0.0)
    assert kappa < 0.01 * model.contact_n_m2  # the lip, not the penalty, sets kappa
    b = lb.stability_boundaries(model)
    assert 0.3 < b.flutter < 2.0 and 100.0 < b.flutter_frequency_hz < 2000.0
    # the trailing lip's kappa softens with friction, the leading lip's stiffens to a sprag
    assert lb.effective_contact_stiffness_n_m2(model, 0.9) < kappa
    leading = lb.baseline_like(sliding_sign=1)
    assert 0.2 < lb.stability_boundaries(leading).sprag < 1.0


def test_bad_parameters_name_the_field():
    with pytest.raises(InvalidParameter, match="sliding_sign"):
        _model(0.0, sliding_sign=0)
    with pytest.raises(InvalidParameter, match="support_yz_n_m2"):
        _model(0.0, support_yz_n_m2=1e9)
    with pytest.raises(InvalidParameter, match="lean_rad"):
        _model(0.0, lean_rad=2.0)
    with pytest.raises(InvalidParameter, match="damping_1_s"):
        lb.stability_boundaries(_model(0.0), -1.0)
    M, C, K = lb.fe_system(_model(0.0), 0.5, 10.0)
    C[2, 2] = 1.0
    with pytest.raises(InvalidParameter, match="C: has entries"):
        lb.condense_massless_dofs(M, C, K, lb.TIP_DOFS)
