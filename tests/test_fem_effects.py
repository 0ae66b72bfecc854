"""The effect library (fem/effects.py): validation, strength 0 = base model, directions.

Operator-level checks on one coarse preload (cheap and exact); CEA-level checks of the
directions are few in the default run (one shared preload) and the rest are marked slow.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from chatter import InvalidParameter
from fem import effects as fx
from fem.assembly import ContactTerms, assemble
from fem.blade import gauss_stations
from fem.pipeline import build_wiper, evaluate, split_parameters

COARSE = {"fidelity": "coarse", "reuse_preload": True}


@pytest.fixture(scope="module")
def base():
    d, op, fid, _ = split_parameters({"fidelity": "coarse"})
    return build_wiper(d, op, fid, reuse_preload=True)


def _assemble(model, law):
    return _assemble_at(model, model.operating, law)


def _contact(model):
    from fem.assembly import ContactLine

    p = model.preload
    return ContactLine(p.contact_dofs_z, p.contact_dofs_y, p.contact_stiffness_n_m2,
                       p.contact_force_n_m)


def _rel(a: sp.spmatrix, b: sp.spmatrix) -> float:
    return float(abs(a - b).max() / abs(b).max())


def _law(model, **strengths):
    return fx.contact_law(fx.Effects(**strengths), model.operating, model.blade.smesh,
                          model.preload)


# ------------------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    ("effects", "match"),
    [
        ({"snow": 0.1}, r"unknown effect 'snow'.*water_film \(0 to 0\.9\)"),
        ({"water_film": 1.2}, r"effects\.water_film: accepted range is 0 to 0\.9"),
        ({"stribeck": -0.1}, r"effects\.stribeck: accepted range is 0 to 1\.5"),
        ({"rubber_temperature": float("nan")}, r"effects\.rubber_temperature"),
        ({"viscoelastic": "a lot"}, r"effects\.viscoelastic: expected a number"),
    ],
)
def test_bad_effects_are_refused_in_one_line(effects, match):
    with pytest.raises(InvalidParameter, match=match) as info:
        split_parameters({"effects": effects})
    assert "\n" not in str(info.value)


def test_flat_effect_keys_and_their_agreement_with_the_mapping():
    from fem.pipeline import resolve_effects

    assert resolve_effects({"effect_stribeck": 0.4}).stribeck == 0.4
    assert resolve_effects({"effects": {"stribeck": 0.4}, "effect_stribeck": 0.4}).active == {
        "stribeck": 0.4}
    with pytest.raises(InvalidParameter, match="effect_stribeck: .* disagrees"):
        resolve_effects({"effects": {"stribeck": 0.4}, "effect_stribeck": 0.5})
    with pytest.raises(InvalidParameter,
                       match=r"effects\.curved_glass: accepted range is 0 to 1, got 5"):
        split_parameters({"effect_curved_glass": 5.0})
    ranges = evaluate.parameter_ranges
    assert ranges["effect_water_film"] == (0.0, 0.9)
    assert set(fx.LIBRARY) == {k[len("effect_"):] for k in ranges if k.startswith("effect_")}


# ------------------------------------------------------------------------ strength 0 = base


def test_zero_strengths_take_the_base_code_path(base):
    zero = fx.check_effects({name: 0.0 for name in fx.LIBRARY})
    op = base.operating
    assert not zero and zero.active == {}
    assert fx.contact_law(zero, op, base.blade.smesh, base.preload) is None
    assert fx.preload_friction(zero, op) == op.friction_coefficient
    assert fx.rubber_modulus_scale(zero, op) == 1.0
    m = build_wiper(base.design, op, "coarse", effects=zero, reuse_preload=True)
    assert m.frequency_dependence is None
    for name in ("K_sym", "K_friction", "C", "M"):
        assert abs(getattr(m.assembly, name) - getattr(base.assembly, name)).max() == 0.0


def test_the_contact_law_path_reproduces_the_base_terms(base):
    """A law returning the base per-point values gives the base operators to round-off."""
    op = base.operating

    def identity(*, x_m, w_m, k, N, speed_m_s, n_points):
        n = len(x_m)
        return ContactTerms(k, N, np.full(n, op.friction_coefficient),
                            np.full(n, op.friction_slope_s_m), np.zeros(n))

    A = _assemble(base, identity)
    for name in ("K_sym", "K_friction", "C"):
        assert _rel(getattr(A, name), getattr(base.assembly, name)) < 1e-12


@pytest.mark.parametrize("name", ["water_film", "stribeck", "curved_glass"])
def test_contact_effects_are_continuous_at_zero(base, name):
    """Nested: a strength of 1e-6 of the range moves the operators by a tiny amount."""
    s = 1e-6 * fx.LIBRARY[name].max_strength
    A = _assemble(base, _law(base, **{name: s}))
    for op_name in ("K_sym", "K_friction", "C"):
        assert _rel(getattr(A, op_name), getattr(base.assembly, op_name)) < 1e-3


# ------------------------------------------------------------------------------- directions


def test_water_film_lowers_friction_adds_squeeze_damping_and_compliance(base):
    phi = 0.5
    A = _assemble(base, _law(base, water_film=phi))
    B = base.assembly
    gap = B.contact_rows[: B.contact_rows.shape[0] // 3]
    # friction stiffness scales with (1 - phi) mu and with the softer contact: lower
    assert sp.linalg.norm(A.K_friction) < (1 - phi) * sp.linalg.norm(B.K_friction) * 1.0001
    # normal contact stiffness: (1 - phi) k + film in series on the wetted share: lower
    kn = lambda X: float((gap @ X @ gap.T).diagonal().sum())  # noqa: E731
    assert (1 - phi) * kn(B.K_sym) * 0.99 < kn(A.K_sym) < kn(B.K_sym)
    # squeeze film: a positive normal viscous term at the contact rows
    assert kn(A.C) > kn(B.C) * 1.001
    # preload friction: the asperities carry (1 - phi) of the load
    assert fx.preload_friction(fx.Effects(water_film=phi), base.operating) == pytest.approx(
        (1 - phi) * base.operating.friction_coefficient)


def test_water_film_does_nothing_on_dry_glass(base):
    d, dry, _, _ = split_parameters({"glass": "dry"})
    eff = fx.Effects(water_film=0.7)
    assert fx.contact_law(eff, dry, base.blade.smesh, base.preload) is None
    assert fx.preload_friction(eff, dry) == dry.friction_coefficient


def test_film_thickness_and_squeeze_damping_follow_the_slider_law():
    """h = b sqrt(6 K eta V / (phi q)); the squeeze damping eta b^3/h^3 is independent of b."""
    h1 = fx.film_thickness_m(0.5, 16.7, 0.9, 20e-6)
    h2 = fx.film_thickness_m(0.5, 16.7, 3.6, 20e-6)
    assert h2 == pytest.approx(2 * h1)  # sqrt(4)
    assert 1e-8 < h1 < 1e-6  # tens of nanometres: mixed lubrication, as the share says
    c = [fx.WATER_VISCOSITY_PA_S * b**3 / fx.film_thickness_m(0.5, 16.7, 0.9, b) ** 3
         for b in (10e-6, 40e-6)]
    assert c[0] == pytest.approx(c[1])


def test_stribeck_adds_negative_slope_damping_more_at_low_speed(base):
    B = base.assembly
    n_rows = B.contact_rows.shape[0] // 3
    Gt = B.contact_rows[n_rows: 2 * n_rows]
    tang = lambda X: float((Gt @ X @ Gt.T).diagonal().sum())  # noqa: E731
    added = {}
    for speed in (0.9, 3.6):
        _, op, _, _ = split_parameters({"speed_rad_s": speed})
        law = fx.contact_law(fx.Effects(stribeck=0.5), op, base.blade.smesh, base.preload)
        A = _assemble_at(base, op, law)
        A0 = _assemble_at(base, op, None)
        added[speed] = tang(A.C) - tang(A0.C)
    assert added[0.9] < 0 and added[3.6] < 0  # negative damping on the sliding direction
    assert added[0.9] < 2 * added[3.6]  # and much more of it at low speed


def _assemble_at(model, op, law):
    return assemble(
        model.blade, model.tree, model.screen, _contact(model),
        friction_coefficient=op.friction_coefficient, sliding_sign=-op.stroke,
        speed_rad_s=op.speed_rad_s, friction_slope_s_m=op.friction_slope_s_m,
        transverse_damping=op.transverse_damping, contact_law=law,
    )


def test_viscoelastic_rubber_raises_every_undamped_frequency(base):
    """K + (s - 1) R with R >= 0: by Rayleigh's monotonicity every frequency rises."""
    A = base.assembly
    R = fx.rubber_stiffness(base.blade, base.preload, A.n_dofs, A.slices["blade"])
    assert abs(R - R.T).max() == 0.0
    # positive semi-definite: built from the material part of the tangent, PSD at every
    # rubber quadrature point (the initial-stress part, which is not, stays in K0)
    from fem.preload import material_tangent
    from fem.section_mesh import STEEL

    At = material_tangent(base.blade.smesh, base.preload)[base.blade.smesh.material != STEEL]
    lam = np.linalg.eigvalsh(0.5 * (At + np.swapaxes(At, -1, -2)))
    assert lam.min() > -1e-9 * lam.max()
    fd = fx.FrequencyDependence(R=R, exponent=fx.viscoelastic_exponent(0.2))
    s = fd.storage_factor(100.0)
    assert s == pytest.approx(1.2**2)  # two decades above 1 Hz
    assert fd.coefficient(0.5) == complex(0.0, math.tan(fd.exponent * math.pi / 2))
    sigma = -(2 * math.pi * 5) ** 2
    f0 = eigsh(A.K_sym.tocsc(), k=10, M=A.M.tocsc(), sigma=sigma, return_eigenvectors=False,
               v0=np.ones(A.n_dofs))
    f1 = eigsh((A.K_sym + (s - 1) * R).tocsc(), k=10, M=A.M.tocsc(), sigma=sigma,
               return_eigenvectors=False, v0=np.ones(A.n_dofs))
    f0, f1 = np.sort(f0), np.sort(f1)
    assert np.all(f1 >= f0 * (1 - 1e-9))
    assert np.max(f1 / f0) > 1.01


