"""Verification of the windscreen plate (fem/glass.py) against closed forms.

References: Navier's solution of the simply supported rectangular Kirchhoff plate,
``ω_mn = π² [(m/a)² + (n/b)²] √(D / ρh)`` with mode ``sin(mπx/a) sin(nπy/b)``, and Leissa,
*Vibration of Plates* (NASA SP-160, 1969), table 4.23: the clamped square plate's
``λ = ω a² √(ρh/D)`` = 35.99 (35.985), 73.39, 73.39, 108.2.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from chatter.errors import InvalidParameter
from fem.glass import (
    calibrate_thickness_for_fundamental,
    clear_plate_cache,
    flexural_rigidity_n_m,
    glass_plate_modes,
)

# windscreen glass from ../shared/reference/materials.csv
E_PA, NU, RHO = 8.7e9, 0.25, 2500.0
H_M = 0.005
A_M, B_M = 1.4, 0.9


def navier_hz(a: float, b: float, h: float, n: int) -> np.ndarray:
    D = flexural_rigidity_n_m(E_PA, NU, h)
    omega = [
        np.pi**2 * ((m / a) ** 2 + (k / b) ** 2) * np.sqrt(D / (RHO * h))
        for m in range(1, 8)
        for k in range(1, 8)
    ]
    return np.sort(omega)[:n] / (2.0 * np.pi)


@pytest.mark.parametrize("element", ["bfs", "argyris"])
def test_simply_supported_plate_matches_navier(element: str) -> None:
    modes = glass_plate_modes(A_M, B_M, H_M, E_PA, NU, RHO, n_modes=6,
                              boundary="simply_supported", element=element)
    exact = navier_hz(A_M, B_M, H_M, 6)
    np.testing.assert_allclose(modes.frequency_hz, exact, rtol=1e-2)
    # measured: <= 0.07 % (BFS), ~1e-6 (Argyris) at the default mesh; a conforming element
    # converges from above
    np.testing.assert_allclose(modes.frequency_hz, exact, rtol=1e-3)
    assert np.all(modes.frequency_hz >= exact * (1 - 1e-9))


def test_simply_supported_convergence_with_refinement() -> None:
    exact = navier_hz(A_M, B_M, H_M, 6)
    err = [
        np.max(np.abs(glass_plate_modes(A_M, B_M, H_M, E_PA, NU, RHO, n_modes=6,
                                        boundary="simply_supported",
                                        refine=r).frequency_hz / exact - 1.0))
        for r in (0, 1)
    ]
    assert err[1] < err[0] / 8.0  # bicubic Hermite: O(h^4) in the eigenvalues


@pytest.mark.parametrize("element", ["bfs", "argyris"])
def test_clamped_square_plate_matches_leissa(element: str) -> None:
    a = 1.0
    modes = glass_plate_modes(a, a, H_M, E_PA, NU, RHO, n_modes=4, boundary="clamped",
                              element=element)
    D = flexural_rigidity_n_m(E_PA, NU, H_M)
    lam = 2 * np.pi * modes.frequency_hz * a**2 * np.sqrt(RHO * H_M / D)
    assert lam[0] == pytest.approx(35.99, rel=1e-2)
    assert lam[0] == pytest.approx(35.985, rel=1e-3)
    np.testing.assert_allclose(lam[1:3], 73.394, rtol=2e-3)
    assert lam[3] == pytest.approx(108.22, rel=5e-3)


def test_mode_shapes_at_points_match_navier_and_are_mass_normalised() -> None:
    modes = glass_plate_modes(A_M, B_M, H_M, E_PA, NU, RHO, n_modes=3,
                              boundary="simply_supported")
    rng = np.random.default_rng(3)
    pts = rng.uniform([0.0, 0.0], [A_M, B_M], size=(50, 2))
    pts = np.vstack([pts, [[0.0, 0.4], [A_M, B_M], [0.7, 0.45]]])  # edges and a corner too
    phi = modes.displacement_at(pts)
    assert phi.shape == (53, 3)
    scale = 2.0 / np.sqrt(RHO * H_M * A_M * B_M)  # ∫ ρh w² dA = 1
    x, y = pts[:, 0], pts[:, 1]
    expected = [
        scale * np.sin(np.pi * x / A_M) * np.sin(np.pi * y / B_M),  # (1,1)
        scale * np.sin(2 * np.pi * x / A_M) * np.sin(np.pi * y / B_M),  # (2,1), 1.4 > 0.9
    ]
    for k, w in enumerate(expected):
        sign = np.sign(phi[np.argmax(np.abs(w)), k] * w[np.argmax(np.abs(w))])
        np.testing.assert_allclose(sign * phi[:, k], w, atol=2e-3 * scale)
    # the fixed sign convention: the largest nodal displacement is positive -> centre > 0
    assert phi[-1, 0] > 0.9 * scale
    # one point as a flat pair works too
    np.testing.assert_allclose(modes.displacement_at([0.7, 0.45]), phi[-1:], atol=1e-9 * scale)


def test_clamped_mode_vanishes_with_slope_on_the_edges() -> None:
    modes = glass_plate_modes(A_M, B_M, H_M, E_PA, NU, RHO, n_modes=2)
    edge = np.column_stack([np.linspace(0, A_M, 9), np.zeros(9)])
    near = edge + [0.0, 1e-3]
    assert np.abs(modes.displacement_at(edge)).max() < 1e-12
    peak = np.abs(modes.displacement_at([[A_M / 2, B_M / 2]])).max()
    # clamped: w grows quadratically off the edge, far below a linear (hinged) rise
    assert np.abs(modes.displacement_at(near)).max() < 1e-3 * peak


def test_thickness_calibration_round_trip() -> None:
    target_hz = 219.0  # the windscreen's measured first mode (component_modes.csv)
    h = calibrate_thickness_for_fundamental(target_hz, A_M, B_M, E_PA, NU, RHO)
    again = glass_plate_modes(A_M, B_M, h, E_PA, NU, RHO, n_modes=1)
    assert again.frequency_hz[0] == pytest.approx(target_hz, rel=1e-9)
    # and against the closed form for the clamped square: f = λ / (2π a²) √(D / ρh) ∝ h
    a = 0.8
    h_sq = calibrate_thickness_for_fundamental(target_hz, a, a, E_PA, NU, RHO)
    h_leissa = 2 * np.pi * target_hz * a**2 / 35.985 * np.sqrt(12 * (1 - NU**2) * RHO / E_PA)
    assert h_sq == pytest.approx(h_leissa, rel=1e-3)
    h2 = calibrate_thickness_for_fundamental(300.0, A_M, B_M, E_PA, NU, RHO, mode=2)
    assert glass_plate_modes(A_M, B_M, h2, E_PA, NU, RHO, n_modes=2).frequency_hz[1] == (
        pytest.approx(300.0, rel=1e-9)
    )


def test_results_are_cached_and_reproducible() -> None:
    clear_plate_cache()
    t0 = time.perf_counter()
    first = glass_plate_modes(1.2, 0.8, H_M, E_PA, NU, RHO, n_modes=4)
    cold = time.perf_counter() - t0
    again = glass_plate_modes(1.2, 0.8, H_M, E_PA, NU, RHO, n_modes=4)
    assert again is first
    clear_plate_cache()
    fresh = glass_plate_modes(1.2, 0.8, H_M, E_PA, NU, RHO, n_modes=4)
    assert fresh is not first
    np.testing.assert_array_equal(fresh.frequency_hz, first.frequency_hz)
    np.testing.assert_array_equal(fresh.modal_vectors, first.modal_vectors)
    assert not fresh.frequency_hz.flags.writeable
    assert cold > 0.0
    assert fresh.mass_kg == pytest.approx(RHO * H_M * 1.2 * 0.8)
    np.testing.assert_allclose(fresh.angular_frequency_rad_s, 2 * np.pi * fresh.frequency_hz)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"length_m": -1.0}, "length_m"),
        ({"thickness_m": 0.0}, "thickness_m"),
        ({"poisson_ratio": 0.6}, "poisson_ratio"),
        ({"boundary": "free"}, "boundary"),
        ({"element": "morley"}, "element"),
        ({"refine": 9}, "refine"),
        ({"n_modes": 0}, "n_modes"),
    ],
)
def test_bad_input_names_the_field(kwargs: dict, field: str) -> None:
    args = {"length_m": A_M, "width_m": B_M, "thickness_m": H_M, "youngs_modulus_pa": E_PA,
            "poisson_ratio": NU, "density_kg_m3": RHO}
    args.update(kwargs)
    with pytest.raises(InvalidParameter, match=field):
        glass_plate_modes(**args)


def test_points_outside_the_plate_are_refused() -> None:
    modes = glass_plate_modes(A_M, B_M, H_M, E_PA, NU, RHO, n_modes=2)
    with pytest.raises(InvalidParameter, match="points_xy"):
        modes.displacement_at([[A_M + 0.1, 0.2]])
    with pytest.raises(InvalidParameter, match="points_xy"):
        modes.displacement_at(np.zeros((3, 3)))
    with pytest.raises(InvalidParameter, match="target_hz"):
        calibrate_thickness_for_fundamental(-5.0, A_M, B_M, E_PA, NU, RHO)
