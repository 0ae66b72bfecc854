"""CEA solver against closed forms, through its own code path (fem.cea, fem.real_modes).

Oracles
- Hoffmann-type 2-DOF mode-coupling model (Hoffmann, Fischer, Gaul & Wagner 2002: a point mass
  on a moving belt held by two inclined springs, a normal contact spring, sliding friction):
  with ``M = m I`` and ``K = K_s + mu [[0, k3], [0, 0]]`` (``K_s`` symmetric, entries
  ``a, b, d``), ``omega^2`` solves ``m^2 w^2 - m(a + d) w + a d - b (b + mu k3) = 0``; the two
  roots merge and turn complex (flutter) when the discriminant vanishes:
  ``mu_c = (((a - d)/2)^2 + b^2) / (-b k3)``.  With mass-proportional damping ``C = alpha M``,
  ``lambda = -alpha/2 +- sqrt(alpha^2/4 - w)`` is unstable when ``Im(w)^2 > alpha^2 Re(w)``,
  i.e. ``mu_c(alpha) = (((a - d)/2)^2 + b^2 + alpha^2 m (a + d)/2) / (-b k3)``.
- Mass on a moving belt with a falling friction-velocity curve: ``m x'' + (c + N dmu/dV) x' +
  k x = 0``, unstable below ``c = -N dmu/dV``.
- No normal-tangential coupling (``b = 0``): ``K`` is triangular, the roots never move.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from chatter.errors import InvalidParameter
from fem.cea import (
    ComplexModes,
    check_projection_convergence,
    complex_modes_full,
    complex_modes_projected,
    friction_matrices,
    projection_cutoff_hz,
    stability_boundary,
    verify_unstable,
)
from fem.real_modes import real_modes

TWO_PI = 2.0 * np.pi


# --------------------------------------------------------------------------- Hoffmann model
MASS_KG = 0.1
K3_N_M = 5e3


def hoffmann_stiffness(k1=1e4, alpha1_deg=135.0, k2=5e3, alpha2_deg=30.0, k3=K3_N_M):
    """Symmetric stiffness of a point mass held by two inclined springs plus a normal spring."""
    ks = np.diag([0.0, k3])
    for k, a in ((k1, alpha1_deg), (k2, alpha2_deg)):
        e = np.array([np.cos(np.radians(a)), np.sin(np.radians(a))])
        ks += k * np.outer(e, e)
    return ks


def hoffmann_mu_crit(ks, k3=K3_N_M, m=MASS_KG, alpha=0.0):
    a, b, d = ks[0, 0], ks[0, 1], ks[1, 1]
    return (((a - d) / 2) ** 2 + b**2 + alpha**2 * m * (a + d) / 2) / (-b * k3)


def hoffmann_system(mu, ks, *, alpha=0.0, sliding_sign=-1):
    """M, C, K for the belt moving at +V under the mass (s = -1), y out of the belt."""
    fr = friction_matrices(
        2,
        [0],
        friction_coefficient=mu,
        sliding_sign=sliding_sign,
        normal_dofs=[1],
        normal_stiffness_n_m=K3_N_M,
        normal_sign=-1,
    )
    M = MASS_KG * np.eye(2)
    C = alpha * M if alpha else None
    K = sp.csr_matrix(ks) + fr.stiffness
    return M, C, K


def test_friction_stiffness_entry_and_sign_convention():
    fr = friction_matrices(
        2,
        [0],
        friction_coefficient=0.3,
        sliding_sign=-1,
        normal_dofs=[1],
        normal_stiffness_n_m=K3_N_M,
        normal_sign=-1,
    )
    k = fr.stiffness.toarray()
    assert k[0, 1] == pytest.approx(0.3 * K3_N_M, rel=1e-15)
    assert np.count_nonzero(k) == 1
    assert fr.damping.nnz == 0
    flipped = friction_matrices(
        2,
        [0],
        friction_coefficient=0.3,
        sliding_sign=1,
        normal_dofs=[1],
        normal_stiffness_n_m=K3_N_M,
        normal_sign=-1,
    )
    assert flipped.stiffness.toarray()[0, 1] == pytest.approx(-0.3 * K3_N_M)


@pytest.mark.parametrize("alpha", [0.0, 40.0])
@pytest.mark.parametrize("path", ["projected", "full"])
def test_hoffmann_critical_mu_matches_closed_form(alpha, path):
    ks = hoffmann_stiffness()
    mu_c = hoffmann_mu_crit(ks, alpha=alpha)
    assert 0.3 < mu_c < 2.0  # the oracle itself is in a sensible range
    basis = real_modes(ks, MASS_KG * np.eye(2), n_modes=2)
    f_mid = np.sqrt(np.trace(ks) / (2 * MASS_KG)) / TWO_PI

    def modes_at(mu):
        M, C, K = hoffmann_system(mu, ks, alpha=alpha)
        if path == "projected":
            return complex_modes_projected(M, C, K, basis, band_hz=(0.0, 500.0))
        return complex_modes_full(M, C, K, near_hz=f_mid, n=2)

    mu_num = stability_boundary(modes_at, 0.0, 5.0, rtol=1e-12)
    assert mu_num == pytest.approx(mu_c, rel=1e-6)
    # and the damping raises the threshold by exactly the closed-form amount
    if alpha:
        assert mu_c > 1.05 * hoffmann_mu_crit(ks)


def test_hoffmann_mode_coupling_picture():
    """At mu = 0 stable; the two frequencies approach as mu grows, merge, one root goes unstable."""
    ks = hoffmann_stiffness()
    mu_c = hoffmann_mu_crit(ks)
    basis = real_modes(ks, MASS_KG * np.eye(2), n_modes=2)
    gaps = []
    for mu in np.linspace(0.0, 0.999 * mu_c, 8):
        cm = complex_modes_projected(*hoffmann_system(mu, ks), basis)
        assert len(cm) == 2 and cm.unstable_count == 0
        assert np.all(np.abs(cm.real_part) < 1e-9 * np.abs(cm.eigenvalues))  # undamped: Re = 0
        gaps.append(np.diff(cm.frequency_hz)[0])
    assert np.all(np.diff(gaps) < 0)
    above = complex_modes_projected(*hoffmann_system(1.2 * mu_c, ks), basis)
    # one merged frequency, a +- pair of real parts: one unstable, one damped
    assert len(above) == 2
    assert np.ptp(above.frequency_hz) < 1e-9 * above.frequency_hz.max()
    assert above.unstable_count == 1
    assert above.real_part.sum() == pytest.approx(0.0, abs=1e-9 * np.abs(above.eigenvalues).max())
    assert above.instability_index > 0
    assert above.dominant_frequency_hz == pytest.approx(above.frequency_hz[0])
    # the closed-form roots above the onset: w = (a+d)/2m +- i sqrt(-disc)
    a, b, d = ks[0, 0], ks[0, 1], ks[1, 1]
    mu = 1.2 * mu_c
    w = (a + d) / (2 * MASS_KG) + 1j * np.sqrt(
        -(((a - d) / 2) ** 2 + b * (b + mu * K3_N_M))
    ) / MASS_KG
    lam = 1j * np.sqrt(w)  # the root with Im > 0 ...
    lam_plus = complex(abs(lam.real), abs(lam.imag))  # ... and its growing partner
    assert above.eigenvalues[above.unstable][0] == pytest.approx(lam_plus, rel=1e-10)


def test_reversed_sliding_or_no_coupling_never_destabilises():
    """b = 0: no mu in [0, 5] moves the roots; b k3 > 0 (the return stroke): no flutter either."""
    uncoupled = hoffmann_stiffness(alpha1_deg=0.0, k2=8e3, alpha2_deg=90.0)
    assert uncoupled[0, 1] == pytest.approx(0.0, abs=1e-9)
    basis = real_modes(uncoupled, MASS_KG * np.eye(2), n_modes=2)
    ref = complex_modes_projected(*hoffmann_system(0.0, uncoupled), basis)
    for mu in np.linspace(0.0, 5.0, 51):
        cm = complex_modes_projected(*hoffmann_system(mu, uncoupled), basis)
        assert cm.unstable_count == 0
        np.testing.assert_allclose(cm.frequency_hz, ref.frequency_hz, rtol=1e-10)
        full = complex_modes_full(*hoffmann_system(mu, uncoupled), near_hz=ref.frequency_hz[0], n=2)
        assert full.unstable_count == 0

    coupled = hoffmann_stiffness()
    basis = real_modes(coupled, MASS_KG * np.eye(2), n_modes=2)
    for mu in np.linspace(0.0, 5.0, 51):
        reverse = complex_modes_projected(*hoffmann_system(mu, coupled, sliding_sign=1), basis)
        assert reverse.unstable_count == 0
    # ... while the forward stroke of the same blade does flutter (the test can fail)
    assert complex_modes_projected(*hoffmann_system(5.0, coupled), basis).unstable_count == 1


# --------------------------------------------------------------------------- falling mu(v)
def belt_system(c_n_s_m, *, slope_s_m=-0.05, normal_force_n=10.0, mu=0.4):
    """Mass on a belt: x along the belt (spring k), y normal (contact spring), falling mu(v)."""
    m, k, kn = 0.1, 1e4, 4e4
    fr = friction_matrices(
        2,
        [0],
        friction_coefficient=mu,
        sliding_sign=-1,
        normal_dofs=[1],
        normal_stiffness_n_m=kn,
        normal_force_n=normal_force_n,
        friction_slope_s_m=slope_s_m,
        normal_sign=-1,
    )
    M = m * np.eye(2)
    K = sp.diags([k, kn]).tocsr() + fr.stiffness
    C = sp.diags([c_n_s_m, 1.0]).tocsr() + fr.damping
    return M, C, K, fr


def test_falling_friction_curve_negative_damping_threshold():
    slope, force = -0.05, 10.0
    c_crit = -force * slope  # 0.5 N s/m
    M, C, K, fr = belt_system(1.0, slope_s_m=slope, normal_force_n=force)
    assert fr.damping.toarray()[0, 0] == pytest.approx(force * slope, rel=1e-15)
    basis = real_modes(sp.diags([1e4, 4e4]), M, n_modes=2)

    def projected(c):
        return complex_modes_projected(*belt_system(c)[:3], basis)

    def full(c):
        return complex_modes_full(*belt_system(c)[:3], near_hz=50.0, n=2)

    for fn in (projected, full):
        assert stability_boundary(fn, 2.0, 0.0, rtol=1e-12) == pytest.approx(c_crit, rel=1e-6)
    # closed-form real part of the tangential mode: -(c + N dmu/dV) / 2m
    c = 0.2
    cm = projected(c)
    f_t = np.sqrt(1e4 / 0.1) / TWO_PI
    i = np.argmin(np.abs(cm.frequency_hz - f_t))
    assert cm.real_part[i] == pytest.approx(-(c + force * slope) / (2 * 0.1), rel=1e-9)
    assert cm.unstable[i] and cm.damping_ratio[i] < 0
    # a rising curve damps: no c >= 0 destabilises
    rising = complex_modes_projected(*belt_system(0.0, slope_s_m=+0.05)[:3], basis)
    assert rising.unstable_count == 0


def test_transverse_follower_damping():
    """In-plane dof perpendicular to sliding: C = mu N / V, Re(lambda) = -mu N / (2 m V)."""
    m, k, mu, force, speed = 0.05, 2e4, 0.8, 6.0, 0.5
    fr = friction_matrices(
        3,
        [0],
        friction_coefficient=mu,
        sliding_sign=1,
        normal_dofs=[1],
        normal_stiffness_n_m=1e4,
        normal_force_n=force,
        transverse_dofs=[2],
        sliding_speed_m_s=speed,
    )
    assert fr.damping.toarray()[2, 2] == pytest.approx(mu * force / speed)
    M = m * np.eye(3)
    K = sp.diags([k, 1e4, 3 * k]).tocsr() + fr.stiffness
    cm = complex_modes_projected(
        M, fr.damping, K, real_modes(sp.diags([k, 1e4, 3 * k]), M, n_modes=3)
    )
    i = np.argmin(np.abs(cm.frequency_hz - np.sqrt(3 * k / m) / TWO_PI))
    assert cm.real_part[i] == pytest.approx(-mu * force / (2 * m * speed), rel=1e-9)


# --------------------------------------------------------------------------- sparse lattice
def lattice(nx, ny, *, mass_kg, bar_n_m, diag_ratio=0.3):
    """2D truss of point masses (nodes (i, j), dofs 2 node + (0: x, 1: y)), sparse K and M."""
    rows, cols, vals = [], [], []

    def bar(a, b, dx, dy, k):
        e = np.array([dx, dy]) / np.hypot(dx, dy)
        ke = k * np.outer(e, e)
        for ia, ib, sign in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            for p in range(2):
                for q in range(2):
                    rows.append(2 * ia + p)
                    cols.append(2 * ib + q)
                    vals.append(sign * ke[p, q])

    node = lambda i, j: j * nx + i  # noqa: E731
    for j in range(ny):
        for i in range(nx):
            if i + 1 < nx:
                bar(node(i, j), node(i + 1, j), 1, 0, bar_n_m)
            if j + 1 < ny:
                bar(node(i, j), node(i, j + 1), 0, 1, bar_n_m)
            if i + 1 < nx and j + 1 < ny:
                bar(node(i, j), node(i + 1, j + 1), 1, 1, diag_ratio * bar_n_m)
                bar(node(i + 1, j), node(i, j + 1), -1, 1, diag_ratio * bar_n_m)
    n = 2 * nx * ny
    K = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    M = sp.diags(np.full(n, mass_kg)).tocsr()
    return K, M, node


@pytest.fixture(scope="module")
def strip():
    """A 80 x 5 strip clamped at its left end, its bottom row sliding on a glass (790 dofs)."""
    nx, ny, kc = 80, 5, 1e4
    K, M, node = lattice(nx, ny, mass_kg=1e-3, bar_n_m=1e5)
    n = K.shape[0]
    clamped = [node(0, j) for j in range(ny)]
    free = np.setdiff1d(np.arange(n), [2 * a + p for a in clamped for p in (0, 1)])
    bottom = np.array([node(i, 0) for i in range(1, nx)])
    contact = sp.coo_matrix((np.full(bottom.size, kc), (2 * bottom + 1, 2 * bottom + 1)), (n, n))
    k_sym = (K + contact).tocsr()[free][:, free]
    m = M[free][:, free]
    where = {dof: i for i, dof in enumerate(free)}
    fr = friction_matrices(
        k_sym.shape[0],
        [where[2 * b] for b in bottom],
        friction_coefficient=0.5,
        sliding_sign=-1,
        normal_dofs=[where[2 * b + 1] for b in bottom],
        normal_stiffness_n_m=kc,
        normal_sign=-1,
    )
    c = 1e-6 * k_sym + 1.0 * m
    band = (0.0, 300.0)
    cutoff = projection_cutoff_hz(band[1])
    modes = real_modes(k_sym, m, f_max_hz=cutoff)
    return {
        "M": m,
        "C": c,
        "K": k_sym + fr.stiffness,
        "K_sym": k_sym,
        "band": band,
        "cutoff": cutoff,
        "modes": modes,
    }


def test_projected_matches_full_unsymmetric_solve(strip):
    s = strip
    assert s["K"].shape == (790, 790) and s["modes"].n_modes < 100  # sparse path, small basis
    assert s["cutoff"] == 900.0
    proj = complex_modes_projected(s["M"], s["C"], s["K"], s["modes"], band_hz=s["band"])
    assert proj.unstable_count >= 3
    checks = verify_unstable(s["M"], s["C"], s["K"], proj)
    assert len(checks) == proj.unstable_count
    for c in checks:
        assert c["unstable_full"]
        assert c["frequency_rel_diff"] < 0.005
        assert c["real_part_rel_diff"] < 0.05
    # a basis of the in-band modes only is measurably worse than the rule's basis
    band_only = complex_modes_projected(
        s["M"], s["C"], s["K"], s["modes"].up_to(s["band"][1]), band_hz=s["band"]
    )
    worse = verify_unstable(s["M"], s["C"], s["K"], band_only)
    assert max(c["real_part_rel_diff"] for c in worse) > max(
        c["real_part_rel_diff"] for c in checks
    )
    # mu = 0: every mode damped; undamped and mu = 0: every real part vanishes
    stable = complex_modes_projected(s["M"], s["C"], s["K_sym"], s["modes"], band_hz=s["band"])
    assert stable.unstable_count == 0 and stable.instability_index < 0
    undamped = complex_modes_projected(s["M"], None, s["K_sym"], s["modes"], band_hz=s["band"])
    assert np.all(np.abs(undamped.real_part) < 1e-9 * np.abs(undamped.eigenvalues))


def test_projection_convergence_as_modes_grow(strip):
    s = strip
    conv = check_projection_convergence(
        s["M"],
        s["C"],
        s["K"],
        s["K_sym"],
        s["band"],
        cutoffs_hz=(300.0, 450.0, 600.0, 900.0),
        modes=s["modes"],
    )
    assert conv.n_modes == tuple(s["modes"].up_to(c).n_modes for c in conv.cutoffs_hz)
    assert conv.converged
    assert conv.recommended_cutoff_hz is not None and conv.recommended_cutoff_hz <= 600.0
    assert conv.recommended_n_modes == s["modes"].up_to(conv.recommended_cutoff_hz).n_modes
    # the change against the reference shrinks as the basis grows
    assert conv.real_part_rel_change[0] > conv.real_part_rel_change[2] > 0.0
    assert conv.frequency_rel_change[-1] == 0.0
    by_count = check_projection_convergence(
        s["M"],
        s["C"],
        s["K"],
        s["K_sym"],
        s["band"],
        n_modes_levels=(14, 33, s["modes"].n_modes),
        modes=s["modes"],
    )
    assert by_count.n_modes == (14, 33, s["modes"].n_modes)
    assert by_count.converged
    assert len(by_count.to_records()) == 3


# --------------------------------------------------------------------------- result type, rigid
def test_free_free_rigid_roots_dropped_and_damped_real_roots_reported():
    K, M, _ = lattice(6, 4, mass_kg=1e-8, bar_n_m=1e3)  # badly scaled SI model, free-free
    modes = real_modes(K, M, n_modes=20)
    assert modes.n_rigid == 3
    alpha = 20.0
    cm = complex_modes_projected(M, alpha * M, K, modes, band_hz=(0.0, 1e6))
    assert cm.n_zero_roots == 3  # one zero root per damped rigid mode ...
    assert len(cm) == 17  # ... no spurious near-zero "modes" in the band
    assert cm.max_real_root == pytest.approx(-alpha, rel=1e-6)  # ... and the -alpha roots
    np.testing.assert_allclose(cm.real_part, -alpha / 2, rtol=1e-6)
    np.testing.assert_allclose(cm.frequency_hz, np.sqrt(modes.omega2[3:] - alpha**2 / 4) / TWO_PI)
    undamped = complex_modes_projected(M, None, K, modes, band_hz=(0.0, 1e6))
    assert undamped.n_zero_roots == 6 and len(undamped) == 17
    assert undamped.max_real_root is None or abs(undamped.max_real_root) < 1.0


def test_complex_modes_conventions():
    lam = np.array([-1.0 + 2j * np.pi * 250.0, 2.0 + 2j * np.pi * 11.5, -0.5 + 2j * np.pi * 900.0])
    cm = ComplexModes(eigenvalues=lam, band_hz=(0.0, 1000.0))
    np.testing.assert_allclose(cm.frequency_hz, [11.5, 250.0, 900.0])
    np.testing.assert_allclose(cm.damping_ratio[0], -2 * 2.0 / (2 * np.pi * 11.5))
    assert list(cm.noise_class) == ["chatter", "reversal", "squeal"]
    assert cm.summary()["instability_index"] == 2.0
    assert cm.unstable_count == 1 and cm.dominant_frequency_hz == pytest.approx(11.5)
    assert [r["unstable"] for r in cm.to_records()] == [True, False, False]
    assert len(cm.band(0.0, 500.0)) == 2
    stable = ComplexModes(eigenvalues=lam[[0, 2]])
    assert stable.dominant_frequency_hz is None and stable.instability_index == -0.5
    with pytest.raises(InvalidParameter, match="eigenvalues"):
        ComplexModes(eigenvalues=np.conj(lam))


def test_chatter_index_sees_only_the_chatter_band():
    # a reversal-band root dominates the index; the chatter index sees only f <= 100 Hz
    lam = np.array([3.0 + 2j * np.pi * 11.5, 40.0 + 2j * np.pi * 250.0, -1.0 + 2j * np.pi * 60.0])
    cm = ComplexModes(eigenvalues=lam)
    assert cm.instability_index == 40.0 and cm.band_index(0.0, 100.0) == 3.0
    assert cm.summary()["chatter_index"] == 3.0 and cm.band_index(300.0, 400.0) is None


def test_bad_input_names_the_field():
    ks = hoffmann_stiffness()
    M, C, K = hoffmann_system(0.5, ks)
    basis = real_modes(ks, M, n_modes=2)
    with pytest.raises(InvalidParameter, match="band_hz"):
        complex_modes_projected(M, C, K, basis, band_hz=(500.0, 100.0))
    with pytest.raises(InvalidParameter, match="basis"):
        complex_modes_projected(M, C, K, np.ones((2, 2)))
    with pytest.raises(InvalidParameter, match="K"):
        complex_modes_projected(M, C, np.eye(3), basis)
    with pytest.raises(InvalidParameter, match="friction_coefficient"):
        friction_matrices(2, [0], friction_coefficient=-0.1, sliding_sign=1)
    with pytest.raises(InvalidParameter, match="sliding_sign"):
        friction_matrices(2, [0], friction_coefficient=0.1, sliding_sign=0)
    with pytest.raises(InvalidParameter, match="normal_force_n"):
        friction_matrices(2, [0], friction_coefficient=0.1, sliding_sign=1, friction_slope_s_m=-1)
    with pytest.raises(InvalidParameter, match="tangential_dofs"):
        friction_matrices(2, [5], friction_coefficient=0.1, sliding_sign=1)
    with pytest.raises(InvalidParameter, match="near_hz"):
        complex_modes_full(M, C, K, near_hz=-1.0)
    with pytest.raises(InvalidParameter, match="stable_at"):
        stability_boundary(
            lambda mu: complex_modes_projected(*hoffmann_system(mu, ks), basis), 4.0, 5.0
        )


def test_verification_finds_a_root_far_from_the_imaginary_axis():
    """An unstable root with a real part larger than the spacing of the lightly damped roots
    around it (as at wide-neck designs near the sprag threshold: 4000 1/s at 200-475 Hz) is
    confirmed by the full solve: the shift sits at the root, not on the axis (where the six
    nearest roots are the undamped ones and the root was reported spurious before 14 Dec)."""
    w_osc = 2 * np.pi * np.linspace(250.0, 350.0, 60)  # undamped, within 50 Hz of the root
    w0, growth = 2 * np.pi * 300.0, 1500.0  # 1/s: farther from the axis than 2 pi 50 Hz
    n = w_osc.size + 1
    K = sp.diags(np.r_[w_osc**2, w0**2 + growth**2]).tocsr()
    C = sp.diags(np.r_[np.zeros(w_osc.size), -2.0 * growth]).tocsr()
    M = sp.identity(n, format="csr")
    projected = complex_modes_projected(M, C, K, np.eye(n), band_hz=(0.0, 500.0))
    assert projected.unstable_count == 1
    (check,) = verify_unstable(M, C, K, projected)
    assert check["unstable_full"]
    assert check["real_part_full"] == pytest.approx(growth, rel=1e-9)
    assert check["frequency_hz_full"] == pytest.approx(300.0, rel=1e-9)
