"""The oblique holder, the analysis settings and the consistent contact of the preload.

What is checked, and why it can fail:
- mirror symmetry: the forward stroke with the holder tilted by +a is the return stroke
  with -a, mirrored: the section's preload to rounding (the section is symmetric), the
  assembly's roots to 1e-3 (the glass under the blade is off its centre line and the lever
  channels are open sections, so the assembly is not exactly symmetric: measured 4e-4);
- the contact law of the final preload state is the exact penalty (its consistent stiffness
  is the penalty, not the smoothed law's fraction of it), and the linearisation uses it;
- the shoulder-head contact of the preload is kept as springs in the dynamics;
- the ``lip_face`` emulation ends on its fixed point (the force along the solved state's
  tip-face normal);
- the ``reference`` setting refuses what contradicts it and assembles no damping;
- the physics: a holder leaning back on the forward stroke couples two lateral modes of the
  lever tree in the chatter band, one leaning forward does not.
"""

from __future__ import annotations

import numpy as np
import pytest

import fem
from chatter import InvalidParameter
from fem import layout as L
from fem.blade import blade_section
from fem.operating import OperatingPoint
from fem.parameters import preset
from fem.pipeline import build_wiper, split_parameters
from fem.preload import PENALTY_FACTOR, PENALTY_LENGTH_M, contact_points, solve_preload
from fem.section import section_basis


def _roots(**params):
    res = fem.analyze(fidelity="coarse", setting="reference", **params)
    lam = np.array([complex(m["real_part"], 2 * np.pi * m["frequency_hz"]) for m in res["modes"]])
    return lam[np.argsort(lam.imag, kind="stable")], res


def test_forward_stroke_tilted_one_way_is_the_return_stroke_tilted_the_other():
    fwd, rf = _roots(holder_tilt_deg=-2.0, stroke=1, friction_coefficient=0.9)
    ret, rr = _roots(holder_tilt_deg=2.0, stroke=-1, friction_coefficient=0.9)
    assert rf["attack_angle_deg"] == pytest.approx(-rr["attack_angle_deg"], rel=1e-8)
    assert len(fwd) == len(ret)
    np.testing.assert_allclose(fwd.imag, ret.imag, rtol=1e-3)
    assert np.abs(fwd.real - ret.real).max() < 1e-3 * np.abs(fwd).max()


def test_the_holder_tilt_turns_the_glass_normal_in_the_section_frame():
    op = OperatingPoint(holder_tilt_deg=4.0)
    assert op.glass_tilt_rad == pytest.approx(-np.radians(4.0))
    design, op, fid, _ = split_parameters({"fidelity": "coarse", "holder_tilt_deg": 4.0,
                                           "friction_coefficient": 0.0})
    model = build_wiper(design, op, fid)
    ny, nz = model.preload.glass_normal_yz
    assert np.arctan2(ny, nz) == pytest.approx(-np.radians(4.0), abs=1e-12)
    # frictionless: the lip leans, relative to the glass, only by what the tilted normal
    # force and the holder's lateral hold make it (small), not by the tilt itself
    assert abs(model.preload.attack_angle_deg) < 4.0


@pytest.mark.parametrize("design", ["baseline", "NBM2"])
def test_the_final_contact_state_obeys_the_exact_penalty(design):
    smesh = blade_section(preset(design), "coarse")
    pre = solve_preload(smesh, 10 / L.BLADE_LENGTH_M, 0.9)
    assert pre.converged and pre.exact_contact
    _, tz, _, trib = contact_points(smesh, section_basis(smesh))
    k_node = PENALTY_FACTOR * 7.1e6 / PENALTY_LENGTH_M * trib
    k_of = dict(zip(tz.tolist(), k_node.tolist(), strict=True))
    expected = np.array([k_of[int(d)] for d in pre.contact_dofs_z])
    np.testing.assert_allclose(pre.contact_stiffness_n_m2, expected, rtol=1e-12)
    # the forces carry the line load along the holder's z
    assert pre.contact_force_n_m.sum() == pytest.approx(10 / L.BLADE_LENGTH_M, rel=1e-6)


def test_shoulder_contact_is_kept_in_the_dynamics():
    from fem.preload import preloaded_operators
    from fem.section import assemble_section

    smesh = blade_section(preset("NBM2"), "coarse")  # the narrow neck rolls onto the shoulder
    pre = solve_preload(smesh, 10 / L.BLADE_LENGTH_M, 0.9)
    assert pre.self_contact_force_n_m > 1.0
    sz, hz = pre.self_contact_dofs
    assert len(sz) >= 1
    ops = preloaded_operators(smesh, pre)
    bare = assemble_section(smesh, tangent=pre.tangent)
    D = (ops.K00 - bare.K00).toarray()
    k = pre.self_contact_stiffness_n_m2
    for a, b, ki in zip(sz, hz, k, strict=True):
        assert D[a, a] == pytest.approx(ki, rel=1e-12)
        assert D[a, b] == pytest.approx(-ki, rel=1e-12)
    assert np.count_nonzero(D) == 4 * len(sz)


