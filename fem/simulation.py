"""The time-domain check of the CEA: the same reduced wiper, its tip contact kept nonlinear.

The complex eigenvalue analysis says which roots grow from steady sliding; it cannot say
which one the blade settles on or how loud it gets. :func:`simulate` integrates the very
model the CEA solves (``fem.pipeline.build_wiper`` and its Ritz basis ``projection_basis``:
``B^T M B = I``, ``B^T K_sym B = diag(omega^2)``), with the contact at every contact point
and Gauss station kept nonlinear (``fem.contact_dynamics``: penalty normal force with
separation, regularised Coulomb friction with the model's friction-velocity law and
stick-slip, the glass sliding at ``V = omega (arm + x)`` along the blade). Linearised at
steady sliding the contact forces are the CEA's friction stiffness and damping (a test checks
it on the assembled wiper), so in the linear phase the simulation grows at the CEA's rates.

What is kept linear: the rubber (the preload's tangent), the levers, the glass, the claws and
the shoulder-head springs of the preload; the water film's squeeze damping (an effect) acts
on the gap also while the tip is lifted off. What is not modelled: the stroke's reversal
(the run is mid-stroke at constant speed), a frequency-dependent rubber (``viscoelastic``:
refused) and the ``lip_face`` emulation (refused: it is not a physical contact).

Start (documented perturbation): steady sliding (``q = 0``), plus an initial velocity of
every in-band real mode (``f <= band_high_hz``) with equal modal energy and random signs
(``seed``), scaled so that the RMS over the contact points of the tips' sliding-velocity
perturbation is ``perturbation_m_s`` (default 1 mm/s, about 1e-3 of the sliding speed): no
mode is favoured, and the response stays linear until a growing mode has gained about three
orders of magnitude.

Outputs (:func:`simulate`; scalars JSON-ready, the record as arrays):

* ``growth_rate_1_s``: half the slope of a least-squares line through the log of the
  perturbation energy (``fem.contact_dynamics.energy``) over the second half of the linear
  phase (from the start until the first point sticks or lifts off, or the end of the run);
  it tends to the largest real part of the roots, whatever their shapes;
* ``chatter``: the mean perturbation energy over the settled window (the last
  ``SETTLED_FRACTION`` of the run) is at least ``CHATTER_ENERGY_RATIO`` (100) times the
  initial one (the amplitude grew tenfold), or the response has settled on a limit cycle;
  ``limit_cycle``: in the settled window some point sticks or lifts off and the RMS
  acceleration of its two halves agree within ``LIMIT_CYCLE_TOLERANCE``;
* ``dominant_frequency_hz``: the peak of the Welch spectrum of the three-axis acceleration
  of the primary yoke (the frame node at the primary lever's centre, where the reference's
  accelerometer sat) over the settled window, by ``chatter.spectrum.peak_from_record``, the
  code measured records go through (chatter band 1-100 Hz; None when no peak stands out);
  ``dominant_frequency_full_band_hz``: the same over 1 Hz to ``band_high_hz``;
* ``amplitude_m_s2``: the RMS of the yoke's acceleration vector (mean removed per axis) over
  the settled window, ``amplitude_axes_m_s2`` per axis; ``amplitude_db``:
  ``20 log10(amplitude / QUIET_AMPLITUDE_M_S2)``, signed (< 0 quiet), the proposal target;
* ``stick_fraction``, ``separation_fraction``: the weighted share of the contact points (by
  their quadrature weights) that stick or have lifted off, averaged over the settled window;
* ``cea_*``: the CEA of the same projected model (the roots the run is compared with): in
  the CEA's band (``cea_instability_index``, ``cea_mode_*``); above it up to the projection's
  cutoff (``cea_unstable_above_band``, ``cea_above_band_*``: squeal-band lip roots on some
  designs, which the run integrates and grows at too); and ``cea_step_growth_*``, the largest
  rate the run's time step lets a linear run grow at (``_whole_spectrum``);
* ``completed`` (False when the contact Newton failed, e.g. in a run blowing up from a
  sliding state that is itself statically unstable: the outputs then describe the history
  up to the failure, ``failure`` says where, and there is no ``amplitude_m_s2``);
* ``record``: ``time_s`` and the yoke's ``accel_x_m_s2``, ``accel_y_m_s2``,
  ``accel_z_m_s2`` (frame axes: x along the blade, y the stroke direction, z the holder's
  normal), the perturbation about steady sliding, sampled at the step midpoints.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from chatter import InvalidParameter
from chatter.spectrum import CHATTER_BAND_HZ, peak_from_record
from fem import layout as L
from fem.contact_dynamics import (
    PointContacts,
    ReducedSystem,
    TimeHistory,
    growth_rate,
    integrate,
)

__all__ = [
    "CHATTER_ENERGY_RATIO",
    "DEFAULT_DURATION_S",
    "DEFAULT_PERTURBATION_M_S",
    "MAX_TIME_STEP_S",
    "QUIET_AMPLITUDE_M_S2",
    "REGULARISATION_M_S",
    "SETTLED_FRACTION",
    "SIMULATION_KEYS",
    "evaluate_simulated",
    "simulate",
    "wiper_system",
]

#: Length of a run (s): the 2 s of the speed target (docs/simulate.md).
DEFAULT_DURATION_S = 2.0
#: Longest time step (s): 2 kHz. The step is ``min(MAX_TIME_STEP_S, 1 / (STEPS_PER_PERIOD
#: f))`` with ``f`` the highest frequency of the CEA's unstable roots (``time_step_s``
#: overrides it): the midpoint rule's period error is ``(omega h)^2 / 12``, 0.8 % at 20 steps
#: per period, 0.03 % at 11 Hz with 2 kHz; docs/simulate.md has the step convergence study.
MAX_TIME_STEP_S = 5e-4
STEPS_PER_PERIOD = 20
#: Newton's tolerance on the contact variables in a run (``fem.contact_dynamics``; scaled:
#: 1e-3 of the separation gap, 1e-3 of ``eps`` in velocity): the records at 1e-3 and 1e-6
#: differed by 0.4 % of their peak over 200 limit-cycle steps, at 0.7 of the cost.
NEWTON_TOLERANCE = 1e-3
#: RMS over the contact points of the initial sliding-velocity perturbation (m/s).
DEFAULT_PERTURBATION_M_S = 1e-3
#: Regularisation speed of the friction's sign (m/s): 1e-3 of a 1 m/s sliding speed (the
#: blade's tips slide at 0.37-1.4 m/s at 1.8 rad/s). A sticking tip creeps at up to 10x this
#: (``fem.contact_dynamics.STICK_FACTOR``); the stick-slip oracle converges like ``eps / V``
#: (tests).
REGULARISATION_M_S = 1e-3
#: Share of the run, at its end, taken as the settled response.
SETTLED_FRACTION = 0.5
#: Chatter: the settled energy at least this many times the initial (amplitude x 10).
CHATTER_ENERGY_RATIO = 100.0
#: A limit cycle: the settled window's two halves' RMS accelerations agree within this.
LIMIT_CYCLE_TOLERANCE = 0.25
#: The amplitude called quiet (m/s^2 RMS at the yoke): ``amplitude_db`` is measured from it.
#: Campaign A measured 19.5 and 55.4 m/s^2 (peak magnitudes) while chattering; 1 m/s^2 is
#: about 25 dB below: an assumption for the proposals' "quiet", not a measured limit.
QUIET_AMPLITUDE_M_S2 = 1.0

#: Upper frequency (Hz) of the whole-spectrum CEA of the reduced model (every root it has:
#: its Ritz vectors reach about 1e5 Hz).
WHOLE_SPECTRUM_HZ = 1e9

#: Keys of the simulation accepted besides the FE model's (``fem.pipeline.ACCEPTED_KEYS``)
#: by :func:`evaluate_simulated` (sweep tables): the run's settings.
SIMULATION_KEYS = ("duration_s", "time_step_s", "perturbation_m_s", "simulation_seed",
                   "stop_at_onset")

_AXES = ("x", "y", "z")
_LIP_FACE = ("contact_direction: the time-domain simulation integrates the physical contact "
             "(glass); lip_face is an emulation of a solver's discretisation, for the CEA only")


# --------------------------------------------------------------------------------------------
# the reduced wiper with its nonlinear contact


def primary_yoke_rows(model) -> sp.csr_matrix:
    """``(3, n_dofs)``: the x, y, z displacement of the primary lever's centre node."""
    frame = model.tree.frame
    target = np.array([0.0, 0.0, L.PRIMARY_LEVER_Z_M])
    node = int(np.argmin(np.linalg.norm(frame.nodes_m - target, axis=1)))
    if np.linalg.norm(frame.nodes_m[node] - target) > 1e-9:
        raise InvalidParameter("primary yoke: no frame node at the primary lever's centre")
    S = sp.coo_matrix(frame.selection_matrix([node], ("ux", "uy", "uz")))
    A = model.assembly
    start = A.slices["frame"].start
    return sp.csr_matrix((S.data, (S.row, S.col + start)), shape=(3, A.n_dofs))


