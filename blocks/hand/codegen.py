"""One description, one kernel source: the plant's physics (``physics.py``) rewritten into scalar kernel functions.

The description is Python source in a restricted "one member, three fingers" style. This module rewrites its
syntax tree into plain scalar functions over one member's state, in the subset of Python that numba compiles, so
the same functions run interpreted (``x`` a list of floats) and compiled (``x`` a float64 array row), bit for bit
alike:

- ``for i in FINGERS:`` (``FINGERS`` = 0, 1, 2) and ``for m, i in ROTS:`` (the rotation joints m = 0, 1 of fingers
  i = 0, 2) are unrolled: ``name[i]`` becomes the local ``name_0``, ``name_1``, ...; other loops
  (``for _ in range(NSUB):``) stay loops. Outside the finger loops ``name[k]`` reads or writes finger k.
- Upper-case names are the plant's numbers (``H``, ``MU_SL``, ``L1[i]`` -> ``L1_0``): fields of the params
  namedtuple (``HandPlant.params()``), read into locals at the top of each function. Nothing numeric is written
  into the source, so a changed parameter reuses the compiled code. Upper-case flags that are arguments
  (``CONTACT``, ``ROT``, ``OBJ``) or params (``SELF_LOCK``) are branched on at run time.
- ``MAX MIN ABS`` become conditional expressions that give the builtins' bits (``b if b > a else a``; ``a if a >
  0.0 else 0.0 - a``) without their calls (a compound argument is computed once, into a temporary, just before
  the statement); ``SIN EXP LOG1P SQRT COPYSIGN`` are the ``math`` module's (numba's scalar math gives the same
  bits); ``EXPC`` is ``exp`` that gives inf instead of raising OverflowError (above 709, where ``exp`` is within
  a factor 2 of overflowing: every use adds 1 to it); ``RINT`` is numpy's rint (round half to even, the sign of
  zero kept); ``WHERE(c, a, b)`` is ``a if c else b``; ``if WHEN(c):`` is ``if c:``; ``ARRAY(a, b, ...)`` a
  float64 vector.
- Names of the state layout (``state.py``) that a function's ``reads`` groups hold are read from ``x`` at the top
  (contiguous slots in one slice), the names of its ``writes`` groups that it assigns are written back at the end.
  Flags stored in the state (``sup``, ``tc[*]``, ...) are floats in ``x`` and bools in the code.

The generated source is built from the description and the layout only (never from user text, never from
parameter values): it is the same for every HandPlant, and kept on each function as ``__graspsim_source__``.
"""

from __future__ import annotations

import ast
import math
import re

import numpy as np

__all__ = ["Section", "transform", "unparse", "param_names", "generate", "compile_functions", "FINGERS", "ROTS",
           "expand"]

FINGERS = (0, 1, 2)
ROTS = ((0, 0), (1, 2))
_MATH = {"SIN": "sin", "EXP": "exp", "LOG1P": "log1p", "SQRT": "sqrt", "COPYSIGN": "copysign"}


class Section:
    """One function: its name, arguments (after ``x, p`` unless ``signature`` is given in full), the state groups
    it reads and writes, its body (the description) and what it returns."""

    def __init__(self, name: str, body: str, reads=(), writes=(), args=(), returns=(), signature=None, raw=()):
        self.name, self.body = name, body
        self.raw = tuple(raw)            # array arguments whose subscripts stay subscripts
        self.reads, self.writes = tuple(reads), tuple(writes)
        self.args = tuple(args)
        self.signature = tuple(signature) if signature is not None else ("x", "p", *self.args)
        self.returns = list(returns)


def expand(names) -> list:
    """``s[*]`` -> s_0, s_1, s_2; ``phi[r]`` -> phi_0, phi_1 (the rotation joints); plain names stay."""
    out = []
    for nm in names:
        if nm.endswith("[*]"):
            out += [f"{nm[:-3]}_{i}" for i in FINGERS]
        elif nm.endswith("[r]"):
            out += [f"{nm[:-3]}_{m}" for m, _ in ROTS]
        else:
            out.append(nm)
    return out


def _expr(text: str) -> ast.expr:
    return ast.parse(text, mode="eval").body


def _name(nm: str, ctx=None) -> ast.Name:
    return ast.Name(nm, ctx or ast.Load())


