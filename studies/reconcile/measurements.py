"""Measured data for reconciliation: one tidy table schema, its reader, and converters.

Why one schema: the workflow compares a model with *any* test-rig campaign (operating chatter
peaks, "no chatter" runs, component modal tests, raw accelerometer records) and must treat
each kind of observation correctly, so every source is converted once, at the boundary, into
the same validated table.

Schema (one row per observation; CSV, ``#`` lines are comments)
---------------------------------------------------------------
Conditions:

``campaign``              str, optional (default ``""``): which rig/test series.
``design``                preset name (``baseline``, ``NBM1`` ... ``NBM5``) or empty; fills
                          the geometry columns that are left empty.
``neck_width_mm``         float, 0.3-2.5 (default from ``design``, else baseline 1.0).
``neck_height_mm``        float, 0.3-2.0 (default from ``design``, else 1.0).
``shoulder_edge_mm``      float, 0-1 (0 = no edge; default from ``design``).
``glass``                 ``dry`` or ``wet`` (operating rows; required there).
``speed_rad_s``           float in the model's range, 0.1-10 (operating rows; required there).
``arm_force_n``           float in the model's range, 0.5-60, or empty = unknown (the
                          model's default is used).
``friction_coefficient``  float in the model's range, 0-3, or empty = unknown (the model
                          calibrates it). The three ranges are ``fem.operating``'s, the
                          ones ``chatter analyze`` enforces.

Observation:

``kind``        ``chatter_peak`` (a dominant chatter frequency was seen), ``no_chatter``
                (the run was quiet: an observation of stability), ``modal_test`` (a component
                natural frequency), or ``record`` (a raw accelerometer file, see below).
``value_hz``    observed frequency (required for ``chatter_peak`` and ``modal_test``; empty
                for ``no_chatter``).
``sigma_hz``    its 1-sigma uncertainty, > 0. Documented defaults when empty:
                chatter peaks ``max(0.5 Hz, 3 % of value)`` (spectral resolution and the
                peak's wander over a stroke); modal tests ``max(1 Hz, 3 % of value)``
                (impact-hammer tests of rubber parts scatter by a few percent).
``component``, ``mode``   modal tests only: e.g. ``rubber_blade``, 1.
``magnitude_m_s2``        optional peak magnitude (reported, not fitted).
``record_path``           ``record`` rows: a CSV with ``time_s`` and one to three
                          acceleration columns; converted to a ``chatter_peak`` by
                          :func:`record_peak` (Welch spectrum, dominant peak, sigma from the
                          record itself: the scatter of the peak over sub-records, at least
                          the documented floor) or to ``no_chatter`` when no peak stands out.
``calibration_target``    optional text: the model constant fitted to this value (empty:
                none). Such a row is data, but its agreement is built in: the reconcile
                report never counts it as agreement (docs/reconcile.md).
``group``       optional held-out group label; default the operating condition
                ``campaign/design/glass/speed/arm force`` (modal tests:
                ``campaign/design/modal``): repeated runs at one condition share its
                systematic error, so the condition, not the run, is the independent unit a
                held-out check needs (docs/reconcile.md).

The reference campaigns (``../shared/reference/chatter_measurements.csv`` and
``component_modes*.csv``) convert with :func:`convert_reference`.
Malformed input raises :class:`chatter.StudyError` with one line naming the row and column.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from chatter import InvalidParameter, StudyError
from chatter.spectrum import (  # peak_from_record re-exported: the one spectrum code
    CHATTER_BAND_HZ,
    MIN_PROMINENCE,
    peak_from_record,
)
from fem.parameters import PRESETS

__all__ = [
    "CONDITION_COLUMNS",
    "DESIGN_PRESETS",
    "KINDS",
    "SCHEMA_COLUMNS",
    "convert_reference",
    "default_sigma_hz",
    "peak_from_record",
    "read_measurements",
    "record_peak",
    "validate_measurements",
]

KINDS = ("chatter_peak", "no_chatter", "modal_test")
CONDITION_COLUMNS = (
    "campaign",
    "design",
    "neck_width_mm",
    "neck_height_mm",
    "shoulder_edge_mm",
    "glass",
    "speed_rad_s",
    "arm_force_n",
    "friction_coefficient",
)
SCHEMA_COLUMNS = CONDITION_COLUMNS + (
    "kind",
    "value_hz",
    "sigma_hz",
    "component",
    "mode",
    "magnitude_m_s2",
    "group",
    "calibration_target",
)

#: Geometry of the reference designs: ``fem.parameters.PRESETS`` (NBM5's edge size is the
#: model card's assumption, the reference gives it only as present).
DESIGN_PRESETS: Mapping[str, Mapping[str, float]] = {
    name: d.to_dict() for name, d in PRESETS.items()
}

_RANGES = {
    "neck_width_mm": (0.3, 2.5),
    "neck_height_mm": (0.3, 2.0),
    "shoulder_edge_mm": (0.0, 1.0),
    "speed_rad_s": (1e-9, math.inf),
    "arm_force_n": (1e-9, math.inf),
    "friction_coefficient": (0.0, math.inf),
    "value_hz": (1e-9, math.inf),
    "sigma_hz": (1e-9, math.inf),
    "magnitude_m_s2": (0.0, math.inf),
}


def default_sigma_hz(kind: str, value_hz: float) -> float:
    """The documented default uncertainty of an observed frequency (see the module doc)."""
    if kind == "modal_test":
        return max(1.0, 0.03 * value_hz)
    return max(0.5, 0.03 * value_hz)


def _fail(row: int, column: str, expected: str, got: object) -> StudyError:
    return StudyError(
        f"measurements row {row}, column {column!r}: expected {expected}, got {got!r}"
    )


def _number(frame: pd.DataFrame, column: str, row_numbers: np.ndarray) -> np.ndarray:
    """Column as floats; empty -> NaN; text that is not a number raises naming the row."""
    if column not in frame.columns:
        return np.full(len(frame), np.nan)
    raw = frame[column]
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    blank = raw.isna().to_numpy() | (raw.astype(str).str.strip() == "").to_numpy()
    bad = np.isnan(values) & ~blank
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _fail(int(row_numbers[i]), column, "a number", raw.iloc[i])
    low, high = _RANGES.get(column, (-math.inf, math.inf))
    out = ~np.isnan(values) & ((values < low) | (values > high) | ~np.isfinite(values))
    if out.any():
        i = int(np.flatnonzero(out)[0])
        expected = f"{low} <= value <= {high}" if math.isfinite(high) else f"value >= {low:g}"
        raise _fail(int(row_numbers[i]), column, expected, values[i])
    return values


def _check_operating(values: np.ndarray, column: str, row_numbers: np.ndarray) -> None:
    """Refuse an operating value the model refuses (``fem.operating.OperatingPoint``, the
    check of ``chatter analyze``): the row, the column and fem's accepted range."""
    from fem.operating import OperatingPoint

    for value in np.unique(values[np.isfinite(values)]):
        try:
            OperatingPoint(**{column: float(value)})
        except InvalidParameter as exc:
            i = int(np.flatnonzero(values == value)[0])
            raise StudyError(
                f"measurements row {int(row_numbers[i])}, column {column!r}: {exc}"
            ) from None


