"""Arithmetic expressions of named parameters: state-space matrix entries and force laws.

Only numbers, parameter names, ``+ - * / **``, parentheses and the functions of
:data:`FUNCTIONS` are allowed: the text is parsed, never executed.

>>> evaluate("k_t + 2 * k2", {"k_t": 1.0, "k2": 0.5})
2.0

A force law is a :class:`Formula` of one variable, evaluated on numpy arrays, with its
derivative found symbolically (no user-written derivative, no finite differences):

>>> f = Formula("c * s * abs(s)", "s", {"c": 2.0})
>>> float(f(np.array(-3.0))), float(f.derivative(np.array(-3.0)))
(-18.0, 12.0)
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable, Mapping

import numpy as np

__all__ = ["FUNCTIONS", "ExpressionError", "Formula", "evaluate", "functions_in", "names_in"]

_BINARY = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
    ast.Div: operator.truediv, ast.Pow: operator.pow,
}  # fmt: skip
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos}
_FUNCTIONS = {
    "sqrt": math.sqrt, "exp": math.exp, "log": math.log, "sin": math.sin, "cos": math.cos,
    "tanh": math.tanh, "atan": math.atan, "sinh": math.sinh, "abs": abs,
    "sign": lambda x: math.copysign(1.0, x) if x else 0.0,
}  # fmt: skip
#: The functions an expression may call.
FUNCTIONS = tuple(_FUNCTIONS)
#: Longest expression text, and deepest nesting, accepted: a bound on time and memory.
MAX_LENGTH = 2000
MAX_DEPTH = 60
#: Largest size of an exponent of the law's input, and of a power law's exponent.
MAX_EXPONENT = 100.0


class ExpressionError(ValueError):
    """An expression that does not parse, uses something not allowed, or names an unknown
    parameter (``name`` is then set)."""

    def __init__(self, message: str, name: str | None = None) -> None:
        super().__init__(message)
        self.name = name


def _shown(text: str) -> str:
    return repr(text) if len(text) <= 60 else repr(text[:57] + "...")


def _parse(text: str) -> ast.Expression:
    if len(text) > MAX_LENGTH:
        raise ExpressionError(
            f"{_shown(text)}: {len(text):,} characters; an expression may have at most {MAX_LENGTH:,}"
        )
    try:
        tree = ast.parse(text, mode="eval")
    except (SyntaxError, RecursionError, MemoryError):
        raise ExpressionError(f"{_shown(text)} is not an arithmetic expression") from None
    if _depth(tree) > MAX_DEPTH:
        raise ExpressionError(
            f"{_shown(text)} is nested more than {MAX_DEPTH} levels deep; write it more simply"
        )
    return tree


def _depth(tree: ast.AST) -> int:
    """Nesting depth of a tree, without recursion (a deep tree must not overflow the stack)."""
    deepest, todo = 0, [(tree, 1)]
    while todo:
        node, d = todo.pop()
        deepest = max(deepest, d)
        todo.extend((child, d + 1) for child in ast.iter_child_nodes(node))
    return deepest


def names_in(text: str) -> set[str]:
    """Parameter names an expression uses."""
    return {
        n.id for n in ast.walk(_parse(text)) if isinstance(n, ast.Name) and n.id not in _FUNCTIONS
    }


def functions_in(text: str) -> set[str]:
    """The functions an expression calls (of :data:`FUNCTIONS`)."""
    return {
        n.func.id
        for n in ast.walk(_parse(text))
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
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
                    f"{_shown(text)} uses {node.id!r}, which is not a parameter", node.id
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
            f"{_shown(text)}: only numbers, parameter names, + - * / **, parentheses and "
            f"{', '.join(_FUNCTIONS)} are allowed"
        )

    try:
        value = walk(_parse(text))
    except (ZeroDivisionError, OverflowError, ValueError, TypeError) as exc:
        if isinstance(exc, ExpressionError):
            raise
        raise ExpressionError(f"{_shown(text)} cannot be evaluated ({exc})") from None
    if isinstance(value, complex) or not math.isfinite(value):
        raise ExpressionError(f"{_shown(text)} is not a finite real number")
    return value


# ----------------------------------------------------------------------------- formulas

_NP = {
    "sqrt": np.sqrt, "exp": np.exp, "log": np.log, "sin": np.sin, "cos": np.cos,
    "tanh": np.tanh, "atan": np.arctan, "sinh": np.sinh, "abs": np.abs, "sign": np.sign,
}  # fmt: skip

# A node of a formula: (op, operands...), with ("var",), ("const", value).
_Node = tuple


def _const(value: float) -> _Node:
    try:
        number = float(value)
    except OverflowError:
        raise ExpressionError(f"{str(value)[:20]}...: a number too large for a float") from None
    if not math.isfinite(number):
        raise ExpressionError(f"{number}: not a finite number")
    return ("const", number)


def _is_const(node: _Node, value: float | None = None) -> bool:
    return node[0] == "const" and (value is None or node[1] == value)


def _add(a: _Node, b: _Node) -> _Node:
    if _is_const(a, 0.0):
        return b
    if _is_const(b, 0.0):
        return a
    return ("+", a, b)


def _mul(a: _Node, b: _Node) -> _Node:
    if _is_const(a, 0.0) or _is_const(b, 0.0):
        return _const(0.0)
    if _is_const(a, 1.0):
        return b
    if _is_const(b, 1.0):
        return a
    return ("*", a, b)


def _derivative(node: _Node) -> _Node:
    """d node / d var, as a node (the chain rule on the tree)."""
    op = node[0]
    if op == "const":
        return _const(0.0)
    if op == "var":
        return _const(1.0)
    if op == "neg":
        d = _derivative(node[1])
        return d if _is_const(d, 0.0) else ("neg", d)
    if op in "+-":
        da, db = _derivative(node[1]), _derivative(node[2])
        return (
            _add(da, db) if op == "+" else _add(da, ("neg", db) if not _is_const(db, 0.0) else db)
        )
    if op == "*":
        a, b = node[1], node[2]
        return _add(_mul(_derivative(a), b), _mul(a, _derivative(b)))
    if op == "/":
        a, b = node[1], node[2]
        num = _add(_mul(_derivative(a), b), ("neg", _mul(a, _derivative(b))))
        return ("/", num, ("*", b, b)) if not _is_const(num, 0.0) else num
    if op == "**":
        a, b = node[1], node[2]
        da, db = _derivative(a), _derivative(b)
        # d a^b = b a^(b-1) da + a^b log(a) db
        first = _mul(_mul(b, ("**", a, ("-", b, _const(1.0)))), da)
        if _is_const(db, 0.0):
            return first
        return _add(first, _mul(_mul(node, ("call", "log", a)), db))
    if op == "call":
        name, u = node[1], node[2]
        du = _derivative(u)
        if _is_const(du, 0.0) or name == "sign":
            return _const(0.0)
        outer = {
            "sqrt": ("/", _const(0.5), node),
            "exp": node,
            "log": ("/", _const(1.0), u),
            "sin": ("call", "cos", u),
            "cos": ("neg", ("call", "sin", u)),
            "tanh": ("-", _const(1.0), ("*", node, node)),
            "atan": ("/", _const(1.0), ("+", _const(1.0), ("*", u, u))),
            "sinh": ("*", _const(0.5), ("+", ("call", "exp", u), ("call", "exp", ("neg", u)))),
            "abs": ("call", "sign", u),
        }[name]
        return _mul(outer, du)
    raise AssertionError(op)


def _evaluator(node: _Node) -> Callable[[np.ndarray], np.ndarray]:
    """A numpy function of the variable computing ``node``."""
    op = node[0]
    if op == "const":
        value = node[1]
        return lambda x: np.full(np.shape(x), value)
    if op == "var":
        return lambda x: np.asarray(x, dtype=float)
    if op == "neg":
        f = _evaluator(node[1])
        return lambda x: -f(x)
    if op == "call":
        fn, f = _NP[node[1]], _evaluator(node[2])
        return lambda x: fn(f(x))
    fa, fb = _evaluator(node[1]), _evaluator(node[2])
    binary = {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide, "**": np.power}[op]
    return lambda x: binary(fa(x), fb(x))


class Formula:
    """An expression of one variable and named parameters, evaluated on numpy arrays.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"c * s * abs(s)"``.
    variable : str
        The variable's name (``"s"``).
    parameters : mapping of str to float
        Values of the other names; they are fixed when the formula is made.

    Raises
    ------
    ExpressionError
        Text that does not parse, uses something not allowed, names an unknown parameter
        (``name`` is set), or is longer or deeper than the bounds.
    """

    def __init__(self, text: str, variable: str, parameters: Mapping[str, float]) -> None:
        self.text = text
        self.variable = variable
        tree = _tree(_parse(text).body, text, variable, parameters)
        self.tree = tree  # nodes ("op", operands...), parameters replaced by their values
        self.derivative_tree = _derivative(tree)
        self._value = _evaluator(tree)
        self._slope = _evaluator(self.derivative_tree)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            return self._value(x)

    def derivative(self, x: np.ndarray) -> np.ndarray:
        """d formula / d variable at ``x``."""
        with np.errstate(all="ignore"):
            return self._slope(x)


def _tree(node: ast.AST, text: str, variable: str, parameters: Mapping[str, float]) -> _Node:
    """The parsed expression as formula nodes, parameters replaced by their values (the
    depth is bounded by MAX_DEPTH, so the recursion is too)."""

    def walk(n: ast.AST) -> _Node:
        if (
            isinstance(n, ast.Constant)
            and isinstance(n.value, int | float)
            and not isinstance(n.value, bool)
        ):
            return _const(n.value)
        if isinstance(n, ast.Name):
            if n.id == variable and variable in parameters:
                raise ExpressionError(
                    f"{_shown(text)} uses {n.id!r}, which is both the law's input and a "
                    "parameter; rename the parameter"
                )
            if n.id == variable:
                return ("var",)
            if n.id not in parameters:
                raise ExpressionError(
                    f"{_shown(text)} uses {n.id!r}, which is neither {variable!r} nor a parameter",
                    n.id,
                )
            return _const(parameters[n.id])
        if isinstance(n, ast.BinOp) and type(n.op) in _BINARY:
            op = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}[
                type(n.op)
            ]
            left, right = walk(n.left), walk(n.right)
            if op == "**" and _uses_variable(left) and not _uses_variable(right):
                with np.errstate(all="ignore"):
                    exponent = float(_evaluator(right)(np.zeros(1))[0])
                if not abs(exponent) <= MAX_EXPONENT:  # s**3**3**3 is s to 7.6e12
                    raise ExpressionError(
                        f"{_shown(text)}: a power of {variable!r} to {exponent:.6g}; its size "
                        f"may be at most {MAX_EXPONENT:g}, as a power law's exponent"
                    )
            return (op, left, right)
        if isinstance(n, ast.UnaryOp) and type(n.op) in _UNARY:
            inner = walk(n.operand)
            return ("neg", inner) if isinstance(n.op, ast.USub) else inner
        if (
            isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
            and n.func.id in _FUNCTIONS and len(n.args) == 1 and not n.keywords
        ):  # fmt: skip
            return ("call", n.func.id, walk(n.args[0]))
        raise ExpressionError(
            f"{_shown(text)}: only numbers, {variable!r}, parameter names, + - * / **, "
            f"parentheses and {', '.join(_FUNCTIONS)} are allowed"
        )

    return walk(node)


def _uses_variable(node: _Node) -> bool:
    """Whether a formula node holds the variable (its depth is bounded by MAX_DEPTH)."""
    if node[0] == "var":
        return True
    return any(isinstance(part, tuple) and _uses_variable(part) for part in node[1:])
