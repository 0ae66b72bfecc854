"""The evaluator contract, and finding an evaluator from a ``module:function`` spec.

An evaluator is any callable taking the parameters (free and fixed) as keyword arguments and
returning a mapping of outputs. A callable taking them as one mapping instead (one required
positional argument that is not a parameter name, like ``fem.evaluate(parameters)``) is
wrapped by :func:`as_keyword_evaluator` into :class:`MappingEvaluator`, so both styles work.
It may carry ``parameter_ranges``: a mapping name -> closed
numeric interval ``(lo, hi)`` or tuple of allowed choices, against which a space is checked
before a sweep starts. doe resolves ``module:function`` only; the wiring layer (``studies``)
resolves the name ``"fem"`` to the FE pipeline (``"fem:evaluate"`` is an ordinary spec).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from typing import Any

from chatter import InvalidParameter, StudyError
from doe.space import ParameterSpace, check_space


def import_callable(spec: str) -> Callable[..., Any]:
    """The callable named by ``"package.module:function"`` (attribute paths like
    ``module:Class.method`` allowed)."""
    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.split(":")):
        raise StudyError(f"evaluator: expected MODULE:FUNCTION, got {spec!r}")
    module_name, attr_path = spec.split(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise StudyError(
            f"evaluator {spec!r}: cannot import module {module_name!r} ({exc})"
        ) from None
    for attr in attr_path.split("."):
        try:
            obj = getattr(obj, attr)
        except AttributeError:
            raise StudyError(
                f"evaluator {spec!r}: {module_name} has no attribute {attr_path!r}"
            ) from None
    if not callable(obj):
        raise StudyError(f"evaluator {spec!r}: {type(obj).__name__} object is not callable")
    return obj


class MappingEvaluator:
    """Calls ``func(dict(parameters))``: adapts a one-mapping-argument evaluator to the
    keyword contract. Module-level and holding only ``func``, so it pickles to workers."""

    def __init__(self, func: Callable[[dict[str, Any]], Any]) -> None:
        self.func = func

    def __call__(self, **parameters: Any) -> Any:
        return self.func(dict(parameters))

    @property
    def parameter_ranges(self) -> Any:
        return getattr(self.func, "parameter_ranges", None)

    def __repr__(self) -> str:
        return f"MappingEvaluator({evaluator_spec(self.func)})"


def _takes_one_mapping(evaluate: Callable[..., Any], names: set[str]) -> bool:
    try:
        params = list(inspect.signature(evaluate).parameters.values())
    except (TypeError, ValueError):
        return False
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return False
    required = [
        p for p in params
        if p.default is inspect.Parameter.empty
        and p.kind in (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    ]
    return len(required) == 1 and required[0].name not in names and not any(
        p.name in names for p in params
    )


def as_keyword_evaluator(
    evaluate: Callable[..., Any], space: ParameterSpace
) -> Callable[..., Any]:
    """``evaluate`` itself when it takes keyword parameters, else a :class:`MappingEvaluator`
    when its signature is one required positional argument that names no parameter."""
    if isinstance(evaluate, MappingEvaluator) or not callable(evaluate):
        return evaluate
    names = {p.name for p in space.parameters}
    return MappingEvaluator(evaluate) if _takes_one_mapping(evaluate, names) else evaluate


def evaluator_spec(evaluate: Callable[..., Any]) -> str:
    """A ``module:qualname`` description of a callable, for the manifest."""
    if isinstance(evaluate, MappingEvaluator):
        return evaluator_spec(evaluate.func)
    module = getattr(evaluate, "__module__", None) or type(evaluate).__module__
    name = getattr(evaluate, "__qualname__", None) or type(evaluate).__qualname__
    return f"{module}:{name}"


def check_evaluator(space: ParameterSpace, evaluate: Callable[..., Any]) -> None:
    """Fail before a sweep starts if the evaluator cannot take the space's parameters.

    Checks ``parameter_ranges`` when the evaluator has it, and otherwise the call signature
    (every parameter must be an accepted keyword, every required keyword a parameter).
    """
    if not callable(evaluate):
        raise StudyError(f"evaluator: expected a callable, got {type(evaluate).__name__}")
    if isinstance(evaluate, MappingEvaluator):
        check_space(space, evaluate.parameter_ranges)
        return
    ranges = getattr(evaluate, "parameter_ranges", None)
    if ranges is not None:
        check_space(space, ranges)
        return
    try:
        sig = inspect.signature(evaluate)
    except (TypeError, ValueError):
        return  # builtins and some C callables have no signature: nothing to check
    params = sig.parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        accepted = None
    else:
        accepted = {
            p.name for p in params
            if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
        }
    names = [p.name for p in space.parameters]
    if accepted is not None:
        for name in names:
            if name not in accepted:
                raise InvalidParameter(
                    f"{name}: unknown parameter; the evaluator {evaluator_spec(evaluate)} "
                    f"accepts {', '.join(sorted(accepted)) or 'no keywords'}"
                )
    for p in params:
        required = p.default is inspect.Parameter.empty and p.kind in (
            inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY
        )
        if required and p.name not in names:
            raise InvalidParameter(
                f"{p.name}: required by the evaluator {evaluator_spec(evaluate)} but not in the "
                "space; add it as a parameter or a fixed value"
            )
