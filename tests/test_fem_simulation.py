"""The time-domain run of the wiper (fem.simulation) on the assembled model, coarse.

Relations, not today's FE numbers: the nonlinear contact of the reduced wiper, linearised at
steady sliding, is the CEA's operator on the same basis; a run is deterministic in its seed;
the record goes through the measured-record path to the same peak; bad settings are refused
naming the field. The agreement with the CEA over designs is docs/simulate.md's study.
"""

from __future__ import annotations

import numpy as np
import pytest

from chatter import InvalidParameter
from fem.blade import gauss_stations
from fem.contact_dynamics import contact_force, energy, integrate
from fem.pipeline import build_wiper, projection_basis, split_parameters
from fem.simulation import (
    analyse_history,
    evaluate_simulated,
    initial_velocity,
    simulate,
    wiper_system,
)


@pytest.fixture(scope="module")
def coarse():
    design, op, fidelity, _ = split_parameters({"fidelity": "coarse"})
    model = build_wiper(design, op, fidelity)
    basis = projection_basis(model)
    return model, basis


def test_the_wipers_contact_linearised_at_steady_sliding_is_the_cea_operator(coarse):
    model, basis = coarse
    system, yoke = wiper_system(model, basis, regularisation_m_s=1e-6)
    c = system.contacts
    assert yoke.shape == (3, system.n_dofs)
    G = c.rows
    W = np.tile(c.weight_m, G.shape[0] // c.n_points)
    n_p = c.n_points

    def force(x, xd):
        return G.T @ (W * contact_force(c, c.gap @ x, c.slide @ xd,
                                        None if c.axial is None else c.axial @ xd))

    B = basis.shapes
    A = model.assembly
    K_cea = B.T @ np.asarray(A.K_friction @ B)
    C_cea = B.T @ np.asarray(A.C @ B)
    # directions that move the contact (the static corrections) and a few modes
    idx = np.r_[np.argsort(-np.abs(c.slide).sum(axis=0))[:6], 0, 1, 2]
    d = 1e-9
    for j in idx:
        e = np.zeros(system.n_dofs)
        e[j] = 1.0
        k_col = -(force(d * e, 0 * e) - force(-d * e, 0 * e)) / (2 * d)
        c_col = -(force(0 * e, d * e) - force(0 * e, -d * e)) / (2 * d)
        assert np.allclose(k_col, K_cea[:, j], rtol=1e-5, atol=1e-6 * np.abs(K_cea).max())
        assert np.allclose(system.damping[:, j] + c_col, C_cea[:, j], rtol=1e-5,
                           atol=1e-6 * np.abs(C_cea).max())
    # every contact point at every Gauss station is a nonlinear contact
    assert n_p == len(model.preload.contact_dofs_z) * len(gauss_stations(model.blade.line)[0])


def test_the_perturbation_is_documented_and_seeded(coarse):
    model, basis = coarse
    system, _ = wiper_system(model, basis)
    v0 = initial_velocity(system, basis, 500.0, 1e-3, seed=4)
    slide = system.contacts.slide @ v0
    assert np.sqrt(np.mean(slide**2)) == pytest.approx(1e-3, rel=1e-12)
    inband = (basis.frequency_hz > 0) & (basis.frequency_hz <= 500.0)
    assert np.all(v0[~inband] == 0)
    assert np.ptp(np.abs(v0[inband])) < 1e-12 * np.abs(v0[inband]).max()  # equal energy
    assert not np.array_equal(v0, initial_velocity(system, basis, 500.0, 1e-3, seed=5))


def test_a_short_run_is_deterministic_and_starts_linear(coarse):
    model, basis = coarse
    system, yoke = wiper_system(model, basis)
    v0 = initial_velocity(system, basis, 500.0, 1e-3, seed=0)
    runs = [integrate(system, np.zeros(system.n_dofs), v0, time_step_s=2.5e-4, n_steps=120,
                      output_rows=yoke) for _ in range(2)]
    assert np.array_equal(runs[0].acceleration, runs[1].acceleration)
    th = runs[0]
    assert th.energy[0] == pytest.approx(energy(system, np.zeros(system.n_dofs), v0))
    assert th.stick_fraction.max() == 0 and th.separation_fraction.max() == 0
    out = analyse_history(th, band_high_hz=500.0)
    assert out["nonlinear_onset_s"] is None and not out["limit_cycle"]
    assert set(out["amplitude_axes_m_s2"]) == {"x", "y", "z"}


def test_simulate_returns_the_documented_keys_and_record():
    res = simulate({"fidelity": "coarse"}, duration_s=0.05)
    for key in ("chatter", "dominant_frequency_hz", "amplitude_m_s2", "growth_rate_1_s",
                "stick_fraction", "separation_fraction", "cea_instability_index",
                "amplitude_db", "limit_cycle", "settings", "timings_s"):
        assert key in res
    # what the step lets grow: the band's largest root (20 steps per period: within 2 %)
    # unless a root above the band outgrows it
    assert res["cea_step_growth_1_s"] >= 0.98 * res["cea_instability_index"]
    above = res["cea_unstable_above_band"]
    assert (res["cea_above_band_largest_real_part_1_s"] is None) == (above == 0)
    rec = res["record"]
    assert set(rec) == {"time_s", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"}
    h = res["settings"]["time_step_s"]
    assert len(rec["time_s"]) == res["settings"]["n_steps"] == round(0.05 / h)
    assert np.allclose(np.diff(rec["time_s"]), h)
    # the automatic step resolves the highest unstable root with 20 steps per period
    unstable = [f for f, r in zip(res["cea_mode_frequencies_hz"], res["cea_mode_real_parts"],
                                  strict=True) if r > 0]
    assert h <= 5e-4 and (not unstable or h <= 1.0 / (20 * max(unstable)) + 1e-15)


def test_the_sweep_record_is_the_ceas_plus_the_run_on_the_same_model():
    rec = evaluate_simulated({"fidelity": "coarse", "duration_s": 0.05, "simulation_seed": 2})
    for key in ("instability_index", "mode_frequencies_hz", "chatter", "amplitude_m_s2",
                "amplitude_db", "growth_rate_1_s", "stick_fraction", "separation_fraction",
                "simulated_frequency_hz", "simulated_time_step_s", "time_simulate_s"):
        assert key in rec
    # the sweep compares the run with the CEA's record: both are of the same projected model
    assert rec["cea_instability_index"] == pytest.approx(rec["instability_index"], rel=1e-6,
                                                         abs=1e-9)
    assert rec["amplitude_db"] == pytest.approx(20 * np.log10(rec["amplitude_m_s2"]))
    with pytest.raises(InvalidParameter, match="duration_s"):
        evaluate_simulated({"fidelity": "coarse", "duration_s": 1e3})


@pytest.mark.parametrize(
    "kwargs, field",
    [({"duration_s": 0.0}, "duration_s"), ({"time_step_s": 1.0}, "time_step_s"),
     ({"perturbation_m_s": -1.0}, "perturbation_m_s"), ({"seed": -3}, "simulation_seed"),
     ({"contact_direction": "lip_face"}, "contact_direction"),
     ({"effects": {"viscoelastic": 0.2}}, "viscoelastic"),
     ({"duration_s": 0.01}, "duration_s")],
)
def test_bad_settings_are_refused_naming_the_field(kwargs, field):
    params = {"fidelity": "coarse"}
    settings = {k: v for k, v in kwargs.items() if k in ("duration_s", "time_step_s",
                                                        "perturbation_m_s", "seed")}
    params.update({k: v for k, v in kwargs.items() if k not in settings})
    with pytest.raises(InvalidParameter, match=field):
        simulate(params, **settings)


@pytest.mark.slow
def test_the_wiper_without_friction_and_damping_conserves_its_energy():
    """The reference setting at mu 0: undamped, frictionless; a large perturbation lifts the
    tips off and lands them; the discrete energy holds over 100 periods of the first mode."""
    design, op, fidelity, _ = split_parameters({"fidelity": "coarse", "setting": "reference",
                                                "friction_coefficient": 0.0})
    model = build_wiper(design, op, fidelity)
    basis = projection_basis(model)
    system, yoke = wiper_system(model, basis)
    assert system.damping is None or np.abs(system.damping).max() < 1e-9
    v0 = initial_velocity(system, basis, 500.0, 0.05, seed=1)
    f1 = basis.frequency_hz[basis.frequency_hz > 0].min()
    h = 1.0 / (40 * f1)
    th = integrate(system, np.zeros(system.n_dofs), v0, time_step_s=h, n_steps=4000,
                   output_rows=yoke, tolerance=1e-9)
    assert th.separation_fraction.max() > 0  # the contact did open
    assert np.abs(th.energy - th.energy[0]).max() < 1e-6 * th.energy[0]


@pytest.mark.slow
def test_the_baselines_growth_in_the_linear_phase_is_the_cea_real_part():
    res = simulate({"fidelity": "coarse"}, duration_s=1.0, perturbation_m_s=1e-5)
    assert res["cea_instability_index"] > 0
    assert res["growth_rate_1_s"] == pytest.approx(res["cea_instability_index"], rel=0.1)


def test_simulate_stopped_at_onset_reports_the_linear_phase_only():
    """A large start (0.1 m/s) reaches stick or lift-off within the run; stopped there, the
    run reports its growth rate and onset, and no settled figures."""
    res = simulate({"fidelity": "coarse"}, duration_s=0.3, perturbation_m_s=0.1,
                   stop_at_onset=True)
    assert res["stopped_at_onset"] and res["completed"]
    assert 0 < res["nonlinear_onset_s"] < 0.3
    assert res["settings"]["stop_at_onset"]
    assert len(res["record"]["time_s"]) < res["settings"]["n_steps"]
    assert res["growth_rate_1_s"] > 0
    for key in ("amplitude_m_s2", "amplitude_db", "stick_fraction", "separation_fraction"):
        assert res[key] is None
    assert res["limit_cycle"] is False
