"""The reconciliation workflow on the analytic toy wiper, with effects hidden in seeded data.

Default run: one seeded draw per case on a reduced campaign; ``slow``: repeated draws that
check the rates the issue asks for (named >= 90 %, none >= 95 %).
"""

import numpy as np
import pandas as pd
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
from studies.reconcile.measurements import default_sigma_hz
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
    if effect == "viscoelastic":
        # its signature sits in the modal tests (the rubber blade's modes most), which stay
        # in training in every fold: the gap it closes is the in-sample one
        assert after["chi2_per_n"] <= 0.5 * before["chi2_per_n"]
    else:
        # the held-out gap: deviance per term above a correct model's
        assert (after["heldout_excess_deviance_per_n"]
                <= 0.5 * before["heldout_excess_deviance_per_n"])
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
    # the localisation points at speed: its smallest Holm p-value is a speed test's, below
    # the candidates' 1 % (since the per-condition groups and the robust frequency term it
    # is 0.007, above the 0.1 % that flags a remaining gap: the ripple is found, the gap is
    # flagged by the goodness of fit)
    best = min(result["localisation_before"], key=lambda t: t["p_holm"])
    assert best["covariate"] == "speed_rad_s" and best["p_holm"] < 0.01
    assert result["gap_after"]["gof_p_value"] < 0.001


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


def test_a_pair_is_named_when_no_single_effect_can_be():
    """The water film (silencing wet runs) and frictional heating (softening dry, fast
    rows) hidden together: alone, neither passes (each fit is pulled by the other's rows);
    the pair stage names both."""
    model = ToyWiperModel()
    hidden = {"water_film": DOCUMENTED["water_film"],
              "rubber_temperature": DOCUMENTED["rubber_temperature"]}
    result = reconcile(_draw(model, hidden, seed=21, **SMALL), model,
                       options=ReconcileOptions(seed=2))
    assert not any(c["passes"] for c in result["candidates"])
    assert result["verdict"] == "named" and set(result["effects"]) == set(hidden)
    pair = result["pairs"][0]
    assert pair["name"] == "water_film+rubber_temperature" and pair["passes"]
    assert pair["supported"]  # each adds significantly to the other alone
    family = len(result["candidates"]) + len(result["pairs"])
    assert pair["p_holm"] >= min(1.0, pair["p_value"])  # Holm over singles and pairs
    assert family == 5 + 10
    assert pair["p_holm"] < 0.01


def test_one_mispairing_does_not_veto_an_effect():
    """A peak no mode of the model explains (35 Hz away from every one) is one outlier of
    the robust frequency term: the hidden effect is still named and held out."""
    model = ToyWiperModel()
    data = _draw(model, {"stribeck": DOCUMENTED["stribeck"]}, seed=21, **SMALL)
    peaks = np.flatnonzero((data["kind"] == "chatter_peak").to_numpy())
    data.loc[peaks[0], "value_hz"] += 35.0
    result = reconcile(data, model, options=ReconcileOptions(seed=2))
    assert result["verdict"] == "named" and result["effect"] == "stribeck"
    assert result["gap_after"]["n_outliers"] == 1


def test_one_record_is_not_enough_to_name_an_effect(tmp_path):
    """Two raw records, an 8 s chatter record on wet glass and a noise-only one on dry
    glass: the Welch path finds the peak with the documented floor as sigma (not half a
    bin), and two runs at two conditions cannot single out an effect."""
    fs, seconds = 400.0, 8.0
    t = np.arange(int(fs * seconds)) / fs
    rng = np.random.default_rng(3)
    chatter = np.sin(2 * np.pi * 11.6 * t) + 0.05 * rng.standard_normal(t.size)
    pd.DataFrame({"time_s": t, "az": chatter}).to_csv(tmp_path / "wet.csv", index=False)
    quiet = np.arange(int(fs * 32.0)) / fs  # long enough for a smooth noise spectrum
    pd.DataFrame({"time_s": quiet, "az": rng.standard_normal(quiet.size)}).to_csv(
        tmp_path / "dry.csv", index=False)
    (tmp_path / "runs.csv").write_text("campaign,glass,speed_rad_s,kind,record_path\n"
                                       "R,wet,1.8,record,wet.csv\nR,dry,1.8,record,dry.csv\n")
    from studies.reconcile import read_measurements

    data = read_measurements(tmp_path / "runs.csv")
    assert data["kind"].tolist() == ["chatter_peak", "no_chatter"]
    assert abs(data["value_hz"].iloc[0] - 11.6) < 0.1
    assert data["sigma_hz"].iloc[0] == 0.5  # the floor, not half a bin (0.06 Hz)
    result = reconcile(data, ToyWiperModel(), options=ReconcileOptions(seed=0))
    assert result["verdict"] != "named", result["candidates"][0]
    assert result["effect"] is None