def _contact_terms(model, rows, speed):
    """The per-point contact law of the linearisation (base model or the active effects)."""
    from fem import effects as fx
    from fem.assembly import ContactTerms

    op = model.operating
    smesh = model.blade.smesh
    law = fx.contact_law(model.effects, op, smesh, model.preload)
    if law is not None:
        return law(x_m=rows.x, w_m=rows.w, k=rows.k, N=rows.N, speed_m_s=speed,
                   n_points=len(model.preload.contact_dofs_z))
    return ContactTerms(k=rows.k, N=rows.N, mu=np.full_like(rows.k, op.friction_coefficient),
                        slope_s_m=np.full_like(rows.k, op.friction_slope_s_m),
                        normal_damping_n_s_m2=np.zeros_like(rows.k))


def wiper_system(model, basis, *, regularisation_m_s: float = REGULARISATION_M_S):
    """The reduced wiper with its nonlinear contact: ``(ReducedSystem, yoke rows (3, n))``.

    ``K = diag(omega^2)`` of the Ritz basis (the frictionless system with the linear
    penalty), ``C = B^T (C_assembly - C_friction) B`` (the structural damping and any normal
    squeeze damping: the friction's own damping comes from the nonlinear law), the contact
    rows ``gap``, ``slide`` and (with transverse friction) ``axial`` projected on ``B``.
    """
    from fem.assembly import ContactTerms, contact_matrices, contact_rows
    from fem.pipeline import contact_line

    op = model.operating
    if op.contact_direction != "glass":
        raise InvalidParameter(_LIP_FACE)
    if model.frequency_dependence is not None:
        raise InvalidParameter(
            "effects.viscoelastic: the time-domain simulation has no frequency-dependent "
            "rubber; simulate with that effect at 0"
        )
    A = model.assembly
    n_all = A.n_dofs

    def lift(S, part):
        S = sp.coo_matrix(S)
        return sp.csr_matrix((S.data, (S.row, S.col + A.slices[part].start)),
                             shape=(S.shape[0], n_all))

    rows = contact_rows(model.blade, contact_line(model.blade.smesh, model.preload),
                        model.screen, lift)
    speed = op.speed_rad_s * (L.ARM_LENGTH_M + rows.x)
    terms = _contact_terms(model, rows, speed)
    friction_only = ContactTerms(k=terms.k, N=terms.N, mu=terms.mu, slope_s_m=terms.slope_s_m,
                                 normal_damping_n_s_m2=np.zeros_like(terms.k))
    _, _, C_friction = contact_matrices(rows, friction_only, sliding_sign=-op.stroke,
                                        speed_m_s=speed,
                                        transverse_damping=op.transverse_damping)
    B = basis.shapes
    C = B.T @ np.asarray((A.C - C_friction) @ B)
    keep = (terms.k > 0) & (rows.w > 0)  # points the curved glass lifted off carry nothing
    axial = np.asarray(rows.axial @ B)[keep] if op.transverse_damping else None
    contacts = PointContacts(
        gap=np.asarray(rows.gap @ B)[keep], slide=np.asarray(rows.slide @ B)[keep],
        axial=axial, weight_m=rows.w[keep], stiffness_n_m2=terms.k[keep],
        force_n_m=terms.N[keep], friction_coefficient=terms.mu[keep],
        friction_slope_s_m=terms.slope_s_m[keep], speed_m_s=speed[keep],
        slip_sign=int(op.stroke), regularisation_m_s=regularisation_m_s,
    )
    system = ReducedSystem(stiffness=np.asarray(basis.omega2, dtype=float), contacts=contacts,
                           damping=C)
    yoke = np.asarray(primary_yoke_rows(model) @ B)
    return system, yoke


