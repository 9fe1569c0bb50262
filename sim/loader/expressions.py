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


#: longest expression text, in characters (an expression is a formula, not a program)
MAX_EXPRESSION_CHARS = 500
#: integers an expression may produce: |n| < 2**63 (larger values are written as floats, 1e30)
MAX_INT = 2 ** 63


def evaluate(expr: str, names: dict):
    """Arithmetic over numbers and ``names`` (no attribute access, no calls but a few math functions).

    An expression that is one name returns that parameter's value whatever its type (a list, a string); every
    operator and function takes real numbers only. Integer results are bounded by ``MAX_INT`` (checked before a
    power is computed, so ``10**10**10`` is refused at once); a float result may be ``inf``.
    """
    text = expr.strip()
    if len(text) > MAX_EXPRESSION_CHARS:
        raise UserError(f"expression of {len(text)} characters (at most {MAX_EXPRESSION_CHARS}): {text[:30]!r}...")

    def number(n):
        v = ev(n)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            what = ast.unparse(n)
            raise UserError(f"{what!r} is {type(v).__name__} {_short(v)}, not a number, in {expr!r}")
        return v

    def ev(n):
        if isinstance(n, ast.Expression):
            return ev(n.body)
        if isinstance(n, ast.Constant) and isinstance(n.value, (int, float)) and not isinstance(n.value, bool):
            return _bounded(n.value, expr)
        if isinstance(n, ast.Name):
            if n.id in names:
                return names[n.id]
            if n.id in CONSTANTS:
                return CONSTANTS[n.id]
            raise UserError(f"unknown parameter {n.id!r} in {expr!r}{_near(n.id, names)}")
        if isinstance(n, ast.BinOp) and type(n.op) in _BINOPS:
            a, b = number(n.left), number(n.right)
            if isinstance(n.op, ast.Pow):
                _check_power(a, b, expr)
            return _bounded(_BINOPS[type(n.op)](a, b), expr)
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
            v = number(n.operand)
            return -v if isinstance(n.op, ast.USub) else v
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in FUNCTIONS and not n.keywords:
            return _bounded(FUNCTIONS[n.func.id](*[number(a) for a in n.args]), expr)
        raise UserError(f"unsupported expression {expr!r} (numbers, parameter names, + - * / // % ** and "
                        f"{', '.join(FUNCTIONS)} only)")
    try:
        tree = ast.parse(text, mode="eval")
    except (SyntaxError, ValueError, MemoryError, RecursionError):
        raise UserError(f"cannot parse expression {expr!r}") from None
    try:
        return ev(tree)
    except OverflowError:
        raise UserError(f"cannot evaluate {expr!r}: the result is beyond the range of floats") from None
    except (ZeroDivisionError, ValueError, TypeError) as e:
        raise UserError(f"cannot evaluate {expr!r}: {e}") from None
    except RecursionError:
        raise UserError(f"expression {expr[:30]!r}... nests too deeply") from None


def _check_power(base, exponent, expr: str) -> None:
    """Refuse an integer power whose result would exceed MAX_INT before computing it (10**10**10 would hang)."""
    if isinstance(base, int) and isinstance(exponent, int) and exponent > 0 and abs(base) > 1:
        if exponent * math.log2(abs(base)) >= 63:
            raise UserError(f"cannot evaluate {expr!r}: the integer result exceeds 2**63 (use floats: 10.0**30)")


def _bounded(value, expr: str):
    if isinstance(value, complex):
        raise UserError(f"cannot evaluate {expr!r}: the result is not a real number")
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= MAX_INT:
        raise UserError(f"cannot evaluate {expr!r}: the integer result exceeds 2**63 (use floats: 1e30)")
    return value


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 30 else text[:27] + "..."


def substitute(value, names: dict, src, keypath: tuple):
    """Replace ``$name`` and ``${expr}`` in strings, recursively; a string that is one reference keeps its type.

    ``src`` is the :class:`~sim.loader.yamlsource.Source` the value came from: errors are located in it, and a
    reference that copies a list or mapping is charged to its value budget (``MAX_VALUES``).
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
            result = _lookup(m, names)
            src.budget.charge_value(result)
            return result
        # "-$u_max" or "2*$F2": an arithmetic expression over references; "models/$finger.npz": text.
        as_expr = _SUBST.sub(lambda mm: f"({mm.group(1)})" if mm.group(1) is not None else mm.group(2), value)
        if _is_expression(as_expr):
            return evaluate(as_expr, names)
        return _SUBST.sub(lambda mm: _text(_lookup(mm, names), src), value)
    except UserError as e:
        raise e.at(src.where(keypath)) from None


def _is_expression(text: str) -> bool:
    """Arithmetic to evaluate, or text with references in it (a path, or a condition on signals)."""
    if len(text.strip()) > MAX_EXPRESSION_CHARS:
        return False
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, MemoryError, RecursionError):
        return False
    # text too: a condition on signals ("hand.fn1 > $threshold" in checks), never arithmetic on parameters
    return not any(isinstance(n, (ast.Attribute, ast.Compare)) for n in ast.walk(tree))


def _text(value, src) -> str:
    src.budget.charge_value(value)
    return str(value)


def _lookup(m, names):
    if m.group(1) is not None:
        return evaluate(m.group(1), names)
    name = m.group(2)
    if name not in names:
        raise UserError(f"unknown parameter ${name}{_near(name, names)} (define it under params)")
    return names[name]


class Usage:
    """Which parameters the build looked up: each parameter is named by its *origin*, the key path of its
    definition (``("params", "kp")``, ``("subsystems", "scaled", "params", "gain")``). A look-up while a
    parameter's own value is being resolved is an edge from that parameter (it is used if that one is); any other
    look-up (a block, a setting, checks, plot) uses it outright."""

    def __init__(self):
        self.roots: set[tuple] = set()
        self.edges: dict[tuple, set[tuple]] = {}
        self.resolving: list[tuple] = []

    def use(self, origin) -> None:
        if origin is None:
            return
        if self.resolving:
            self.edges.setdefault(self.resolving[-1], set()).add(origin)
        else:
            self.roots.add(origin)

    def used(self) -> set[tuple]:
        """The origins used outright or through a used parameter's value."""
        seen, todo = set(self.roots), list(self.roots)
        while todo:
            for nxt in self.edges.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen


class Names(dict):
    """Parameter name -> value, remembering each name's origin and recording every look-up in ``usage``."""

    def __init__(self, values=(), origins=None, usage: Usage | None = None):
        super().__init__(values)
        self.origins: dict = dict(origins or {})
        self.usage = usage

    def __getitem__(self, name):
        value = super().__getitem__(name)
        if self.usage is not None:
            self.usage.use(self.origins.get(name))
        return value


def resolve_params(params: dict, src, keypath: tuple, outer: dict | None = None, usage: Usage | None = None) -> Names:
    """``params:`` -> names, in order (a parameter may use the ones before it and those of ``outer``).

    Each name's origin is ``keypath + (name,)``; look-ups are recorded in ``usage`` (or in ``outer``'s)."""
    names = Names(outer or {}, getattr(outer, "origins", None), usage or getattr(outer, "usage", None))
    for k, v in params.items():
        if not isinstance(k, str) or not k.isidentifier():
            raise UserError(f"parameter names must be identifiers, got {k!r}", src.where(keypath + (k,)))
        if names.usage is not None:
            names.usage.resolving.append(keypath + (k,))
        try:
            value = substitute(v, names, src, keypath + (k,))
        finally:
            if names.usage is not None:
                names.usage.resolving.pop()
        names[k] = value
        names.origins[k] = keypath + (k,)
    return names
