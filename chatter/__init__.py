"""Shared bottom layer of the wiper-chatter platform: version and error types.

Every other package (``fem``, ``doe``, ``surrogate``, ``studies``, ``dashboards``) may import
this one; it imports none of them.
"""

from chatter.errors import ChatterError, ConvergenceError, InvalidParameter, StudyError

__version__ = "0.1.0"

__all__ = ["ChatterError", "ConvergenceError", "InvalidParameter", "StudyError", "__version__"]