def test_calibration_targets_are_not_counted_as_agreement():
    model = ToyWiperModel()
    data = _draw(model, {}, seed=11, **SMALL)
    peak = int(np.flatnonzero((data["kind"] == "chatter_peak").to_numpy())[0])
    flagged = data.assign(calibration_target="")
    flagged.loc[peak, "calibration_target"] = "a constant fitted to this value"
    plain = reconcile(data, model, options=ReconcileOptions(seed=0))
    marked = reconcile(flagged, model, options=ReconcileOptions(seed=0))
    # the same fit (the row is still data), but not part of the agreement figures
    assert marked["params_before"] == plain["params_before"]
    g0, g1 = plain["gap_before"], marked["gap_before"]
    assert g1["n_frequency"] == g0["n_frequency"] - 1 and g1["n_calibration_targets"] == 1
    assert [r["row"] for r in marked["calibration_targets"]] == [peak]


def test_a_confounded_effect_names_the_parameter_and_the_measurement_that_separates_them():
    """Without modal tests, the rubber's viscoelastic stiffening trades off against the
    calibrated stiffness factor (both raise every mode): significant, but loose along that
    trade-off. The verdict says so and proposes the measurement with the largest expected
    discrimination; made, it names the effect."""
    model = ToyWiperModel()
    campaign = dict(designs=("baseline", "NBM3"), modal_tests=())
    data = _draw(model, {"viscoelastic": 0.15}, seed=21, **campaign)
    result = reconcile(data, model, options=ReconcileOptions(seed=2))
    assert result["verdict"] == "confounded", result["verdict"]
    conf = result["confounded"]
    assert conf["effect"] == "viscoelastic" and conf["with"] == "stiffness_factor"
    assert conf["r2"] >= 0.9
    sep = result["separating_measurement"]
    assert sep["expected_discrimination"] > 0 and sep["runs_for_decision"] >= 1
    # the people's report says it too: the verdict, the parameter, the measurement
    from studies.reconcile import render_markdown

    headline = render_markdown(result).split("## Verdict\n\n", 1)[1].splitlines()[0]
    assert headline.startswith("Confounded: **viscoelastic**") and "stiffness_factor" in headline
    assert "expected discrimination" in headline
    assert sep["expected_discrimination"] >= max(
        r["expected_discrimination"] for r in sep["ranking"])
    cond = sep["conditions"]
    runs = max(3, sep["runs_for_decision"])
    if sep["kind"] == "modal_test":
        added = {"campaign": "synthetic", "design": cond["design"], "kind": "modal_test",
                 "component": cond["component"], "mode": int(cond["mode"])}
    else:
        added = {"campaign": "synthetic", **cond, "kind": "operating"}
    conditions = pd.concat([toy_conditions(**campaign), pd.DataFrame([added] * runs)],
                           ignore_index=True)
    # the new runs with the uncertainty of their kind (a modal test: the documented 3 %)
    guess = next(iter(sep["prediction"].values()))["frequency_hz"]
    noise = np.where(conditions["kind"] == "modal_test",
                     default_sigma_hz("modal_test", guess), NOISE_HZ)
    more = synthesize(model, conditions, {"viscoelastic": 0.15}, noise_hz=noise, seed=21)
    again = reconcile(more, model, options=ReconcileOptions(seed=2))
    assert again["verdict"] == "named" and again["effect"] == "viscoelastic"


def _film_evaluator(p):
    """A closed form in which a wet-glass film lowers the friction by ``s^2`` (the
    calibrated wet friction can absorb it; at ``s = 0`` it has no slope, so the local
    correlation cannot show the trade-off) and damps a little (``-0.5 s``)."""
    mu = p["friction_coefficient"]
    s = p.get("effects", {}).get("film", 0.0) if p["glass"] == "wet" else 0.0
    mu = mu * (1.0 - s * s)
    f = 11.0 + 4 * mu
    return {"instability_index": 10 * (mu - 0.2) - 0.5 * s, "dominant_frequency_hz": f,
            "least_stable_frequency_hz": f, "unstable_frequencies_hz": [f], "converged": True}


def test_an_effect_the_calibration_absorbs_is_reported_with_the_parameter():
    """The hidden film is not found (D = 0: the calibrated wet friction absorbs it), and at
    zero strength there is no correlation to show it. Its profile is flat: at half its bound
    it would move every wet row with the calibration kept, and the refitted wet friction
    takes it back. Reported as undetectable by this campaign, with friction_wet named."""
    from studies.reconcile import EffectSpec, EvaluatorModel

    model = EvaluatorModel(_film_evaluator, effects={
        "film": EffectSpec("film", 0.8, "wet-glass film", "share", "wet rows only")})
    conditions = toy_conditions(designs=("baseline",), modal_tests=())
    data = synthesize(model, conditions, {"film": 0.6},
                      params={"friction_dry": 0.9, "friction_wet": 0.75}, noise_hz=0.1, seed=0)
    result = reconcile(data, model, options=ReconcileOptions(seed=0))
    assert result["verdict"] == "none"
    (u,) = result["undetectable"]
    assert u["effect"] == "film" and u["confounded_with"] == "friction_wet"
    assert u["test"] == "profile" and u["r2"] is None  # no local correlation to go by
    assert u["fixed_deviance"] >= u["critical_deviance"] > u["profile_deviance"]
    assert "separating_measurement" in u
