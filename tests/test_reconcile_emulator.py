"""The FE emulator: grids, disk cache and resume, tracking and interpolation, on a fake evaluator.

The fake has the FE record's keys and a closed form (three complex modes depending smoothly on
friction and two effect strengths), so every claim is checked in milliseconds; the real FE
comparison is a slow test at the end.
"""

import json
import math

import numpy as np
import pandas as pd
import pytest

from chatter import InvalidParameter
from studies.reconcile import (
    EffectSpec,
    EvaluatorModel,
    FEEmulator,
    ReconcileOptions,
    reconcile,
    synthesize,
)

EFFECTS = {
    "film": EffectSpec("film", 0.8, "water film", "share", "wet rows only"),
    "stiff": EffectSpec("stiff", 1.0, "contact stiffening", "1", "all rows"),
}


def fake_modes(p):
    """(frequencies, real parts) of the fake's three modes at FE parameters ``p``."""
    mu = p["friction_coefficient"]
    fx = p.get("effects", {})
    film = fx.get("film", 0.0) if p["glass"] == "wet" else 0.0
    stiff = fx.get("stiff", 0.0)
    m = mu * (1 - film)
    v, force = p["speed_rad_s"], p["arm_force_n"]
    f = [11.0 + 0.8 * m + 0.1 * force + 2.0 * stiff,
         37.0 + 3.0 * m**2 + 6.0 * stiff - 0.5 * v,
         77.0 - 2.0 * m + 1.5 * stiff]
    r = [12.0 * (m - 0.6) - 0.8 * v + 1.5 * stiff,
         9.0 * (m - 0.8) + 4.0 * stiff**2 - 0.1 * force,
         -6.0 + 2.0 * m * (1 + stiff)]
    return f, r


def fake_record(p):
    f, r = fake_modes(p)
    k = int(np.argmax(r))
    return {"instability_index": float(r[k]),
            "dominant_frequency_hz": float(f[k]) if r[k] > 0 else None,
            "least_stable_frequency_hz": float(f[k]),
            "unstable_frequencies_hz": [float(a) for a, b in zip(f, r, strict=True) if b > 0],
            "mode_frequencies_hz": [float(a) for a in f],
            "mode_real_parts": [float(b) for b in r],
            "chatter_index": None, "converged": True}


class FakeFE:
    """The fake evaluator, counting its calls."""

    def __init__(self):
        self.calls = []

    def __call__(self, p):
        self.calls.append(json.dumps(p, sort_keys=True))
        return fake_record(p)


def component_modes(component, mode, row):
    return {"rubber_blade": [40.0, 150.0]}.get(component, [])[mode - 1:mode][0] \
        if component == "rubber_blade" and mode <= 2 else math.nan


def emulator(fe=None, **kw):
    kw.setdefault("n_friction", 4)
    kw.setdefault("n_strength", 3)
    return FEEmulator(fe or FakeFE(), effects=EFFECTS, component_modes=component_modes,
                      evaluator_id="fake", **kw)


def rows(**over):
    base = {"glass": ["dry", "wet", "wet"], "speed_rad_s": [1.8, 1.8, 2.5],
            "arm_force_n": [10.0, 10.0, 12.0], "friction_coefficient": [np.nan] * 3,
            "kind": ["operating"] * 3, "neck_width_mm": 1.0, "neck_height_mm": 1.0,
            "shoulder_edge_mm": 0.0}
    base.update(over)
    return pd.DataFrame(base)


def fe_point(row, mu, effects=None):
    p = {"neck_width_mm": 1.0, "neck_height_mm": 1.0, "shoulder_edge_mm": 0.0,
         "arm_force_n": row["arm_force_n"], "speed_rad_s": row["speed_rad_s"],
         "glass": row["glass"], "friction_coefficient": mu}
    if effects:
        p["effects"] = effects
    return p


def test_grid_runs_base_column_and_one_grid_per_effect_and_skips_inactive_effects():
    fe = FakeFE()
    em = emulator(fe)
    table = rows()
    em.predict(table, {}, {})
    assert len(fe.calls) == 3 * 4  # 3 conditions x 4 friction nodes
    em.predict(table, {}, {"film": 0.3})
    # wet conditions: 4 x 2 non-zero strengths; dry: the probe at full strength only
    assert len(fe.calls) == 12 + 2 * 8 + 1
    em.predict(table, {}, {"film": 0.5})  # grids exist: no FE run
    assert len(fe.calls) == 29
    assert em.stats()["n_fe_runs"] == 29
    nodes = np.linspace(0.3, 1.5, 4)  # friction_dry bounds
    dry = [json.loads(c) for c in fe.calls if '"dry"' in c]
    assert sorted({p["friction_coefficient"] for p in dry}) == pytest.approx(nodes)


