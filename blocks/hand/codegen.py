"""One description, two kernels: the plant's physics is written once (``physics.py``) and compiled twice.

The description is Python source in a restricted, "one member" style. This module rewrites its syntax tree into

- a **scalar** kernel for a single run: Python floats and bools, conditionals as ``if``/``x if c else y``, the
  functions ``sqrt copysign`` of the standard library, and ``max``/``min``/``abs`` as conditional expressions
  that give the builtins' bits (``b if b > a else a``; ``a if a > 0.0 else 0.0 - a``) without their calls; and
- an **ensemble** kernel: every name holds a numpy array with one value per member, conditionals become
  ``numpy.where``, ``and/or/not`` become ``& | ~``.

Both evaluate the same IEEE operations in the same order (``+ - * /``, ``sqrt``, ``abs``, ``min``, ``max``,
``copysign`` and selection are exact in both), so member k of an ensemble is bit-identical to that member run alone.
Transcendental functions (``SIN COS TANH EXP LOGADDEXP0``) are evaluated by numpy in both kernels (for the scalar one
on a short list: numpy's results differ from the ``math`` module's in the last bit on some machines, but not between
array lengths), and only outside the sub-step loop.

The description's conventions:

- ``for i in FINGERS:`` (``FINGERS`` = 0, 1, 2) and ``for m, i in ROTS:`` (the rotation joints m = 0, 1 of fingers
  i = 0, 2): the scalar kernel unrolls them (``name[i]`` becomes the local ``name_0``, ``name_1``, ...; an
  upper-case ``NAME[i]`` is a per-finger constant and becomes its float literal); the ensemble kernel runs the body
  once on (3, n) arrays, one row per finger (``name[i]`` is the array, ``NAME[i]`` a (3, 1) column; inside a ROTS
  loop ``name[m]`` is a (2, n) array and ``name[i]`` the finger rows 0 and 2). Outside the loops ``name[k]`` reads
  finger k (one finger's value is written only inside a loop).
- ``x[ALL], y[ROT] = SIN(a[ALL], b[ROT])`` applies a numpy function elementwise to every finger's (joint's) value:
  one numpy call on a short list in the scalar kernel, one per array in the ensemble kernel;
  ``x[ALL] = FINGERWISE(a, b, c)`` sets the three fingers' values.
- Upper-case names are constants (``H``, ``MU_SL``, ...), written into the kernel as float literals
  (``repr(float)`` round-trips exactly); upper-case flags (``CONTACT``, ``OBJ``, ...) in ``if FLAG:`` select the
  code of a kernel variant at generation time.
- ``WHERE(c, a, b)`` selects per member. ``if WHEN(c): ... else: ...`` runs the branch per member: in the scalar
  kernel a real ``if``; in the ensemble kernel both branches run and every name they assign is merged with
  ``numpy.where``. Such branches assign only fresh names; the names the ``else`` branch assigns are the results
  (merged), the others the branch's temporaries.

The generated source is built from the description and numbers only (never from user text), and is kept for
inspection (``HandPlant.generated_source``).
"""

from __future__ import annotations

import ast
import math

import numpy as np

__all__ = ["Section", "generate", "compile_kernel", "layout", "FINGERS", "ROTS"]

FINGERS = (0, 1, 2)
ROTS = ((0, 0), (1, 2))
_SELECT = {"MAX": ("max", "_np.maximum"), "MIN": ("min", "_np.minimum"), "ABS": ("abs", "_np.abs"),
           "SQRT": ("_sqrt", "_np.sqrt"), "COPYSIGN": ("_copysign", "_np.copysign"), "RINT": ("_rint", "_np.rint")}
_NUMPY = {"SIN": "_np.sin", "COS": "_np.cos", "TANH": "_np.tanh", "EXP": "_np.exp", "LOG1P": "_np.log1p",
          "LOGADDEXP0": "_logaddexp0"}


