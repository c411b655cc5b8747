"""Safe arithmetic expressions of ``k`` (step index) and ``t`` (seconds).

The mission format lets angles be strings such as ``"pi/3 - k*pi/60 + (k*pi/120)**2"``.
They are parsed with :mod:`ast` and checked against a small whitelist (numbers, the
names ``k``, ``t``, ``pi``, the functions ``sin cos tan sqrt abs exp min max``, the
operators ``+ - * / **`` and parentheses), then compiled into a tree of closures over
numpy functions. Nothing is ever passed to :func:`eval`. Because the closures use
numpy, an expression evaluates element-wise on an array of step indices, which is how
a whole target trajectory is computed in one call.

All constants become ``float`` so that ``9**9**9`` overflows to ``inf`` at once
instead of building a huge integer.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

MAX_EXPRESSION_CHARS = 500
MAX_EXPRESSION_NODES = 200

Value = float | np.ndarray
Evaluator = Callable[[Value, Value], Value]


class ExpressionError(ValueError):
    """The text is not an allowed expression; the message says why."""


def _reduce(fn: Callable[[Value, Value], Value]) -> Callable[..., Value]:
    def apply(*args: Value) -> Value:
        if not args:
            raise ExpressionError("min/max need at least one argument")
        out = args[0]
        for a in args[1:]:
            out = fn(out, a)
        return out

    return apply


_FUNCTIONS: dict[str, tuple[Callable[..., Value], int | None]] = {
    "sin": (np.sin, 1),
    "cos": (np.cos, 1),
    "tan": (np.tan, 1),
    "sqrt": (np.sqrt, 1),
    "abs": (np.abs, 1),
    "exp": (np.exp, 1),
    "min": (_reduce(np.minimum), None),
    "max": (_reduce(np.maximum), None),
}
_BINARY = {
    ast.Add: np.add,
    ast.Sub: np.subtract,
    ast.Mult: np.multiply,
    ast.Div: np.divide,
    ast.Pow: np.power,
}
_UNARY = {ast.USub: np.negative, ast.UAdd: np.positive}


def _compile(node: ast.AST) -> Evaluator:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, int | float):
            raise ExpressionError(f"only numbers are allowed, not {node.value!r}")
        value = float(node.value)
        return lambda k, t: value
    if isinstance(node, ast.Name):
        if node.id == "k":
            return lambda k, t: k
        if node.id == "t":
            return lambda k, t: t
        if node.id == "pi":
            return lambda k, t: math.pi
        raise ExpressionError(f"unknown name {node.id!r} (allowed: k, t, pi)")
    if isinstance(node, ast.BinOp):
        op = _BINARY.get(type(node.op))
        if op is None:
            raise ExpressionError(f"operator {type(node.op).__name__} is not allowed")
        left, right = _compile(node.left), _compile(node.right)
        return lambda k, t: op(left(k, t), right(k, t))
    if isinstance(node, ast.UnaryOp):
        uop = _UNARY.get(type(node.op))
        if uop is None:
            raise ExpressionError(f"operator {type(node.op).__name__} is not allowed")
        operand = _compile(node.operand)
        return lambda k, t: uop(operand(k, t))
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in _FUNCTIONS:
            shown = node.func.id if isinstance(node.func, ast.Name) else "this call"
            raise ExpressionError(
                f"function {shown!r} is not allowed (allowed: {', '.join(_FUNCTIONS)})"
            )
        if node.keywords:
            raise ExpressionError("keyword arguments are not allowed")
        fn, arity = _FUNCTIONS[node.func.id]
        if arity is not None and len(node.args) != arity:
            raise ExpressionError(f"{node.func.id}() takes {arity} argument")
        if not node.args:
            raise ExpressionError(f"{node.func.id}() needs an argument")
        args = [_compile(a) for a in node.args]
        return lambda k, t: fn(*(a(k, t) for a in args))
    raise ExpressionError(f"{type(node).__name__} is not allowed in an expression")


@dataclass(frozen=True)
class Expression:
    """A compiled angle expression; call it with ``(k, t)`` (scalars or arrays)."""

    source: str
    uses_k: bool
    uses_t: bool
    _fn: Evaluator

    @property
    def is_constant(self) -> bool:
        return not (self.uses_k or self.uses_t)

    def __call__(self, k: Value = 0.0, t: Value = 0.0) -> Value:
        with np.errstate(all="ignore"):
            return self._fn(k, t)

    def constant_value(self) -> float:
        return float(self(0.0, 0.0))


def constant(value: float) -> Expression:
    """An expression for a plain number (as given in YAML)."""
    v = float(value)
    return Expression(source=repr(v), uses_k=False, uses_t=False, _fn=lambda k, t: v)


def compile_expression(text: str) -> Expression:
    """Parse and compile ``text``; raise :class:`ExpressionError` if it is not allowed."""
    if not isinstance(text, str):
        raise ExpressionError("an expression must be a string")
    if len(text) > MAX_EXPRESSION_CHARS:
        raise ExpressionError(f"expression longer than {MAX_EXPRESSION_CHARS} characters")
    if not text.strip():
        raise ExpressionError("empty expression")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"does not parse: {exc.msg}") from None
    except (ValueError, RecursionError, MemoryError):
        raise ExpressionError("does not parse") from None
    nodes = list(ast.walk(tree))
    if len(nodes) > MAX_EXPRESSION_NODES:
        raise ExpressionError(f"expression has more than {MAX_EXPRESSION_NODES} parts")
    names = {n.id for n in nodes if isinstance(n, ast.Name)}
    fn = _compile(tree.body)
    return Expression(source=text, uses_k="k" in names, uses_t="t" in names, _fn=fn)
