"""Arithmetic expressions of named parameters, for state-space matrix entries.

Only numbers, parameter names, ``+ - * / **``, parentheses and ``sqrt``/``exp``/``log``/``sin``/
``cos`` are allowed: the text is parsed, never executed.

>>> evaluate("k_t + 2 * k2", {"k_t": 1.0, "k2": 0.5})
2.0
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Mapping

__all__ = ["ExpressionError", "evaluate", "names_in"]

_BINARY = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
    ast.Div: operator.truediv, ast.Pow: operator.pow,
}  # fmt: skip
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos}
_FUNCTIONS = {"sqrt": math.sqrt, "exp": math.exp, "log": math.log, "sin": math.sin, "cos": math.cos}


class ExpressionError(ValueError):
    """An expression that does not parse, uses something not allowed, or names an unknown
    parameter (``name`` is then set)."""

    def __init__(self, message: str, name: str | None = None) -> None:
        super().__init__(message)
        self.name = name


def _parse(text: str) -> ast.Expression:
    try:
        return ast.parse(text, mode="eval")
    except SyntaxError:
        raise ExpressionError(f"{text!r} is not an arithmetic expression") from None


def names_in(text: str) -> set[str]:
    """Parameter names an expression uses."""
    return {
        n.id for n in ast.walk(_parse(text)) if isinstance(n, ast.Name) and n.id not in _FUNCTIONS
    }


def evaluate(text: str, parameters: Mapping[str, float]) -> float:
    """The value of ``text`` with ``parameters``."""

    def walk(node: ast.AST) -> float:
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if (
            isinstance(node, ast.Constant)
            and isinstance(node.value, int | float)
            and not isinstance(node.value, bool)
        ):
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id not in parameters:
                raise ExpressionError(
                    f"{text!r} uses {node.id!r}, which is not a parameter", node.id
                )
            return float(parameters[node.id])
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            return _BINARY[type(node.op)](walk(node.left), walk(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return _UNARY[type(node.op)](walk(node.operand))
        if (
            isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id in _FUNCTIONS and len(node.args) == 1 and not node.keywords
        ):  # fmt: skip
            return _FUNCTIONS[node.func.id](walk(node.args[0]))
        raise ExpressionError(
            f"{text!r}: only numbers, parameter names, + - * / **, parentheses and "
            f"{', '.join(_FUNCTIONS)} are allowed"
        )

    try:
        value = walk(_parse(text))
    except (ZeroDivisionError, OverflowError, ValueError) as exc:
        if isinstance(exc, ExpressionError):
            raise
        raise ExpressionError(f"{text!r} cannot be evaluated ({exc})") from None
    if not math.isfinite(value):
        raise ExpressionError(f"{text!r} is not finite")
    return value