def initial_velocity(system: ReducedSystem, basis, band_high_hz: float, perturbation_m_s: float,
                     seed: int) -> np.ndarray:
    """The documented perturbation (module docstring): equal-energy in-band modal velocities
    with seeded random signs, scaled to ``perturbation_m_s`` RMS sliding velocity."""
    f = np.asarray(basis.frequency_hz)
    inband = (f > 0) & (f <= band_high_hz)
    if not inband.any():
        raise InvalidParameter(f"band_high_hz: no real mode of the wiper below {band_high_hz} Hz")
    rng = np.random.default_rng(seed)
    v = np.zeros(system.n_dofs)
    v[inband] = rng.choice((-1.0, 1.0), size=int(inband.sum()))
    slide = system.contacts.slide @ v
    rms = math.sqrt(float(np.mean(slide * slide)))
    if rms == 0.0:
        raise InvalidParameter("perturbation: the in-band modes do not move the contact points")
    return v * (perturbation_m_s / rms)


# --------------------------------------------------------------------------------------------
# reading the run


def _peak(t: np.ndarray, acc: np.ndarray, band: tuple[float, float]) -> dict | None:
    """The measured-record peak, or None when the window is too short to resolve the band
    (fewer than three Welch bins in it: a run of a few tens of milliseconds)."""
    if len(t) < 16:
        return None
    try:
        return peak_from_record(t, acc, band_hz=band)
    except InvalidParameter:
        return None


