"""The toy wiper against closed forms, and its effects: zero is the base, signs are physical."""

import math

import numpy as np
import pandas as pd
import pytest

from chatter import InvalidParameter
from studies.reconcile import CachedModel, ToyWiperModel, toy_conditions
from studies.reconcile.measurements import validate_measurements
from studies.reconcile.toy import _PAIRS, MU_DRY, TOY_EFFECTS

TWO_PI = 2 * math.pi


def _operating(**columns):
    n = max([len(v) for v in columns.values() if isinstance(v, list)] or [1])
    frame = pd.DataFrame({k: (v if isinstance(v, list) else [v] * n) for k, v in columns.items()})
    frame["kind"] = "operating"
    return frame


def _closed_form_roots(mu, force_n=10.0):
    """Roots of det(s^2 I + s C + K) for the L pair: a quartic, solved by np.roots."""
    spec = _PAIRS["L"]
    w2 = (TWO_PI * spec["f0"]) ** 2
    kx, ky = w2 * (1 - spec["a"] * mu), w2 * (1 + spec["dy"])
    kc, kn = w2 * spec["c"], w2 * spec["n"] * (force_n / 10.0) ** (1 / 3)
    c = 2 * spec["zeta"] * TWO_PI * spec["f0"]
    k12, k21, k22 = -kc + mu * kn, -kc, ky + kn
    # (s^2 + c s + kx)(s^2 + c s + k22) - k12 k21
    poly = np.polymul([1, c, kx], [1, c, k22])
    poly[-1] -= k12 * k21
    return np.roots(poly)


@pytest.mark.parametrize("mu", [0.0, 0.3, 0.9, 1.3])
def test_low_pair_matches_the_closed_form_quartic(mu):
    rows = _operating(glass="dry", speed_rad_s=2.0, arm_force_n=10.0, friction_coefficient=mu)
    p = ToyWiperModel().predict(rows, {}, {})
    roots = _closed_form_roots(mu)
    upper = roots[roots.imag > 0]
    expected = sorted(upper.imag / TWO_PI)
    got = [f for f in p["mode_frequencies_hz"].iloc[0] if f < 25.0]  # the L pair
    np.testing.assert_allclose(sorted(got), expected, rtol=1e-9)


def test_friction_onset_of_mode_coupling():
    # with no friction every mode is damped; at dry friction the L pair flutters
    mus = [0.0, MU_DRY]
    rows = _operating(glass="dry", speed_rad_s=2.0, friction_coefficient=mus)
    p = ToyWiperModel().predict(rows, {}, {})
    assert p["instability_index"].iloc[0] < 0
    assert p["instability_index"].iloc[1] > 0
    assert max(_closed_form_roots(MU_DRY).real) > 0 > max(_closed_form_roots(0.0).real)


def _campaign():
    frame = toy_conditions(speeds_rad_s=(1.0, 2.8), arm_forces_n=(6.0, 14.0))
    geometry = validate_measurements(frame.assign(
        kind=np.where(frame["kind"] == "modal_test", "modal_test", "no_chatter"),
        value_hz=np.where(frame["kind"] == "modal_test", 1.0, np.nan)))
    for col in ("neck_width_mm", "neck_height_mm", "shoulder_edge_mm"):
        frame[col] = geometry[col].to_numpy()
    return frame


@pytest.mark.parametrize("effect", [e.spec.name for e in TOY_EFFECTS])
def test_zero_strength_is_the_base_model_and_continuous(effect):
    model = ToyWiperModel()
    rows = _campaign()
    base = model.predict(rows, {}, {})
    zero = model.predict(rows, {}, {effect: 0.0})
    pd.testing.assert_frame_equal(base, zero)
    tiny = model.predict(rows, {}, {effect: 1e-9 * model.effects[effect].max_strength})
    np.testing.assert_allclose(tiny["instability_index"], base["instability_index"], atol=1e-5)
    np.testing.assert_allclose(tiny["frequency_hz"], base["frequency_hz"], atol=1e-6)


def _delta(effect, strength, column="least_stable_frequency_hz"):
    model = ToyWiperModel()
    rows = _campaign()
    base = model.predict(rows, {}, {})
    moved = model.predict(rows, {}, {effect: strength})
    return rows, moved[column] - base[column], base, moved


