"""An FE emulator as a reconciliation model: FE records on adaptive per-condition grids.

Why: the workflow needs thousands of predictions (calibration, candidate refits, pairs,
held-out folds, profiles) and one coarse FE evaluation takes seconds. The complex modes of
one operating condition depend smoothly on the two things the workflow varies there: the
calibrated friction coefficient and the strength of a candidate effect. So, per distinct
operating condition (geometry, glass, speed, arm force), the FE evaluator runs on

* the **base column**: friction nodes spanning the bounds of the calibration parameter that
  acts on the row (``friction_dry`` or ``friction_wet``; one node at the row's value when
  its friction is known), no effect; ``n_friction`` evenly spaced to start with;
* one **strength grid per effect**: friction nodes (a subset of the base column's) x
  strengths ``0 .. max_strength`` (``n_strength`` to start with; the s = 0 nodes are the
  base column). An effect whose record at full strength equals the base record (to 1e-9)
  is *inactive* at that condition (``water_film`` on dry glass) and its grid is not run.

**Modes tracked by shape.** Each record's complex modes are assigned to tracks node to node
(outward from the middle friction node, and along strength from 0) by the modal assurance
criterion of their shape signatures (:mod:`studies.reconcile.fe_signatures`; Hungarian
assignment on ``1 - MAC``, a pair with MAC below 0.5 never matched, frequencies never more
than max(5 Hz, 50 %) apart), falling back to the nearest complex eigenvalue for modes
without a signature. Two modes that cross in frequency between two nodes keep their
identity.

**Interpolation.** Each track's frequency and real part: monotone cubic (PCHIP) along
friction on the base column; an effect's change from the base (``record - base`` at its
nodes, zero at strength 0) PCHIP along friction, then along strength, added to the base
interpolated at the same friction. At a grid node the FE record itself is returned (strength
0 at a friction node is the FE record exactly), and strength -> 0 tends to the base
continuously. In an interval where a track is present at one end only, it is present on the
half nearer that end, with an error of its own size (below). Two effects at once (pairs, and
a second round after a first effect is named) add the two one-effect changes: an
**approximation**, checked by the final confirmation against direct FE.

**Untrusted records are no nodes.** A grid record whose preload did not converge or whose
steady sliding state is statically unstable (:func:`untrusted_reason`, the trust flags
``surrogate.study.trusted_rows`` reads) linearises about a state the wiper never sits in: its
complex roots are not modes between its neighbours. It is left out of every interpolant (and
not returned at its own node), each axis interpolates across it from the trusted nodes, and
tracks continue from trusted nodes, so a root only a divergent node has is carried nowhere.
:meth:`FEEmulator.untrusted_nodes` (and ``grid(row)["untrusted"]``) lists them with the
reason. Where no trusted node brackets a query the nearest trusted value is returned with an
infinite error (counted in ``stats()["n_unbracketed_predictions"]``): the likelihood then
learns nothing from it instead of an extrapolation.

**The emulator's own error.** Along each axis, the leave-one-node-out error of every
interior trusted node (the node's value against the interpolant of the others) estimates the
error of the adjacent intervals: an interval's estimate is :data:`LOO_SAFETY` (1.5) times the
largest such error of its end nodes and their neighbours, times ``4 u (1 - u)`` at local
coordinate ``u`` (zero at the nodes). On smooth test functions (sines, exponentials, square
roots, tanh steps, 3-17 nodes) the actual PCHIP error reached at most 1.15 times the
unscaled estimate, hence the factor; near a kink (a mode coupling's onset) it can be
exceeded, which the final confirmation by direct FE guards against. An interval with no
estimate (two trusted nodes) uses its own change; one that spans a left-out node is at least
:data:`LOO_SAFETY` times the distance of that record's shared tracks from the interpolant
across it. The errors of the base along friction and of the effect's change along friction
and along strength add up (an estimate for each tracked mode). A track present at one end of
an interval only carries its own real part and its offset to the nearest mode at the other
end (:func:`one_ended_errors`). The predictions carry the errors
(``mode_frequency_errors_hz``, ``mode_real_part_errors_per_s``, ``instability_error_per_s``)
and the likelihood adds them to the measurement's uncertainty: a coarse grid widens the
evidence instead of shifting it.

**Adaptive refinement, where the decision is made.** :meth:`FEEmulator.refine` takes the
workflow's fitted points (base fit, every candidate's fit) and bisects the base interval,
the effect's friction interval or its strength interval that holds each point wherever the
estimated error of a chatter-band mode there exceeds ``tolerance_hz`` or
``tolerance_per_s``, up to ``max_friction_nodes`` / ``max_strength_nodes`` per axis and
``max_refinement_runs`` FE runs per call, the worst intervals (error over tolerance) first;
the workflow passes the base fit and the fits of the candidates near a decision (Holm
p < 0.5) and then decides again. :meth:`FEEmulator.direct_predict` is the exact model behind the
emulator (one FE run per condition), used to confirm the final fit.

The prediction reads the modes of the **chatter band** ``band_hz`` (default 0-100 Hz, the
band in which the rig's peaks are read): the FE record's 0-500 Hz band also holds modes at
300-400 Hz that the Stribeck effect drives to growth rates of 10^3 1/s.

FE runs go through an injected ``map`` (serial, joblib, dask; results may come in any
order) in batches of one condition and friction node (so the preload, reused with
``reuse_preload``, is solved once per batch for the effects that act after it), with
progress (records done / total, rate, ETA) on stderr when ``progress`` is set, and every
record is cached on disk atomically as it is made (``cache_dir``; key = every input of the
evaluation and the evaluator's identity, for ``fem.evaluate`` a hash of the ``fem``
sources), so an interrupted build resumes.
"""

from __future__ import annotations

import bisect
import hashlib
import json
import logging
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter, StudyError
from studies.reconcile.fe_model import condition_point
from studies.reconcile.model import (
    EffectSpec,
    check_effects,
    check_params,
    condition_kinds,
    empty_prediction,
)

logger = logging.getLogger(__name__)

__all__ = [
    "FE_CHATTER_BAND_HZ",
    "FE_FIXED",
    "FEComponentModes",
    "FEEmulator",
    "GRID_LIMITS",
    "band_summary",
    "check_band",
    "fe_emulator",
    "fem_source_id",
    "joblib_map",
]

Record = Mapping[str, Any]

#: Accepted initial grid sizes (friction nodes, strength nodes including 0): at least three,
#: so that every axis has a leave-one-node-out error from the start.
GRID_LIMITS = {"n_friction": (3, 9), "n_strength": (3, 7)}
#: Records of an inactive effect equal the base record to this relative tolerance.
_SAME_RTOL = 1e-9
#: Two modes are the same track only if the MAC of their signatures is at least this.
MIN_TRACKING_MAC = 0.5
#: Floors of the error of a track in an interval where it is present at one end only
#: (:func:`one_ended_errors`: frequency at least this or 5 % of the frequency, real part at
#: least this); the error itself is the track's own real part and its offset to the nearest
#: mode at the other end.
MISSING_ERROR_HZ = 1.0
MISSING_ERROR_PER_S = 5.0
#: Safety factor on the leave-one-node-out estimate of an interval's error (on smooth test
#: functions the actual PCHIP error reached 1.15 times the unscaled estimate, docstring).
LOO_SAFETY = 1.5


def check_band(band_hz) -> tuple[float, float]:
    """``(low, high)`` in Hz, ``0 <= low < high`` (``fem.cea.check_band``, imported only
    when used, so that the toy model's reconciliation does not load the FE package)."""
    from fem.cea import check_band as fem_check_band

    return fem_check_band(band_hz)


