"""Mode coupling from the wiper model itself: the friction operator, the loci, the tracking.

The model's friction stiffness is ``K_friction = s mu G_t^T W k G_gap`` (``fem.assembly``).
These tests take it from the assembled model (not from a hand-built oracle matrix) and check
(i) that the frozen-preload loci re-assemble the model exactly, (ii) that the CEA code path
finds the closed-form Hoffmann critical mu of a two-mode reduction of the model's own
operators, and (iii) that mode coupling emerges from the full model: two modes approach,
merge and one turns unstable (model card, section 6, "Mode coupling").
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from chatter import InvalidParameter
from fem.cea import complex_modes_projected, stability_boundary
from fem.loci import coupling_events, eigenvalue_loci, frozen_assembly, mac_matrix, track_modes
from fem.pipeline import build_wiper, modes_up_to, split_parameters
from fem.real_modes import RealModes

#: The unleaned static state (preload without friction): three contact points, lip upright.
UNLEANED = {"fidelity": "coarse", "friction_coefficient": 0.0, "friction_slope_s_m": 0.0,
            "transverse_damping": False}


@pytest.fixture(scope="module")
def unleaned_model():
    design, op, fidelity, _ = split_parameters(UNLEANED)
    return build_wiper(design, op, fidelity)


def test_frozen_assembly_reproduces_the_model_and_is_linear_in_mu(unleaned_model):
    m = unleaned_model
    a0 = frozen_assembly(m, 0.0)
    for name in ("M", "K_sym", "C", "K_friction"):
        diff = getattr(a0, name) - getattr(m.assembly, name)
        assert abs(diff).max() == 0.0, name
    a1, a2 = frozen_assembly(m, 1.0), frozen_assembly(m, 2.5)
    assert abs(a1.K_friction).max() > 0
    assert abs(a2.K_friction - 2.5 * a1.K_friction).max() <= 1e-12 * abs(a2.K_friction).max()
    assert abs(a2.K_sym - a0.K_sym).max() == 0.0  # mu enters the sliding terms only


def _pair_critical_mu(w2: np.ndarray, B: np.ndarray) -> float:
    """Smallest mu > 0 at which ``diag(w2) + mu B`` (2 x 2) gets complex eigenvalues."""
    a, db = w2[1] - w2[0], B[1, 1] - B[0, 0]
    # discriminant (a + mu db)^2 + 4 mu^2 B01 B10 = 0
    roots = np.roots([db**2 + 4 * B[0, 1] * B[1, 0], 2 * a * db, a**2])
    pos = [r.real for r in roots if abs(r.imag) <= 1e-9 * abs(r) and r.real > 0]
    return min(pos)


def test_two_mode_reduction_of_the_model_meets_hoffmann_through_the_cea(unleaned_model):
    """The two real modes that couple in the full model (a lever mode near 272 Hz and the
    lateral blade-lever mode near 300 Hz): their 2 x 2 reduction of the model's own ``K_sym``
    and ``K_friction`` is a Hoffmann system; the projected CEA and the stability bisection
    find its closed-form critical mu to 1e-6. The reduction's mu_c is *not* the full
    model's (1.6-1.8, next test): the friction force follows the normal force ``k gap`` and a
    two-mode basis resolves the gap badly, the reason the projection basis carries the
    contact vectors."""
    m = unleaned_model
    A = m.assembly
    Kf1 = frozen_assembly(m, 1.0).K_friction
    rm = modes_up_to(A.K_sym, A.M, 320.0)
    i = int(np.argmin(np.abs(rm.frequency_hz - 272.0)))
    j = int(np.argmin(np.abs(rm.frequency_hz - 300.0)))
    Phi = rm.shapes[:, [i, j]]
    w2 = (2 * np.pi * rm.frequency_hz[[i, j]]) ** 2
    B = Phi.T @ (Kf1 @ Phi)
    assert B[0, 1] * B[1, 0] < 0  # the sign that can couple
    mu_c = _pair_critical_mu(w2, B)
    basis = RealModes(frequency_hz=rm.frequency_hz[[i, j]], shapes=Phi, n_rigid=0)

    def modes_at(mu: float):
        return complex_modes_projected(A.M, None, A.K_sym + mu * Kf1, basis, band_hz=(0, 1000),
                                       return_shapes=False)

    found = stability_boundary(modes_at, 0.5 * mu_c, 2.0 * mu_c, rtol=1e-9)
    assert found == pytest.approx(mu_c, rel=1e-6)
    assert mu_c > 5.0  # measured 13.1: the reduction misplaces the full model's onset


def test_track_modes_keeps_identity_through_a_frequency_crossing():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal(6), rng.standard_normal(6)
    steps = [np.column_stack([a, b]), np.column_stack([b + 0.01 * a, a]),
             np.column_stack([rng.standard_normal(6)])]
    ids = track_modes([s.astype(complex) for s in steps])
    assert list(ids[0]) == [0, 1]
    assert list(ids[1]) == [1, 0]  # swapped order, same modes
    assert mac_matrix(steps[1], steps[0])[0, 1] > 0.99
    assert mac_matrix(steps[2], steps[1]).max() < 0.5  # unrelated shape: a new branch
    assert ids[2][0] == 2


def test_coupling_events_names_the_merged_pair():
    rows = [
        {"friction_coefficient": 0.0, "mode": 0, "frequency_hz": 100.0, "real_part": 0.0,
         "unstable": False},
        {"friction_coefficient": 0.0, "mode": 1, "frequency_hz": 110.0, "real_part": 0.0,
         "unstable": False},
        {"friction_coefficient": 1.0, "mode": 0, "frequency_hz": 105.0, "real_part": -3.0,
         "unstable": False},
        {"friction_coefficient": 1.0, "mode": 1, "frequency_hz": 105.0, "real_part": 3.0,
         "unstable": True},
    ]
    (e,) = coupling_events(rows)
    assert e["friction_coefficient"] == 1.0 and e["mode"] == 1 and e["partner"] == 0
    assert e["merged"] and e["relative_gap"] == 0.0
    assert e["partner_gap_before"] == pytest.approx(10 / 110)


@pytest.mark.slow
def test_mode_coupling_emerges_from_the_model():
    """Frozen unleaned preload, no damping, flat friction law: at mu = 0 every root is on the
    imaginary axis (Re = 0 to rounding); at mu = 1.0 and 1.6 none is unstable; at 1.8 the
    lever mode (272 Hz at mu = 0) has risen onto the lateral blade-lever mode (300 Hz): the
    two frequencies have merged (gap < 0.1 %) with real parts +-Re, and the unstable root is
    a root of the full unsymmetric solve (confirmed). Measured on the 0.1 grid: mu_c between
    1.6 and 1.7, 298.1 Hz (model card)."""
    loci = eigenvalue_loci(UNLEANED, [0.0, 1.0, 1.6, 1.8], frozen_preload=True, damping_scale=0.0,
                           confirm=True)
    by_mu: dict[float, list[dict]] = {}
    for r in loci["loci"]:
        by_mu.setdefault(r["friction_coefficient"], []).append(r)
    zero = by_mu[0.0]
    assert max(abs(r["real_part"]) / (2 * np.pi * r["frequency_hz"]) for r in zero) < 1e-8
    assert not any(r["unstable"] for mu in (0.0, 1.0, 1.6) for r in by_mu[mu])
    assert loci["first_unstable_friction_coefficient"] == 1.8
    (event,) = [e for e in loci["coupling"] if e["friction_coefficient"] == 1.8]
    assert event["merged"] and event["relative_gap"] < 1e-3
    assert 290.0 < event["frequency_hz"] < 310.0
    assert event["real_part"] > 0
    assert event["partner_real_part"] == pytest.approx(-event["real_part"], rel=0.05)
    assert event["partner_gap_before"] > 5 * event["relative_gap"]  # they approached
    unstable = [r for r in by_mu[1.8] if r["unstable"]]
    assert all(r["confirmed"] for r in unstable)


@pytest.mark.slow
def test_trailing_lip_at_the_calibrated_state_shows_no_coupling_up_to_mu_2():
    """The finding of the model card: frozen at the calibrated lean (mu 0.9, lip trailing),
    flat friction law, damping on, no transverse damping, the loci up to mu = 2 have no
    unstable root in the band (beyond ~2.1 the linearised contact diverges statically, far
    out of band, and the loci stop meaning anything)."""
    params = {"fidelity": "coarse", "friction_coefficient": 0.9, "friction_slope_s_m": 0.0,
              "transverse_damping": False}
    loci = eigenvalue_loci(params, [0.0, 1.0, 2.0], frozen_preload=True)
    assert loci["attack_angle_deg"] < -5  # leaning: the tip trails
    assert loci["first_unstable_friction_coefficient"] is None
    assert len(loci["loci"]) >= 3 * 20


def test_cli_frozen_preload_needs_a_sweep():
    p = subprocess.run([sys.executable, "-m", "studies", "analyze", "--frozen-preload"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "frozen_preload" in lines[0]


@pytest.mark.slow
def test_mode_coupling_survives_light_damping_and_every_mode_is_damped_at_mu_0():
    """The same coupling with the model's damping matrix scaled by 0.1 (rubber loss factor
    0.01 instead of 0.1, steel and glass scaled alike): at mu = 0 every root has a negative
    real part; at 1.6 none is unstable; at 1.8 the 300 Hz pair has merged and one root is
    unstable (confirmed by the full solve), its partner damped more than before. Measured
    (model card, section 6): onset between 1.7 and 1.75; at 0.2 of the model's damping the
    pair merges without turning unstable, so the documented rubber damping suppresses this
    coupling."""
    loci = eigenvalue_loci(UNLEANED, [0.0, 1.6, 1.8], frozen_preload=True, damping_scale=0.1,
                           confirm=True)
    assert loci["damping_scale"] == 0.1
    by_mu: dict[float, list[dict]] = {}
    for r in loci["loci"]:
        by_mu.setdefault(r["friction_coefficient"], []).append(r)
    assert max(r["real_part"] for r in by_mu[0.0]) < 0
    assert not any(r["unstable"] for r in by_mu[1.6])
    assert loci["first_unstable_friction_coefficient"] == 1.8
    (event,) = [e for e in loci["coupling"] if e["friction_coefficient"] == 1.8]
    assert event["merged"] and event["relative_gap"] < 2e-3
    assert 290.0 < event["frequency_hz"] < 310.0
    assert event["real_part"] > 0 > event["partner_real_part"]
    # the pair exchanges damping: their real parts split, their sum stays (the signature of
    # coupling, measured -25.6 -> -25.4 1/s)
    before = {r["mode"]: r["real_part"] for r in by_mu[1.6]}
    assert event["mode"] in before and event["partner"] in before
    assert event["partner_real_part"] < before[event["partner"]] < 0
    pair_sum = before[event["mode"]] + before[event["partner"]]
    assert event["real_part"] + event["partner_real_part"] == pytest.approx(pair_sum, rel=0.1)
    assert all(r["confirmed"] for r in by_mu[1.8] if r["unstable"])


def test_damping_scale_is_checked():
    with pytest.raises(InvalidParameter, match="damping_scale"):
        eigenvalue_loci(UNLEANED, [0.0], frozen_preload=True, damping_scale=-1.0)
    with pytest.raises(InvalidParameter, match="damping_scale"):
        eigenvalue_loci(UNLEANED, [0.0], damping_scale=0.5)


def test_cli_damping_scale_needs_a_frozen_preload():
    p = subprocess.run([sys.executable, "-m", "studies", "analyze", "--mu-sweep", "0:1:3",
                        "--damping-scale", "0.1"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "damping_scale" in lines[0]