def test_material_tangent_is_linear_elasticity_in_the_unloaded_state(base):
    import dataclasses

    from fem.preload import material_tangent
    from fem.section import material_fields, section_basis

    smesh = base.blade.smesh
    unloaded = dataclasses.replace(base.preload, u=np.zeros_like(base.preload.u))
    _, linear = material_fields(smesh, section_basis(smesh))
    assert np.abs(material_tangent(smesh, unloaded) - linear).max() <= 1e-9 * np.abs(
        linear).max()


def test_curved_glass_redistributes_the_contact_load_along_the_blade(base):
    smesh, pre = base.blade.smesh, base.preload
    x, w = gauss_stations(base.blade.line)
    q0 = float(pre.contact_force_n_m.sum())
    flat = fx.station_line_load_n_m(fx.NO_EFFECTS, smesh, pre, x)
    assert np.all(flat == q0)
    lifted = []
    for kappa in (0.1, 0.5):
        q = fx.station_line_load_n_m(fx.Effects(curved_glass=kappa), smesh, pre, x)
        assert (w * q).sum() == pytest.approx(q0 * w.sum(), rel=5e-3)  # equilibrium
        ends = np.abs(x) > 0.29
        assert q[ends].max() < 0.5 * q0  # the ends lift off
        assert q.max() > 1.2 * q0  # the load piles up inboard of them
        assert abs(q[np.argmin(np.abs(x))] - q0) < 0.01 * q0  # the middle conforms
        lifted.append(float(w[q <= 0].sum()))
    assert lifted[1] > lifted[0] > 0
    # at kappa -> 0 the beam model itself gives the uniform load (a rigid translation)
    tiny = fx.curved_glass_line_load(0.0, q0, 0.06, 1e6, x)
    assert np.allclose(tiny, q0, rtol=1e-9)
    # and the assembly's contact forces follow it, the total kept
    law = _law(base, curved_glass=0.5)
    t = law(x_m=np.repeat(x, len(pre.contact_force_n_m)),
            w_m=np.repeat(w, len(pre.contact_force_n_m)),
            k=np.tile(pre.contact_stiffness_n_m2, len(x)), N=np.tile(pre.contact_force_n_m,
                                                                     len(x)),
            speed_m_s=np.full(len(x) * len(pre.contact_force_n_m), 0.9),
            n_points=len(pre.contact_force_n_m))
    assert (np.repeat(w, len(pre.contact_force_n_m)) * t.N).sum() == pytest.approx(
        q0 * w.sum(), rel=1e-12)