def _check_grid(name: str, value: int) -> int:
    lo, hi = GRID_LIMITS[name]
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        raise InvalidParameter(f"{name}: expected an integer in {lo}..{hi}, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------------------------
# FE runs: batches, disk cache


def _key(evaluator_id: str, point: Mapping[str, Any]) -> str:
    text = json.dumps({"evaluator": evaluator_id, "parameters": point}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:40]


def _run_batch(task: tuple) -> tuple[int, list[dict], float]:
    """Evaluate one batch of points in order (one worker), caching each record as it comes."""
    from chatter.atomic import atomic_write_json

    batch_id, evaluate, evaluator_id, points, cache_dir = task
    start = time.process_time()
    out = []
    for point in points:
        try:
            record = dict(evaluate(dict(point)))
        except Exception as exc:  # report the failing point, then re-raise (as emcee does)
            raise StudyError(
                f"FE emulator: evaluation failed at {json.dumps(point, sort_keys=True)} "
                f"({type(exc).__name__}: {exc}); the records made so far are cached"
            ) from exc
        if cache_dir is not None:
            atomic_write_json(Path(cache_dir) / f"{_key(evaluator_id, point)}.json",
                              {"evaluator": evaluator_id, "parameters": point, "record": record})
        out.append(record)
    return batch_id, out, time.process_time() - start


# --------------------------------------------------------------------------------------------
# mode tracking


def _modes(record: Record) -> tuple[np.ndarray, np.ndarray]:
    f = np.asarray(record.get("mode_frequencies_hz") or [], dtype=float)
    r = np.asarray(record.get("mode_real_parts") or [], dtype=float)
    if f.shape != r.shape:
        raise StudyError("FE emulator: record's mode_frequencies_hz and mode_real_parts differ "
                         f"in length ({f.size} vs {r.size})")
    return f, r


def _signatures(record: Record, n: int) -> list[np.ndarray | None]:
    raw = record.get("mode_signatures")
    if not raw or len(raw) != n:
        return [None] * n
    return [None if s is None else np.asarray(s[0], float) + 1j * np.asarray(s[1], float)
            for s in raw]


def _mac(a: np.ndarray, b: np.ndarray) -> float:
    den = float(np.vdot(a, a).real * np.vdot(b, b).real)
    return float(abs(np.vdot(a, b)) ** 2 / den) if den > 0 else 0.0


def _match(prev: list[tuple[float, float, np.ndarray | None]],
           new: list[tuple[float, float, np.ndarray | None]]) -> np.ndarray:
    """For each new mode, the index into ``prev`` of the track it continues (-1: new track).

    Cost ``1 - MAC`` where both modes have a signature (MAC >= :data:`MIN_TRACKING_MAC`),
    else the distance of the complex eigenvalues in units of the frequency gate,
    ``hypot(df, dr / 2 pi) / max(5 Hz, 50 %)``; frequencies more than ``max(5 Hz, 50 %)``
    apart are never matched. Hungarian assignment (``scipy.optimize.linear_sum_assignment``).
    """
    from scipy.optimize import linear_sum_assignment

    out = np.full(len(new), -1)
    if not prev or not new:
        return out
    big = 1e9
    cost = np.full((len(prev), len(new)), big)
    for a, (pf, pr, ps) in enumerate(prev):
        gate = max(5.0, 0.5 * pf)
        for b, (f, r, s) in enumerate(new):
            if abs(pf - f) > gate:
                continue
            if ps is not None and s is not None and ps.shape == s.shape:
                mac = _mac(ps, s)
                if mac >= MIN_TRACKING_MAC:
                    cost[a, b] = 1.0 - mac
            else:
                cost[a, b] = 1.0 + math.hypot(pf - f, (pr - r) / (2 * math.pi)) / gate
    rows, cols = linear_sum_assignment(cost)
    for a, b in zip(rows, cols, strict=True):
        if cost[a, b] < big:
            out[b] = a
    return out


def untrusted_reason(record: Record) -> str | None:
    """Why an FE record is not a steady sliding state to interpolate (None: it is).

    The record's trust flags (``surrogate.study.TRUST_COLUMNS``: ``converged``,
    ``steady_sliding_stable``; read by ``surrogate.study.trusted_rows``, the one rule the
    sweeps' surrogates use; a flag the record lacks counts as true): a preload that did not
    converge, or a steady sliding state that is statically unstable (a positive real root,
    ``max_real_root``), linearises about a state the wiper never sits in, so the record's
    complex roots are not the modes between its trusted neighbours.
    """
    from surrogate.study import TRUST_COLUMNS, trusted_rows

    why = []
    for col in TRUST_COLUMNS:
        if col in record and not trusted_rows(pd.DataFrame([{col: record[col]}]), col)[0]:
            if col == "converged":
                why.append("preload not converged")
            elif col == "steady_sliding_stable":
                root = record.get("max_real_root")
                why.append("steady sliding statically unstable" + (
                    f" (max_real_root {float(root):.3g} 1/s)" if root is not None else ""))
            else:
                why.append(f"{col} false")
    return "; ".join(why) or None


class _Tracks:
    """Mode tracks over the nodes of one condition: node -> (frequency, real part) per track,
    and each tracked mode's signature. Only modes up to ``limit_hz`` are tracked. Untrusted
    nodes (:func:`untrusted_reason`) are tracked too (for the record), with their reason in
    ``untrusted``; the interpolants leave them out."""

    def __init__(self, limit_hz: float = math.inf) -> None:
        self.n = 0
        self.limit_hz = limit_hz
        self.values: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self.shapes: dict[tuple, dict[int, np.ndarray | None]] = {}
        self.untrusted: dict[tuple, str] = {}

    def trusted(self, node: tuple) -> bool:
        return node in self.values and node not in self.untrusted

    def prev(self, candidates: Iterable[tuple]) -> tuple | None:
        """The node a new node is tracked from: the first trusted tracked candidate (so a
        divergent node's roots never seed the tracks of its neighbours), else the first
        tracked one, else None."""
        candidates = [c for c in candidates if c in self.values]
        trusted = [c for c in candidates if c not in self.untrusted]
        return (trusted or candidates or [None])[0]

    def add(self, node: tuple, record: Record, prev: tuple | None) -> None:
        why = untrusted_reason(record)
        if why is not None:
            self.untrusted[node] = why
        f, r = _modes(record)
        sig = _signatures(record, f.size)
        keep = np.flatnonzero(f <= self.limit_hz)
        new = [(float(f[i]), float(r[i]), sig[i]) for i in keep]
        idx = np.full(len(new), -1)
        if prev is not None:
            pf, pr = self.at(prev)
            alive = [t for t in range(pf.size) if np.isfinite(pf[t])]
            old = [(float(pf[t]), float(pr[t]), self.shapes[prev].get(t)) for t in alive]
            hit = _match(old, new)
            idx = np.array([alive[h] if h >= 0 else -1 for h in hit], dtype=int)
        fresh = np.flatnonzero(idx < 0)
        idx[fresh] = self.n + np.arange(fresh.size)
        self.n += fresh.size
        tf, tr = np.full(self.n, np.nan), np.full(self.n, np.nan)
        for t, (fi, ri, _) in zip(idx, new, strict=True):
            tf[t], tr[t] = fi, ri
        self.values[node] = (tf, tr)
        self.shapes[node] = {int(t): m[2] for t, m in zip(idx, new, strict=True)}

    def at(self, node: tuple) -> tuple[np.ndarray, np.ndarray]:
        tf, tr = self.values[node]
        if tf.size < self.n:
            pad = np.full(self.n - tf.size, np.nan)
            tf, tr = np.concatenate([tf, pad]), np.concatenate([tr, pad])
        return tf, tr

    def stack(self, node: tuple) -> np.ndarray:
        """(T, 2): frequency and real part of every track at ``node``."""
        return np.stack(self.at(node), axis=-1)


# --------------------------------------------------------------------------------------------
# interpolation along one axis, and its leave-one-node-out error


def _locate(x: np.ndarray, t: float) -> tuple[int, float]:
    """Interval ``k`` of ``t`` (clipped to the nodes) and the local coordinate ``u``."""
    lo, hi = float(x[0]), float(x[-1])
    t = lo if t < lo else (hi if t > hi else float(t))
    k = min(max(bisect.bisect_left(x.tolist(), t) - 1, 0), x.size - 2)
    return k, (t - float(x[k])) / float(x[k + 1] - x[k])


class _Axis:
    """1-D interpolation of ``Y`` (nodes first) at a point: exact at nodes, PCHIP inside
    (Fritsch-Carlson slopes, scipy's end conditions), linear next to a missing value (NaN);
    in an interval with one end missing, the present end's value on the half nearer it and
    NaN on the other half. (scipy's ``PchipInterpolator`` refuses NaN.)"""

    def __init__(self, x: np.ndarray, Y: np.ndarray) -> None:
        self.x, self.Y = np.asarray(x, float), np.asarray(Y, float)
        self.d = _pchip_slopes(self.x, self.Y) if self.x.size >= 2 else None

    def __call__(self, t: float) -> np.ndarray:
        x, Y = self.x, self.Y
        hit = np.flatnonzero(x == t)
        if hit.size:
            return Y[hit[0]].copy()
        if self.d is None:
            raise StudyError(f"FE emulator: {t!r} is not the grid's single node {x[0]!r}")
        k, u = _locate(x, t)
        h = x[k + 1] - x[k]
        linear = Y[k] + u * (Y[k + 1] - Y[k])
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        with np.errstate(invalid="ignore"):
            smooth = h00 * Y[k] + h10 * h * self.d[k] + h01 * Y[k + 1] + h11 * h * self.d[k + 1]
        out = np.where(np.isfinite(smooth), smooth, linear)
        near = Y[k] if u < 0.5 else Y[k + 1]
        return np.where(np.isfinite(out), out, near)


def _pchip_slopes(x: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Node slopes of the monotone cubic (as ``scipy.interpolate.PchipInterpolator``), NaN
    next to a NaN value."""
    shape = (-1,) + (1,) * (Y.ndim - 1)
    h = np.diff(x).reshape(shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.diff(Y, axis=0) / h
        d = np.empty_like(Y)
        if x.size == 2:
            d[0] = d[1] = delta[0]
            return d
        h0, h1 = h[:-1], h[1:]
        w1, w2 = 2 * h1 + h0, h1 + 2 * h0
        dl, dr = delta[:-1], delta[1:]
        same = dl * dr > 0
        inner = (w1 + w2) / (w1 / dl + w2 / dr)
        d[1:-1] = np.where(same, inner, np.where(np.isnan(dl * dr), np.nan, 0.0))
        d[0] = _pchip_end(h[0], h[1], delta[0], delta[1])
        d[-1] = _pchip_end(h[-1], h[-2], delta[-1], delta[-2])
    return d


def _pchip_end(h0, h1, m0, m1):
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    d = np.where(np.sign(d) != np.sign(m0), 0.0, d)
    d = np.where((np.sign(m0) != np.sign(m1)) & (np.abs(d) > 3 * np.abs(m0)), 3 * m0, d)
    return np.where(np.isnan(m0) | np.isnan(m1), np.nan, d)


def loo_errors(x: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Leave-one-node-out error ``|interpolant without node k (x_k) - Y_k|`` of every
    interior node (NaN at the two end nodes and where a value is missing); ``Y`` nodes
    first."""
    x = np.asarray(x, float)
    Y = np.asarray(Y, float)
    out = np.full(Y.shape, np.nan)
    for k in range(1, x.size - 1):
        keep = np.ones(x.size, bool)
        keep[k] = False
        with np.errstate(invalid="ignore"):
            out[k] = np.abs(_Axis(x[keep], Y[keep])(x[k]) - Y[k])
    return out


def interval_errors(x: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Estimated interpolation error of each interval ``(n - 1, ...)`` (module docstring):
    :data:`LOO_SAFETY` times the largest leave-one-node-out error of its end nodes and their
    neighbours; where no node has an estimate (two nodes: no interior node to leave out, as
    when untrusted nodes were left out) the interval's own change ``|Y[k+1] - Y[k]|``; NaN
    where a value of the interval's ends is missing (:func:`one_ended_errors`)."""
    x = np.asarray(x, float)
    Y = np.asarray(Y, float)
    n = x.size
    loo = loo_errors(x, Y)
    out = np.full((n - 1,) + Y.shape[1:], np.nan)
    for k in range(n - 1):
        window = loo[max(k - 1, 0):min(k + 3, n)]
        seen = np.isfinite(window)
        est = np.where(seen.any(axis=0), np.max(np.where(seen, window, -np.inf), axis=0),
                       np.nan)
        ends_ok = np.isfinite(Y[k]) & np.isfinite(Y[k + 1])
        est = np.where(np.isfinite(est), LOO_SAFETY * est, np.abs(Y[k + 1] - Y[k]))
        out[k] = np.where(ends_ok, est, np.nan)
    return out


def one_ended_errors(x: np.ndarray, modes: np.ndarray) -> np.ndarray:
    """The error of a track in each interval where it is present at one end only.

    ``modes``: (n, ..., T, 2) absolute frequency and real part of every track at the nodes.
    Such a track is carried onto the half of the interval nearer the end that has it
    (:class:`_Axis`), but whether it exists there is not known: it may vanish, or be the
    mode the other end holds under another identity. So its real-part error is its own real
    part (at least :data:`MISSING_ERROR_PER_S`), and its frequency error its offset to the
    nearest mode at the other end (at most the tracking gate max(5 Hz, 50 %), the whole gate
    when the other end has no mode within it; at least :data:`MISSING_ERROR_HZ` or 5 %).
    Returns (n - 1, ..., T, 2), NaN where the track is present at both ends or at neither.
    """
    M = np.asarray(modes, float)
    out = np.full((M.shape[0] - 1,) + M.shape[1:], np.nan)
    for k in range(M.shape[0] - 1):
        for a, b in ((k, k + 1), (k + 1, k)):
            here, there = M[a], M[b]
            one = np.isfinite(here[..., 0]) & ~np.isfinite(there[..., 0])
            if not one.any():
                continue
            f, r = here[..., 0], here[..., 1]
            gate = np.maximum(5.0, 0.5 * np.abs(f))
            with np.errstate(invalid="ignore"):
                dist = np.abs(f[..., :, None] - there[..., None, :, 0])
            dist = np.where(np.isfinite(dist), dist, np.inf).min(axis=-1)
            err_f = np.maximum(np.maximum(MISSING_ERROR_HZ, 0.05 * np.abs(f)),
                               np.minimum(dist, gate))
            err_r = np.maximum(MISSING_ERROR_PER_S, np.abs(r))
            out[k] = np.where(one[..., None], np.stack([err_f, err_r], axis=-1), out[k])
    return out


def _bump(u: float) -> float:
    return 4.0 * u * (1.0 - u)


# --------------------------------------------------------------------------------------------
# one operating condition


@dataclass
class _Condition:
    base_point: dict            # FE parameters without friction and effects
    mu: list                    # base friction nodes (sorted)
    records: dict = field(default_factory=dict)   # (mu, effect or None, s) -> record
    inactive: set = field(default_factory=set)    # effects that do not act here
    effect_mu: dict = field(default_factory=dict)  # effect -> friction nodes of its grid
    effect_s: dict = field(default_factory=dict)   # effect -> strength nodes (0 first)
    tracks: _Tracks | None = None
    version: int = 0
    cache: dict = field(default_factory=dict)      # interpolants of the current version

    def point(self, mu: float, effect: str | None, strength: float) -> dict:
        p = {**self.base_point, "friction_coefficient": float(mu)}
        if effect is not None and strength > 0:
            p["effects"] = {effect: float(strength)}
        return p

    def built(self, effect: str) -> bool:
        return effect in self.inactive or effect in self.effect_s


def _node(mu: float, effect: str | None = None, s: float = 0.0) -> tuple:
    return (float(mu), None, 0.0) if effect is None or s == 0 else (float(mu), effect, float(s))


def _same(a: Record, b: Record) -> bool:
    fa, ra = _modes(a)
    fb, rb = _modes(b)
    if fa.shape != fb.shape:
        return False
    scale = max(1.0, float(np.max(np.abs(np.concatenate([fa, ra, [0.0]])))))
    return bool(np.all(np.abs(fa - fb) <= _SAME_RTOL * scale)
                and np.all(np.abs(ra - rb) <= _SAME_RTOL * scale))


class _Line:
    """Interpolation along one axis over the trusted nodes ``x`` of values ``Y`` (n, T, C):
    C = 2 (frequency, real part) or C = 4 (an effect's change from the base, then the
    absolute value), with the error of the value at a point (T, 2).

    The error is zero at a node, :func:`_bump` times the interval's
    :func:`interval_errors` inside (the change's where it has one, else the absolute
    value's), :func:`one_ended_errors` for a track present at one end only; where no
    trusted node brackets the point the nearest node's value is returned with an infinite
    error and ``bracketed`` false: the emulator never extrapolates silently.

    ``witness_x`` / ``witness_Y``: the left-out (untrusted) nodes of the line. They are not
    interpolated through, but an interval that spans one is wider than the grid's and its
    leave-one-node-out estimate knows nothing of what lies at the left-out node; the
    interval's estimate is then at least :data:`LOO_SAFETY` times the distance of the
    left-out record's values, for the tracks it shares with the trusted nodes, from the
    interpolant across it (the roots of a divergent linearisation are not modes of steady
    sliding, but where they continue a trusted track they are the only sign of its
    curvature there; a root no trusted node has is no track and no witness).
    """

    def __init__(self, x: np.ndarray, Y: np.ndarray, witness_x=(), witness_Y=None) -> None:
        self.x, self.Y = np.asarray(x, float), np.asarray(Y, float)
        n = self.x.size
        self.axis = _Axis(self.x, self.Y) if n else None
        self.err = interval_errors(self.x, self.Y) if n >= 2 else None
        self.one = one_ended_errors(self.x, self.Y[..., -2:]) if n >= 2 else None
        for c, wy in zip(witness_x, () if witness_Y is None else witness_Y, strict=True):
            if n < 2 or not self.x[0] < c < self.x[-1]:
                continue
            k, _ = _locate(self.x, c)
            with np.errstate(invalid="ignore"):
                gap = LOO_SAFETY * np.abs(np.asarray(wy, float) - self.axis(c))
            seen = np.isfinite(gap) & np.isfinite(self.err[k])
            self.err[k] = np.where(seen, np.maximum(self.err[k], gap), self.err[k])

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, bool] | None:
        """(value, error, bracketed) at ``t``; None when the line has no node."""
        x = self.x
        if x.size == 0:
            return None
        hit = np.flatnonzero(x == t)
        shape = self.Y.shape[1:-1] + (2,)
        if hit.size:
            return self.Y[hit[0]].copy(), np.zeros(shape), True
        if x.size < 2 or not x[0] < t < x[-1]:
            return self.Y[int(np.argmin(np.abs(x - t)))].copy(), np.full(shape, np.inf), False
        k, u = _locate(x, t)
        est = self.err[k]
        if est.shape[-1] == 4:
            est = np.where(np.isfinite(est[..., :2]), est[..., :2], est[..., 2:])
        err = np.where(np.isfinite(self.one[k]), self.one[k], _bump(u) * est)
        return self.axis(t), err, True


class _Interpolants:
    """The base and effect interpolants of one condition and their error estimates, over
    the condition's **trusted** nodes only (:func:`untrusted_reason`): an untrusted node is
    interpolated across from its trusted neighbours, and its leave-one-node-out error is
    then that of the wider spacing.

    Base: one :class:`_Line` along friction (with no trusted base node at all, the nearest
    untrusted record with an infinite error). An effect: its change from the base at each
    of its nodes, ``record - base(mu)`` with the base interpolated at the node's friction
    (so that base + change is the record there), one :class:`_Line` along friction per
    strength node over the trusted nodes of that strength (strength 0: the base, change
    zero); at a query, each strength whose trusted friction nodes bracket it gives a value
    and its friction error, and a :class:`_Line` along those strengths (the
    leave-one-node-out error along strength at the query's friction) gives the value at
    the query's strength.
    """

    def __init__(self, cond: _Condition, n_tracks: int) -> None:
        tr = cond.tracks

        def stack(node: tuple) -> np.ndarray:
            return tr.stack(node)[:n_tracks]

        self.mu_all = np.array(cond.mu, float)
        trusted = np.array([tr.trusted(_node(m)) for m in cond.mu], bool)
        self.no_trusted_base = not trusted.any()
        self.mu = self.mu_all if self.no_trusted_base else self.mu_all[trusted]
        left_out = [] if self.no_trusted_base else list(self.mu_all[~trusted])
        self.base = _Line(self.mu, np.stack([stack(_node(m)) for m in self.mu]), left_out,
                          [stack(_node(m)) for m in left_out])
        self.effects = {}
        for e, s_nodes in cond.effect_s.items():
            mu_e = np.array(cond.effect_mu[e], float)
            s = np.array(s_nodes, float)
            base_e = np.stack([self.base(m)[0] for m in mu_e])  # (n_mu, T, 2)
            lines = []
            for j, v in enumerate(s):
                if j == 0:
                    keep, A = np.ones(mu_e.size, bool), base_e
                else:
                    keep = np.array([tr.trusted(_node(m, e, v)) for m in mu_e], bool)
                    A = np.stack([stack(_node(m, e, v)) for m in mu_e])
                Y = np.concatenate([A - base_e, A], axis=-1)  # change, absolute
                lines.append(_Line(mu_e[keep], Y[keep], mu_e[~keep], Y[~keep]))
            self.effects[e] = (mu_e, s, lines)

    def base_at(self, mu: float) -> tuple[np.ndarray, np.ndarray]:
        """(T, 2) values and estimated errors of the base at ``mu`` (infinite where no
        trusted node brackets it)."""
        value, err, _ = self.base(mu)
        if self.no_trusted_base:
            err = np.full_like(err, np.inf)
        return value, err

    def change_at(self, effect: str, mu: float, s: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The effect's change from the base (T, 2), the absolute value (for tracks the base
        lacks), and the errors along friction and along strength at ``(mu, s)``."""
        _, s_nodes, lines = self.effects[effect]
        xs, values, errs = [], [], []
        for v, line in zip(s_nodes, lines, strict=True):
            got = line(mu)
            if got is not None and got[2]:
                xs.append(v)
                values.append(got[0])
                errs.append(got[1])
        if not xs:  # the friction is outside every trusted node: nothing to say
            change = np.zeros((lines[0].Y.shape[1], 2))
            return change, np.full_like(change, np.nan), np.full_like(change, np.inf), change
        xs, V, E = np.array(xs), np.stack(values), np.stack(errs)
        hit = np.flatnonzero(xs == s)
        if hit.size:
            i = hit[0]
            return V[i, :, :2], V[i, :, 2:], E[i], np.zeros_like(E[i])
        value, err_s, _ = _Line(xs, V)(s)
        if xs.size >= 2 and xs[0] < s < xs[-1]:
            l, v = _locate(xs, s)
            err_mu = (1 - v) * E[l] + v * E[l + 1]
        else:  # no trusted strength above s at this friction: err_s is infinite
            err_mu = E[int(np.argmin(np.abs(xs - s)))]
        return value[:, :2], value[:, 2:], err_mu, err_s


def _unknown_error(values: np.ndarray) -> np.ndarray:
    """The error of a present track whose estimate is unknown (T, 2): the tracking gate
    max(5 Hz, 50 %) in frequency, its own real part (at least :data:`MISSING_ERROR_PER_S`)."""
    return np.stack([np.maximum(5.0, 0.5 * np.abs(values[:, 0])),
                     np.maximum(MISSING_ERROR_PER_S, np.abs(values[:, 1]))], axis=-1)


class FEEmulator:
    """A :class:`~studies.reconcile.model.ForwardModel` interpolating FE records on grids.

    ``evaluate(parameters) -> record`` (``fem.evaluate`` with signatures,
    :func:`studies.reconcile.fe_signatures.evaluate_with_signatures`) must return
    ``mode_frequencies_hz`` and ``mode_real_parts`` (aligned lists, every complex mode of the
    band) and may return ``mode_signatures``. ``evaluator_id`` names it in the cache key
    (change it when the evaluator changes). ``direct_evaluate`` / ``direct_id``: the exact
    model for :meth:`direct_predict` (default: ``evaluate``). ``fixed`` is merged into every
    FE call. ``component_modes`` (a :class:`FEComponentModes` or any
    ``(component, mode, row) -> Hz``) answers modal-test rows (NaN: the component is
    unknown, the workflow ignores the row). ``map`` evaluates batches (``map(func, tasks)``,
    results in any order). ``band_hz``: the chatter band the predictions read.
    ``tolerance_hz``, ``tolerance_per_s``, ``max_friction_nodes``, ``max_strength_nodes``,
    ``max_refinement_runs`` (FE runs per :meth:`refine`, the worst intervals first): the
    refinement (module docstring). ``progress``: FE records done / total, rate and ETA
    on stderr.
    """

    instability_scale_per_s = 5.0
    #: a new operating condition costs FE runs: the workflow's search for a separating
    #: measurement predicts new conditions by :meth:`direct_predict` only
    expensive_conditions = True
    #: component modes a modal test can measure (``FEComponentModes``; the FE effects do not
    #: act on them, so they separate calibrations only)
    modal_test_candidates = tuple((c, m) for c in ("rubber_blade", "primary_lever", "levers",
                                                   "windscreen") for m in (1, 2, 3))

    def __init__(
        self,
        evaluate: Callable[[Mapping], Record],
        effects: Mapping[str, EffectSpec] | None = None,
        calibration_parameters: Mapping[str, tuple[float, float, float]] | None = None,
        fixed: Mapping[str, Any] | None = None,
        *,
        n_friction: int = 4,
        n_strength: int = 3,
        cache_dir: str | Path | None = None,
        map: Callable = map,  # noqa: A002 - the builtin is the serial default
        component_modes: Callable[[str, int, Mapping], float] | None = None,
        default_arm_force_n: float = 10.0,
        band_hz: tuple[float, float] = (0.0, 100.0),
        evaluator_id: str = "evaluator",
        direct_evaluate: Callable[[Mapping], Record] | None = None,
        direct_id: str | None = None,
        tolerance_hz: float = 0.1,
        tolerance_per_s: float = 0.5,
        max_friction_nodes: int = 17,
        max_strength_nodes: int = 9,
        max_refinement_runs: int = 48,
        progress: bool = False,
        name: str = "emulator",
    ) -> None:
        self.band_hz = check_band(band_hz)
        self.n_friction = _check_grid("n_friction", n_friction)
        self.n_strength = _check_grid("n_strength", n_strength)
        if not (math.isfinite(default_arm_force_n) and default_arm_force_n > 0):
            raise InvalidParameter(
                f"default_arm_force_n: expected a finite value > 0, got {default_arm_force_n}")
        for label, v in (("tolerance_hz", tolerance_hz), ("tolerance_per_s", tolerance_per_s)):
            if not (math.isfinite(v) and v > 0):
                raise InvalidParameter(f"{label}: expected a finite value > 0, got {v!r}")
        if max_friction_nodes < self.n_friction or max_strength_nodes < self.n_strength:
            raise InvalidParameter("max_friction_nodes / max_strength_nodes: expected at least "
                                   "the initial n_friction / n_strength")
        self.evaluate = evaluate
        self.effects = dict(effects or {})
        self.calibration_parameters = dict(
            calibration_parameters
            or {"friction_dry": (0.3, 1.5, 0.9), "friction_wet": (0.05, 1.0, 0.45)})
        self.fixed = dict(fixed or {})
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self.map = map
        self.component_modes = component_modes
        self.default_arm_force_n = float(default_arm_force_n)
        self.evaluator_id = evaluator_id
        self.direct_evaluate = direct_evaluate or evaluate
        self.direct_id = direct_id or evaluator_id
        self.tolerance = np.array([float(tolerance_hz), float(tolerance_per_s)])
        self.max_friction_nodes = int(max_friction_nodes)
        self.max_strength_nodes = int(max_strength_nodes)
        self.max_refinement_runs = int(max_refinement_runs)
        self.progress = bool(progress)
        self.name = name
        self._conditions: dict[str, _Condition] = {}
        self._direct: dict[str, dict] = {}  # direct records by point (JSON text)
        self._parsed: dict[int, tuple] = {}
        self.n_fe_runs = 0
        self.n_refinement_runs = 0
        self.n_direct_runs = 0
        self.n_cache_hits = 0
        self.n_unbracketed_predictions = 0  # band modes with an infinite error (docstring)
        self.fe_time_s = 0.0       # wall time of the FE batches
        self.fe_cpu_time_s = 0.0   # summed over workers

    # ---------------------------------------------------------------- conditions and grids

    def strength_nodes(self, effect: str) -> np.ndarray:
        """The strengths an effect's grid starts with: ``0 .. max_strength``, evenly spaced."""
        return np.linspace(0.0, self.effects[effect].max_strength, self.n_strength)

    def _condition_of(self, row: Mapping) -> tuple[str, _Condition]:
        glass = str(row.get("glass") or "dry")
        mu = row.get("friction_coefficient")
        point = condition_point(row, self.default_arm_force_n, self.fixed)
        known = mu is not None and np.isfinite(mu)
        key = json.dumps({**point, "friction": float(mu) if known else f"friction_{glass}"},
                         sort_keys=True)
        cond = self._conditions.get(key)
        if cond is None:
            if known:
                nodes = [float(mu)]
            else:
                low, high, _ = self.calibration_parameters[f"friction_{glass}"]
                nodes = [float(v) for v in np.linspace(low, high, self.n_friction)]
            cond = self._conditions[key] = _Condition(point, nodes)
        return key, cond

    def _fetch(self, wanted: list[tuple[_Condition, tuple, dict]], evaluator_id: str,
               evaluate: Callable, label: str) -> list[dict]:
        """Records of ``(condition, node, point)``: known, from the disk cache, else FE runs
        (batches of one condition and friction node). Returns the records in order."""
        out: list[dict | None] = [None] * len(wanted)
        todo: dict[tuple, dict[str, tuple[dict, list[int]]]] = {}
        direct = evaluator_id != self.evaluator_id
        for k, (cond, node, point) in enumerate(wanted):
            text = json.dumps(point, sort_keys=True)
            known = self._direct.get(text) if direct else cond.records.get(node)
            if known is None:
                known = self._load(evaluator_id, point)
                if known is not None:
                    self.n_cache_hits += 1
            if known is not None:
                out[k] = known
                if direct:
                    self._direct[text] = known
                continue
            # one batch per condition and friction node: the preload is reused within it
            batch = todo.setdefault((id(cond), float(point["friction_coefficient"])), {})
            batch.setdefault(text, (point, []))[1].append(k)
        if todo:
            batches = [list(b.values()) for b in todo.values()]
            tasks = [(b, evaluate, evaluator_id, [p for p, _ in items],
                      None if self.cache_dir is None else str(self.cache_dir))
                     for b, items in enumerate(batches)]
            n = sum(len(t[3]) for t in tasks)
            logger.info("FE emulator: %d FE runs (%s) in %d batches", n, label, len(tasks))
            bar = _progress(n, self.progress, f"FE records ({label})")
            start = time.perf_counter()
            for batch_id, records, cpu in self.map(_run_batch, tasks):
                self.fe_cpu_time_s += cpu
                for (point, ks), record in zip(batches[batch_id], records, strict=True):
                    for k in ks:
                        out[k] = record
                    if direct:
                        self._direct[json.dumps(point, sort_keys=True)] = record
                    bar.update("ok")
            bar.close()
            self.fe_time_s += time.perf_counter() - start
            self.n_fe_runs += n
        return out  # type: ignore[return-value]

    def _load(self, evaluator_id: str, point: Mapping) -> dict | None:
        if self.cache_dir is None:
            return None
        file = self.cache_dir / f"{_key(evaluator_id, point)}.json"
        if not file.exists():
            return None
        try:
            stored = json.loads(file.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            return None  # unreadable: recomputed and rewritten
        if stored.get("parameters") != json.loads(json.dumps(point)):
            return None
        return stored["record"]

    def _run(self, wanted: list[tuple[_Condition, tuple, dict]]) -> int:
        """Grid records for ``(condition, node, point)`` not yet known; returns FE runs."""
        before = self.n_fe_runs
        missing, seen = [], set()
        for w in wanted:  # each record once (two refinements may ask for the same node)
            key = (id(w[0]), w[1])
            if w[1] not in w[0].records and key not in seen:
                seen.add(key)
                missing.append(w)
        for (cond, node, _), rec in zip(missing, self._fetch(missing, self.evaluator_id,
                                                               self.evaluate, "grid"),
                                        strict=True):
            cond.records[node] = rec
        return self.n_fe_runs - before

    def build(self, conditions: pd.DataFrame, effects: Sequence[str] = ()) -> None:
        """Run (or load) the base columns of every operating condition of ``conditions`` and
        the grids of ``effects`` there. Predictions build what they need; call this to
        build up front (and time it)."""
        for e in effects:
            if e not in self.effects:
                raise InvalidParameter(
                    f"effect {e!r} unknown; accepted: {', '.join(self.effects) or 'none'}")
        self._build(self._conds(conditions), sorted(set(effects)))

    def _conds(self, conditions: pd.DataFrame) -> list[_Condition]:
        out, seen = [], set()
        kind = condition_kinds(conditions)
        for i, row in enumerate(conditions.to_dict("records")):
            if kind[i] == "modal_test":
                continue
            key, cond = self._condition_of(row)
            if key not in seen:
                seen.add(key)
                out.append(cond)
        return out

    def _build(self, conds: list[_Condition], effects: list[str]) -> None:
        wanted = []
        for cond in conds:
            for m in cond.mu:
                wanted.append((cond, _node(m), cond.point(m, None, 0.0)))
            mid = cond.mu[len(cond.mu) // 2]
            for e in effects:  # the probe: the full strength at the middle friction node
                if cond.built(e):
                    continue
                s = self.effects[e].max_strength
                wanted.append((cond, _node(mid, e, s), cond.point(mid, e, s)))
        self._run(wanted)
        wanted = []
        for cond in conds:
            if cond.tracks is None:
                self._track_base(cond)
            mid = cond.mu[len(cond.mu) // 2]
            for e in effects:
                if cond.built(e):
                    continue
                s_max = self.effects[e].max_strength
                if _same(cond.records[_node(mid, e, s_max)], cond.records[_node(mid)]):
                    cond.inactive.add(e)
                    continue
                mu_e = self._initial_mu(cond)
                cond.effect_mu[e] = mu_e
                cond.effect_s[e] = [float(v) for v in self.strength_nodes(e)]
                for m in mu_e:
                    for v in cond.effect_s[e][1:]:
                        wanted.append((cond, _node(m, e, v), cond.point(m, e, v)))
        self._run(wanted)
        for cond in conds:
            for e in effects:
                if e in cond.effect_s and not any(
                        _node(m, e, cond.effect_s[e][1]) in cond.tracks.values
                        for m in cond.effect_mu[e]):
                    for m in cond.effect_mu[e]:
                        self._track_strengths(cond, e, m, cond.effect_s[e][1:])
                    cond.version += 1

    def _initial_mu(self, cond: _Condition) -> list[float]:
        if len(cond.mu) == 1:
            return list(cond.mu)
        glass = cond.base_point["glass"]
        low, high, _ = self.calibration_parameters[f"friction_{glass}"]
        return [float(v) for v in np.linspace(low, high, self.n_friction)]

    def _track_base(self, cond: _Condition) -> None:
        cond.tracks = _Tracks(1.5 * self.band_hz[1])  # a margin: modes move across the edge
        mu = cond.mu
        mid = len(mu) // 2
        order = [mid] + [i for k in range(1, len(mu)) for i in (mid - k, mid + k)
                         if 0 <= i < len(mu)]
        for i in order:  # from the nearest node towards the middle (trusted ones first)
            inward = range(i + 1, mid + 1) if i < mid else range(i - 1, mid - 1, -1)
            prev = cond.tracks.prev(_node(mu[j]) for j in inward)
            cond.tracks.add(_node(mu[i]), cond.records[_node(mu[i])], prev)
        cond.version += 1

    def _track_strengths(self, cond: _Condition, e: str, m: float, strengths: Iterable[float]
                         ) -> None:
        """Track the records of ``e`` at friction ``m`` and ``strengths`` (ascending), each
        from the nearest lower strength already tracked (the base at 0)."""
        for v in sorted(strengths):
            lower = sorted((s for s in cond.effect_s[e] if 0 < s < v), reverse=True)
            # the nearest lower strength, the base here, then the base nearest in friction
            # (trusted ones first: a divergent node never seeds its neighbours' tracks)
            base = sorted(cond.mu, key=lambda x: abs(x - m))
            prev = cond.tracks.prev([_node(m, e, s) for s in lower] + [_node(x) for x in base])
            cond.tracks.add(_node(m, e, v), cond.records[_node(m, e, v)], prev)

    def _interpolants(self, cond: _Condition) -> _Interpolants:
        hit = cond.cache.get("interp")
        if hit is None or hit[0] != cond.version or hit[1] != cond.tracks.n:
            cond.cache["interp"] = (cond.version, cond.tracks.n,
                                    _Interpolants(cond, cond.tracks.n))
        return cond.cache["interp"][2]

    # ---------------------------------------------------------------- prediction

    def _modes_at(self, cond: _Condition, mu: float, strengths: Mapping[str, float]
                  ) -> tuple[Record | None, np.ndarray | None, np.ndarray | None]:
        """The record itself at a node (one effect at most), else the tracked modes and
        their estimated errors (T, 2) each."""
        active = {e: s for e, s in strengths.items() if e not in cond.inactive}
        if len(active) <= 1:
            node = _node(mu, *next(iter(active.items()))) if active else _node(mu)
            if node in cond.records and cond.tracks.trusted(node):
                return cond.records[node], None, None
        interp = self._interpolants(cond)
        base, err = interp.base_at(mu)
        err = np.where(np.isfinite(base), err, 0.0)  # tracks the base lacks: no base error
        total = base.copy()
        for e, s in active.items():
            change, absolute, err_mu, err_s = interp.change_at(e, mu, s)
            # tracks the base lacks: the effect grid's own values
            total = np.where(np.isfinite(base), total + change, absolute)
            err = err + err_mu + err_s
        present = np.isfinite(total)
        err = np.where(present & np.isnan(err), _unknown_error(total), err)
        err = np.where(present, err, 0.0)
        band = present[:, 0] & (total[:, 0] >= self.band_hz[0]) & (total[:, 0] <= self.band_hz[1])
        if np.isinf(err[band]).any():
            self.n_unbracketed_predictions += 1
        return None, total, err

    def predict(
        self,
        conditions: pd.DataFrame,
        params: Mapping[str, float],
        effects: Mapping[str, float],
    ) -> pd.DataFrame:
        """Interpolated FE predictions; the columns of the protocol, with the errors."""
        params = check_params(self, params)
        strengths = check_effects(self, effects)
        strengths = {e: min(s, self.effects[e].max_strength) for e, s in strengths.items()}
        n = len(conditions)
        keys, records, needed = self._parse(conditions)
        missing = [c for c in needed.values()
                   if c.tracks is None or any(not c.built(e) for e in strengths)]
        if missing:
            self._build(missing, sorted(strengths))
        out = _columns(n)
        memo: dict[str, dict] = {}
        state = tuple(sorted(strengths.items()))
        for i, key in enumerate(keys):
            if key is None:
                self._modal(out, i, records[i])
                continue
            if key not in memo:
                cond = needed[key]
                mu = self._mu(cond, params)
                hit = cond.cache.get("summaries")
                if hit is None or hit[0] != (cond.version, cond.tracks.n):
                    hit = cond.cache["summaries"] = ((cond.version, cond.tracks.n), {})
                summaries = hit[1]
                found = summaries.get((mu, state))
                if found is None:
                    found = _summary(*self._modes_at(cond, mu, strengths), self.band_hz)
                    if len(summaries) >= 4096:
                        summaries.pop(next(iter(summaries)))
                    summaries[(mu, state)] = found
                memo[key] = found
            for col, value in memo[key].items():
                out[col][i] = value
        return pd.DataFrame(out, index=conditions.index)

    def _parse(self, conditions: pd.DataFrame) -> tuple[list, list, dict]:
        """Per row its condition key (None on modal rows), the rows as mappings, and the
        conditions; memoised per table object (the workflow passes the same tables
        thousands of times; tables are not modified in place)."""
        hit = self._parsed.get(id(conditions))
        if hit is not None and hit[0] is conditions and hit[1] == conditions.shape:
            return hit[2]
        kind = condition_kinds(conditions)
        records = conditions.to_dict("records")
        keys: list[str | None] = []
        needed: dict[str, _Condition] = {}
        for i, row in enumerate(records):
            if kind[i] == "modal_test":
                keys.append(None)
                continue
            key, cond = self._condition_of(row)
            keys.append(key)
            needed[key] = cond
        if len(self._parsed) >= 256:
            self._parsed.pop(next(iter(self._parsed)))
        self._parsed[id(conditions)] = (conditions, conditions.shape, (keys, records, needed))
        return keys, records, needed

    def _mu(self, cond: _Condition, params: Mapping[str, float]) -> float:
        if len(cond.mu) == 1:
            return float(cond.mu[0])
        return float(params[f"friction_{cond.base_point['glass']}"])

    def _modal(self, out: dict, i: int, row: Mapping) -> None:
        if self.component_modes is not None:
            out["frequency_hz"][i] = self.component_modes(
                str(row.get("component")), int(row.get("mode")), row)

    def direct_predict(self, conditions: pd.DataFrame, params: Mapping[str, float],
                       effects: Mapping[str, float]) -> pd.DataFrame:
        """The exact model behind the emulator: one FE run per distinct condition at these
        parameters (``direct_evaluate``, through the disk cache and the ``map``); the
        protocol's columns, no error."""
        params = check_params(self, params)
        strengths = check_effects(self, effects)
        n = len(conditions)
        kind = condition_kinds(conditions)
        records = conditions.to_dict("records")
        wanted, index, keys = [], {}, []
        for i, row in enumerate(records):
            if kind[i] == "modal_test":
                keys.append(None)
                continue
            _, cond = self._condition_of(row)
            point = {**cond.point(self._mu(cond, params), None, 0.0)}
            if strengths:
                point["effects"] = dict(sorted(strengths.items()))
            k = json.dumps(point, sort_keys=True)
            if k not in index:
                index[k] = len(wanted)
                wanted.append((cond, ("direct", k), point))
            keys.append(index[k])
        before = self.n_fe_runs
        results = self._fetch(wanted, self.direct_id, self.direct_evaluate, "direct")
        self.n_direct_runs += self.n_fe_runs - before
        out = _columns(n)
        for i, k in enumerate(keys):
            if k is None:
                self._modal(out, i, records[i])
                continue
            for col, value in _summary(results[k], None, None, self.band_hz).items():
                out[col][i] = value
        return pd.DataFrame(out, index=conditions.index)

    # ---------------------------------------------------------------- refinement

    def error_at(self, row: Mapping, params: Mapping[str, float],
                 strengths: Mapping[str, float]) -> dict:
        """The estimated error components at one operating row (for tests and the bench):
        the largest over the chatter band's tracks of the base and of each effect's change,
        frequency (Hz) and real part (1/s)."""
        _, cond = self._condition_of(row)
        mu = self._mu(cond, check_params(self, params))
        parts = self._error_parts(cond, mu, strengths)
        return {k: [float(v[0]), float(v[1])] for k, (_, v) in parts.items()}

    def _error_parts(self, cond: _Condition, mu: float, strengths: Mapping[str, float]
                     ) -> dict[tuple, tuple[int, np.ndarray]]:
        """Per axis component: (interval index, worst error (2,) over the band's tracks)."""
        interp = self._interpolants(cond)
        base, _ = interp.base_at(mu)
        band = np.isfinite(base[:, 0]) & (base[:, 0] <= self.band_hz[1])
        out: dict[tuple, tuple[int, np.ndarray]] = {}

        def worst(err: np.ndarray, mask: np.ndarray) -> np.ndarray:
            e = np.where(mask[:, None] & ~np.isfinite(err), np.inf, np.nan_to_num(err))
            return np.max(np.where(mask[:, None], e, 0.0), axis=0) if mask.any() else np.zeros(2)

        if interp.mu_all.size >= 2:  # intervals of the full grid: a bisection may be trusted
            k, _ = _locate(interp.mu_all, mu)
            out[("base",)] = (k, worst(interp.base_at(mu)[1], band))
        for e, s in strengths.items():
            if e in cond.inactive or s <= 0 or e not in interp.effects:
                continue
            mu_e, s_nodes, _ = interp.effects[e]
            change, absolute, err_mu, err_s = interp.change_at(e, mu, s)
            value = np.where(np.isfinite(base), base + change, absolute)
            mask = np.isfinite(value[:, 0]) & (value[:, 0] <= self.band_hz[1])
            if mu_e.size >= 2:
                out[("mu", e)] = (_locate(mu_e, mu)[0], worst(err_mu, mask))
            out[("s", e)] = (_locate(s_nodes, s)[0], worst(err_s, mask))
        return out

    def refine(self, data: pd.DataFrame, fits: Sequence) -> int:
        """Bisect the grid intervals that hold the fitted points where the estimated error of
        a chatter-band mode exceeds the tolerance (module docstring); run the new FE records.
        ``fits``: objects with ``params`` and ``strengths``. Returns the FE runs made."""
        conds = self._conds(data)
        plan: dict[int, tuple[_Condition, dict]] = {}
        for fit in fits:
            params = check_params(self, fit.params)
            strengths = {e: s for e, s in fit.strengths.items() if s > 0}
            for cond in conds:
                if cond.tracks is None or any(not cond.built(e) for e in strengths):
                    continue
                mu = self._mu(cond, params)
                for part, (k, err) in self._error_parts(cond, mu, strengths).items():
                    ratio = float(np.max(err / self.tolerance))
                    if not ratio > 1.0:
                        continue
                    actions = plan.setdefault(id(cond), (cond, {}))[1]
                    key = (*part, k)
                    actions[key] = max(actions.get(key, 0.0), ratio)
        # the worst first, within the budget of one pass
        ordered = sorted(((ratio, cond, action) for cond, actions in plan.values()
                          for action, ratio in actions.items()),
                         key=lambda t: (-t[0], str(t[2])))
        wanted, new_nodes = [], []
        for _, cond, action in ordered:
            if len(wanted) >= self.max_refinement_runs:
                break
            node = self._bisection(cond, action)
            if node is None:
                continue
            kind, e, value = node
            new_nodes.append((cond, kind, e, value))
            if kind in ("base", "mu"):
                wanted.append((cond, _node(value), cond.point(value, None, 0.0)))
            if kind == "mu":
                wanted += [(cond, _node(value, e, v), cond.point(value, e, v))
                           for v in cond.effect_s[e][1:]]
            if kind == "s":
                wanted += [(cond, _node(m, e, value), cond.point(m, e, value))
                           for m in cond.effect_mu[e]]
        # a new friction node and a new strength node of one effect in the same pass: the
        # lists above hold the other axis's old nodes only, so add their crossings
        added: dict[tuple, tuple[_Condition, str, dict[str, list]]] = {}
        for cond, kind, e, value in new_nodes:
            if kind in ("mu", "s"):
                added.setdefault((id(cond), e), (cond, e, {"mu": [], "s": []}))[2][kind].append(
                    value)
        for cond, e, axes in added.values():
            wanted += [(cond, _node(m, e, v), cond.point(m, e, v))
                       for m in axes["mu"] for v in axes["s"]]
        if not wanted:
            return 0
        n = self._run(wanted)
        self.n_refinement_runs += n
        for cond, kind, e, value in new_nodes:
            if kind in ("base", "mu") and value not in cond.mu:
                self._insert_base(cond, value)
            if kind == "mu" and value not in cond.effect_mu[e]:
                cond.effect_mu[e] = sorted(cond.effect_mu[e] + [value])
                self._track_strengths(cond, e, value, cond.effect_s[e][1:])
            if kind == "s" and value not in cond.effect_s[e]:
                cond.effect_s[e] = sorted(cond.effect_s[e] + [value])
                for m in cond.effect_mu[e]:
                    self._track_strengths(cond, e, m, [value])
            cond.version += 1
        return n

    def _bisection(self, cond: _Condition, action: tuple) -> tuple | None:
        """The node that bisects the interval of ``action`` (``("base", k)``,
        ``("mu", effect, k)`` or ``("s", effect, k)``): (kind, effect, value), or None when
        the axis is at its node limit or the node exists."""
        kind, k = action[0], action[-1]
        e = action[1] if kind != "base" else None
        nodes = {"base": cond.mu, "mu": cond.effect_mu.get(e), "s": cond.effect_s.get(e)}[kind]
        limit = self.max_strength_nodes if kind == "s" else self.max_friction_nodes
        if nodes is None or len(nodes) >= limit:
            return None
        value = 0.5 * (nodes[k] + nodes[k + 1])
        return None if value in nodes else (kind, e, value)

    def _insert_base(self, cond: _Condition, m: float) -> None:
        prev = cond.tracks.prev(_node(x) for x in sorted(cond.mu, key=lambda x: abs(x - m)))
        cond.mu = sorted(cond.mu + [m])
        cond.tracks.add(_node(m), cond.records[_node(m)], prev)

    def grid(self, row: Mapping) -> dict:
        """The current nodes of a row's condition: base friction nodes, and per effect its
        friction and strength nodes (``inactive`` effects listed)."""
        _, cond = self._condition_of(row)
        return {"friction": list(cond.mu), "inactive": sorted(cond.inactive),
                "effects": {e: {"friction": list(cond.effect_mu[e]),
                                "strength": list(cond.effect_s[e])} for e in cond.effect_s},
                "untrusted": self._untrusted(cond)}

    @staticmethod
    def _untrusted(cond: _Condition) -> list[dict]:
        if cond.tracks is None:
            return []
        return [{"friction": mu, "effect": e, "strength": s, "reason": why}
                for (mu, e, s), why in sorted(cond.tracks.untrusted.items(),
                                              key=lambda t: (t[0][0], t[0][1] or "", t[0][2]))]

    def untrusted_nodes(self) -> list[dict]:
        """The grid nodes left out of the interpolation (:func:`untrusted_reason`), every
        condition's: its operating point (glass, speed, arm force, geometry), friction,
        effect and strength (None, 0 on the base column) and the reason."""
        keys = ("glass", "speed_rad_s", "arm_force_n", "neck_width_mm", "neck_height_mm",
                "shoulder_edge_mm")
        return [{**{k: cond.base_point.get(k) for k in keys}, **node}
                for cond in self._conditions.values() for node in self._untrusted(cond)]

    def stats(self) -> dict[str, float]:
        """FE runs made (grid, refinement, direct), records loaded from the cache, and the
        FE wall and CPU time."""
        return {"n_conditions": len(self._conditions), "n_fe_runs": self.n_fe_runs,
                "n_refinement_runs": self.n_refinement_runs,
                "n_direct_runs": self.n_direct_runs,
                "n_cache_hits": self.n_cache_hits, "fe_time_s": self.fe_time_s,
                "n_untrusted_nodes": len(self.untrusted_nodes()),
                "n_unbracketed_predictions": self.n_unbracketed_predictions,
                "fe_cpu_time_s": self.fe_cpu_time_s}


def _progress(total: int, enabled: bool, label: str):
    from doe.progress import Progress

    return Progress(total, enabled=enabled, label=f"reconcile: {label}", unit="run",
                    line_interval_s=10.0)


def _columns(n: int) -> dict[str, Any]:
    out = empty_prediction(n)
    out["mode_frequency_errors_hz"] = [()] * n
    out["mode_real_part_errors_per_s"] = [()] * n
    out["instability_error_per_s"] = np.zeros(n)
    return out


def band_summary(freq_hz, real_parts, band_hz: tuple[float, float]) -> tuple:
    """(dominant Hz, instability index, unstable Hz, mode Hz, least-stable Hz) of the modes
    with ``band_hz[0] <= frequency <= band_hz[1]`` (NaN entries ignored); index NaN when the
    band holds no mode."""
    cols = _band_columns(freq_hz, real_parts, None, band_hz)
    return (cols["dominant_frequency_hz"], cols["instability_index"],
            cols["unstable_frequencies_hz"], cols["mode_frequencies_hz"],
            cols["least_stable_frequency_hz"])


def _band_columns(freq_hz, real_parts, errors, band_hz) -> dict[str, Any]:
    f = np.asarray(freq_hz, dtype=float)
    r = np.asarray(real_parts, dtype=float)
    e = np.zeros((f.size, 2)) if errors is None else np.asarray(errors, dtype=float)
    ok = np.isfinite(f) & np.isfinite(r) & (f >= band_hz[0]) & (f <= band_hz[1])
    f, r, e = f[ok], r[ok], e[ok]
    order = np.argsort(f, kind="stable")
    f, r, e = f[order], r[order], e[order]
    if f.size == 0:
        return {"dominant_frequency_hz": math.nan, "instability_index": math.nan,
                "unstable_frequencies_hz": (), "mode_frequencies_hz": (), "mode_real_parts": (),
                "least_stable_frequency_hz": math.nan, "mode_frequency_errors_hz": (),
                "mode_real_part_errors_per_s": (), "instability_error_per_s": 0.0}
    k = int(np.argmax(r))
    index = float(r[k])
    return {"dominant_frequency_hz": float(f[k]) if index > 0 else math.nan,
            "instability_index": index,
            "unstable_frequencies_hz": tuple(float(x) for x in f[r > 0]),
            "mode_frequencies_hz": tuple(float(x) for x in f),
            "mode_real_parts": tuple(float(x) for x in r),
            "least_stable_frequency_hz": float(f[k]),
            "mode_frequency_errors_hz": tuple(float(x) for x in e[:, 0]),
            "mode_real_part_errors_per_s": tuple(float(x) for x in e[:, 1]),
            "instability_error_per_s": float(e[k, 1])}


def _summary(record: Record | None, modes: np.ndarray | None, errors: np.ndarray | None,
             band_hz) -> dict[str, Any]:
    if record is not None:
        return _band_columns(*_modes(record), None, band_hz)
    return _band_columns(modes[:, 0], modes[:, 1], errors, band_hz)


# --------------------------------------------------------------------------------------------
# modal tests


class FEComponentModes:
    """Modal-test predictions of the FE model: ``(component, mode, row) -> Hz``.

    From ``fem.modal_analysis`` of the row's geometry at ``fidelity``, with the pairing of
    ``fem.validation`` (stated, not searched): rubber blade = free-free *vertical bending*
    modes in order; primary lever, levers, windscreen in frequency order. Any other
    component (e.g. campaign B's ``primary_yoke``) is NaN: the workflow ignores the row.
    The FE effects do not act on the free components (``modal_analysis`` has none), so a
    modal test constrains the base model only. One analysis per geometry, memoised.
    """

    COMPONENTS = ("rubber_blade", "primary_lever", "levers", "windscreen")

    def __init__(self, fidelity: str = "coarse") -> None:
        self.fidelity = fidelity
        self._tables: dict[tuple, dict[str, list[float]]] = {}

    def table(self, geometry: tuple[float, float, float]) -> dict[str, list[float]]:
        """Component -> mode frequencies (Hz) for ``(neck_width, neck_height, shoulder_edge)``
        in mm."""
        hit = self._tables.get(geometry)
        if hit is None:
            from fem.pipeline import modal_analysis, resolve_design
            from fem.validation import vertical_bending

            design = resolve_design(dict(zip(
                ("neck_width_mm", "neck_height_mm", "shoulder_edge_mm"), geometry, strict=True)))
            res = modal_analysis(design, self.fidelity)
            blade, modes = res["_blade_modes"]
            hit = {
                "rubber_blade": [f for f, _ in vertical_bending(blade, modes, 8)],
                "primary_lever": list(res["components"]["primary_lever"]),
                "levers": list(res["components"]["levers"]),
                "windscreen": list(res["components"]["windscreen"]),
            }
            self._tables[geometry] = hit
        return hit

    def __call__(self, component: str, mode: int, row: Mapping) -> float:
        if component not in self.COMPONENTS:
            return math.nan
        geometry = tuple(float(row.get(k, d)) if row.get(k) is not None
                         and np.isfinite(row.get(k)) else d
                         for k, d in (("neck_width_mm", 1.0), ("neck_height_mm", 1.0),
                                      ("shoulder_edge_mm", 0.0)))
        freqs = self.table(geometry).get(component, [])
        return float(freqs[mode - 1]) if 1 <= mode <= len(freqs) else math.nan


# --------------------------------------------------------------------------------------------
# the FE model's emulator


#: The chatter band of the FE predictions (Hz): the band measured peaks are read in.
FE_CHATTER_BAND_HZ = (0.0, 100.0)
#: Settings of every FE run of the emulator (and of the direct FE runs compared with it):
#: coarse fidelity, the default 0-500 Hz band (a 0-150 Hz band was tried: its thinner
#: projection basis gave spurious unstable roots whose full-solve confirmation took minutes),
#: the preload reused across the strengths of the effects that act after it.
FE_FIXED = {"fidelity": "coarse", "reuse_preload": True}


def fe_emulator(
    n_friction: int = 4,
    n_strength: int = 3,
    cache_dir: str | Path | None = None,
    map: Callable = map,  # noqa: A002 - the builtin is the serial default
    progress: bool = False,
    **options: Any,
) -> FEEmulator:
    """The emulator of ``fem.evaluate`` over the FE effect library (:data:`FE_FIXED`,
    chatter band :data:`FE_CHATTER_BAND_HZ`), grid records with mode signatures
    (:func:`studies.reconcile.fe_signatures.evaluate_with_signatures`), direct runs by
    ``fem.evaluate``, the FE component modes for modal tests; ``options`` go to
    :class:`FEEmulator` (tolerances, node limits)."""
    from fem import evaluate
    from studies.reconcile.fe_model import fem_effect_specs
    from studies.reconcile.fe_signatures import evaluate_with_signatures

    source = fem_source_id()
    signature_code = Path(__file__).with_name("fe_signatures.py").read_bytes()
    grid_id = (source.replace("fem.evaluate", "fem.evaluate+signatures")
               + "+" + hashlib.sha256(signature_code).hexdigest()[:8])
    return FEEmulator(evaluate_with_signatures, effects=fem_effect_specs(), fixed=FE_FIXED,
                      n_friction=n_friction, n_strength=n_strength, cache_dir=cache_dir,
                      map=map, component_modes=FEComponentModes("coarse"),
                      band_hz=FE_CHATTER_BAND_HZ,
                      evaluator_id=grid_id,
                      direct_evaluate=evaluate, direct_id=source, progress=progress,
                      name="fem:emulator", **options)


def fem_source_id() -> str:
    """``fem.evaluate@<hash>``: a hash of the ``fem`` package's source and data files, part
    of the cache key, so records made by another version of the FE code are not reused."""
    import fem

    root = Path(fem.__file__).parent
    digest = hashlib.sha256()
    for file in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (
            ".py", ".csv", ".json", ".toml") and "__pycache__" not in p.parts):
        digest.update(file.relative_to(root).as_posix().encode())
        digest.update(file.read_bytes())
    return f"fem.evaluate@{digest.hexdigest()[:12]}"


def joblib_map(n_jobs: int) -> Callable:
    """``map(func, items)`` on ``n_jobs`` loky worker processes (``doe.backends.loky_map``:
    one BLAS thread each, gone within a second when this process is killed); the workers
    persist between calls, and so do their in-process preload caches. Results come as they
    finish, each tagged with its batch (the emulator does not rely on their order)."""
    from doe.backends import loky_map

    return loky_map(n_jobs)