class Section:
    """One kernel: a name, the groups of names it unpacks from its list arguments, its body and what it returns."""

    def __init__(self, name: str, args: dict, body: str, returns: list):
        self.name, self.args, self.body, self.returns = name, args, body, list(returns)


def _expr(text: str) -> ast.expr:
    return ast.parse(text, mode="eval").body


class _Specialize(ast.NodeTransformer):
    """Unroll (scalar) or vectorize (ensemble) the finger loops, substitute constants and flags, lower the
    selection functions for one target."""

    def __init__(self, consts: dict, flags: dict, scalar: bool, source: str | None = None):
        self.consts, self.flags, self.scalar = consts, flags, scalar
        self.source = None if source is None else source.splitlines()     # the description's lines
        self.env: dict = {}          # loop variables -> int (scalar) or a marker (ensemble)
        self.when = 0
        self.columns: dict = {}      # ensemble: per-finger constants as (k, 1) columns, by name

    # ---- constants, loop variables and per-finger names
    def _literal(self, value):
        if isinstance(value, (bool, np.bool_)):
            return ast.Constant(bool(value))
        if isinstance(value, (int, np.integer)):
            return ast.Constant(int(value))
        v = float(value)
        if isinstance(v, float) and not math.isfinite(v):
            return _expr("_inf" if v > 0 else "(-_inf)")
        return ast.Constant(v)

    def _column(self, base, rows):
        name = f"_col_{base}" if rows == FINGERS else f"_rcol_{base}"
        self.columns[name] = [float(self.consts[base][k]) for k in rows]
        return ast.Name(name, ast.Load())

    def visit_Name(self, node):
        if node.id in self.env:
            if isinstance(self.env[node.id], int):
                return ast.Constant(self.env[node.id])
            raise SyntaxError(f"loop variable {node.id} used outside a subscript in the physics description")
        if node.id in self.consts:
            return self._literal(self.consts[node.id])
        return node

    def visit_Subscript(self, node):
        sl = node.slice
        if not isinstance(node.value, ast.Name):
            raise SyntaxError(f"unsupported subscript in the physics description: {ast.unparse(node)}")
        base = node.value.id
        store = isinstance(node.ctx, ast.Store)
        marker = self.env.get(sl.id) if isinstance(sl, ast.Name) else None
        if isinstance(marker, str):                      # ensemble: a vectorized loop index
            if marker == "finger":                       # for i in FINGERS: x[i] is the (3, n) array x
                return self._column(base, FINGERS) if base in self.consts else ast.Name(base, node.ctx)
            if marker == "rot":                          # for m, i in ROTS: x[m] is the (2, n) array x
                return ast.Name(base, node.ctx)
            # marker == "rot_finger": x[i] with i = 0, 2 are the rows 0 and 2 of the finger array x
            if base in self.consts:
                return self._column(base, (0, 2))
            if store:
                raise SyntaxError(f"{base}[i] is read-only inside a ROTS loop")
            return ast.Subscript(value=ast.Name(base, ast.Load()),
                                 slice=ast.Slice(lower=None, upper=None, step=ast.Constant(2)), ctx=ast.Load())
        sl = self.visit(sl)
        if isinstance(sl, ast.Constant):
            k = sl.value
            if base in self.consts:
                return self._literal(self.consts[base][k])
            if self.scalar:
                return ast.copy_location(ast.Name(f"{base}_{k}", node.ctx), node)
            if store:
                raise SyntaxError(f"{base}[{k}] = ...: write one finger's value inside a finger loop instead")
            return ast.Subscript(value=ast.Name(base, ast.Load()), slice=ast.Constant(k), ctx=ast.Load())
        raise SyntaxError(f"unsupported subscript in the physics description: {ast.unparse(node)}")

    def visit_For(self, node):
        it = node.iter
        if isinstance(it, ast.Name) and it.id in ("FINGERS", "ROTS"):
            targets = [t.id for t in node.target.elts] if isinstance(node.target, ast.Tuple) else [node.target.id]
            if not self.scalar:                          # one vectorized pass over the fingers (or joints)
                saved = dict(self.env)
                self.env.update(dict(zip(targets, ("finger",) if it.id == "FINGERS" else ("rot", "rot_finger"))))
                out = self._block(node.body)           # visited once: transformed in place
                self.env = saved
                return out
            out = []
            items = FINGERS if it.id == "FINGERS" else ROTS
            for n, item in enumerate(items):
                binding = dict(zip(targets, item if isinstance(item, tuple) else (item,)))
                saved = dict(self.env)
                self.env.update(binding)
                # each unrolled copy is transformed in place: a fresh body for all but the last
                out.extend(self._block(self._fresh(node.body) if n < len(items) - 1 else node.body))
                self.env = saved
            return out
        return self.generic_visit(node)

    def _fresh(self, body: list) -> list:
        """A new syntax tree of statements of the description, parsed again from their lines (faster than
        copying the tree); the lines keep their numbers, so a loop inside them can be copied the same way."""
        first, last = body[0].lineno, body[-1].end_lineno
        if self.source is None or first < 2:
            return _clone(body)
        text = "\n" * (first - 2) + "if 1:\n" + "\n".join(self.source[first - 1:last])
        return ast.parse(text).body[0].body

    # ---- flags and per-member branches
    def visit_If(self, node):
        t = node.test
        if isinstance(t, ast.Name) and t.id in self.flags:
            body = node.body if self.flags[t.id] else node.orelse
            return self._block(body) or [ast.Pass()]
        if isinstance(t, ast.Call) and isinstance(t.func, ast.Name) and t.func.id == "WHEN":
            cond = self.visit(t.args[0])
            then = self._block(node.body)
            other = self._block(node.orelse)
            if self.scalar:
                return ast.If(test=cond, body=then, orelse=other or [ast.Pass()])
            return self._merge(cond, then, other)
        return self.generic_visit(node)

    def _block(self, stmts):
        out = []
        for stmt in stmts:
            res = self.visit(stmt)
            out.extend(res if isinstance(res, list) else [res])
        return out

    def _merge(self, cond, then, other):
        """Both branches on every member, then numpy.where per assigned name."""
        self.when += 1
        tag = self.when
        names_t = _assigned(then)
        names_o = _assigned(other)
        if not names_o <= names_t:
            raise SyntaxError(f"WHEN: the else branch assigns names the branch does not: {sorted(names_o - names_t)}")
        cname = f"_c{tag}"
        out = [ast.Assign(targets=[ast.Name(cname, ast.Store())], value=cond)]
        out += _rename(then, names_t, f"__t{tag}")
        out += _rename(other, names_o, f"__f{tag}")
        for nm in sorted(names_o):       # names only the branch assigns are its temporaries
            out.append(ast.Assign(targets=[ast.Name(nm, ast.Store())],
                                  value=_expr(f"_np.where({cname}, {nm}__t{tag}, {nm}__f{tag})")))
        return out

    # ---- expressions
    def visit_Call(self, node):
        node = self.generic_visit(node)
        f = node.func.id if isinstance(node.func, ast.Name) else None
        if f == "RINT" and self.scalar:
            # numpy.rint for a float: round half to even, keeping the sign of a zero result (rint(-0.4) = -0.0)
            (a,) = node.args
            if not isinstance(a, ast.Name):
                raise SyntaxError("RINT takes a name in the physics description")
            return _expr(f"_copysign(round({a.id}), {a.id})")
        elif f in ("MAX", "MIN") and self.scalar:
            return self._select(*node.args, ast.Gt() if f == "MAX" else ast.Lt())
        elif f == "ABS" and self.scalar:
            return self._abs(node.args[0])
        elif f in _SELECT:
            node.func = _expr(_SELECT[f][0 if self.scalar else 1])
        elif f == "WHERE":
            c, a, b = node.args
            if self.scalar:
                return ast.IfExp(test=c, body=a, orelse=b)
            node.func = _expr("_np.where")
        return node

    def _select(self, a, b, op):
        """max(a, b) as ``b if b > a else a`` (min: ``<``), exactly what the builtin returns (its first argument
        unless the second compares greater: NaNs and signed zeros included), without its call; a compound
        argument is evaluated once, into a temporary."""
        self.when += 1
        tag = self.when
        args = []
        for name, e in (("a", a), ("b", b)):
            if isinstance(e, (ast.Name, ast.Constant)) or (isinstance(e, ast.UnaryOp) and isinstance(e.operand, ast.Constant)):
                args.append((e, e))
            else:
                tmp = f"_{name}{tag}"
                args.append((ast.NamedExpr(target=ast.Name(tmp, ast.Store()), value=e), ast.Name(tmp, ast.Load())))
        (a_first, a_ref), (b_first, b_ref) = args
        # evaluation order: the test reads b, then a (each once); the branches read the temporaries
        return ast.IfExp(test=ast.Compare(left=b_first, ops=[op], comparators=[a_first]), body=b_ref, orelse=a_ref)

    def _abs(self, a):
        """abs(a) as ``a if a > 0.0 else 0.0 - a`` without the call: the same bits for every number (0.0 - a is
        exact; it gives +0.0 for both zeros and +inf for -inf); a NaN keeps its sign bit, which nothing reads (a
        NaN stops the run)."""
        if isinstance(a, ast.Name):
            first, ref = a, a
        else:
            self.when += 1
            tmp = f"_v{self.when}"
            first, ref = ast.NamedExpr(target=ast.Name(tmp, ast.Store()), value=a), ast.Name(tmp, ast.Load())
        return ast.IfExp(test=ast.Compare(left=first, ops=[ast.Gt()], comparators=[ast.Constant(0.0)]), body=ref,
                         orelse=ast.BinOp(left=ast.Constant(0.0), op=ast.Sub(), right=ref))

    def _group(self, e):
        """``x[ALL]`` / ``x[ROT]`` -> the element names (scalar) or the array name (ensemble); others as they are."""
        if isinstance(e, ast.Subscript) and isinstance(e.slice, ast.Name) and e.slice.id in ("ALL", "ROT"):
            base = e.value.id
            if not self.scalar:
                return [ast.Name(base, e.ctx)]
            idx = FINGERS if e.slice.id == "ALL" else tuple(range(len(ROTS)))
            return [ast.Name(f"{base}_{k}", e.ctx) for k in idx]
        return [self.visit(e)]

    def visit_Assign(self, node):
        v = node.value
        if isinstance(v, ast.Call) and isinstance(v.func, ast.Name) and v.func.id in (*_NUMPY, "FINGERWISE"):
            tnode = node.targets[0]
            telts = tnode.elts if isinstance(tnode, ast.Tuple) else [tnode]
            targets = [t for e in telts for t in self._group(e)]
            args = [a for e in v.args for a in self._group(e)]
            tgt = ast.Tuple(elts=targets, ctx=ast.Store()) if len(targets) > 1 else targets[0]
            if v.func.id == "FINGERWISE":
                if self.scalar:
                    value = ast.Tuple(elts=args, ctx=ast.Load())
                else:
                    value = ast.Call(func=_expr("_fw"), args=args, keywords=[])
                return ast.Assign(targets=[tgt], value=value)
            fn = _NUMPY[v.func.id]
            if self.scalar:
                call = ast.Call(func=_expr(fn), args=[ast.List(elts=args, ctx=ast.Load())], keywords=[])
                value = ast.Call(func=ast.Attribute(value=call, attr="tolist", ctx=ast.Load()), args=[], keywords=[])
            else:                   # one call per group array
                calls = [ast.Call(func=_expr(fn), args=[a], keywords=[]) for a in args]
                value = ast.Tuple(elts=calls, ctx=ast.Load()) if len(calls) > 1 else calls[0]
            return ast.Assign(targets=[tgt], value=value)
        return self.generic_visit(node)

    def visit_BoolOp(self, node):
        node = self.generic_visit(node)
        if self.scalar:
            return node
        op = ast.BitAnd() if isinstance(node.op, ast.And) else ast.BitOr()
        out = node.values[0]
        for v in node.values[1:]:
            out = ast.BinOp(left=out, op=op, right=v)
        return out

    def visit_UnaryOp(self, node):
        node = self.generic_visit(node)
        if isinstance(node.op, ast.Not) and not self.scalar:
            return ast.UnaryOp(op=ast.Invert(), operand=node.operand)
        return node