def test_water_film_acts_on_wet_glass_only_and_stabilises():
    rows, _, base, moved = _delta("water_film", 0.3)
    wet = (rows["glass"] == "wet").to_numpy()
    dry = (rows["glass"] == "dry").to_numpy()
    np.testing.assert_array_equal(moved["instability_index"][dry], base["instability_index"][dry])
    assert np.all(moved["instability_index"][wet] < base["instability_index"][wet])


def test_stribeck_destabilises_more_at_low_speed():
    rows, d, base, moved = _delta("stribeck", 0.5, "instability_index")
    op = (rows["kind"] == "operating").to_numpy()
    slow = op & (rows["speed_rad_s"] == 1.0).to_numpy()
    fast = op & (rows["speed_rad_s"] == 2.8).to_numpy()
    assert np.all(d[op] >= 0)
    assert d[slow].mean() > 2 * d[fast].mean()


def test_viscoelastic_stiffens_rubber_modes_more_at_higher_frequency():
    rows, d, base, moved = _delta("viscoelastic", 0.2, "frequency_hz")
    rubber = (rows["component"] == "rubber_blade").to_numpy()
    other = (rows["kind"] == "modal_test").to_numpy() & ~rubber
    ratio = (moved["frequency_hz"] / base["frequency_hz"])[rubber].to_numpy()
    assert np.all(ratio > 1) and np.all(np.diff(ratio) > 0)  # modes 1, 2, 3 in order
    np.testing.assert_array_equal(d[other], 0.0)


def test_curved_glass_raises_frequencies_more_at_low_arm_force():
    model = ToyWiperModel()
    rows = _campaign()
    rows = rows[rows["kind"] == "operating"].reset_index(drop=True)

    def low_hz(pred):  # lowest in-band mode: the L pair, tracked without mode switching
        return np.array([min(m) for m in pred["mode_frequencies_hz"]])

    d = low_hz(model.predict(rows, {}, {"curved_glass": 0.2})) - low_hz(model.predict(rows, {}, {}))
    light = (rows["arm_force_n"] == 6.0).to_numpy()
    assert np.all(d > 0)
    assert d[light].mean() > d[~light].mean()


def test_rubber_temperature_softens_the_lip_on_dry_fast_rows():
    model = ToyWiperModel()
    rows = _campaign()
    rows = rows[rows["kind"] == "operating"].reset_index(drop=True)
    base = model.predict(rows, {}, {})
    hot = model.predict(rows, {}, {"rubber_temperature": 20.0})

    def lip_hz(pred):  # highest in-band mode: the H pair
        return np.array([max(m) for m in pred["mode_frequencies_hz"]])

    d = lip_hz(hot) - lip_hz(base)
    dry_fast = ((rows["glass"] == "dry") & (rows["speed_rad_s"] == 2.8)).to_numpy()
    wet_slow = ((rows["glass"] == "wet") & (rows["speed_rad_s"] == 1.0)).to_numpy()
    assert np.all(d < 0)
    assert d[dry_fast].mean() < d[wet_slow].mean()


def test_memo_tracks_the_table_and_cache_counts_hits():
    model = CachedModel(ToyWiperModel())
    a = _operating(glass="dry", speed_rad_s=2.0, friction_coefficient=[0.2, 0.9])
    b = _operating(glass="dry", speed_rad_s=2.0, friction_coefficient=[0.9, 0.2])
    pa, pb = model.predict(a, {}, {}), model.predict(b, {}, {})
    np.testing.assert_allclose(pa["instability_index"].to_numpy()[::-1],
                               pb["instability_index"].to_numpy())
    model.predict(a, {}, {"water_film": 0.0})
    assert model.stats()["n_hits"] == 1


def test_bad_strength_and_parameter_raise():
    model = ToyWiperModel()
    rows = _operating(glass="dry", speed_rad_s=[2.0])
    with pytest.raises(InvalidParameter, match="stribeck strength"):
        model.predict(rows, {}, {"stribeck": 99.0})
    with pytest.raises(InvalidParameter, match="friction_scale"):
        model.predict(rows, {"friction_scale": 5.0}, {})