def test_at_grid_nodes_the_fe_record_is_returned_and_strength_zero_is_the_base():
    em = emulator()
    table = rows()
    wet_nodes = np.linspace(0.05, 1.0, 4)
    for mu in wet_nodes:
        p = em.predict(table, {"friction_wet": mu}, {})
        rec = fake_record(fe_point(table.iloc[1], float(mu)))
        assert p["instability_index"].iloc[1] == rec["instability_index"]
        assert p["mode_frequencies_hz"].iloc[1] == tuple(rec["mode_frequencies_hz"])
        assert p["unstable_frequencies_hz"].iloc[1] == tuple(rec["unstable_frequencies_hz"])
        s = em.strength_nodes("stiff")[1]
        p = em.predict(table, {"friction_wet": mu}, {"stiff": s})
        rec = fake_record(fe_point(table.iloc[1], float(mu), {"stiff": s}))
        assert p["instability_index"].iloc[1] == rec["instability_index"]
    # strength 0 is the base model, on and off the friction nodes
    for mu in (0.05, 0.33, 0.71):
        a = em.predict(table, {"friction_wet": mu}, {})
        b = em.predict(table, {"friction_wet": mu}, {"stiff": 0.0, "film": 0.0})
        pd.testing.assert_frame_equal(a, b)


def test_off_grid_interpolation_is_close_to_the_evaluator():
    em = emulator(n_friction=5, n_strength=4)
    table = rows()
    worst_hz, worst_rate = 0.0, 0.0
    for mu in (0.17, 0.52, 0.88):
        for s in (0.0, 0.21, 0.63):
            p = em.predict(table, {"friction_wet": mu, "friction_dry": 0.9}, {"stiff": s})
            f, r = fake_modes(fe_point(table.iloc[1], mu, {"stiff": s}))
            got = p["mode_frequencies_hz"].iloc[1]
            worst_hz = max(worst_hz, max(abs(a - b) for a, b in zip(got, sorted(f),
                                                                   strict=True)))
            worst_rate = max(worst_rate, abs(p["instability_index"].iloc[1] - max(r)))
    assert worst_hz < 0.02 and worst_rate < 0.05


def test_two_effects_are_the_base_plus_the_one_effect_changes():
    em = emulator()
    table = rows()
    mu, film, stiff = 0.6, 0.4, 0.5
    both = em.predict(table, {"friction_wet": mu}, {"film": film, "stiff": stiff})
    one = em.predict(table, {"friction_wet": mu}, {"film": film})
    two = em.predict(table, {"friction_wet": mu}, {"stiff": stiff})
    base = em.predict(table, {"friction_wet": mu}, {})
    for k in range(3):
        want = (np.array(one["mode_frequencies_hz"].iloc[k])
                + np.array(two["mode_frequencies_hz"].iloc[k])
                - np.array(base["mode_frequencies_hz"].iloc[k]))
        assert np.allclose(sorted(want), both["mode_frequencies_hz"].iloc[k])
    # the fake's film and stiffness interact (the third mode's real part has m * stiff):
    # the additive combination is an approximation, close here
    f, r = fake_modes(fe_point(table.iloc[1], mu, {"film": film, "stiff": stiff}))
    assert both["instability_index"].iloc[1] == pytest.approx(max(r), abs=0.3)


def test_records_are_cached_on_disk_and_a_new_emulator_resumes(tmp_path):
    fe = FakeFE()
    em = emulator(fe, cache_dir=tmp_path)
    table = rows()
    first = em.predict(table, {"friction_wet": 0.4}, {"stiff": 0.3})
    n = len(fe.calls)
    files = sorted(tmp_path.glob("*.json"))
    assert len(files) == n
    # an interrupted build: two records lost, one file half-written
    files[0].unlink()
    files[1].unlink()
    files[2].write_text("{ truncated")
    fe2 = FakeFE()
    em2 = emulator(fe2, cache_dir=tmp_path)
    again = em2.predict(table, {"friction_wet": 0.4}, {"stiff": 0.3})
    assert len(fe2.calls) == 3 and em2.stats()["n_cache_hits"] == n - 3
    pd.testing.assert_frame_equal(first, again)
    # another grid or other fixed inputs are other keys
    fe3 = FakeFE()
    emulator(fe3, cache_dir=tmp_path, fixed={"fidelity": "fine"}).predict(table, {}, {})
    assert len(fe3.calls) == 12


