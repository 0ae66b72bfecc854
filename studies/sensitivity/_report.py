"""Reports: the ranked table as JSON and CSV in ``DIR/reports/``, and agreement between methods.

Each (method, target) pair has one report, ``sensitivity-<method>-<target>.json`` and
``.csv``, written atomically. Agreement compares the rankings of every pair of methods on
their common parameters: are the top-k sets equal, and the Spearman rank correlation of
their ranking indices (ST, mu_star, delta, S1). Two screening methods need not give equal
numbers - they measure different things - but a driver ranked first by one and last by
another deserves a look.
"""

from __future__ import annotations

import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from chatter import StudyError
from chatter.atomic import atomic_write_json, atomic_write_text
from studies.sensitivity._result import SensitivityResult

__all__ = ["load_reports", "method_agreement", "report_paths", "write_report"]


def report_paths(reports_dir: str | Path, method: str, target: str) -> dict[str, Path]:
    """Where the JSON and CSV report of ``method`` on ``target`` live."""
    base = Path(reports_dir) / f"sensitivity-{method}-{target}"
    return {"json": base.with_suffix(".json"), "csv": base.with_suffix(".csv")}


def write_report(
    result: SensitivityResult,
    reports_dir: str | Path,
    *,
    extra: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Write the ranked table (CSV) and the full result (JSON, plus ``extra``) atomically."""
    paths = report_paths(reports_dir, result.method, result.target)
    buf = io.StringIO()
    result.table().to_csv(buf, index=False)
    atomic_write_text(paths["csv"], buf.getvalue())
    payload = result.to_dict()
    payload.update(extra or {})
    atomic_write_json(paths["json"], payload)
    return paths


def load_reports(reports_dir: str | Path, target: str) -> dict[str, SensitivityResult]:
    """Every stored sensitivity report on ``target``, keyed by method."""
    out: dict[str, SensitivityResult] = {}
    for path in sorted(Path(reports_dir).glob(f"sensitivity-*-{target}.json")):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            result = SensitivityResult.from_dict(data)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise StudyError(f"unreadable sensitivity report {path}: {exc}") from exc
        if result.target == target:
            out[result.method] = result
    return out


def method_agreement(results: Sequence[SensitivityResult], *, top: int = 2) -> dict[str, Any]:
    """Pairwise agreement of rankings: equal top-``top`` sets and Spearman rank correlation.

    Only parameters common to both results are compared. ``spearman`` is None when fewer
    than 3 common parameters or a constant ranking index make it undefined.
    """
    from scipy.stats import spearmanr

    pairs = []
    for i in range(len(results)):
        for j in range(i + 1, len(results)):
            a, b = results[i], results[j]
            common = [p for p in a.parameters if p in b.parameters]
            sa = _scores(a, common)
            sb = _scores(b, common)
            top_a = [p for p in a.ranking() if p in common][:top]
            top_b = [p for p in b.ranking() if p in common][:top]
            rho = None
            if len(common) >= 3 and np.ptp(sa) > 0 and np.ptp(sb) > 0:
                rho = float(spearmanr(sa, sb).statistic)
            pairs.append(
                {
                    "methods": [a.method, b.method],
                    "indices": [a.rank_by, b.rank_by],
                    "parameters": common,
                    "top_k": top,
                    "top_k_a": top_a,
                    "top_k_b": top_b,
                    "top_k_equal": set(top_a) == set(top_b),
                    "spearman": rho,
                }
            )
    return {
        "methods": [r.method for r in results],
        "pairs": pairs,
        "all_top_k_equal": all(p["top_k_equal"] for p in pairs) if pairs else None,
    }


def _scores(result: SensitivityResult, names: list[str]) -> np.ndarray:
    values = np.asarray(result.indices[result.rank_by], dtype=float)
    idx = [result.parameters.index(n) for n in names]
    return np.nan_to_num(values[idx], nan=0.0)