class _Scalar(ast.NodeTransformer):
    """Unroll the finger loops and lower the description's functions (see the module docstring)."""

    def __init__(self, source: str, raw: set):
        self.lines = source.splitlines()
        self.raw = raw               # names whose subscripts stay subscripts (the draws wd)
        self.env: dict = {}          # loop variables -> int
        self.tmp = 0
        self.pre: list = []          # temporaries of the statement being visited

    # ---- statements
    def block(self, stmts) -> list:
        out = []
        for stmt in stmts:
            saved, self.pre = self.pre, []
            res = self.visit(stmt)
            out.extend(self.pre)
            out.extend(res if isinstance(res, list) else [res])
            self.pre = saved
        return out

    def visit_For(self, node):
        it = node.iter
        if isinstance(it, ast.Name) and it.id in ("FINGERS", "ROTS"):
            targets = [t.id for t in node.target.elts] if isinstance(node.target, ast.Tuple) else [node.target.id]
            items = FINGERS if it.id == "FINGERS" else ROTS
            out = []
            for n, item in enumerate(items):
                saved = dict(self.env)
                self.env.update(zip(targets, item if isinstance(item, tuple) else (item,)))
                out.extend(self.block(self._fresh(node.body) if n < len(items) - 1 else node.body))
                self.env = saved
            return out
        node.iter = self.visit(node.iter)
        node.body = self.block(node.body)
        return node

    def _fresh(self, body: list) -> list:
        """A new syntax tree of statements of the description, parsed again from their lines (the lines keep their
        numbers, so a loop inside them can be copied the same way)."""
        first, last = body[0].lineno, body[-1].end_lineno
        text = "\n" * (first - 2) + "if 1:\n" + "\n".join(self.lines[first - 1:last])
        return ast.parse(text).body[0].body

    def visit_If(self, node):
        t = node.test
        if isinstance(t, ast.Call) and isinstance(t.func, ast.Name) and t.func.id == "WHEN":
            t = t.args[0]
        node.test = self.visit(t)
        node.body = self.block(node.body) or [ast.Pass()]
        node.orelse = self.block(node.orelse)
        return node

    # ---- names and subscripts
    def visit_Name(self, node):
        if node.id in self.env:
            return ast.Constant(self.env[node.id])
        return node

    def visit_Subscript(self, node):
        base = node.value.id if isinstance(node.value, ast.Name) else None
        sl = self.visit(node.slice)
        if isinstance(sl, ast.BinOp) and isinstance(sl.op, ast.Add) and isinstance(sl.left, ast.Constant) and \
                isinstance(sl.right, ast.Constant):            # w[i + 3] in a finger loop
            sl = ast.Constant(sl.left.value + sl.right.value)
        if base is None or not isinstance(sl, ast.Constant):
            raise SyntaxError(f"unsupported subscript in the physics description: {ast.unparse(node)}")
        if base in self.raw:
            node.slice = sl
            return node
        return ast.copy_location(_name(f"{base}_{sl.value}", node.ctx), node)

    # ---- expressions
    def _once(self, e):
        """(first use, later uses) of an argument: a name or constant as it is, anything else into a temporary
        assigned just before the statement."""
        if isinstance(e, (ast.Name, ast.Constant)) or (isinstance(e, ast.UnaryOp) and isinstance(e.operand,
                                                                                                   ast.Constant)):
            return e
        self.tmp += 1
        nm = f"_t{self.tmp}"
        self.pre.append(ast.Assign(targets=[_name(nm, ast.Store())], value=e))
        return _name(nm)

    def visit_Call(self, node):
        node = self.generic_visit(node)
        f = node.func.id if isinstance(node.func, ast.Name) else None
        if f in ("MAX", "MIN"):
            # max(a, b) as ``b if b > a else a`` (min: ``<``): what the builtin returns (its first argument unless
            # the second compares greater: NaNs and signed zeros included), without its call
            a, b = (self._once(v) for v in node.args)
            return ast.IfExp(test=ast.Compare(left=b, ops=[ast.Gt() if f == "MAX" else ast.Lt()], comparators=[a]),
                             body=b, orelse=a)
        if f == "ABS":
            # abs(a) as ``a if a > 0.0 else 0.0 - a``: the same bits for every number (0.0 - a is exact; +0.0 for
            # both zeros, +inf for -inf); a NaN keeps its sign bit, which nothing reads (a NaN stops the run)
            a = self._once(node.args[0])
            return ast.IfExp(test=ast.Compare(left=a, ops=[ast.Gt()], comparators=[ast.Constant(0.0)]), body=a,
                             orelse=ast.BinOp(left=ast.Constant(0.0), op=ast.Sub(), right=a))
        if f == "EXPC":
            a = self._once(node.args[0])
            return ast.IfExp(test=ast.Compare(left=a, ops=[ast.Lt()], comparators=[ast.Constant(709.0)]),
                             body=ast.Call(func=_expr("math.exp"), args=[a], keywords=[]), orelse=_expr("math.inf"))
        if f == "RINT":
            # numpy.rint for a float: round half to even, keeping the sign of a zero result (rint(-0.4) = -0.0)
            a = self._once(node.args[0])
            return ast.Call(func=_expr("math.copysign"), args=[ast.Call(func=_name("round"), args=[a], keywords=[]),
                                                               a], keywords=[])
        if f in _MATH:
            node.func = _expr(f"math.{_MATH[f]}")
            return node
        if f == "WHERE":
            c, a, b = node.args
            return ast.IfExp(test=c, body=a, orelse=b)
        if f == "ARRAY":
            return ast.Call(func=_expr("_np.array"), args=[ast.Tuple(elts=node.args, ctx=ast.Load())], keywords=[])
        return node