def _text(frame: pd.DataFrame, column: str, default: str = "") -> pd.Series:
    if column not in frame.columns:
        return pd.Series([default] * len(frame), index=frame.index, dtype=object)
    return frame[column].astype(object).fillna(default).astype(str).str.strip()


def validate_measurements(
    table: pd.DataFrame,
    base_dir: str | Path | None = None,
    first_row: int | Sequence[int] = 1,
) -> pd.DataFrame:
    """Check a measurements table and return it in the schema, defaults filled in.

    ``first_row`` is the row number reported for the table's first row, or one number per
    row (the CSV reader passes the file line numbers). ``record`` rows are converted to peaks
    (paths relative to ``base_dir``). Raises :class:`chatter.StudyError` naming the row and
    column.
    """
    frame = table.reset_index(drop=True).copy()
    if isinstance(first_row, int | np.integer):
        rows = np.arange(len(frame)) + int(first_row)
    else:
        rows = np.asarray(first_row, dtype=int)
        if rows.size != len(frame):
            raise InvalidParameter(
                f"first_row: expected {len(frame)} row numbers, got {rows.size}"
            )
    if len(frame) == 0:
        raise StudyError("measurements: the table has no rows")
    if "kind" not in frame.columns:
        raise StudyError(f"measurements: column 'kind' missing; expected one of {KINDS}")
    kind = _text(frame, "kind").str.lower()
    allowed = set(KINDS) | {"record"}
    bad = ~kind.isin(allowed)
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise _fail(int(rows[i]), "kind", " | ".join(sorted(allowed)), frame["kind"].iloc[i])
    out = pd.DataFrame(index=frame.index)
    out["campaign"] = _text(frame, "campaign")
    design = _text(frame, "design")
    unknown = ~design.isin(list(DESIGN_PRESETS) + [""])
    if unknown.any():
        i = int(np.flatnonzero(unknown.to_numpy())[0])
        raise _fail(int(rows[i]), "design", " | ".join(DESIGN_PRESETS) + " or empty", design[i])
    out["design"] = design
    for col in ("neck_width_mm", "neck_height_mm", "shoulder_edge_mm"):
        values = _number(frame, col, rows)
        preset = np.array(
            [DESIGN_PRESETS.get(d or "baseline")[col] for d in design], dtype=float
        )
        out[col] = np.where(np.isnan(values), preset, values)
    glass = _text(frame, "glass").str.lower()
    operating = kind.isin(["chatter_peak", "no_chatter", "record"]).to_numpy()
    bad = operating & ~glass.isin(["dry", "wet"]).to_numpy()
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _fail(int(rows[i]), "glass", "dry | wet", frame.get("glass", pd.Series([""])).iloc[i])
    out["glass"] = glass
    for col in ("speed_rad_s", "arm_force_n", "friction_coefficient"):
        out[col] = _number(frame, col, rows)
        _check_operating(out[col].to_numpy(), col, rows)
    bad = operating & np.isnan(out["speed_rad_s"].to_numpy())
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _fail(int(rows[i]), "speed_rad_s", "a speed > 0 on operating rows", "")
    out["kind"] = kind
    out["value_hz"] = _number(frame, "value_hz", rows)
    out["sigma_hz"] = _number(frame, "sigma_hz", rows)
    out["component"] = _text(frame, "component")
    out["mode"] = _number(frame, "mode", rows)
    out["magnitude_m_s2"] = _number(frame, "magnitude_m_s2", rows)
    record_path = _text(frame, "record_path")
    for i in np.flatnonzero((kind == "record").to_numpy()):
        path = Path(record_path.iloc[i])
        if not record_path.iloc[i]:
            raise _fail(int(rows[i]), "record_path", "a path to an accelerometer CSV", "")
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        try:
            rec = pd.read_csv(path, comment="#")
        except (OSError, pd.errors.ParserError) as exc:
            raise _fail(int(rows[i]), "record_path", "a readable CSV", str(path)) from exc
        axes = [c for c in rec.columns if c != "time_s"]
        if "time_s" not in rec.columns or not 1 <= len(axes) <= 3:
            raise _fail(int(rows[i]), "record_path", "columns time_s + 1-3 axes", list(rec.columns))
        peak = record_peak(rec["time_s"].to_numpy(float), rec[axes].to_numpy(float))
        if peak is None:
            out.loc[i, "kind"] = "no_chatter"
        else:
            out.loc[i, "kind"] = "chatter_peak"
            out.loc[i, "value_hz"] = peak["peak_hz"]
            out.loc[i, "sigma_hz"] = peak["sigma_hz"]
            out.loc[i, "magnitude_m_s2"] = peak["magnitude_m_s2"]
    kind = out["kind"]
    needs_value = kind.isin(["chatter_peak", "modal_test"]).to_numpy()
    bad = needs_value & np.isnan(out["value_hz"].to_numpy())
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _fail(int(rows[i]), "value_hz", f"a frequency for kind {kind.iloc[i]}", "")
    modal = (kind == "modal_test").to_numpy()
    bad = modal & ((out["component"] == "").to_numpy() | np.isnan(out["mode"].to_numpy()))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _fail(int(rows[i]), "component/mode", "both set on modal_test rows", "")
    sigma = out["sigma_hz"].to_numpy().copy()
    for i in np.flatnonzero(np.isnan(sigma) & needs_value):
        sigma[i] = default_sigma_hz(kind.iloc[i], out["value_hz"].iloc[i])
    out["sigma_hz"] = sigma
    group = _text(frame, "group")
    default_group = out["campaign"] + "/" + out["design"].replace("", "baseline") + "/"
    condition = (out["glass"] + "/" + out["speed_rad_s"].map("{:g}".format)
                 + out["arm_force_n"].map(lambda f: "" if np.isnan(f) else f"/{f:g}"))
    default_group = default_group + np.where(modal, "modal", condition)
    out["group"] = np.where(group == "", default_group, group)
    out["calibration_target"] = _text(frame, "calibration_target")
    return out[list(SCHEMA_COLUMNS)]