def _clone(node):
    """A deep copy of a syntax tree (what copy.deepcopy gives, several times faster: generating the kernels of
    a run is then a small part of its first second)."""
    if isinstance(node, list):
        return [_clone(v) for v in node]
    if not isinstance(node, ast.AST):
        return node                                   # identifiers, numbers, None: immutable
    new = node.__class__()
    for f in node._fields:
        if hasattr(node, f):
            setattr(new, f, _clone(getattr(node, f)))
    for a in node._attributes:
        if hasattr(node, a):
            setattr(new, a, getattr(node, a))
    return new


def _assigned(stmts) -> set:
    out = set()
    for stmt in stmts:
        for n in ast.walk(stmt):
            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
                out.add(n.id)
    return out


def _rename(stmts, names, suffix):
    class R(ast.NodeTransformer):
        def visit_Name(self, node):
            if node.id in names:
                return ast.copy_location(ast.Name(node.id + suffix, node.ctx), node)
            return node
    return [R().visit(_clone(s)) for s in stmts]


def _expand(names: list) -> list:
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


def layout(names: list, scalar: bool) -> list:
    """The slots of a group in one mode: every element a slot (scalar), or one (3, n) / (2, n) array per
    per-finger / per-joint name (ensemble)."""
    if scalar:
        return _expand(names)
    return [nm[:-3] if nm[-3:] in ("[*]", "[r]") else nm for nm in names]