def analyse_history(th: TimeHistory, *, band_high_hz: float,
                    settled_fraction: float = SETTLED_FRACTION) -> dict[str, Any]:
    """The scalar outputs of a run (module docstring) from its time history."""
    n = len(th.time_s) - 1
    if th.failure is not None and n < 64:  # it stopped before anything could be read
        grew = bool(th.energy[-1] >= CHATTER_ENERGY_RATIO * th.energy[0])
        rate, window = growth_rate(th.time_s, th.energy, n)
        return {"chatter": grew, "limit_cycle": False, "dominant_frequency_hz": None,
                "peak_sigma_hz": None, "peak_magnitude_m_s2": None,
                "dominant_frequency_full_band_hz": None, "amplitude_m_s2": None,
                "amplitude_axes_m_s2": None, "amplitude_db": None, "growth_rate_1_s": rate,
                "growth_fit_window_s": list(window), "nonlinear_onset_s": None,
                "energy_ratio": float(th.energy[-1] / th.energy[0]), "stick_fraction": None,
                "separation_fraction": None, "settled_window_s": None}
    nonlinear = (th.stick_fraction > 0) | (th.separation_fraction > 0)
    onset = int(np.argmax(nonlinear)) if nonlinear.any() else n
    rate, window = growth_rate(th.time_s, th.energy, max(onset, 1))
    first = int(round((1.0 - settled_fraction) * n))
    acc = th.acceleration[first:]
    t_acc = th.acceleration_time_s[first:]
    a0 = acc - acc.mean(axis=0)
    amplitude = math.sqrt(float(np.mean(np.sum(a0 * a0, axis=1))))
    axes = {ax: math.sqrt(float(np.mean(a0[:, i] ** 2))) for i, ax in enumerate(_AXES)}
    half = len(a0) // 2
    rms = [math.sqrt(float(np.mean(np.sum(p * p, axis=1)))) for p in (a0[:half], a0[half:])]
    settled_energy = float(np.mean(th.energy[first:]))
    ratio = settled_energy / th.energy[0] if th.energy[0] > 0 else math.inf
    peak = _peak(t_acc, acc, CHATTER_BAND_HZ)
    peak_wide = _peak(t_acc, acc, (CHATTER_BAND_HZ[0], float(band_high_hz)))
    linear = {
        "dominant_frequency_hz": None if peak is None else peak["peak_hz"],
        "peak_sigma_hz": None if peak is None else peak["sigma_hz"],
        "dominant_frequency_full_band_hz": None if peak_wide is None else peak_wide["peak_hz"],
        "growth_rate_1_s": rate,
        "growth_fit_window_s": list(window),
        "energy_ratio": float(ratio),
    }
    if th.stopped_at_onset:  # a linear phase only: nothing has settled
        return {**linear, "chatter": bool(ratio >= CHATTER_ENERGY_RATIO), "limit_cycle": False,
                "peak_magnitude_m_s2": None, "amplitude_m_s2": None,
                "amplitude_axes_m_s2": None, "amplitude_db": None,
                "nonlinear_onset_s": float(th.time_s[-1]), "stick_fraction": None,
                "separation_fraction": None, "settled_window_s": None}
    stick = float(np.mean(th.stick_fraction[first + 1:]))
    separation = float(np.mean(th.separation_fraction[first + 1:]))
    limit_cycle = bool((stick > 0 or separation > 0) and max(rms) > 0
                       and abs(rms[1] - rms[0]) <= LIMIT_CYCLE_TOLERANCE * max(rms))
    return {
        **linear,
        "chatter": bool(ratio >= CHATTER_ENERGY_RATIO or limit_cycle),
        "limit_cycle": limit_cycle,
        "peak_magnitude_m_s2": None if peak is None else peak["magnitude_m_s2"],
        "amplitude_m_s2": amplitude,
        "amplitude_axes_m_s2": axes,
        "amplitude_db": 20.0 * math.log10(max(amplitude, 1e-300) / QUIET_AMPLITUDE_M_S2),
        "nonlinear_onset_s": None if onset >= n else float(th.time_s[onset]),
        "stick_fraction": stick,
        "separation_fraction": separation,
        "settled_window_s": [float(th.time_s[first]), float(th.time_s[-1])],
    }