def test_known_friction_is_one_node_and_modal_rows_use_the_component_modes():
    fe = FakeFE()
    em = emulator(fe)
    table = pd.DataFrame({"glass": ["wet", None], "speed_rad_s": [1.8, np.nan],
                          "arm_force_n": [10.0, np.nan], "friction_coefficient": [0.7, np.nan],
                          "kind": ["chatter_peak", "modal_test"],
                          "component": [None, "rubber_blade"], "mode": [np.nan, 2]})
    p = em.predict(table, {"friction_wet": 0.2}, {"stiff": 0.4})
    assert {json.loads(c)["friction_coefficient"] for c in fe.calls} == {0.7}
    assert p["frequency_hz"].iloc[1] == 150.0
    f, r = fake_modes(fe_point({"arm_force_n": 10.0, "speed_rad_s": 1.8, "glass": "wet"},
                               0.7, {"stiff": 0.4}))
    assert p["instability_index"].iloc[0] == pytest.approx(max(r), abs=0.05)


def test_modes_are_tracked_when_they_cross_and_when_one_disappears():
    def evaluate(p):
        mu = p["friction_coefficient"]
        f = [20.0 + 10.0 * mu, 25.0]  # the first mode crosses the second at mu = 0.5
        r = [-1.0 + 2.0 * mu, -3.0]
        if mu > 0.9:  # a mode leaves the band
            f, r = f[:1], r[:1]
        return {"instability_index": max(r), "mode_frequencies_hz": sorted(f),
                "mode_real_parts": [x for _, x in sorted(zip(f, r, strict=True))],
                "unstable_frequencies_hz": [], "dominant_frequency_hz": None,
                "least_stable_frequency_hz": None}

    em = FEEmulator(evaluate, calibration_parameters={"friction_dry": (0.0, 1.0, 0.5)},
                    n_friction=6)
    table = pd.DataFrame({"glass": ["dry"], "speed_rad_s": [1.8], "arm_force_n": [10.0],
                          "friction_coefficient": [np.nan], "kind": ["operating"]})
    p = em.predict(table, {"friction_dry": 0.7}, {})
    assert p["instability_index"].iloc[0] == pytest.approx(-1.0 + 1.4)
    assert p["dominant_frequency_hz"].iloc[0] == pytest.approx(27.0)
    # between the last two nodes the 25 Hz mode is missing at one end: absent inside
    p = em.predict(table, {"friction_dry": 0.95}, {})
    assert p["mode_frequencies_hz"].iloc[0] == (pytest.approx(29.5),)


def test_emulator_reconciles_data_from_the_direct_evaluator_and_names_the_effect():
    fe = FakeFE()
    direct = EvaluatorModel(fe, effects=EFFECTS, component_modes=component_modes)
    conditions = pd.DataFrame(
        [{"design": "baseline", "glass": g, "speed_rad_s": v, "arm_force_n": f,
          "kind": "operating"} for g in ("dry", "wet") for v in (1.0, 2.8) for f in (7.0, 12.0)]
        + [{"design": "baseline", "kind": "modal_test", "component": "rubber_blade", "mode": 1}])
    data = synthesize(direct, conditions, {"stiff": 0.6},
                      params={"friction_dry": 1.1, "friction_wet": 0.7}, noise_hz=0.1, seed=1)
    em = emulator(fe, n_friction=5, n_strength=4)
    result = reconcile(data, em, options=ReconcileOptions(seed=0))
    assert result["verdict"] == "named" and result["effect"] == "stiff"
    assert result["timings_s"]["n_fe_runs"] == em.stats()["n_fe_runs"] > 0
    # the time split adds up, FE runs outside the predictions (build, refinement, direct)
    # counted in "fe", not subtracted from the interpolation
    t = result["timings_s"]
    assert min(t["fe"], t["interpolation"], t["statistics"]) >= 0.0
    assert t["fe"] + t["interpolation"] + t["statistics"] == pytest.approx(t["total"])
    # the final fit is confirmed by the direct evaluator, and gap_after is the direct one
    confirmation = result["confirmation"]
    assert confirmation["confirmed"] and result["gap_after"]["source"] == "direct"
    assert em.stats()["n_direct_runs"] > 0
    assert result["gap_after"]["heldout_deviance_per_n"] < 0.5 * result["gap_before"][
        "heldout_deviance_per_n"]


@pytest.mark.parametrize("kw", [{"n_friction": 2}, {"n_friction": 10}, {"n_strength": 2},
                                {"n_strength": 2.5}])
def test_grid_sizes_out_of_range_are_refused(kw):
    with pytest.raises(InvalidParameter, match="expected an integer"):
        emulator(**kw)


def test_a_failing_evaluation_names_the_point():
    from chatter import StudyError

    def evaluate(p):
        raise ValueError("singular pencil")

    em = FEEmulator(evaluate)
    with pytest.raises(StudyError, match="singular pencil"):
        em.predict(rows(), {}, {})


