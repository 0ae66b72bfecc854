"""Gaussian-process surrogates of study outputs, their validation, and adaptive sampling.

See docs/surrogate.md. Numeric core: :class:`GPSurrogate` (scikit-learn estimator on arrays),
:func:`validate`, :func:`refine_boundary`; on study directories: :func:`fit_study`,
:func:`load_surrogate`, :func:`refine_study`.
"""

from surrogate.adaptive import RefinementResult, refine_boundary
from surrogate.encoding import InputEncoder, InputSpec
from surrogate.gp import GPSurrogate
from surrogate.study import StudySurrogate, fit_study, load_surrogate, refine_study, save_surrogate
from surrogate.validation import Gates, ValidationReport, validate

__all__ = [
    "Gates",
    "GPSurrogate",
    "InputEncoder",
    "InputSpec",
    "RefinementResult",
    "StudySurrogate",
    "ValidationReport",
    "fit_study",
    "load_surrogate",
    "refine_boundary",
    "refine_study",
    "save_surrogate",
    "validate",
]
