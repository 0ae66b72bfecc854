"""The reconciliation workflow on the analytic toy wiper, with effects hidden in seeded data.

Default run: one seeded draw per case on a reduced campaign; ``slow``: repeated draws that
check the rates the issue asks for (named >= 90 %, none >= 95 %).
"""

import numpy as np
import pytest

from chatter import InvalidParameter
from studies.reconcile import (
    EffectSpec,
    ReconcileOptions,
    ToyEffect,
    ToyWiperModel,
    calibrate,
    reconcile,
    synthesize,
    toy_conditions,
)
from studies.reconcile._likelihood import chibar_p_value, holm
from studies.reconcile.toy import TOY_EFFECTS

#: documented strengths at which each hidden effect must be named (docs/reconcile.md)
DOCUMENTED = {
    "water_film": 0.25,
    "stribeck": 0.5,
    "viscoelastic": 0.1,
    "curved_glass": 0.1,
    "rubber_temperature": 8.0,
}
NOISE_HZ = 0.2
SMALL = dict(designs=("baseline", "NBM3"))


def _draw(model, effects, seed, **campaign):
    return synthesize(model, toy_conditions(**campaign), effects, noise_hz=NOISE_HZ, seed=seed)


def test_chibar_and_holm_match_closed_forms():
    # 1/2 P(chi2_1 >= 2.705543) = 0.05 exactly (one-sided 10 % point of chi2_1)
    assert chibar_p_value(2.705543454) == pytest.approx(0.05, rel=1e-6)
    assert chibar_p_value(0.0) == 1.0
    adjusted = holm(np.array([0.01, 0.04, 0.03, 0.5]))
    np.testing.assert_allclose(adjusted, [0.04, 0.09, 0.09, 0.5])


def test_calibration_recovers_base_parameters_and_is_seeded():
    model = ToyWiperModel()
    truth = {"friction_scale": 1.2, "stiffness_factor": 0.9}
    data = synthesize(model, toy_conditions(**SMALL), params=truth, noise_hz=0.05, seed=3)
    fit = calibrate(model, data, options=ReconcileOptions(seed=1))
    assert fit.params["friction_scale"] == pytest.approx(1.2, abs=0.02)
    assert fit.params["stiffness_factor"] == pytest.approx(0.9, abs=0.01)
    again = calibrate(model, data, options=ReconcileOptions(seed=1))
    assert again.params == fit.params


def test_nothing_hidden_gives_none():
    model = ToyWiperModel()
    result = reconcile(_draw(model, {}, seed=11, **SMALL), model)
    assert result["verdict"] == "none", [(c["name"], c["p_holm"]) for c in result["candidates"]]
    assert result["effect"] is None
    assert result["gap_after"] == result["gap_before"]


@pytest.mark.parametrize("effect", sorted(DOCUMENTED))
def test_hidden_effect_is_named_and_gap_halves(effect):
    model = ToyWiperModel()
    data = _draw(model, {effect: DOCUMENTED[effect]}, seed=21, **SMALL)
    result = reconcile(data, model, options=ReconcileOptions(seed=2))
    assert result["verdict"] == "named", (result["verdict"], result["ambiguous_between"])
    assert result["effect"] == effect
    before, after = result["gap_before"], result["gap_after"]
    assert after["heldout_rmse_hz"] <= 0.5 * before["heldout_rmse_hz"]
    assert after["rmse_hz"] < 2 * NOISE_HZ
    lo, hi = result["strength"][effect]["interval"]
    assert lo <= result["strength"][effect]["value"] <= hi
    assert result["candidates"][0]["name"] == effect


def _twin_of_water_film():
    water = next(e for e in TOY_EFFECTS if e.spec.name == "water_film")

    def friction(state, s):
        water.friction(state, 0.5 * s)

    def stiffness(state, s):
        water.stiffness(state, 0.5 * s)

    spec = EffectSpec("wet_lubrication", 1.6, "same as water_film, reparametrised",
                      "twice the film fraction", "wet rows only")
    return ToyEffect(spec, friction=friction, stiffness=stiffness)


def test_two_effects_with_the_same_signature_are_ambiguous():
    model = ToyWiperModel(extra_effects=[_twin_of_water_film()])
    data = _draw(ToyWiperModel(), {"water_film": DOCUMENTED["water_film"]}, seed=5, **SMALL)
    result = reconcile(data, model, effects=["water_film", "wet_lubrication", "stribeck"])
    assert result["verdict"] == "ambiguous"
    assert set(result["ambiguous_between"]) == {"water_film", "wet_lubrication"}
    assert result["separating_measurement"]["conditions"]


