"""The nonlinear contact integrator (fem.contact_dynamics) against closed forms.

Oracles
- Mass on a moving belt with a falling friction law (``mu(v) = mu_0 + beta (v - V)``,
  ``beta < 0``): the stick-slip limit cycle is exact piecewise: stick (the mass rides the
  belt) until the spring force reaches the static friction ``mu(0) N``, i.e. ``x_b = -beta V N
  / k``; then slip, ``m x'' + beta N x' + k x = 0`` (negative damping), from ``(x_b, V)``
  until the velocity returns to the belt's; the next stick starts there. Period and amplitude
  follow from the closed-form slip solution and one root (brentq).
- Hoffmann's 2-DOF model (as in tests/test_fem_cea.py): in the linear phase the energy grows
  at twice the CEA's largest real part.
- Friction and damping off: the discrete energy is conserved over 100 periods through
  repeated separation and impact of the penalty contact.
- The linearisation of the contact law at steady sliding is ``fem.assembly.contact_matrices``
  (the CEA's operators), compared by finite differences.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import brentq
from scipy.signal import find_peaks
from test_fem_cea import K3_N_M, MASS_KG, hoffmann_mu_crit, hoffmann_stiffness  # the CEA's

from chatter import InvalidParameter
from fem.assembly import ContactRows, ContactTerms, contact_matrices
from fem.cea import complex_modes_projected, friction_matrices
from fem.contact_dynamics import (
    PointContacts,
    ReducedSystem,
    contact_force,
    energy,
    growth_rate,
    integrate,
)
from fem.real_modes import real_modes

# ------------------------------------------------------------------------ the belt oracle
BELT = {"m": 1.0, "k": 1000.0, "N": 10.0, "mu0": 0.5, "beta": -0.3, "V": 0.2}


def belt_cycle(m, k, N, mu0, beta, V):
    """Exact stick-slip cycle: (period, x_max, x_min) in perturbation coordinates."""
    sig = -beta * N / (2 * m)
    wd = np.sqrt(k / m - sig**2)
    xb = -beta * V * N / k
    A, B = xb, (V - sig * xb) / wd

    def x(t):
        return np.exp(sig * t) * (A * np.cos(wd * t) + B * np.sin(wd * t))

    def xd(t):
        return np.exp(sig * t) * ((sig * A + wd * B) * np.cos(wd * t)
                                  + (sig * B - wd * A) * np.sin(wd * t))

    t = np.linspace(1e-9, 3 * np.pi / wd, 100001)
    g = xd(t) - V
    i = np.flatnonzero((g[:-1] < 0) & (g[1:] >= 0))[0]
    ts = brentq(lambda s: xd(s) - V, t[i], t[i + 1], xtol=1e-15)
    slip = x(np.linspace(0.0, ts, 200001))
    return ts + (xb - x(ts)) / V, slip.max(), slip.min()


def belt_system(eps, m, k, N, mu0, beta, V):
    """The belt as a point contact: x along the belt, y the normal (no coupling)."""
    kn = 1e6
    s = 1.0 / np.sqrt(m)
    c = PointContacts(gap=[[0.0, s]], slide=[[s, 0.0]], weight_m=[1.0], stiffness_n_m2=[kn],
                      force_n_m=[N], friction_coefficient=[mu0], friction_slope_s_m=[beta],
                      speed_m_s=[V], slip_sign=-1, regularisation_m_s=eps)
    return ReducedSystem(stiffness=np.array([k / m, kn / m]), contacts=c)


def test_belt_stick_slip_limit_cycle_matches_the_exact_period_and_amplitude():
    p = BELT
    period, x_max, x_min = belt_cycle(**p)
    assert x_max > 0 > x_min and period > 2 * np.pi * np.sqrt(p["m"] / p["k"])  # stick adds
    system = belt_system(1e-4, **p)
    h = period / 800
    # start riding the belt (x' = V): the first stick ends at x_b and the exact cycle begins
    th = integrate(system, np.zeros(2), np.array([p["V"] * np.sqrt(p["m"]), 0.0]),
                   time_step_s=h, n_steps=int(6 * period / h), output_rows=[[1.0, 0.0]])
    x = th.displacement[:, 0] / np.sqrt(p["m"])
    t = th.time_s
    last = t > t[-1] - 2.5 * period
    peaks, _ = find_peaks(x)
    peaks = peaks[t[peaks] > t[-1] - 4 * period]
    assert np.mean(np.diff(t[peaks])) == pytest.approx(period, rel=0.01)
    assert x[last].max() == pytest.approx(x_max, rel=0.01)
    assert x[last].min() == pytest.approx(x_min, rel=0.01)
    assert 0.05 < th.stick_fraction[last].mean() < 0.3  # it sticks part of the cycle
    assert th.separation_fraction.max() == 0.0


def test_belt_cycle_error_shrinks_with_the_regularisation():
    p = BELT
    period, x_max, _ = belt_cycle(**p)
    errors = []
    for eps in (2e-3, 2e-4):
        th = integrate(belt_system(eps, **p), np.zeros(2), np.array([p["V"], 0.0]),
                       time_step_s=period / 400, n_steps=int(3.5 * period / (period / 400)),
                       output_rows=[[1.0, 0.0]])
        x = th.displacement[:, 0]
        errors.append(abs(x[th.time_s > 2 * period].max() - x_max) / x_max)
    assert errors[1] < 0.5 * errors[0]


# ------------------------------------------------------------------------ Hoffmann
def hoffmann_contact(mu, normal_force_n=20.0, slope=0.0):
    """The belt moves at +1 m/s under the mass (it slides at -1 m/s relative to the belt);
    y (the normal) points out of the belt; unit-mass coordinates q = sqrt(m) x."""
    s = 1.0 / np.sqrt(MASS_KG)
    return PointContacts(gap=[[0.0, s]], slide=[[s, 0.0]], weight_m=[1.0],
                         stiffness_n_m2=[K3_N_M], force_n_m=[normal_force_n],
                         friction_coefficient=[mu], friction_slope_s_m=[slope],
                         speed_m_s=[1.0], slip_sign=-1, regularisation_m_s=1e-4)


def test_hoffmann_growth_rate_in_the_linear_phase_is_the_cea_real_part():
    ks = hoffmann_stiffness()
    mu = 1.05 * hoffmann_mu_crit(ks)
    fr = friction_matrices(2, [0], friction_coefficient=mu, sliding_sign=-1, normal_dofs=[1],
                           normal_stiffness_n_m=K3_N_M, normal_sign=-1)
    cm = complex_modes_projected(MASS_KG * np.eye(2), None, sp.csr_matrix(ks) + fr.stiffness,
                                 real_modes(ks, MASS_KG * np.eye(2), n_modes=2),
                                 band_hz=(0.0, 1e4))
    assert cm.unstable_count == 1
    sigma = cm.instability_index
    system = ReducedSystem(stiffness=ks / MASS_KG, contacts=hoffmann_contact(mu))
    period = 1.0 / cm.frequency_hz[0]
    h = period / 200
    th = integrate(system, np.zeros(2), np.array([1e-7, 0.0]), time_step_s=h,
                   n_steps=int(30 * period / h))
    assert th.separation_fraction.max() == 0 and th.stick_fraction.max() == 0  # linear
    rate, _ = growth_rate(th.time_s, th.energy)
    assert rate == pytest.approx(sigma, rel=0.01)


def test_a_run_stopped_at_its_onset_is_the_full_runs_linear_phase():
    """``stop_at_onset``: the history ends at the first stick or lift-off, and up to there it
    is the full run's, sample for sample (so the growth rate fitted over the linear phase is
    the same); the full run goes on into the nonlinear phase."""
    ks = hoffmann_stiffness()
    mu = 1.2 * hoffmann_mu_crit(ks)
    system = ReducedSystem(stiffness=ks / MASS_KG, contacts=hoffmann_contact(mu))
    kw = dict(time_step_s=2e-4, n_steps=4000)
    full = integrate(system, np.zeros(2), np.array([1e-5, 0.0]), **kw)
    stop = integrate(system, np.zeros(2), np.array([1e-5, 0.0]), stop_at_onset=True, **kw)
    nonlinear = (full.stick_fraction > 0) | (full.separation_fraction > 0)
    onset = int(np.argmax(nonlinear))
    assert nonlinear.any() and onset < kw["n_steps"] - 1000  # the full run goes on past it
    assert stop.stopped_at_onset and not full.stopped_at_onset
    assert len(stop.time_s) == onset + 1 and stop.failure is None
    assert np.array_equal(stop.energy, full.energy[:onset + 1])
    assert np.array_equal(stop.acceleration, full.acceleration[:onset])
    assert growth_rate(stop.time_s, stop.energy, onset) == growth_rate(full.time_s,
                                                                       full.energy, onset)


def test_hoffmann_below_the_flutter_threshold_does_not_grow():
    ks = hoffmann_stiffness()
    system = ReducedSystem(stiffness=ks / MASS_KG,
                           contacts=hoffmann_contact(0.9 * hoffmann_mu_crit(ks)))
    th = integrate(system, np.zeros(2), np.array([1e-6, 0.0]), time_step_s=2e-4,
                   n_steps=6000)
    # undamped and stable: the energy beats (the roots are not normal) but neither grows nor
    # decays: the two halves of the run reach the same largest energy
    half = len(th.energy) // 2
    assert th.energy[half:].max() == pytest.approx(th.energy[:half].max(), rel=0.02)


def test_energy_is_conserved_without_friction_through_separation_and_impact():
    ks = hoffmann_stiffness()
    system = ReducedSystem(stiffness=ks / MASS_KG,
                           contacts=hoffmann_contact(0.0, normal_force_n=2.0))
    f_low = np.sqrt(np.linalg.eigvalsh(ks / MASS_KG)[0]) / (2 * np.pi)
    h = 1.0 / (40 * f_low)
    th = integrate(system, np.zeros(2), np.array([0.3, 0.5]), time_step_s=h,
                   n_steps=100 * 40)
    e = th.energy
    assert 0.2 < th.separation_fraction.mean() < 0.9  # it lifts off and lands, repeatedly
    assert np.abs(e - e[0]).max() < 1e-6 * e[0]
    assert e[-1] == pytest.approx(energy(system, *th.state), rel=1e-12)


def test_damping_only_removes_energy():
    ks = hoffmann_stiffness()
    C = 5.0 * np.eye(2)
    system = ReducedSystem(stiffness=ks / MASS_KG, damping=C,
                           contacts=hoffmann_contact(0.0, normal_force_n=2.0))
    th = integrate(system, np.zeros(2), np.array([0.3, 0.5]), time_step_s=2e-4,
                   n_steps=2000)
    assert th.energy[-1] < 0.5 * th.energy[0]
    assert np.all(np.diff(th.energy) <= 1e-9 * th.energy[0])


# ------------------------------------------------------------------------ the linearisation
def test_the_contact_law_linearised_at_steady_sliding_is_the_cea_operator():
    rng = np.random.default_rng(3)
    n, n_p = 7, 4
    gap, slide, axial = (rng.standard_normal((n_p, n)) for _ in range(3))
    w = rng.uniform(0.5, 1.5, n_p)
    k = rng.uniform(1e5, 3e5, n_p)
    N = rng.uniform(5.0, 15.0, n_p)
    mu = rng.uniform(0.3, 1.0, n_p)
    slope = rng.uniform(-0.4, 0.1, n_p)
    V = rng.uniform(0.4, 1.4, n_p)
    for stroke, transverse in ((1, True), (-1, False)):
        rows = ContactRows(gap=sp.csr_matrix(gap), normal=sp.csr_matrix(gap),
                           slide=sp.csr_matrix(slide), axial=sp.csr_matrix(axial),
                           face_rotation=None, w=w, k=k, N=N, x=np.zeros(n_p))
        terms = ContactTerms(k=k, N=N, mu=mu, slope_s_m=slope,
                             normal_damping_n_s_m2=np.zeros(n_p))
        _, K_un, C = contact_matrices(rows, terms, sliding_sign=-stroke, speed_m_s=V,
                                      transverse_damping=transverse)
        c = PointContacts(gap=gap, slide=slide, axial=axial if transverse else None,
                          weight_m=w, stiffness_n_m2=k, force_n_m=N, friction_coefficient=mu,
                          friction_slope_s_m=slope, speed_m_s=V, slip_sign=stroke,
                          regularisation_m_s=1e-6)
        G = c.rows
        W = np.tile(w, G.shape[0] // n_p)
        zero = np.zeros(n_p)
        assert np.abs(contact_force(c, zero, zero, zero)).max() < 1e-12  # an equilibrium

        def force(x, xd, c=c, G=G, W=W):  # generalised contact force, minus the penalty
            return G.T @ (W * contact_force(c, gap @ x, slide @ xd, axial @ xd))

        d = 1e-7
        K_fd = np.column_stack([-(force(d * e, 0 * e) - force(-d * e, 0 * e)) / (2 * d)
                                for e in np.eye(n)])
        C_fd = np.column_stack([-(force(0 * e, d * e) - force(0 * e, -d * e)) / (2 * d)
                                for e in np.eye(n)])
        assert np.allclose(K_fd, K_un.toarray(), rtol=1e-6, atol=1e-6 * np.abs(K_fd).max())
        assert np.allclose(C_fd, C.toarray(), rtol=1e-5, atol=1e-5 * np.abs(C_fd).max())


def test_point_contacts_refuse_bad_input_naming_the_field():
    good = {"gap": [[0.0, 1.0]], "slide": [[1.0, 0.0]], "weight_m": [1.0],
            "stiffness_n_m2": [1e5], "force_n_m": [1.0], "friction_coefficient": [0.5],
            "friction_slope_s_m": [0.0], "speed_m_s": [1.0], "slip_sign": 1,
            "regularisation_m_s": 1e-4}
    for field, value in (("speed_m_s", [0.0]), ("slip_sign", 0), ("regularisation_m_s", 0.0),
                         ("slide", [[1.0, 0.0, 0.0]]), ("friction_coefficient", [-1.0])):
        with pytest.raises(InvalidParameter, match=field):
            PointContacts(**{**good, field: value})


def test_a_failing_run_returns_its_history_up_to_the_failure(monkeypatch):
    import fem.contact_dynamics as cd

    p = BELT
    system = belt_system(1e-4, **p)
    monkeypatch.setattr(cd, "_ITERATIONS_BEFORE_SPLIT", 1)
    monkeypatch.setattr(cd, "_MAX_SPLIT_DEPTH", 0)
    with pytest.raises(cd.ConvergenceError, match="did not converge at step"):
        integrate(system, np.zeros(2), np.array([p["V"], 0.0]), time_step_s=1e-3,
                  n_steps=400)
    th = integrate(system, np.zeros(2), np.array([p["V"], 0.0]), time_step_s=1e-3,
                   n_steps=400, output_rows=[[1.0, 0.0]], partial=True)
    assert th.failure is not None and "did not converge" in th.failure
    k = len(th.time_s) - 1
    assert 0 <= k < 400
    assert len(th.energy) == len(th.displacement) == k + 1 and len(th.acceleration) == k