@pytest.mark.slow
def test_fe_emulator_against_direct_fe_off_grid(tmp_path):
    """Real FE (coarse, 12 runs, a few minutes): the emulator at a grid node is the FE record;
    at an off-grid friction and strength it is compared with direct FE in the chatter band
    (the errors are printed; docs/reconcile.md quotes them): the mode frequencies within
    3 Hz; the instability index within the emulator's own error estimate, and within 5 1/s
    where the direct record is a steady sliding state (trusted: where it is not, there is no
    steady-sliding truth to be close to, and the grid's untrusted nodes are left out)."""
    from fem import evaluate
    from studies.reconcile.emulator import (
        FE_CHATTER_BAND_HZ,
        FE_FIXED,
        band_summary,
        untrusted_reason,
    )
    from studies.reconcile.fe_model import fem_effect_specs

    specs = fem_effect_specs()
    em = FEEmulator(evaluate, effects={"stribeck": specs["stribeck"]}, fixed=FE_FIXED,
                    n_friction=3, n_strength=3, cache_dir=tmp_path, evaluator_id="fem.evaluate",
                    band_hz=FE_CHATTER_BAND_HZ)
    cond = {"glass": "wet", "speed_rad_s": 1.8, "arm_force_n": 10.0, "neck_width_mm": 1.0,
            "neck_height_mm": 1.0, "shoulder_edge_mm": 0.0}
    table = pd.DataFrame([{**cond, "friction_coefficient": np.nan, "kind": "operating"}])
    node = em.predict(table, {"friction_wet": 0.525}, {})  # the middle node: the FE record
    rec = evaluate({**FE_FIXED, **cond, "friction_coefficient": 0.525})
    want = band_summary(rec["mode_frequencies_hz"], rec["mode_real_parts"], FE_CHATTER_BAND_HZ)
    assert node["instability_index"].iloc[0] == want[1]
    assert node["mode_frequencies_hz"].iloc[0] == want[3]
    for mu, s in ((0.4, 0.4), (0.7, 0.4)):
        got = em.predict(table, {"friction_wet": mu}, {"stribeck": s})
        rec = evaluate({**FE_FIXED, **cond, "friction_coefficient": mu,
                        "effects": {"stribeck": s}})
        _, index, _, f_true, _ = band_summary(rec["mode_frequencies_hz"],
                                              rec["mode_real_parts"], FE_CHATTER_BAND_HZ)
        f_em = np.array(got["mode_frequencies_hz"].iloc[0])
        errs = [float(np.min(np.abs(f_em - f))) for f in f_true]
        err_rate = abs(got["instability_index"].iloc[0] - index)
        est = got["instability_error_per_s"].iloc[0]
        trusted = untrusted_reason(rec) is None
        print(f"emulator vs FE at mu={mu}, stribeck={s}: |df| per mode "
              f"{[round(e, 3) for e in errs]} Hz at {[round(f, 1) for f in f_true]} Hz, "
              f"|d instability| {err_rate:.3f} 1/s (FE {index:.2f}, emulator's own error "
              f"{est:.1f} 1/s; direct record {'trusted' if trusted else untrusted_reason(rec)})")
        assert max(errs) < 3.0
        # the emulator's own error estimate covers its miss (a left-out node widens it)
        assert err_rate <= est
        if trusted:  # a steady sliding state: the emulator must be close to it
            assert err_rate < 5.0
    # the divergent grid nodes were left out, and their lone roots are carried nowhere
    assert all("statically unstable" in n["reason"] or "not converged" in n["reason"]
               for n in em.untrusted_nodes())


# --------------------------------------------------------------------------------------------
# tracking by shape, the error estimate, refinement, direct runs, progress


def crossing_record(p, signatures=True):
    """Two modes whose frequencies cross at mu = 0.5 (linear in mu, so that PCHIP along a
    correctly tracked mode is exact); mode A unstable, mode B stable; shapes orthogonal."""
    mu = p["friction_coefficient"]
    modes = [(30.0 + 20.0 * mu, 3.0, [1.0, 0.1 * mu, 0.0]),   # A
             (50.0 - 20.0 * mu, -2.0, [0.0, 1.0, 0.2])]       # B
    modes.sort()
    rec = {"instability_index": 3.0, "mode_frequencies_hz": [m[0] for m in modes],
           "mode_real_parts": [m[1] for m in modes], "unstable_frequencies_hz": [],
           "dominant_frequency_hz": None, "least_stable_frequency_hz": None}
    if signatures:
        rec["mode_signatures"] = [[m[2], [0.0, 0.0, 0.0]] for m in modes]
    return rec