def _outside_effect():
    def modes(state, s):
        for pair in state.freq_hz:
            state.freq_hz[pair] = state.freq_hz[pair] + s * np.sin(3.0 * state.speed_rad_s)[:, None]

    spec = EffectSpec("speed_ripple", 5.0, "an effect no candidate describes", "Hz",
                      "non-monotone in speed")
    return ToyEffect(spec, modes=modes)


def test_effect_outside_the_library_is_unexplained():
    hidden = ToyWiperModel(extra_effects=[_outside_effect()])
    data = _draw(hidden, {"speed_ripple": 1.5}, seed=7, **SMALL)
    result = reconcile(data, ToyWiperModel())
    assert result["verdict"] == "unexplained", result["effects"]
    assert result["effect"] is None
    assert any(t["significant"] for t in result["localisation_before"]
               if t["covariate"] == "speed_rad_s")


def test_unknown_effect_and_bad_options_raise():
    model = ToyWiperModel()
    data = _draw(model, {}, seed=1, **SMALL)
    with pytest.raises(InvalidParameter, match="effects"):
        reconcile(data, model, effects=["no_such_effect"])
    with pytest.raises(InvalidParameter, match="alpha"):
        ReconcileOptions(alpha=1.5)


@pytest.mark.slow
@pytest.mark.parametrize("effect", sorted(DOCUMENTED))
def test_named_in_at_least_90_percent_of_draws(effect):
    model = ToyWiperModel()
    n = 10
    named = sum(
        reconcile(_draw(model, {effect: DOCUMENTED[effect]}, seed=1000 + k), model,
                  options=ReconcileOptions(seed=k))["effect"] == effect
        for k in range(n)
    )
    assert named >= 0.9 * n


@pytest.mark.slow
def test_none_in_at_least_95_percent_of_draws():
    model = ToyWiperModel()
    n = 20
    none = sum(
        reconcile(_draw(model, {}, seed=2000 + k), model,
                  options=ReconcileOptions(seed=k))["verdict"] == "none"
        for k in range(n)
    )
    assert none >= 0.95 * n


def test_parametric_bootstrap_p_value_of_a_strong_effect_is_its_minimum():
    # B replicates of the fitted null: a strong effect is never matched, so p = 1 / (B + 1)
    model = ToyWiperModel()
    data = _draw(model, {"curved_glass": 0.1}, seed=4, designs=("baseline",))
    result = reconcile(data, model, effects=["curved_glass", "stribeck"],
                       options=ReconcileOptions(n_bootstrap=3, max_effects=1))
    lead = result["candidates"][0]
    assert lead["name"] == "curved_glass"
    assert lead["p_bootstrap"] == pytest.approx(0.25)
    assert lead["p_asymptotic"] < 1e-6


def _glass_evaluator(p):
    """A closed-form evaluator whose rows depend on their own glass's friction only."""
    mu = p["friction_coefficient"]
    f = 11.0 + 4 * mu
    return {"instability_index": 10 * (mu - 0.2), "dominant_frequency_hz": f,
            "least_stable_frequency_hz": f, "unstable_frequencies_hz": [f], "converged": True}


def test_a_fold_that_holds_out_a_glass_is_reported_uninformed():
    """One design, groups by glass: a dry fold and a wet fold, and each fold's training rows
    say nothing about the held-out glass's friction. The report names that
    (``heldout_folds_uninformed``); the default groups (per condition) inform both."""
    from studies.reconcile import EvaluatorModel

    model = EvaluatorModel(_glass_evaluator)
    conditions = toy_conditions(designs=("baseline",), modal_tests=())
    data = synthesize(model, conditions, params={"friction_dry": 0.9, "friction_wet": 0.45},
                      noise_hz=0.1, seed=0)
    per_glass = data.assign(group=np.where(data["kind"] == "modal_test", "modal",
                                           data["campaign"] + "/" + data["glass"]))
    report = reconcile(per_glass, model, options=ReconcileOptions(seed=0))
    blind = {tuple(e["heldout_groups"]): e["uninformed"]
             for e in report["heldout_folds_uninformed"]}
    assert len(blind) == 2
    for groups, names in blind.items():
        glass = groups[0].rsplit("/", 1)[-1]
        assert names == [f"friction_{glass}"]
    assert reconcile(data, model, options=ReconcileOptions(seed=0))[
        "heldout_folds_uninformed"] == []
