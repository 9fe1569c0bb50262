"""``$name`` and ``${expression}`` substitution, and the small arithmetic evaluator behind it (no ``eval``).

An expression is numbers, parameter names, ``+ - * / // % **``, parentheses and the functions in ``FUNCTIONS``;
nothing else parses (no attribute access, no other calls, no strings).
"""

from __future__ import annotations

import ast
import math
import operator
import re

from ..errors import UserError, did_you_mean

_SUBST = re.compile(r"\$\{([^}]*)\}|\$([A-Za-z_][A-Za-z0-9_]*)")
_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
           ast.FloorDiv: operator.floordiv, ast.Mod: operator.mod, ast.Pow: operator.pow}
FUNCTIONS = {"min": min, "max": max, "abs": abs, "sqrt": math.sqrt, "sin": math.sin, "cos": math.cos,
             "tan": math.tan, "radians": math.radians, "degrees": math.degrees}
CONSTANTS = {"pi": math.pi, "inf": math.inf}


def _near(word, options) -> str:
    return did_you_mean(word, options, cutoff=0.5)


def evaluate(expr: str, names: dict):
    """Arithmetic over numbers and ``names`` (no attribute access, no calls but a few math functions)."""
    def ev(n):
        if isinstance(n, ast.Expression):
            return ev(n.body)
        if isinstance(n, ast.Constant) and isinstance(n.value, (int, float)) and not isinstance(n.value, bool):
            return n.value
        if isinstance(n, ast.Name):
            if n.id in names:
                return names[n.id]
            if n.id in CONSTANTS:
                return CONSTANTS[n.id]
            raise UserError(f"unknown parameter {n.id!r} in {expr!r}{_near(n.id, names)}")
        if isinstance(n, ast.BinOp) and type(n.op) in _BINOPS:
            return _BINOPS[type(n.op)](ev(n.left), ev(n.right))
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
            v = ev(n.operand)
            return -v if isinstance(n.op, ast.USub) else v
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in FUNCTIONS and not n.keywords:
            return FUNCTIONS[n.func.id](*[ev(a) for a in n.args])
        raise UserError(f"unsupported expression {expr!r} (numbers, parameter names, + - * / ** and "
                        f"{', '.join(FUNCTIONS)} only)")
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError:
        raise UserError(f"cannot parse expression {expr!r}") from None
    try:
        return ev(tree)
    except (ZeroDivisionError, OverflowError, ValueError, TypeError) as e:
        raise UserError(f"cannot evaluate {expr!r}: {e}") from None


def substitute(value, names: dict, src, keypath: tuple):
    """Replace ``$name`` and ``${expr}`` in strings, recursively; a string that is one reference keeps its type.

    ``src`` is the :class:`~sim.loader.yamlsource.Source` the value came from (errors are located in it).
    """
    if isinstance(value, dict):
        return {k: substitute(v, names, src, keypath + (k,)) for k, v in value.items()}
    if isinstance(value, list):
        return [substitute(v, names, src, keypath + (i,)) for i, v in enumerate(value)]
    if not isinstance(value, str) or "$" not in value:
        return value
    try:
        m = _SUBST.fullmatch(value.strip())
        if m:
            return _lookup(m, names)
        # "-$u_max" or "2*$F2": an arithmetic expression over references; "models/$finger.npz": text.
        as_expr = _SUBST.sub(lambda mm: f"({mm.group(1)})" if mm.group(1) is not None else mm.group(2), value)
        try:
            tree = ast.parse(as_expr.strip(), mode="eval")
        except SyntaxError:
            tree = None
        # text too: a condition on signals ("hand.fn1 > $threshold" in checks), never arithmetic on parameters
        if tree is None or any(isinstance(n, (ast.Attribute, ast.Compare)) for n in ast.walk(tree)):
            return _SUBST.sub(lambda mm: str(_lookup(mm, names)), value)
        return evaluate(as_expr, names)
    except UserError as e:
        raise e.at(src.where(keypath)) from None


def _lookup(m, names):
    if m.group(1) is not None:
        return evaluate(m.group(1), names)
    name = m.group(2)
    if name not in names:
        raise UserError(f"unknown parameter ${name}{_near(name, names)} (define it under params)")
    return names[name]


def resolve_params(params: dict, src, keypath: tuple, outer: dict | None = None) -> dict:
    """``params:`` -> names, in order (a parameter may use the ones before it and those of ``outer``)."""
    names = dict(outer or {})
    for k, v in params.items():
        if not isinstance(k, str) or not k.isidentifier():
            raise UserError(f"parameter names must be identifiers, got {k!r}", src.where(keypath + (k,)))
        names[k] = substitute(v, names, src, keypath + (k,))
    return names
