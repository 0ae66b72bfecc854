"""Refuse Sobol' indices of a surrogate that failed its validation gate.

Indices of a bad surrogate are indices of the surrogate's errors, reported with confident
intervals - worse than no answer. So the analysis refuses, and says why, unless forced; a
forced report carries the failed verdict and its reasons.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

from chatter import StudyError

__all__ = ["gate_verdict", "require_validated"]

log = logging.getLogger(__name__)


def gate_verdict(model: Any) -> dict[str, Any]:
    """``{"passed": bool | None, "reasons": [...]}`` from ``model.validation_`` (None: absent)."""
    validation = getattr(model, "validation_", None)
    if not isinstance(validation, Mapping):
        return {"passed": None, "reasons": ["the surrogate carries no validation_ verdict"]}
    reasons = validation.get("reasons", [])
    if isinstance(reasons, str):
        reasons = [reasons]
    elif isinstance(reasons, Mapping):
        reasons = [f"{k}: {v}" for k, v in reasons.items()]
    return {"passed": validation.get("passed"), "reasons": [str(r) for r in reasons]}


def require_validated(model: Any, *, force: bool = False, what: str = "surrogate") -> dict:
    """The gate verdict, or StudyError when it did not pass and ``force`` is False."""
    verdict = gate_verdict(model)
    if verdict["passed"] is True:
        return {**verdict, "forced": False}
    why = "; ".join(verdict["reasons"]) or "no reason recorded"
    if not force:
        raise StudyError(
            f"{what} did not pass its validation gate ({why}); refit it on more points, "
            "or pass --force to analyse it anyway"
        )
    log.warning("analysing %s although it did not pass its validation gate: %s", what, why)
    return {**verdict, "forced": True}
