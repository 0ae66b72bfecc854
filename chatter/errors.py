"""One error hierarchy for the whole platform.

Every error the platform raises on purpose derives from :class:`ChatterError` and also from
the matching builtin (as optuna does), so callers can catch either. The CLI maps any
``ChatterError`` to exit status 2 and one line on stderr.
"""


class ChatterError(Exception):
    """Base of every error raised on purpose by the platform."""


class InvalidParameter(ChatterError, ValueError):
    """A named input is outside its accepted range or of the wrong type.

    The message names the field, the accepted range and the value received.
    """


class StudyError(ChatterError, ValueError):
    """A study directory, space file or stored artefact is missing, malformed or inconsistent."""


class ConvergenceError(ChatterError, RuntimeError):
    """A numerical solve (Newton, eigen solver, optimiser) did not converge."""