def transform(section: Section) -> list:
    """The section's body as scalar statements (unrolled, lowered)."""
    tree = ast.parse(section.body)
    return _Scalar(section.body, set(section.raw)).block(tree.body)


_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_STORE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*(?:, [A-Za-z_][A-Za-z0-9_]*)*) = ", re.M)


def _names(text: str) -> tuple[list, set]:
    """(every name the generated statements mention, in order of first appearance; the names they assign). From
    the text (the statements are plain ``name = expression`` or ``a, b = call(...)``, ``if``/``else`` and ``for _
    in range(...)``): a
    superset of the names read, which is all the callers need (reading a slot more is harmless)."""
    seen, order = set(), []
    for m in _IDENT.finditer(text):
        nm = m.group(0)
        if nm not in seen:
            seen.add(nm)
            order.append(nm)
    return order, {nm for targets in _STORE.findall(text) for nm in targets.split(", ")}


def _runs(indices: list, gap: int = 2) -> list:
    """Sorted indices as runs (first, last), joining runs separated by at most ``gap`` unused slots."""
    runs = []
    for k in sorted(indices):
        if runs and k - runs[-1][1] <= gap + 1:
            runs[-1][1] = k
        else:
            runs.append([k, k])
    return runs


def unparse(body: list) -> str:
    """The statements as source text, indented for a function body."""
    mod = ast.Module(body=body, type_ignores=[])
    ast.fix_missing_locations(mod)
    return "\n".join("    " + line for line in ast.unparse(mod).splitlines())


def param_names(text: str, fields: set) -> list:
    """The params fields the statements read, in order of first appearance."""
    return [nm for nm in _names(text)[0] if nm in fields]


def generate(section: Section, text: str, layout, param_fields: list) -> str:
    """Python source of one function: read its params and state slots, the body (``unparse``'s text), write its
    state slots back."""
    fields = {nm: k for k, nm in enumerate(param_fields)}
    order, stores = _names(text)
    loads = set(order) | set(expand(section.returns))
    lines = [f"def {section.name}({', '.join(section.signature)}):"]
    # the params it reads: runs of consecutive fields in one tuple slice each
    used = [fields[nm] for nm in loads if nm in fields and nm not in section.signature]
    for a, b in _runs(used, gap=0):
        names = param_fields[a:b + 1]
        if a == b:
            lines.append(f"    {names[0]} = p[{a}]")
        else:
            lines.append(f"    {', '.join(names)} = p[{a}:{b + 1}]")
    # the state it reads (and every slot it may write, so that a conditional write has a value)
    readable = set(expand(layout.names_of(section.reads)))
    writable = set(expand(layout.names_of(section.writes)))
    want = {nm for nm in (loads | (stores & writable)) if nm in readable and nm not in section.signature}
    conv = []
    for a, b in _runs([layout.index[nm] for nm in want]):
        names = []
        for k in range(a, b + 1):
            nm = layout.names[k]
            if nm in layout.bools:
                names.append(f"_f_{nm}")
                if nm in want:
                    conv.append(f"    {nm} = _f_{nm} != 0.0")
            else:
                names.append(nm)
        if a == b:
            lines.append(f"    {names[0]} = x[{a}]")
        else:
            lines.append(f"    {', '.join(names)}{',' if len(names) == 1 else ''} = x[{a}:{b + 1}]")
    lines += conv
    lines.append(text)
    for nm in sorted(stores & writable, key=layout.index.get):
        value = f"1.0 if {nm} else 0.0" if nm in layout.bools else nm
        lines.append(f"    x[{layout.index[nm]}] = {value}")
    if section.returns:
        rets = expand(section.returns)
        lines.append(f"    return {rets[0]}" if len(rets) == 1 else f"    return ({', '.join(rets)})")
    return "\n".join(lines) + "\n"


def compile_functions(sources: dict, label: str = "HandPlant") -> dict:
    """Compile generated functions (name -> source) into one namespace; returns {name: function}. Each function
    carries its source as ``__graspsim_source__`` (the compiled engine hashes it)."""
    # __name__ names an importable module: numba rebuilds a cached function's environment by importing it
    namespace = {"math": math, "_np": np, "__name__": __name__}
    out = {}
    for name, src in sources.items():
        # built from physics.py and the state layout only (no user text, no parameter values)
        exec(compile(src, f"<{label} {name}>", "exec"), namespace)   # noqa: S102 - generated from physics.py only
        fn = namespace[name]
        fn.__graspsim_source__ = src
        out[name] = fn
    return out