def test_modes_are_tracked_by_shape_across_a_crossing_between_two_nodes():
    table = pd.DataFrame({"glass": ["wet"], "speed_rad_s": [1.8], "arm_force_n": [10.0],
                          "friction_coefficient": [np.nan], "kind": ["operating"]})
    mu = 0.3  # between the nodes 0.05 and 0.525: mode A at 36 Hz, unstable (+3 1/s)
    by_shape = FEEmulator(crossing_record, n_friction=3).predict(table, {"friction_wet": mu}, {})
    f = np.array(by_shape["mode_frequencies_hz"].iloc[0])
    r = np.array(by_shape["mode_real_parts"].iloc[0])
    assert f == pytest.approx([36.0, 44.0], abs=1e-9)
    assert r == pytest.approx([3.0, -2.0], abs=1e-9)
    assert by_shape["unstable_frequencies_hz"].iloc[0] == (pytest.approx(36.0),)
    # by nearest eigenvalue the two swap at the crossing (31 -> 39.5 Hz is nearer than
    # 31 -> 40.5 Hz): the unstable mode's growth rate is interpolated towards the stable one's
    by_value = FEEmulator(lambda p: crossing_record(p, signatures=False), n_friction=3)
    r_value = np.array(by_value.predict(table, {"friction_wet": mu}, {})[
        "mode_real_parts"].iloc[0])
    assert np.max(r_value) < 2.5


def smooth_record(p):
    """One mode, curved in friction and in strength (so a coarse grid has a visible error)."""
    mu = p["friction_coefficient"]
    s = p.get("effects", {}).get("stiff", 0.0)
    f = 40.0 + 6.0 * math.sin(3.0 * mu) + 3.0 * s**2 * (1 + mu)
    r = 4.0 * math.cos(2.0 * mu) - 3.0 + 2.0 * s
    return {"instability_index": r, "mode_frequencies_hz": [f], "mode_real_parts": [r],
            "unstable_frequencies_hz": [f] if r > 0 else [], "dominant_frequency_hz": None,
            "least_stable_frequency_hz": f}


def test_the_error_estimate_is_zero_at_nodes_and_bounds_the_actual_error_between_them():
    em = FEEmulator(smooth_record, effects={"stiff": EFFECTS["stiff"]}, n_friction=4,
                    n_strength=3)
    table = pd.DataFrame({"glass": ["wet"], "speed_rad_s": [1.8], "arm_force_n": [10.0],
                          "friction_coefficient": [np.nan], "kind": ["operating"]})
    at_node = em.predict(table, {"friction_wet": float(np.linspace(0.05, 1.0, 4)[1])},
                         {"stiff": 0.5})
    assert at_node["mode_frequency_errors_hz"].iloc[0] == (0.0,)
    for mu in (0.12, 0.3, 0.45, 0.66, 0.9):
        for s in (0.0, 0.2, 0.7):
            p = em.predict(table, {"friction_wet": mu}, {"stiff": s})
            want = smooth_record({"friction_coefficient": mu, "effects": {"stiff": s}})
            err_f = abs(p["mode_frequencies_hz"].iloc[0][0] - want["mode_frequencies_hz"][0])
            err_r = abs(p["mode_real_parts"].iloc[0][0] - want["mode_real_parts"][0])
            assert err_f <= p["mode_frequency_errors_hz"].iloc[0][0] + 1e-9
            assert err_r <= p["mode_real_part_errors_per_s"].iloc[0][0] + 1e-9
            assert p["instability_error_per_s"].iloc[0] == p["mode_real_part_errors_per_s"].iloc[
                0][0]


def _refinement_case():
    """One wet operating row, its table, and a fit (``params``, ``strengths``) off the grid."""
    row = {"glass": "wet", "speed_rad_s": 1.8, "arm_force_n": 10.0,
           "friction_coefficient": np.nan, "kind": "operating"}

    class Fit:
        params = {"friction_wet": 0.4}
        strengths = {"stiff": 0.3}

    return row, pd.DataFrame([row]), Fit


def test_refinement_bisects_where_the_fit_is_and_shrinks_the_error_there():
    fe_calls = []

    def evaluate(p):
        fe_calls.append(p)
        return smooth_record(p)

    em = FEEmulator(evaluate, effects={"stiff": EFFECTS["stiff"]}, n_friction=3,
                    n_strength=3, tolerance_hz=0.01, tolerance_per_s=0.02,
                    max_friction_nodes=9, max_strength_nodes=5)
    row, table, Fit = _refinement_case()
    em.predict(table, Fit.params, Fit.strengths)
    before = em.error_at(row, Fit.params, Fit.strengths)
    grid_before = em.grid(row)
    n0 = len(fe_calls)
    made = em.refine(table, [Fit])
    assert made == len(fe_calls) - n0 > 0
    grid = em.grid(row)
    assert len(grid["friction"]) > len(grid_before["friction"])
    assert len(grid["effects"]["stiff"]["strength"]) > 3
    after = em.error_at(row, Fit.params, Fit.strengths)
    assert sum(v[0] for v in after.values()) < sum(v[0] for v in before.values())
    for _ in range(6):  # until the tolerance or the node limits stop it
        if em.refine(table, [Fit]) == 0:
            break
    assert em.refine(table, [Fit]) == 0
    grid = em.grid(row)
    assert len(grid["friction"]) <= 9 and len(grid["effects"]["stiff"]["strength"]) <= 5
    want = smooth_record({"friction_coefficient": 0.4, "effects": {"stiff": 0.3}})
    got = em.predict(table, Fit.params, Fit.strengths)
    assert abs(got["mode_frequencies_hz"].iloc[0][0] - want["mode_frequencies_hz"][0]) < 0.05
    # nothing to do where the estimate is below the tolerance
    loose = FEEmulator(evaluate, effects={"stiff": EFFECTS["stiff"]}, n_friction=3,
                       n_strength=3, tolerance_hz=100.0, tolerance_per_s=100.0)
    loose.predict(table, Fit.params, Fit.strengths)
    assert loose.refine(table, [Fit]) == 0