# --------------------------------------------------------------------------------------------
# the public calls


def _whole_spectrum(whole, band_high_hz: float, cutoff_hz: float,
                    time_step_s: float) -> dict[str, Any]:
    """What the run integrates besides the CEA's band: the unstable roots above the band up
    to the projection's cutoff (``cea_unstable_above_band``, ``cea_above_band_*``: squeal-band
    lip roots of 0.5-1.3 kHz on some wide-neck designs; above the cutoff the reduced model's
    roots are the static vectors' and not converged: the contact penalty's own 10-100 kHz
    roots), and the rate a linear run can grow at with the run's step,
    ``cea_step_growth_*``: the largest ``ln|z| / h`` over every root, ``z = (1 + lambda h/2) /
    (1 - lambda h/2)`` the implicit midpoint map, which damps away what the step does not
    resolve (z tends to -1). That is the CEA's prediction for the run at its step (friction
    and damping at the step's end make the map differ a little for strongly damped roots,
    not for the growing ones)."""
    lam = np.asarray(whole.eigenvalues)
    f, r = np.asarray(whole.frequency_hz), np.asarray(whole.real_part)
    above = (f > band_high_hz) & (f <= cutoff_hz) & (r > 0)
    z = lam * (0.5 * time_step_s)
    rate = np.log(np.abs((1.0 + z) / (1.0 - z))) / time_step_s if len(lam) else np.zeros(0)
    j = int(np.argmax(rate)) if len(rate) else None
    k = int(np.flatnonzero(above)[np.argmax(r[above])]) if above.any() else None
    return {
        "cea_step_growth_1_s": None if j is None else float(rate[j]),
        "cea_step_growth_hz": None if j is None else float(f[j]),
        "cea_unstable_above_band": int(above.sum()),
        "cea_above_band_largest_real_part_1_s": None if k is None else float(r[k]),
        "cea_above_band_largest_real_part_hz": None if k is None else float(f[k]),
    }