def test_rubber_temperature_softens_with_friction_power(base):
    op = base.operating
    scales = [fx.rubber_modulus_scale(fx.Effects(rubber_temperature=t), op)
              for t in (0.0, 10.0, 20.0, 40.0)]
    assert scales[0] == 1.0
    assert scales[0] > scales[1] > scales[2] > scales[3] > 0.7
    _, fast, _, _ = split_parameters({"speed_rad_s": 3.6})
    eff = fx.Effects(rubber_temperature=20.0)
    assert fx.temperature_rise_k(20.0, fast) == pytest.approx(40.0)
    assert fx.rubber_modulus_scale(eff, fast) < fx.rubber_modulus_scale(eff, op)


# ------------------------------------------------------------------- the CEA, end to end


def test_stribeck_makes_the_wiper_more_unstable_and_the_record_lists_unstable_modes(base):
    """Shares the fixture's cached preload: two projections and confirmations only."""
    plain = evaluate(COARSE)
    strib = evaluate({**COARSE, "effects": {"stribeck": 0.5}})
    assert strib["instability_index"] > plain["instability_index"] + 5.0
    for rec in (plain, strib):
        assert rec["unstable_frequencies_hz"] == sorted(rec["unstable_frequencies_hz"])
        assert len(rec["unstable_frequencies_hz"]) == rec["unstable_count"]
        assert rec["dominant_frequency_hz"] in rec["unstable_frequencies_hz"]


@pytest.mark.slow
def test_each_effect_moves_the_cea_in_its_direction():
    plain = evaluate(COARSE)
    wet = evaluate({**COARSE, "effects": {"water_film": 0.5}})
    assert wet["instability_index"] < plain["instability_index"]
    ve = evaluate({**COARSE, "effects": {"viscoelastic": 0.2}})
    f0, f1 = np.array(plain["mode_frequencies_hz"]), np.array(ve["mode_frequencies_hz"])
    near = [f1[np.argmin(np.abs(f1 - f))] for f in f0[(f0 > 20) & (f0 < 100)]]
    assert np.all(np.array(near) >= f0[(f0 > 20) & (f0 < 100)] * 0.999)
    assert np.max(np.array(near) / f0[(f0 > 20) & (f0 < 100)]) > 1.003
    warm = evaluate({**COARSE, "effects": {"rubber_temperature": 30.0}})
    g = np.array(warm["mode_frequencies_hz"])
    assert g[(g > 20) & (g < 100)].min() < f0[(f0 > 20) & (f0 < 100)].min()
    curved = evaluate({**COARSE, "effects": {"curved_glass": 0.5}})
    assert curved["instability_index"] != pytest.approx(plain["instability_index"], rel=1e-3)