def read_measurements(path: str | Path) -> pd.DataFrame:
    """Read a measurements CSV: the tidy schema, or the reference ``chatter_measurements``
    layout (``campaign, condition, speed_rad_s, dominant_hz, magnitude_m_s2``) which is
    converted on the fly. Row numbers in errors are file line numbers."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise StudyError(f"measurements file {path}: cannot be read ({exc.strerror})") from exc
    lines = text.splitlines()
    header_line = next(
        (n for n, line in enumerate(lines, 1) if line.strip() and not line.startswith("#")), None
    )
    if header_line is None:
        raise StudyError(f"measurements file {path}: no header row")
    try:
        frame = pd.read_csv(path, comment="#", dtype=str, keep_default_na=False)
    except pd.errors.ParserError as exc:
        raise StudyError(f"measurements file {path}: {' '.join(str(exc).split())}") from exc
    # file line numbers of the data rows (the reader skips comment and blank lines)
    data_lines = [
        n for n, line in enumerate(lines, 1) if n > header_line and line.strip()
        and not line.startswith("#")
    ]
    if len(data_lines) != len(frame):
        data_lines = header_line + 1  # quoted multi-line fields: fall back to counting
    if {"condition", "dominant_hz"} <= set(frame.columns):
        return _convert_chatter_table(frame, first_row=data_lines)
    return validate_measurements(frame.replace("", np.nan), base_dir=path.parent,
                                 first_row=data_lines)


def _convert_chatter_table(
    frame: pd.DataFrame, first_row: int | Sequence[int] = 1
) -> pd.DataFrame:
    """The reference chatter_measurements layout -> the schema (baseline design, arm force
    unknown; a blank ``dominant_hz`` means no chatter)."""
    hz = frame["dominant_hz"].replace("", np.nan)
    out = pd.DataFrame(
        {
            "campaign": frame.get("campaign", ""),
            "design": "baseline",
            "glass": frame["condition"],
            "speed_rad_s": frame["speed_rad_s"],
            "kind": np.where(hz.isna(), "no_chatter", "chatter_peak"),
            "value_hz": hz,
            "magnitude_m_s2": frame.get("magnitude_m_s2", pd.Series(np.nan)).replace("", np.nan),
        }
    )
    return validate_measurements(out, first_row=first_row)


def convert_reference(reference_dir: str | Path) -> pd.DataFrame:
    """The reference measurements of the real wiper, in the schema.

    ``chatter_measurements.csv`` (campaigns A and B, baseline blade, arm force unknown),
    ``component_modes.csv`` (campaign A's modal tests; the ``measured_hz`` column) and
    ``component_modes_first_campaign.csv`` (the earlier rig, campaign B) when present. Rows
    the FE model's constants were fitted to carry ``calibration_target``
    (``fem.validation.CHATTER_CALIBRATION`` and ``CALIBRATION_TARGETS``, campaign A).
    """
    from fem.validation import CALIBRATION_TARGETS, CHATTER_CALIBRATION

    ref = Path(reference_dir)
    chatter = read_measurements(ref / "chatter_measurements.csv")
    chatter["calibration_target"] = [
        CHATTER_CALIBRATION.get((c, g, float(v)), "") if k == "chatter_peak" else ""
        for c, g, v, k in zip(chatter["campaign"], chatter["glass"], chatter["speed_rad_s"],
                              chatter["kind"], strict=True)]
    parts = [chatter]
    for name, campaign in (
        ("component_modes.csv", "A"),
        ("component_modes_first_campaign.csv", "B"),
    ):
        file = ref / name
        if not file.exists():
            continue
        modes = pd.read_csv(file, comment="#")
        table = validate_measurements(
            pd.DataFrame(
                {
                    "campaign": campaign,
                    "design": "baseline",
                    "kind": "modal_test",
                    "component": modes["component"],
                    "mode": modes["mode"],
                    "value_hz": modes["measured_hz"],
                }
            )
        )
        if campaign == "A":
            table["calibration_target"] = [
                CALIBRATION_TARGETS.get((c, int(m)), "")
                for c, m in zip(table["component"], table["mode"], strict=True)]
        parts.append(table)
    return pd.concat(parts, ignore_index=True)


#: A record is split into this many sub-records (each at least :data:`MIN_SUBRECORD_S`
#: long) for the scatter of its peak.
RECORD_SPLITS = 4
MIN_SUBRECORD_S = 2.0


def record_peak(time_s: np.ndarray, accel: np.ndarray,
                band_hz: tuple[float, float] = CHATTER_BAND_HZ,
                min_prominence: float = MIN_PROMINENCE) -> dict | None:
    """The dominant chatter peak of a record, with its uncertainty from the record itself.

    ``peak_hz`` and ``magnitude_m_s2`` are :func:`peak_from_record`'s on the whole record.
    ``sigma_hz`` is the largest of

    * the **scatter** of the peak over the record: the sample standard deviation of the
      peaks of :data:`RECORD_SPLITS` consecutive sub-records (fewer when the record is
      shorter than ``RECORD_SPLITS x MIN_SUBRECORD_S``; sub-records without a standing-out
      peak are skipped; none when fewer than two remain). A peak that wanders over the
      stroke, or jumps between two modes, shows here;
    * the **resolution**: half a frequency bin of the whole record's spectrum;
    * the **floor** ``max(0.5 Hz, 3 %)`` (:func:`default_sigma_hz`, the documented default of
      a chatter peak): half a Welch bin (0.06 Hz for an 8 s record) is far tighter than the
      spread of real chatter peaks between rig runs (the reference's wet peaks: 11.54 and
      10.99 Hz, 5 %; 68 and 70 Hz, 3 %), which a single record cannot show.

    ``sigma_source`` says which one it is; ``subrecord_peaks_hz`` lists the sub-records'
    peaks. None when the whole record has no standing-out peak (a quiet run).
    """
    peak = peak_from_record(time_s, accel, band_hz, min_prominence)
    if peak is None:
        return None
    t = np.asarray(time_s, dtype=float)
    a = np.asarray(accel, dtype=float)
    duration = float(t[-1] - t[0])
    k = int(min(RECORD_SPLITS, duration // MIN_SUBRECORD_S))
    subs = []
    if k >= 2:
        edges = np.linspace(0, t.size, k + 1).astype(int)
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            try:
                sub = peak_from_record(t[lo:hi], a[lo:hi], band_hz, min_prominence)
            except InvalidParameter:  # a sub-record too short for the band
                sub = None
            if sub is not None:
                subs.append(sub["peak_hz"])
    scatter = float(np.std(subs, ddof=1)) if len(subs) >= 2 else math.nan
    candidates = {"floor": default_sigma_hz("chatter_peak", peak["peak_hz"]),
                  "resolution": peak["sigma_hz"]}
    if math.isfinite(scatter):
        candidates["scatter"] = scatter
    source = max(candidates, key=candidates.get)
    return {**peak, "sigma_hz": candidates[source], "sigma_source": source,
            "resolution_hz": peak["sigma_hz"], "scatter_hz": scatter,
            "subrecord_peaks_hz": subs}
