"""An analytic "toy wiper": two Hoffmann-type friction mode-coupling pairs, and toy effects.

Why it exists: the reconciliation statistics must be tested on data with a known hidden
effect, thousands of times, which the FE model is far too slow for. The toy has the same
interface (:class:`studies.reconcile.model.ForwardModel`) and the same physics *signatures*
as the FE effects: which conditions an effect acts on and in which direction.

The base model
--------------
Two independent 2-DOF oscillators (unit modal mass), each a tangential DOF ``x`` and a
normal DOF ``y`` coupled by a structural spring ``-k_c`` and pressed onto the glass by a
contact spring ``k_n``. Friction turns the normal contact force into a tangential one,
``mu * k_n * y``, which makes the stiffness unsymmetric::

    K = [[k_x, -k_c + mu*k_n],      C = diag(c_x, c_y)
         [-k_c,  k_y + k_n  ]]

Eigenvalues of ``s^2 I + s C + K = 0`` follow from the 4x4 state matrix; two modes merge and
one turns unstable once ``mu`` exceeds about ``|k_x - k_y - k_n| / k_n`` (mode coupling).

* pair ``L`` ("blade along its length with levers and arm"): modes near 11-14 Hz;
* pair ``H`` ("lip and neck of the rubber"): modes near 40-70 Hz.

Conditions enter through physically motivated (not fitted) laws:

* friction ``mu``: the ``friction_coefficient`` column when known, else 0.9 dry / 0.45 wet,
  times the calibration parameter ``friction_scale``;
* the lip bends over under friction, softening the tangential stiffness:
  ``k_x = k_x0 * (1 - 0.25 mu)``;
* Hertz-like line contact: ``k_n = k_n0 * (arm_force_n / 10 N)^(1/3)``;
* the neck is a short beam hinge: the H pair's stiffness scales with
  ``(neck_width_mm / 1 mm)^1.5 / (neck_height_mm / 1 mm)^0.5``, times 1.2 with a shoulder
  edge (``shoulder_edge_mm > 0``);
* ``stiffness_factor`` (calibration parameter) scales all structural stiffness.

Speed does not enter the base model (the reference analysis found it barely mattered).
Modal-test rows return the component mode from the reference FE table
(``component_modes.csv``, ``reference_fe_hz``), the rubber blade's scaled by
``sqrt(stiffness_factor)``.

Toy effects (strength 0 is the base model, exactly: an effect with zero strength is skipped)
-------------------------------------------------------------------------------------------
``water_film``   wet rows only: friction times ``(1 - s)`` and squeeze-film damping on ``y``.
``stribeck``     friction falls with speed: ``mu * (1 + s exp(-v / 1.2 rad/s))`` and the
                 negative slope adds negative damping on ``x``; grows at low speed.
``viscoelastic`` rubber storage modulus rises with frequency, ``E(f) = E0 (1 + s f/100 Hz)``:
                 each mode moves by ``sqrt(1 + s f/100)`` (more at higher frequency; also the
                 rubber-blade modal tests) and gains loss ``eta = 0.3 s f/100``.
``curved_glass`` the curved screen forces the blade to conform; the vertebra's conforming
                 load adds contact stiffness ``k_n * (1 + s * 10 N / arm_force_n)``: the
                 shift grows as the arm force falls.
``rubber_temperature`` frictional heating ``dT = s * (mu/0.9) (F/10 N) (v/2 rad/s)`` kelvin
                 softens the rubber (H pair) by ``exp(-dT / 25 K)``: dry, fast, heavy rows.

Extra effects can be plugged in (tests use a twin and an effect outside the library) with
:class:`ToyEffect`: a spec plus a function applied at one stage of the computation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from chatter import InvalidParameter
from studies.reconcile.model import (
    EffectSpec,
    check_effects,
    check_params,
    empty_prediction,
)

__all__ = ["TOY_EFFECTS", "ToyEffect", "ToyState", "ToyWiperModel"]

TWO_PI = 2.0 * math.pi
MU_DRY = 0.9
MU_WET = 0.45
F_REF_N = 10.0
V_REF_RAD_S = 2.0
LIP_SOFTENING = 0.25
BAND_HZ = (0.0, 100.0)

#: Modal-test frequencies the toy returns (reference FE model values, component_modes.csv).
COMPONENT_MODES_HZ = {
    ("windscreen", 1): 207.0,
    ("windscreen", 2): 248.0,
    ("windscreen", 3): 319.0,
    ("rubber_blade", 1): 42.0,
    ("rubber_blade", 2): 152.0,
    ("rubber_blade", 3): 281.0,
    ("primary_lever", 1): 247.0,
    ("levers", 1): 705.0,
    ("levers", 2): 857.0,
}
RUBBER_COMPONENTS = ("rubber_blade",)

# Pair constants (dimensionless, in units of omega0^2): K = w0^2 [[1 - a mu, -c + mu n],
# [-c, 1 + dy + n]], damping ratio zeta on both DOFs.
_PAIRS = {
    "L": {"f0": 11.5, "a": 0.3, "n": 0.4, "dy": -0.58, "c": 0.12, "zeta": 0.005},
    "H": {"f0": 40.0, "a": 0.5, "n": 0.4, "dy": -0.7, "c": 0.12, "zeta": 0.01},
}


class ToyState:
    """Per-condition arrays the toy's stages read and the effects modify in place.

    Shapes: every array is ``(n,)`` over the operating rows being evaluated. Built from the
    condition arrays of :func:`_condition_arrays` (read-only, shared between calls).
    """

    def __init__(self, arrays: Mapping[str, np.ndarray]) -> None:
        self.n = n = int(arrays["wet"].size)
        self.wet = arrays["wet"]
        self.speed_rad_s = arrays["speed_rad_s"]
        self.arm_force_n = arrays["arm_force_n"]
        self.known_mu = arrays["friction_coefficient"]
        self.neck_width_mm = arrays["neck_width_mm"]
        self.neck_height_mm = arrays["neck_height_mm"]
        self.shoulder_edge_mm = arrays["shoulder_edge_mm"]
        # filled by the stages
        self.mu = np.zeros(n)
        self.damping_add = {p: {"x": np.zeros(n), "y": np.zeros(n)} for p in _PAIRS}
        self.stiffness = {}
        self.freq_hz = {}
        self.real_per_s = {}


def _condition_arrays(conditions: pd.DataFrame) -> dict[str, np.ndarray]:
    """The columns the toy reads, as read-only numpy arrays (defaults filled in)."""
    n = len(conditions)
    kind = (
        conditions["kind"].astype(str).to_numpy()
        if "kind" in conditions.columns
        else np.full(n, "operating")
    )
    modal = kind == "modal_test"
    op = ~modal
    glass = (
        conditions["glass"].astype(str).to_numpy() if "glass" in conditions.columns
        else np.full(n, "dry")
    )
    out = {
        "modal": modal,
        "operating_rows": np.flatnonzero(op),
        "wet": glass[op] == "wet",
        "speed_rad_s": _column(conditions, "speed_rad_s", V_REF_RAD_S)[op],
        "arm_force_n": _column(conditions, "arm_force_n", F_REF_N)[op],
        "friction_coefficient": _column(conditions, "friction_coefficient", np.nan)[op],
        "neck_width_mm": _column(conditions, "neck_width_mm", 1.0)[op],
        "neck_height_mm": _column(conditions, "neck_height_mm", 1.0)[op],
        "shoulder_edge_mm": _column(conditions, "shoulder_edge_mm", 0.0)[op],
    }
    if modal.any():
        comp = conditions["component"].astype(str).to_numpy()[modal]
        mode = pd.to_numeric(conditions["mode"], errors="coerce").to_numpy(dtype=float)[modal]
        out["component"] = comp
        out["component_hz"] = np.array(
            [
                COMPONENT_MODES_HZ.get((c, int(m)), np.nan) if np.isfinite(m) else np.nan
                for c, m in zip(comp, mode, strict=True)
            ]
        )
    for value in out.values():
        value.setflags(write=False)
    return out


@dataclass(frozen=True)
class ToyEffect:
    """A toy effect: its spec and hooks run at the stages of the toy's computation.

    Stages, in order: ``friction(state, s)`` (modify ``state.mu`` and
    ``state.damping_add[pair][dof]``), ``stiffness(state, s)`` (modify
    ``state.stiffness[pair][key]``), ``modes(state, s)`` (modify ``state.freq_hz[pair]`` and
    ``state.real_per_s[pair]``, arrays of shape ``(n, 2)``), and for modal-test rows
    ``modal(component, freq_hz, s) -> freq_hz``. Hooks left ``None`` are skipped.
    """

    spec: EffectSpec
    friction: Callable[[ToyState, float], None] | None = None
    stiffness: Callable[[ToyState, float], None] | None = None
    modes: Callable[[ToyState, float], None] | None = None
    modal: Callable[[np.ndarray, np.ndarray, float], np.ndarray] | None = None


def _column(conditions: pd.DataFrame, name: str, default: float) -> np.ndarray:
    if name not in conditions.columns:
        return np.full(len(conditions), float(default))
    values = pd.to_numeric(conditions[name], errors="coerce").to_numpy(dtype=float)
    if not math.isnan(default):
        values = np.where(np.isnan(values), default, values)
    return values


# ---------------------------------------------------------------- built-in toy effects


def _water_film(state: ToyState, s: float) -> None:
    state.mu = np.where(state.wet, state.mu * (1.0 - s), state.mu)
    for pair, spec in _PAIRS.items():
        omega = TWO_PI * spec["f0"]
        state.damping_add[pair]["y"] += np.where(state.wet, 2.0 * 0.02 * s * omega, 0.0)


def _water_film_contact(state: ToyState, s: float) -> None:
    # the film is a compliant layer in series with the rubber contact
    for pair in state.stiffness:
        state.stiffness[pair]["kn"] = np.where(
            state.wet, state.stiffness[pair]["kn"] / (1.0 + s), state.stiffness[pair]["kn"]
        )


def _stribeck(state: ToyState, s: float) -> None:
    decay = np.exp(-state.speed_rad_s / 1.2)
    mu0 = state.mu.copy()
    state.mu = mu0 * (1.0 + s * decay)
    for pair, spec in _PAIRS.items():
        omega = TWO_PI * spec["f0"]
        # slope d(mu)/dv < 0 times the normal load: negative damping, largest at low speed
        state.damping_add[pair]["x"] -= 2.0 * 0.01 * s * omega * (mu0 / MU_DRY) * decay


def _viscoelastic_modes(state: ToyState, s: float) -> None:
    for pair in state.freq_hz:
        f = state.freq_hz[pair]
        ratio = f / 100.0
        state.freq_hz[pair] = f * np.sqrt(1.0 + s * ratio)
        # loss factor eta adds a decay eta * omega / 2
        state.real_per_s[pair] = state.real_per_s[pair] - 0.3 * s * ratio * TWO_PI * f / 2.0


def _viscoelastic_modal(component: np.ndarray, freq_hz: np.ndarray, s: float) -> np.ndarray:
    rubber = np.isin(component, RUBBER_COMPONENTS)
    return np.where(rubber, freq_hz * np.sqrt(1.0 + s * freq_hz / 100.0), freq_hz)


def _curved_glass(state: ToyState, s: float) -> None:
    factor = 1.0 + s * F_REF_N / state.arm_force_n
    for pair in state.stiffness:
        state.stiffness[pair]["kn"] = state.stiffness[pair]["kn"] * factor


def _rubber_temperature(state: ToyState, s: float) -> None:
    heat = (state.mu / MU_DRY) * (state.arm_force_n / F_REF_N) * (state.speed_rad_s / V_REF_RAD_S)
    softening = np.exp(-s * heat / 25.0)
    for key in ("kx", "ky", "kc"):
        state.stiffness["H"][key] = state.stiffness["H"][key] * softening


TOY_EFFECTS: tuple[ToyEffect, ...] = (
    ToyEffect(
        EffectSpec(
            "water_film",
            0.8,
            "water film on wet glass: lowers the effective friction and adds squeeze-film "
            "damping",
            "fraction of wet friction removed",
            "wet rows only; frequencies shift through the friction-softened lip, "
            "wet chatter weakens",
        ),
        friction=_water_film,
        stiffness=_water_film_contact,
    ),
    ToyEffect(
        EffectSpec(
            "stribeck",
            1.5,
            "Stribeck falling friction: friction rises and its negative slope adds negative "
            "damping as the sliding speed falls",
            "relative friction rise at zero speed",
            "grows at low speed on both glasses (more on dry); destabilising",
        ),
        friction=_stribeck,
    ),
    ToyEffect(
        EffectSpec(
            "viscoelastic",
            1.0,
            "rubber viscoelasticity: storage modulus rising with frequency, with loss",
            "relative modulus rise at 100 Hz",
            "shifts every frequency up, more at higher frequency (rubber modal tests most); "
            "adds damping",
        ),
        modes=_viscoelastic_modes,
        modal=_viscoelastic_modal,
    ),
    ToyEffect(
        EffectSpec(
            "curved_glass",
            1.0,
            "curved windscreen: the conforming load redistributes the contact, stiffening it",
            "relative contact-stiffness rise at 10 N arm force",
            "frequencies rise, more at low arm force; both glasses",
        ),
        stiffness=_curved_glass,
    ),
    ToyEffect(
        EffectSpec(
            "rubber_temperature",
            40.0,
            "rubber temperature: frictional heating softens the rubber lip and neck",
            "K rise at mu=0.9, 10 N, 2 rad/s",
            "lip/neck (higher) frequencies fall with friction x force x speed: dry, fast, "
            "heavy rows most",
        ),
        stiffness=_rubber_temperature,
    ),
)


class ToyWiperModel:
    """The analytic toy wiper (see the module docstring); a :class:`ForwardModel`.

    ``effects`` selects the library (default: all of :data:`TOY_EFFECTS`); ``extra_effects``
    appends more (e.g. a test's twin or out-of-library effect).
    """

    name = "toy"
    instability_scale_per_s = 1.0
    calibration_parameters = {
        "friction_scale": (0.6, 1.6, 1.0),
        "stiffness_factor": (0.7, 1.4, 1.0),
    }

    #: the component modes a modal test can measure (for the separating-measurement search)
    modal_test_candidates = tuple(COMPONENT_MODES_HZ)

    def __init__(
        self,
        effects: Sequence[ToyEffect] | None = None,
        extra_effects: Sequence[ToyEffect] = (),
    ) -> None:
        chosen = tuple(TOY_EFFECTS if effects is None else effects) + tuple(extra_effects)
        names = [e.spec.name for e in chosen]
        if len(set(names)) != len(names):
            raise InvalidParameter(f"toy effects: duplicate names in {names}")
        self._toy_effects = {e.spec.name: e for e in chosen}
        self.effects = {e.spec.name: e.spec for e in chosen}
        self._memo: dict[int, tuple] = {}

    def without(self, *names: str) -> ToyWiperModel:
        """The same toy with the named effects removed from its library."""
        return ToyWiperModel(
            effects=[e for n, e in self._toy_effects.items() if n not in names]
        )

    def predict(
        self,
        conditions: pd.DataFrame,
        params: Mapping[str, float],
        effects: Mapping[str, float],
    ) -> pd.DataFrame:
        """Predictions per condition row (columns as in :mod:`studies.reconcile.model`)."""
        params = check_params(self, params)
        strengths = check_effects(self, effects)
        arrays = self._arrays(conditions)
        n = len(conditions)
        cols = empty_prediction(n)
        if arrays["operating_rows"].size:
            self._operating(arrays, params, strengths, arrays["operating_rows"], cols)
        if arrays["modal"].any():
            cols["frequency_hz"][arrays["modal"]] = self._modal(arrays, params, strengths)
        return pd.DataFrame(cols, index=conditions.index)

    def _arrays(self, conditions: pd.DataFrame) -> dict[str, np.ndarray]:
        """Condition arrays, memoised per table object (the workflow reuses one table for
        hundreds of calls; the object itself is kept so its id cannot be recycled)."""
        key = id(conditions)
        hit = self._memo.get(key)
        if hit is not None and hit[0] is conditions and hit[1] == conditions.shape:
            return hit[2]
        arrays = _condition_arrays(conditions)
        if len(self._memo) >= 64:
            self._memo.pop(next(iter(self._memo)))
        self._memo[key] = (conditions, conditions.shape, arrays)
        return arrays

    # ------------------------------------------------------------------ internals

    def _ordered(self, strengths: Mapping[str, float], stage: str):
        for name, effect in self._toy_effects.items():
            s = strengths.get(name, 0.0)
            hook = getattr(effect, stage)
            if s > 0 and hook is not None:
                yield hook, s

    def _operating(self, arrays, params, strengths, rows_out, cols) -> None:
        state = ToyState(arrays)
        base_mu = np.where(state.wet, MU_WET, MU_DRY) * params["friction_scale"]
        state.mu = np.where(np.isnan(state.known_mu), base_mu, state.known_mu)
        for hook, s in self._ordered(strengths, "friction"):
            hook(state, s)
        kappa = params["stiffness_factor"]
        neck = (state.neck_width_mm**1.5) / np.sqrt(state.neck_height_mm)
        neck = neck * np.where(state.shoulder_edge_mm > 0, 1.2, 1.0)
        for pair, spec in _PAIRS.items():
            geom = neck if pair == "H" else np.ones(state.n)
            w2 = (TWO_PI * spec["f0"]) ** 2
            state.stiffness[pair] = {
                "kx": w2 * kappa * geom * (1.0 - spec["a"] * state.mu),
                "ky": w2 * kappa * geom * (1.0 + spec["dy"]),
                "kc": w2 * kappa * geom * spec["c"],
                "kn": w2 * spec["n"] * np.cbrt(state.arm_force_n / F_REF_N),
            }
        for hook, s in self._ordered(strengths, "stiffness"):
            hook(state, s)
        n = state.n
        a = np.zeros((len(_PAIRS), n, 4, 4))
        for p, (pair, spec) in enumerate(_PAIRS.items()):
            st = state.stiffness[pair]
            c0 = 2 * spec["zeta"] * TWO_PI * spec["f0"]
            a[p, :, 0, 2] = a[p, :, 1, 3] = 1.0
            a[p, :, 2, 0] = -st["kx"]
            a[p, :, 2, 1] = st["kc"] - state.mu * st["kn"]
            a[p, :, 3, 0] = st["kc"]
            a[p, :, 3, 1] = -(st["ky"] + st["kn"])
            a[p, :, 2, 2] = -(c0 + state.damping_add[pair]["x"])
            a[p, :, 3, 3] = -(c0 + state.damping_add[pair]["y"])
        # state matrix of s^2 I + s C + K: one batched eigen solve for both pairs
        lam = np.linalg.eigvals(a.reshape(-1, 4, 4)).reshape(len(_PAIRS), n, 4)
        for p, pair in enumerate(_PAIRS):
            # keep one of each conjugate pair (positive imaginary part); overdamped roots drop
            freq = lam[p].imag / TWO_PI
            keep = freq > 1e-9
            state.freq_hz[pair] = np.where(keep, freq, np.nan)
            state.real_per_s[pair] = np.where(keep, lam[p].real, np.nan)
        for hook, s in self._ordered(strengths, "modes"):
            hook(state, s)
        freq = np.concatenate([state.freq_hz[p] for p in _PAIRS], axis=1)
        real = np.concatenate([state.real_per_s[p] for p in _PAIRS], axis=1)
        in_band = (freq > BAND_HZ[0]) & (freq <= BAND_HZ[1])
        real_band = np.where(in_band, real, -np.inf)
        idx = np.argmax(real_band, axis=1)
        rows = np.arange(state.n)
        lead = real_band[rows, idx]
        lead_f = freq[rows, idx]
        valid = np.isfinite(lead)
        cols["instability_index"][rows_out] = np.where(valid, lead, np.nan)
        cols["least_stable_frequency_hz"][rows_out] = np.where(valid, lead_f, np.nan)
        cols["dominant_frequency_hz"][rows_out] = np.where(valid & (lead > 0), lead_f, np.nan)
        order = np.argsort(np.where(in_band, freq, np.inf), axis=1)
        f_sorted = np.take_along_axis(freq, order, axis=1)
        r_sorted = np.take_along_axis(real, order, axis=1)
        b_sorted = np.take_along_axis(in_band, order, axis=1)
        for j, i in enumerate(rows_out):
            band = b_sorted[j]
            f_j = f_sorted[j, band].tolist()
            cols["mode_frequencies_hz"][i] = tuple(f_j)
            cols["mode_real_parts"][i] = tuple(r_sorted[j, band].tolist())
            cols["unstable_frequencies_hz"][i] = tuple(
                f for f, r in zip(f_j, r_sorted[j, band].tolist(), strict=True) if r > 0
            )

    def _modal(self, arrays, params, strengths) -> np.ndarray:
        comp = arrays["component"]
        freq = arrays["component_hz"]
        rubber = np.isin(comp, RUBBER_COMPONENTS)
        freq = np.where(rubber, freq * math.sqrt(params["stiffness_factor"]), freq)
        for name, effect in self._toy_effects.items():
            s = strengths.get(name, 0.0)
            if s > 0 and effect.modal is not None:
                freq = effect.modal(comp, freq, s)
        return freq