def test_direct_predictions_are_the_evaluator_at_the_point_and_cached(tmp_path):
    fe = FakeFE()
    em = emulator(fe, cache_dir=tmp_path)
    table = rows()
    p = em.direct_predict(table, {"friction_wet": 0.37, "friction_dry": 0.8}, {"stiff": 0.25})
    for i, row in table.iterrows():
        mu = 0.37 if row["glass"] == "wet" else 0.8
        f, r = fake_modes(fe_point(row, mu, {"stiff": 0.25}))
        assert p["mode_frequencies_hz"].iloc[i] == tuple(sorted(f))
        assert p["instability_index"].iloc[i] == max(r)
    n = len(fe.calls)
    assert n == 3 and em.stats()["n_direct_runs"] == 3
    em.direct_predict(table, {"friction_wet": 0.37, "friction_dry": 0.8}, {"stiff": 0.25})
    assert len(fe.calls) == n
    fe2 = FakeFE()  # a new emulator reads them from the disk cache
    emulator(fe2, cache_dir=tmp_path).direct_predict(
        table, {"friction_wet": 0.37, "friction_dry": 0.8}, {"stiff": 0.25})
    assert fe2.calls == []


def test_fe_progress_is_written_to_stderr(capsys):
    em = emulator(progress=True)
    em.predict(rows(), {}, {})
    err = capsys.readouterr().err
    assert "FE records (grid): 12/12" in err and "ETA" in err
    quiet = emulator()
    quiet.predict(rows(), {}, {})
    assert capsys.readouterr().err == ""


def test_the_signatures_share_coordinates_across_preloads():
    """The rigid section fields, the frame and the glass: the same degrees of freedom and
    the same mass at two frictions (so that the MAC of two nodes' shapes is meaningful)."""
    from fem.pipeline import build_wiper, split_parameters
    from studies.reconcile.fe_signatures import signature_dofs

    out = []
    for mu in (0.3, 1.0):
        design, op, fidelity, _ = split_parameters({"fidelity": "coarse", "glass": "wet",
                                                    "friction_coefficient": mu})
        model = build_wiper(design, op, fidelity, reuse_preload=True)
        dofs, weight = signature_dofs(model)
        out.append((dofs, weight, model.blade.basis.Phi[:, :6]))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    np.testing.assert_allclose(out[0][2], out[1][2], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["sin", "exp", "sqrt", "quadratic", "tanh"])
@pytest.mark.parametrize("n", [3, 4, 5, 9, 17])
def test_the_interval_error_estimate_bounds_pchip_on_smooth_functions(name, n):
    """Verification of the estimator: leave-one-node-out errors, scaled, times 4u(1-u),
    against the actual error of PCHIP through the nodes (scipy's, the reference)."""
    from scipy.interpolate import PchipInterpolator

    from studies.reconcile.emulator import interval_errors

    f = {"sin": lambda x: np.sin(3 * x) + x**2, "exp": lambda x: np.exp(2 * x),
         "sqrt": lambda x: np.sqrt(x + 0.1), "quadratic": lambda x: (x - 0.3) ** 2,
         "tanh": lambda x: np.tanh(8 * (x - 0.5))}[name]
    x = np.linspace(0.0, 1.0, n)
    est = interval_errors(x, f(x))
    exact = PchipInterpolator(x, f(x))
    for k in range(n - 1):
        u = np.linspace(0.0, 1.0, 41)[1:-1]
        t = x[k] + u * (x[k + 1] - x[k])
        actual = np.abs(exact(t) - f(t))
        if n == 3 and name == "tanh":  # odd about the middle node: its LOO error is 0
            assert est[k] == 0.0
            continue
        assert np.all(actual <= 4 * u * (1 - u) * est[k] + 1e-12)