def test_lip_face_emulation_ends_on_its_fixed_point():
    from fem.preload import tip_face_tilt_rad

    smesh = blade_section(preset("baseline"), "coarse")
    pre = solve_preload(smesh, 10 / L.BLADE_LENGTH_M, 0.9, contact_direction="lip_face")
    assert pre.converged
    face = tip_face_tilt_rad(smesh, pre.u, section_basis(smesh))
    ny, nz = pre.force_direction_yz
    assert np.arctan2(ny, nz) == pytest.approx(face, abs=np.radians(1e-4))
    assert abs(np.degrees(face)) > 3.0  # the trailing lip's face is turned by degrees


def test_reference_setting_refuses_what_contradicts_it():
    with pytest.raises(InvalidParameter, match="friction_slope_s_m"):
        OperatingPoint(setting="reference", friction_slope_s_m=-0.2)
    with pytest.raises(InvalidParameter, match="transverse_damping"):
        OperatingPoint(setting="reference", transverse_damping=True)
    with pytest.raises(InvalidParameter, match="effects"):
        split_parameters({"setting": "reference", "effect_stribeck": 0.5})
    with pytest.raises(InvalidParameter, match="setting"):
        OperatingPoint(setting="abaqus")
    with pytest.raises(InvalidParameter, match="holder_tilt_deg"):
        OperatingPoint(holder_tilt_deg=30.0)
    op = OperatingPoint(setting="reference")
    assert op.friction_slope_s_m == 0.0 and op.transverse_damping is False
    assert OperatingPoint().friction_slope_s_m == -0.2  # realistic keeps the glass's slope


def test_reference_setting_assembles_no_damping():
    design, op, fid, _ = split_parameters({"fidelity": "coarse", "setting": "reference"})
    model = build_wiper(design, op, fid)
    assert abs(model.assembly.C).max() == 0.0
    design, op, fid, _ = split_parameters({"fidelity": "coarse"})
    assert abs(build_wiper(design, op, fid).assembly.C).max() > 0.0


def test_a_holder_leaning_back_couples_lateral_modes_in_the_chatter_band():
    """Forward stroke, constant friction, undamped: at -3 deg (holder's top lagging) two
    lateral modes of the lever tree merge in 30-70 Hz; at +3 deg and square, none does."""
    lam, _ = _roots(holder_tilt_deg=-3.0, friction_coefficient=0.9)
    f = lam.imag / (2 * np.pi)
    coupled = (lam.real > 1.0) & (f > 30) & (f < 70)
    assert coupled.sum() == 1
    for tilt in (0.0, 3.0):
        lam, _ = _roots(holder_tilt_deg=tilt, friction_coefficient=0.9)
        f = lam.imag / (2 * np.pi)
        assert not np.any((lam.real > 1e-6) & (f < 100))


def test_energy_split_names_the_arms_sway():
    """The 11.5 Hz root of the calibrated point: the arm and levers carry most of the kinetic
    and all but a little of the strain energy, and the blade only translates (rigid lateral
    motion along its length): the sway, not a blade mode. Fractions of each split sum to 1."""
    from fem.cea import complex_modes_reduced
    from fem.mode_energy import energy_split
    from fem.pipeline import project_assembly, projection_basis

    design, op, fid, _ = split_parameters({"fidelity": "coarse"})
    model = build_wiper(design, op, fid)
    basis = projection_basis(model)
    cm = complex_modes_reduced(*project_assembly(model.assembly, basis), basis,
                               band_hz=(5.0, 20.0), return_shapes=True)
    f = cm.eigenvalues.imag / (2 * np.pi)
    i = int(np.flatnonzero(cm.unstable & (f > 10) & (f < 13))[0])
    e = energy_split(model, cm.shapes[:, i])
    for part in ("kinetic", "strain", "blade_kinetic"):
        assert sum(e[part].values()) == pytest.approx(1.0, abs=1e-12)
    assert e["kinetic"]["frame"] > 0.6
    assert e["strain"]["frame"] > 0.9
    assert e["blade_kinetic"]["lateral_rigid"] > 0.9
    assert e["dominant"]["blade_kinetic"] == "lateral_rigid"


def test_tilt_tolerance_reports_the_worse_end_and_both_ends():
    rec = fem.evaluate(fidelity="coarse", holder_tilt_tolerance_deg=3.0)
    minus, plus = rec["chatter_index_tilt_minus"], rec["chatter_index_tilt_plus"]
    assert rec["chatter_index"] == pytest.approx(max(minus, plus))
    assert rec["worst_holder_tilt_deg"] == (-3.0 if minus >= plus else 3.0)
    assert minus > plus  # leaning back on the forward stroke couples the lateral pair
    single = fem.evaluate(fidelity="coarse", holder_tilt_deg=-3.0)
    assert rec["chatter_index_tilt_minus"] == pytest.approx(single["chatter_index"], rel=1e-12)
    with pytest.raises(InvalidParameter, match="holder_tilt_tolerance_deg"):
        fem.evaluate(fidelity="coarse", holder_tilt_tolerance_deg=20.0)
