"""Re-run candidate designs on the FE model before anything is called quiet.

A surrogate optimum is where the surrogate is most wrong as often as where the design is
best. So every candidate (and every preset) is evaluated by the study's evaluator at every
operating point, through a *runner* (the sweep runner in the platform: parallel, stored in
``DIR/proposals/verify-.../``). A design is *verified quiet* only if every point ran, every
point converged, and the worst (largest) instability index over the points is < 0.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter
from studies.proposals._objective import OutputConstraint, RobustObjective
from surrogate.study import TRUST_COLUMNS, trusted_rows

__all__ = ["Runner", "summarize_verification", "verification_table", "verify_designs"]

#: ``run(design: DataFrame) -> DataFrame`` with one row per input row, in order, holding the
#: target column and optionally ``status`` ("ok"/"failed") and ``converged``.
Runner = Callable[[pd.DataFrame], pd.DataFrame]


def verification_table(
    designs: pd.DataFrame, labels: Sequence[str], objective: RobustObjective
) -> tuple[pd.DataFrame, np.ndarray]:
    """Every design at every operating point (held columns filled) and each row's label."""
    if len(labels) != len(designs):
        raise InvalidParameter(f"{len(labels)} labels for {len(designs)} designs")
    table = objective.frame(designs)
    row_labels = np.repeat(np.asarray(labels, dtype=object), len(objective.operating))
    return table, row_labels


def summarize_verification(
    results: pd.DataFrame,
    row_labels: np.ndarray,
    *,
    target: str = "instability_index",
    constraints: Sequence[OutputConstraint] = (),
) -> pd.DataFrame:
    """Per label: ``verified`` worst index, point counts, convergence and ``verified_quiet``.

    With ``constraints`` whose output the runner returns, ``verified_constraint_<output>``
    is the largest violation over the points and ``verified_feasible`` says whether all hold
    (constraints whose output is absent are not checked: ``verified_feasible`` stays True).
    """
    if len(results) != len(row_labels):
        raise InvalidParameter(
            f"runner returned {len(results)} rows for {len(row_labels)} verification points"
        )
    if target not in results.columns:
        raise InvalidParameter(
            f"runner results lack the target column {target!r}; have {list(results.columns)}"
        )
    y = pd.to_numeric(results[target], errors="coerce").to_numpy(dtype=float)
    ok = np.isfinite(y)
    if "status" in results.columns:
        ok &= (results["status"].astype(str) == "ok").to_numpy()
    # trusted: the preload converged and the sliding state does not diverge statically
    # (surrogate.study.TRUST_COLUMNS); a design is verified quiet only on trusted results
    converged = ok & trusted_rows(results, TRUST_COLUMNS)
    rows = []
    for label in dict.fromkeys(row_labels):
        sel = row_labels == label
        n = int(sel.sum())
        n_ok = int(ok[sel].sum())
        worst = float(np.max(y[sel][ok[sel]])) if n_ok else float("nan")
        all_conv = bool(converged[sel].all())
        extra: dict[str, Any] = {}
        feasible = True
        for c in constraints:
            if c.output in results.columns:
                vals = pd.to_numeric(results[c.output], errors="coerce").to_numpy(dtype=float)
                v = c.violation(vals[sel][ok[sel]])
                worst_v = float(np.max(v)) if v.size else float("nan")
                extra[f"verified_constraint_{c.output}"] = worst_v
                feasible &= bool(worst_v <= 0)
        rows.append(
            {
                "label": label,
                "verified": worst,
                "n_points": n,
                "n_failed": n - n_ok,
                "all_converged": all_conv,
                "n_unstable_points": int((y[sel][ok[sel]] >= 0).sum()),
                "verified_quiet": bool(n_ok == n and all_conv and worst < 0),
                **extra,
                "verified_feasible": feasible,
            }
        )
    return pd.DataFrame(rows)


def verify_designs(
    designs: pd.DataFrame,
    labels: Sequence[str],
    objective: RobustObjective,
    run: Runner,
    *,
    target: str = "instability_index",
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run every design at every operating point; return (summary per label, raw results)."""
    table, row_labels = verification_table(designs, labels, objective)
    results = run(table)
    if not isinstance(results, pd.DataFrame):
        results = pd.DataFrame({target: np.asarray(results, dtype=float).reshape(-1)})
    results = results.reset_index(drop=True)
    summary = summarize_verification(
        results, row_labels, target=target, constraints=objective.constraints
    )
    raw = pd.concat([pd.DataFrame({"label": row_labels}), table, results.drop(
        columns=[c for c in results.columns if c in table.columns])], axis=1)
    return summary, raw