def curved_change_record(p):
    """One mode whose effect change is curved in friction and in strength, so that one
    refinement pass bisects the effect's friction and strength axes together."""
    mu = p["friction_coefficient"]
    s = p.get("effects", {}).get("stiff", 0.0)
    f = 40.0 + 6.0 * math.sin(3.0 * mu) + 3.0 * s**2 * (1 + math.sin(3.0 * mu))
    r = 4.0 * math.cos(2.0 * mu) - 3.0 + 2.0 * s * math.cos(2.0 * mu)
    return {"instability_index": r, "mode_frequencies_hz": [f], "mode_real_parts": [r],
            "unstable_frequencies_hz": [f] if r > 0 else [], "dominant_frequency_hz": None,
            "least_stable_frequency_hz": f}


def test_one_pass_refining_friction_and_strength_of_an_effect_runs_their_crossing():
    """A new friction node and a new strength node of the same effect in one pass: the record
    at their crossing is run too (it was missing: a KeyError on the reference data)."""
    calls = []

    def evaluate(p):
        calls.append(p)
        return curved_change_record(p)

    em = FEEmulator(evaluate, effects={"stiff": EFFECTS["stiff"]}, n_friction=3,
                    n_strength=3, tolerance_hz=1e-4, tolerance_per_s=1e-4,
                    max_friction_nodes=9, max_strength_nodes=5)
    row, table, Fit = _refinement_case()
    em.predict(table, Fit.params, Fit.strengths)
    before = em.grid(row)["effects"]["stiff"]
    n0 = len(calls)
    made = em.refine(table, [Fit])
    after = em.grid(row)["effects"]["stiff"]
    new_mu = sorted(set(after["friction"]) - set(before["friction"]))
    new_s = sorted(set(after["strength"]) - set(before["strength"]))
    assert new_mu and new_s  # both axes of the effect in the same pass
    keys = {(round(c["friction_coefficient"], 12), c.get("effects", {}).get("stiff", 0.0))
            for c in calls}
    assert all((round(m, 12), v) in keys for m in new_mu for v in new_s)
    assert made == len(calls) - n0 == len(keys) - n0  # each record run once
    want = curved_change_record({"friction_coefficient": new_mu[0],
                                 "effects": {"stiff": new_s[0]}})
    got = em.predict(table, {"friction_wet": new_mu[0]}, {"stiff": new_s[0]})
    assert got["mode_frequencies_hz"].iloc[0][0] == pytest.approx(
        want["mode_frequencies_hz"][0], abs=1e-12)


# --------------------------------------------------------------------------------------------
# untrusted grid nodes and one-ended tracks


def _line_record(mu, diverging=False, extra=()):
    """One mode linear in friction (so interpolation across two nodes is exact); a diverging
    record (steady sliding statically unstable) adds a lone 10 Hz root growing at 3000 1/s
    and moves the regular mode's growth rate by +50 1/s."""
    modes = [(30.0 + 10.0 * mu, -2.0 + 20.0 * mu + (50.0 if diverging else 0.0)), *extra]
    if diverging:
        modes.append((10.0, 3000.0))
    modes.sort()
    return {"instability_index": max(r for _, r in modes),
            "mode_frequencies_hz": [f for f, _ in modes], "mode_real_parts": [r for _, r in modes],
            "unstable_frequencies_hz": [], "dominant_frequency_hz": None,
            "least_stable_frequency_hz": None, "converged": True,
            "steady_sliding_stable": not diverging,
            "max_real_root": 1.0e4 if diverging else -3.0e3}


_DRY = pd.DataFrame({"glass": ["dry"], "speed_rad_s": [1.8], "arm_force_n": [10.0],
                     "friction_coefficient": [np.nan], "kind": ["operating"]})


def test_a_divergent_node_between_two_trusted_ones_is_not_interpolated_through():
    em = FEEmulator(lambda p: _line_record(p["friction_coefficient"],
                                           diverging=p["friction_coefficient"] == 0.5),
                    calibration_parameters={"friction_dry": (0.0, 1.0, 0.5)}, n_friction=3)
    for mu in (0.3, 0.5):  # beside the divergent node and on it
        p = em.predict(_DRY, {"friction_dry": mu}, {})
        assert p["mode_frequencies_hz"].iloc[0] == (pytest.approx(30.0 + 10.0 * mu),)
        assert p["instability_index"].iloc[0] == pytest.approx(-2.0 + 20.0 * mu)
        # the left-out node's record (+50 1/s) bounds the error across the wider interval
        assert p["instability_error_per_s"].iloc[0] >= 1.5 * 50.0 * 4 * mu * (1 - mu) - 1e-9
    (node,) = em.grid(_DRY.iloc[0].to_dict())["untrusted"]
    assert node["friction"] == 0.5 and node["effect"] is None
    assert "statically unstable" in node["reason"] and "1e+04" in node["reason"]
    assert em.untrusted_nodes()[0]["glass"] == "dry"
    assert em.stats()["n_untrusted_nodes"] == 1 and em.stats()["n_unbracketed_predictions"] == 0


