"""The simulated hammer test (fem.hammer_test): what a modal test of the free blade would list."""

from __future__ import annotations

import numpy as np
import pytest

from chatter import InvalidParameter
from fem.blade import blade_section, build_blade
from fem.hammer_test import accelerance, peaks_hz, point_displacements, standard_points_m
from fem.parameters import preset
from fem.pipeline import free_free_modes
from fem.validation import vertical_bending


@pytest.fixture(scope="module")
def free_blade():
    blade = build_blade(blade_section(preset("baseline"), "coarse"))
    return blade, free_free_modes(blade.K, blade.M, 40)


def _peaks(blade, modes, drive, response, direction="z", lo=5.0, hi=300.0):
    f = np.arange(lo, hi, 0.25)
    pts = standard_points_m(0.6)
    frf = accelerance(blade, modes, drive_x_m=pts[drive], response_x_m=pts[response],
                      direction=direction, frequencies_hz=f, loss_factor=0.02)
    return peaks_hz(f, frf)


def _near(peaks, f, rtol=0.02):
    return any(abs(p - f) <= rtol * f for p in peaks)


def test_end_point_sees_every_vertical_bending_mode_and_the_centre_only_the_symmetric(
    free_blade,
):
    """At the free end every bending mode has an antinode; at the centre the antisymmetric
    modes have a node, so a response there cannot show them (beam theory)."""
    blade, modes = free_blade
    bending = [(f, sym) for f, sym in vertical_bending(blade, modes, 6) if f < 280]
    end = _peaks(blade, modes, "end", "end")
    centre = _peaks(blade, modes, "end", "centre")
    assert len(bending) >= 5
    for f, sym in bending:
        assert _near(end, f), (f, end)
        assert _near(centre, f) == sym, (f, sym, centre)


def test_peaks_sit_at_the_modal_frequencies_for_light_damping(free_blade):
    blade, modes = free_blade
    first = vertical_bending(blade, modes, 1)[0][0]
    (p,) = [q for q in _peaks(blade, modes, "end", "end", lo=first * 0.8, hi=first * 1.2)]
    assert p == pytest.approx(first, abs=0.25)


def test_point_displacements_are_odd_for_an_antisymmetric_mode(free_blade):
    blade, modes = free_blade
    f2 = vertical_bending(blade, modes, 2)[1][0]  # the second bending mode: antisymmetric
    j = int(np.argmin(np.abs(modes.frequency_hz - f2)))
    a = point_displacements(blade, modes, [-0.2, 0.2, 0.0], "z")[:, j]
    assert a[0] == pytest.approx(-a[1], rel=1e-6)
    assert abs(a[2]) < 1e-6 * abs(a[0])


def test_bad_input_names_the_field(free_blade):
    blade, modes = free_blade
    with pytest.raises(InvalidParameter, match="direction"):
        point_displacements(blade, modes, [0.0], "x")
    with pytest.raises(InvalidParameter, match="x_m"):
        point_displacements(blade, modes, [0.4], "z")
    with pytest.raises(InvalidParameter, match="loss_factor"):
        accelerance(blade, modes, drive_x_m=0.0, response_x_m=0.0, direction="z",
                    frequencies_hz=np.array([10.0]), loss_factor=0.0)