def _check_settings(duration_s: float, time_step_s: float, perturbation_m_s: float,
                    seed: Any) -> int:
    if not (isinstance(duration_s, int | float) and math.isfinite(duration_s)
            and 0.05 <= duration_s <= 60.0):
        raise InvalidParameter(f"duration_s: accepted range 0.05 to 60 s, got {duration_s!r}")
    if not (isinstance(time_step_s, int | float) and math.isfinite(time_step_s)
            and 1e-6 <= time_step_s <= 2e-3):
        raise InvalidParameter(f"time_step_s: accepted range 1e-06 to 0.002 s, got "
                               f"{time_step_s!r}")
    if duration_s / time_step_s < 64:
        raise InvalidParameter(f"duration_s: at least 64 time steps of {time_step_s:g} s "
                               f"needed, got {duration_s:g} s")
    if not (isinstance(perturbation_m_s, int | float) and math.isfinite(perturbation_m_s)
            and 1e-9 <= perturbation_m_s <= 0.1):
        raise InvalidParameter(f"perturbation_m_s: accepted range 1e-09 to 0.1 m/s, got "
                               f"{perturbation_m_s!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidParameter(f"simulation_seed: expected an integer >= 0, got {seed!r}")
    return int(round(duration_s / time_step_s))


def simulate(
    parameters: Mapping[str, Any] | None = None,
    *,
    duration_s: float = DEFAULT_DURATION_S,
    time_step_s: float | None = None,
    perturbation_m_s: float = DEFAULT_PERTURBATION_M_S,
    seed: int = 0,
    regularisation_m_s: float = REGULARISATION_M_S,
    progress: Callable[[int, int], None] | None = None,
    stop_at_onset: bool = False,
    **kwargs: Any,
) -> dict[str, Any]:
    """Integrate the preloaded wiper from steady sliding plus a small perturbation.

    ``parameters`` (or keywords): the names of ``fem.evaluate`` (design, operating point,
    ``fidelity``, ``effects``, ``reuse_preload``). Returns the scalars of the module
    docstring, ``parameters``, ``settings`` (the run's), ``cea_*`` (the CEA of the same
    projected model), ``timings_s`` and ``record`` (arrays: ``time_s``, ``accel_x_m_s2``,
    ``accel_y_m_s2``, ``accel_z_m_s2``). Deterministic: the same inputs and ``seed`` give
    the same numbers. Bad input raises ``InvalidParameter`` naming the field.
    ``time_step_s`` None: ``STEPS_PER_PERIOD`` steps per period of the highest unstable CEA
    root, at most ``MAX_TIME_STEP_S``. ``progress(done, n_steps)`` is called after every
    time step (a progress display). ``stop_at_onset``: end the run at the first stick or
    lift-off (``fem.contact_dynamics.integrate``): the growth rate, the growing response's
    frequency (the Welch peak of the second half of the linear phase, when long enough) and
    ``nonlinear_onset_s`` as in the full run; the settled figures (amplitude, limit cycle,
    stick and lift-off shares) None; ``stopped_at_onset`` says whether it happened.
    """
    from fem.cea import ComplexModes, complex_modes_reduced, projection_cutoff_hz
    from fem.pipeline import (
        build_wiper,
        project_assembly,
        projection_basis,
        resolve_effects,
        split_parameters,
    )

    params = {**(parameters or {}), **kwargs}
    reuse = bool(params.pop("reuse_preload", False))
    params.pop("confirm", None)
    _check_settings(duration_s, MAX_TIME_STEP_S if time_step_s is None else time_step_s,
                    perturbation_m_s, seed)
    if not (math.isfinite(regularisation_m_s) and 1e-7 <= regularisation_m_s <= 1e-2):
        raise InvalidParameter(f"regularisation_m_s: accepted range 1e-07 to 0.01 m/s, got "
                               f"{regularisation_m_s!r}")
    design, op, fidelity, _ = split_parameters(params)
    effects = resolve_effects(params)
    if effects.viscoelastic:
        raise InvalidParameter(
            "effects.viscoelastic: the time-domain simulation has no frequency-dependent "
            "rubber; simulate with that effect at 0"
        )
    if op.contact_direction != "glass":
        raise InvalidParameter(_LIP_FACE)
    t_all = time.perf_counter()
    model = build_wiper(design, op, fidelity, effects=effects, reuse_preload=reuse)
    timings = dict(model.timings_s)
    t0 = time.perf_counter()
    basis = projection_basis(model)
    timings["real_modes_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # every oscillatory root of the reduced model (the run integrates them all, and a root
    # above the CEA's band, a squeal-band lip root of 0.5-1.3 kHz on some wide-neck designs,
    # grows in it as fast as its real part says); the CEA's band is a selection of them
    whole = complex_modes_reduced(*project_assembly(model.assembly, basis), basis,
                                  band_hz=(0.0, WHOLE_SPECTRUM_HZ), return_shapes=False)
    lo, hi = op.band_hz
    f_all = np.asarray(whole.frequency_hz)
    cm = ComplexModes(eigenvalues=np.asarray(whole.eigenvalues)[(f_all >= lo) & (f_all <= hi)],
                      band_hz=(lo, hi), max_real_root=whole.max_real_root,
                      n_zero_roots=whole.n_zero_roots)
    timings["cea_s"] = time.perf_counter() - t0
    if time_step_s is None:
        f_top = max((float(f) for f, r in zip(cm.frequency_hz, cm.real_part, strict=True)
                     if r > 0), default=0.0)
        time_step_s = MAX_TIME_STEP_S if f_top <= 0 else min(
            MAX_TIME_STEP_S, 1.0 / (STEPS_PER_PERIOD * f_top))
    n_steps = _check_settings(duration_s, time_step_s, perturbation_m_s, seed)
    t0 = time.perf_counter()
    system, yoke = wiper_system(model, basis, regularisation_m_s=regularisation_m_s)
    v0 = initial_velocity(system, basis, op.band_high_hz, perturbation_m_s, seed)
    timings["system_s"] = time.perf_counter() - t0
    th = integrate(system, np.zeros(system.n_dofs), v0, time_step_s=time_step_s,
                   n_steps=n_steps, output_rows=yoke, progress=progress,
                   tolerance=NEWTON_TOLERANCE, partial=True,
                   stop_at_onset=bool(stop_at_onset))
    timings["integrate_s"] = th.timings_s["integrate_s"]
    out: dict[str, Any] = {
        "parameters": {**design.to_dict(), **op.to_dict(), "fidelity": fidelity,
                       "effects": effects.active},
        "settings": {"duration_s": float(duration_s), "time_step_s": float(time_step_s),
                     "perturbation_m_s": float(perturbation_m_s), "seed": int(seed),
                     "regularisation_m_s": float(regularisation_m_s), "n_steps": n_steps,
                     "stop_at_onset": bool(stop_at_onset),
                     "n_coordinates": int(system.n_dofs),
                     "n_contact_points": int(system.contacts.n_points),
                     "transverse_friction": system.contacts.axial is not None},
        **analyse_history(th, band_high_hz=op.band_high_hz),
        "completed": th.failure is None,
        "failure": th.failure,
        "stopped_at_onset": bool(th.stopped_at_onset),
        "cea_instability_index": cm.instability_index,
        **_whole_spectrum(whole, hi, projection_cutoff_hz(op.band_high_hz), time_step_s),
        "cea_chatter_index": cm.summary()["chatter_index"],
        "cea_dominant_frequency_hz": cm.dominant_frequency_hz,
        "cea_mode_frequencies_hz": [float(f) for f in cm.frequency_hz],
        "cea_mode_real_parts": [float(r) for r in cm.real_part],
        "newton_iterations": int(th.newton_iterations),
        "factorisations": int(th.factorisations),
        "converged": bool(model.preload.converged),
    }
    if th.failure is not None:  # a blown-up run has no settled amplitude to report
        out.update(amplitude_m_s2=None, amplitude_axes_m_s2=None, amplitude_db=None)
    timings["total_s"] = time.perf_counter() - t_all
    out["timings_s"] = timings
    out["record"] = {"time_s": th.acceleration_time_s,
                     **{f"accel_{ax}_m_s2": th.acceleration[:, i] for i, ax in enumerate(_AXES)}}
    return out


#: The scalars of :func:`simulate` that :func:`evaluate_simulated` adds to the CEA record
#: (``dominant_frequency_hz`` is renamed: the CEA record has its own).
_SWEEP_OUTPUTS = ("chatter", "limit_cycle", "amplitude_m_s2", "amplitude_db", "growth_rate_1_s",
                  "stick_fraction", "separation_fraction", "energy_ratio", "nonlinear_onset_s",
                  "peak_magnitude_m_s2", "dominant_frequency_full_band_hz", "completed",
                  "newton_iterations", "cea_instability_index", "stopped_at_onset",
                  "cea_step_growth_1_s", "cea_step_growth_hz",
                  "cea_unstable_above_band", "cea_above_band_largest_real_part_1_s",
                  "cea_above_band_largest_real_part_hz")


def evaluate_simulated(parameters: Mapping[str, Any] | None = None,
                       **kwargs: Any) -> dict[str, Any]:
    """The sweep runner's call with the simulation: ``fem.evaluate``'s record plus the run.

    Accepts the names of ``fem.evaluate`` and :data:`SIMULATION_KEYS` (``duration_s``,
    ``time_step_s``, ``perturbation_m_s``, ``simulation_seed``, ``stop_at_onset``; defaults as
    :func:`simulate`). Adds ``chatter``, ``amplitude_m_s2``, ``amplitude_db``,
    ``growth_rate_1_s``, ``stick_fraction``, ``separation_fraction`` and the other scalars
    of :func:`simulate`, with ``simulated_frequency_hz`` for the simulation's dominant
    frequency, ``simulated_time_step_s`` (the step taken) and ``time_simulate_s``. The
    preload is solved once for both (cached). With ``holder_tilt_tolerance_deg``
    (``fem.evaluate``: the CEA at both ends of the tolerance, the worse end's record) the run
    is made at the worse end's holder tilt.
    """
    from fem.pipeline import evaluate

    params = {**(parameters or {}), **kwargs}
    settings = {k: params.pop(k) for k in SIMULATION_KEYS if k in params}
    settings = {k: v for k, v in settings.items() if v is not None}
    seed = settings.pop("simulation_seed", 0)
    if isinstance(seed, float) and seed.is_integer():
        seed = int(seed)
    rec = evaluate({**params, "reuse_preload": True})
    run_params = {k: v for k, v in params.items() if k != "holder_tilt_tolerance_deg"}
    if rec.get("worst_holder_tilt_deg") is not None:  # a tilt tolerance: the worse end
        run_params["holder_tilt_deg"] = rec["worst_holder_tilt_deg"]
    t0 = time.perf_counter()
    run = simulate({**run_params, "reuse_preload": True}, seed=seed, **settings)
    for key in _SWEEP_OUTPUTS:
        rec[key] = run[key]
    rec["simulated_frequency_hz"] = run["dominant_frequency_hz"]
    rec["simulated_time_step_s"] = run["settings"]["time_step_s"]
    rec["time_simulate_s"] = time.perf_counter() - t0
    return rec


def _parameter_ranges() -> dict[str, Any]:
    from fem.pipeline import evaluate

    return {**evaluate.parameter_ranges, **_SIMULATION_RANGES}


_SIMULATION_RANGES = {
    "duration_s": (0.05, 60.0),
    "time_step_s": (1e-6, 2e-3),
    "perturbation_m_s": (1e-9, 0.1),
    "simulation_seed": (0, 2**31 - 1),
    "stop_at_onset": (True, False),
}

evaluate_simulated.parameter_ranges = _parameter_ranges()  # type: ignore[attr-defined]