def test_a_query_no_trusted_node_brackets_has_an_infinite_error():
    em = FEEmulator(lambda p: _line_record(p["friction_coefficient"],
                                           diverging=p["friction_coefficient"] == 1.0),
                    calibration_parameters={"friction_dry": (0.0, 1.0, 0.5)}, n_friction=3)
    inside = em.predict(_DRY, {"friction_dry": 0.3}, {})
    assert np.isfinite(inside["instability_error_per_s"].iloc[0])
    beyond = em.predict(_DRY, {"friction_dry": 0.8}, {})  # between 0.5 and the divergent 1.0
    assert beyond["instability_error_per_s"].iloc[0] == np.inf
    assert beyond["mode_frequency_errors_hz"].iloc[0] == (np.inf,)
    assert 10.0 not in beyond["mode_frequencies_hz"].iloc[0]
    assert em.stats()["n_unbracketed_predictions"] == 1


def test_an_untrusted_effect_node_is_interpolated_across_along_friction():
    def evaluate(p):
        mu, s = p["friction_coefficient"], p.get("effects", {}).get("stiff", 0.0)
        rec = _line_record(mu + 0.2 * s, diverging=(mu == 0.5 and s == 1.0))
        return rec

    em = FEEmulator(evaluate, effects={"stiff": EFFECTS["stiff"]},
                    calibration_parameters={"friction_dry": (0.0, 1.0, 0.5)}, n_friction=3,
                    n_strength=3)
    p = em.predict(_DRY, {"friction_dry": 0.5}, {"stiff": 0.8})
    assert max(p["mode_real_parts"].iloc[0]) < 100.0  # the lone 3000 1/s root is not carried
    assert p["mode_frequencies_hz"].iloc[0] == (pytest.approx(30.0 + 10.0 * (0.5 + 0.16),
                                                              abs=0.05),)
    (node,) = em.grid(_DRY.iloc[0].to_dict())["untrusted"]
    assert (node["friction"], node["effect"], node["strength"]) == (0.5, "stiff", 1.0)


def test_a_track_seen_at_one_end_only_carries_its_own_real_part_and_offset_as_error():
    def evaluate(p):
        mu = p["friction_coefficient"]
        return _line_record(mu, extra=[(25.0, 40.0)] if mu <= 0.9 else [])

    em = FEEmulator(evaluate, calibration_parameters={"friction_dry": (0.0, 1.0, 0.5)},
                    n_friction=6)
    p = em.predict(_DRY, {"friction_dry": 0.85}, {})  # nodes 0.8 (has it) and 1.0 (not)
    f = np.array(p["mode_frequencies_hz"].iloc[0])
    i = int(np.argmin(np.abs(f - 25.0)))
    assert f[i] == 25.0 and p["mode_real_parts"].iloc[0][i] == 40.0
    assert p["mode_real_part_errors_per_s"].iloc[0][i] == pytest.approx(40.0)  # its own size
    # its offset to the nearest mode at the other end (30 + 10 = 40 Hz at mu = 1: 15 Hz),
    # capped by the tracking gate max(5 Hz, 50 % of 25 Hz)
    assert p["mode_frequency_errors_hz"].iloc[0][i] == pytest.approx(12.5)
    assert p["instability_error_per_s"].iloc[0] == pytest.approx(40.0)


def test_the_reconcile_report_lists_the_grid_records_left_out():
    from studies.reconcile.report import render_markdown

    def evaluate(p):
        rec = fake_record(p)
        if p["glass"] == "wet" and p.get("effects", {}).get("stiff") == 1.0:
            rec.update(steady_sliding_stable=False, max_real_root=2.0e4)
        return rec

    conditions = pd.DataFrame(
        [{"design": "baseline", "glass": g, "speed_rad_s": 1.8, "arm_force_n": 10.0,
          "kind": "operating"} for g in ("dry", "wet")])
    data = synthesize(EvaluatorModel(FakeFE(), effects=EFFECTS), conditions, {},
                      params={"friction_dry": 1.1, "friction_wet": 0.7}, noise_hz=0.1, seed=1)
    em = emulator(evaluate, n_friction=3, n_strength=3)
    result = reconcile(data, em, options=ReconcileOptions(seed=0, confirm=False,
                                                          max_refine_passes=0))
    left_out = result["untrusted_nodes"]
    assert left_out and all(n["glass"] == "wet" and n["effect"] == "stiff"
                            and n["strength"] == 1.0 for n in left_out)
    assert "statically unstable" in left_out[0]["reason"]
    assert f"{len(left_out)} FE grid records left out" in render_markdown(result)