def generate(section: Section, consts: dict, flags: dict, scalar: bool, fname: str | None = None) -> str:
    """Python source of one kernel variant: ``def fname(group1, group2, ...)`` returning a list."""
    tree = ast.parse(section.body)
    spec = _Specialize(consts, flags, scalar, section.body)
    body = spec._block(tree.body)
    lines = [f"{name} = _np.array({vals!r}).reshape(-1, 1)" for name, vals in sorted(spec.columns.items())]
    lines.append(f"def {fname or section.name}({', '.join(section.args)}):")
    for group, names in section.args.items():
        names = layout(names, scalar)
        if names:
            lines.append(f"    {', '.join(names)}{',' if len(names) == 1 else ''} = {group}")
    mod = ast.Module(body=body, type_ignores=[])
    ast.fix_missing_locations(mod)
    for line in ast.unparse(mod).splitlines():
        lines.append("    " + line)
    lines.append(f"    return [{', '.join(layout(section.returns, scalar))}]")
    return "\n".join(lines) + "\n"


def _fw(*values):
    """Per-finger values (arrays of n members or numbers) as one (k, n) array (ensemble kernels)."""
    n = 1
    for v in values:
        if v.__class__ is np.ndarray and v.ndim:
            n = v.shape[-1]
            break
    out = np.empty((len(values), n))
    for j, v in enumerate(values):
        out[j] = v
    return out


def _logaddexp0(v):
    return np.logaddexp(0.0, v)


def _rint(v: float) -> float:
    """numpy.rint for a float: round half to even, keeping the sign of a zero result (rint(-0.4) = -0.0)."""
    return math.copysign(round(v), v)


def compile_kernel(source: str, fname: str):
    """Compile one generated kernel; returns the function."""
    namespace = {"_np": np, "_sqrt": math.sqrt, "_copysign": math.copysign, "_inf": math.inf,
                 "_logaddexp0": _logaddexp0, "_rint": _rint, "_fw": _fw}
    exec(compile(source, f"<HandPlant {fname}>", "exec"), namespace)   # noqa: S102 - built from physics.py only
    return namespace[fname]
