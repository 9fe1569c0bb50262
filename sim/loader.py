"""YAML diagram files -> :class:`sim.diagram.Diagram`, with errors that name file:line:col and the key path.

The file format is :class:`DiagramFile` below (its field descriptions are the reference; ``graspsim schema``
prints it as JSON Schema). Loading never runs code from the file: ``yaml`` is composed with the safe loader,
block types come from the registry (``sim.registry``), and ``$name`` / ``${expression}`` substitutions are
evaluated by a small arithmetic evaluator over numbers and parameter names (``+ - * / // % **``, parentheses,
``min max abs sqrt sin cos tan pi``), not by ``eval``.

    d = load("diagrams/pid_step.yaml", overrides=["blocks.pid.kp=3", "duration=5"])
"""

from __future__ import annotations

import ast
import difflib
import inspect
import math
import operator
import re
import typing
from pathlib import Path
from typing import Any, Optional, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from . import registry
from .diagram import Diagram, split_ref
from .errors import DataError, UserError

RESERVED_BLOCK_KEYS = ("type", "period", "offset")


# ---------------------------------------------------------------------- the file format
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)   # no "true" as 1 s, no "5" as 5


class SubsystemSpec(_Strict):
    """A reusable diagram, instantiated as a block: ``{type: NAME, param: value}``."""
    params: dict[str, Any] = Field(default_factory=dict,
                                   description="parameters with their defaults, used as $name inside; an instance "
                                               "overrides them by key")
    inputs: dict[str, Union[str, list[str]]] = Field(default_factory=dict,
                                                    description="exported input -> inner 'block.port' (or a list)")
    outputs: dict[str, str] = Field(default_factory=dict, description="exported output -> inner 'block.port'")
    blocks: dict[str, dict[str, Any]] = Field(description="inner blocks, as at the top level")
    wires: list[str] = Field(default_factory=list, description="inner wires 'src.port -> dst.port'")


class DiagramFile(_Strict):
    """One runnable experiment."""
    name: str = Field("diagram", description="a title for the run")
    dt: float = Field(1e-3, gt=0, description="base step, s; every block runs every `period` base steps")
    duration: float = Field(gt=0, description="simulated time, s; the run has round(duration/dt) ticks")
    seed: int = Field(0, ge=0, description="seed of every random stream in the run")
    ensemble: int = Field(1, ge=1, description="number of members; each draws its own randomness")
    params: dict[str, Any] = Field(default_factory=dict, description="named values, used as $name anywhere below")
    subsystems: dict[str, SubsystemSpec] = Field(default_factory=dict,
                                                 description="reusable diagrams, usable as block types")
    blocks: dict[str, dict[str, Any]] = Field(
        description="name -> {type: BlockType, period: base steps (default 1), offset: ticks, ...parameters}")
    wires: list[str] = Field(default_factory=list, description="'src.port -> dst.port', one per line")
    log: Optional[list[str]] = Field(None, description="glob patterns of signals to record, e.g. 'hand.E*'; "
                                                       "default: every top-level signal")
    checks: Optional[list[dict[str, Any]]] = Field(None, description="response checks evaluated after the run "
                                                                     "(step, disturbance, bounds, latency)")


# ---------------------------------------------------------------------- YAML with marks
class _SafeLoader(yaml.SafeLoader):
    """The safe loader, reading ``1e-3`` and ``1.0e308`` as floats (YAML 1.2), not as strings (PyYAML's 1.1)."""


_SafeLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)(?:[eE][-+]?[0-9]+)$"),
    list("-+0123456789."))

class Source:
    """The text of one diagram file and the line:col of every key path in it."""

    def __init__(self, path: str, data, marks: dict):
        self.path, self.data, self.marks = path, data, marks
        self.overridden: list[tuple] = []    # key paths set from the command line (--set)

    def where(self, keypath: tuple = ()) -> str:
        kp = tuple(keypath)
        dotted = ".".join(str(k) for k in kp)
        if any(kp[:len(o)] == o for o in self.overridden):
            return f"--set {dotted}"
        while kp and kp not in self.marks:
            kp = kp[:-1]
        line, col = self.marks.get(kp, (1, 1))
        return f"{self.path}:{line}:{col}" + (f": {dotted}" if dotted else "")


def read_yaml(path) -> Source:
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such file")
    if path.is_dir():
        raise DataError(f"{path}: is a folder, expected a diagram file (.yaml)")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: cannot read ({e})") from None
    return parse_yaml(text, str(path))


def parse_yaml(text: str, name: str = "<string>") -> Source:
    try:
        node = yaml.compose(text, Loader=_SafeLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        loc = f"{name}:{mark.line + 1}:{mark.column + 1}" if mark else name
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise UserError(f"not valid YAML: {problem}", loc) from None
    if node is None:
        raise UserError("the file is empty; expected a diagram (a mapping with blocks, wires, duration ...)",
                        f"{name}:1:1")
    marks: dict = {}
    constructor = _SafeLoader("")

    def convert(n, path):
        marks[path] = (n.start_mark.line + 1, n.start_mark.column + 1)
        if isinstance(n, yaml.MappingNode):
            out = {}
            for k, v in n.value:
                key = constructor.construct_object(k, deep=True)
                if not isinstance(key, (str, int, float, bool)):
                    raise UserError("mapping keys must be plain scalars", f"{name}:{k.start_mark.line + 1}")
                if key in out:
                    raise UserError(f"key {key!r} appears twice", f"{name}:{k.start_mark.line + 1}:"
                                                                 f"{k.start_mark.column + 1}")
                out[key] = convert(v, path + (key,))
                marks[path + (key,)] = (k.start_mark.line + 1, k.start_mark.column + 1)
            return out
        if isinstance(n, yaml.SequenceNode):
            return [convert(v, path + (i,)) for i, v in enumerate(n.value)]
        try:
            return constructor.construct_object(n, deep=True)
        except yaml.YAMLError as e:
            raise UserError(f"bad value: {e}", f"{name}:{n.start_mark.line + 1}") from None

    data = convert(node, ())
    if not isinstance(data, dict):
        raise UserError(f"expected a mapping at the top of the file (keys blocks, wires, ...), got "
                        f"{type(data).__name__}", f"{name}:1:1")
    return Source(name, data, marks)


# ---------------------------------------------------------------------- overrides
def apply_overrides(data: dict, overrides) -> dict:
    """``["blocks.pid.kp=3", "params.F2=8"]`` applied in order; values parse as YAML scalars/lists."""
    for item in overrides or ():
        if "=" not in item:
            raise UserError(f"--set {item!r}: expected KEY.PATH=VALUE, e.g. blocks.pid.kp=3")
        key, _, raw = item.partition("=")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise UserError(f"--set {item!r}: the value is not valid YAML") from None
        parts = key.strip().split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node, dict) or part not in node:
                opts = list(node) if isinstance(node, dict) else []
                raise UserError(f"--set {key}: no key {part!r} under {'.'.join(parts[:i]) or 'the file'}"
                                f"{_near(part, opts)}")
            node = node[part]
        if not isinstance(node, dict):
            raise UserError(f"--set {key}: {'.'.join(parts[:-1])} is not a mapping")
        node[parts[-1]] = value
    return data


def _near(word, options) -> str:
    near = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=0.5)
    return f"; did you mean {near[0]}?" if near else ""


# ---------------------------------------------------------------------- $name and ${expression}
_SUBST = re.compile(r"\$\{([^}]*)\}|\$([A-Za-z_][A-Za-z0-9_]*)")
_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
           ast.FloorDiv: operator.floordiv, ast.Mod: operator.mod, ast.Pow: operator.pow}
_FUNCS = {"min": min, "max": max, "abs": abs, "sqrt": math.sqrt, "sin": math.sin, "cos": math.cos,
          "tan": math.tan, "radians": math.radians, "degrees": math.degrees}
_CONSTS = {"pi": math.pi, "inf": math.inf}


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
            if n.id in _CONSTS:
                return _CONSTS[n.id]
            raise UserError(f"unknown parameter {n.id!r} in {expr!r}{_near(n.id, names)}")
        if isinstance(n, ast.BinOp) and type(n.op) in _BINOPS:
            return _BINOPS[type(n.op)](ev(n.left), ev(n.right))
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
            v = ev(n.operand)
            return -v if isinstance(n.op, ast.USub) else v
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in _FUNCS and not n.keywords:
            return _FUNCS[n.func.id](*[ev(a) for a in n.args])
        raise UserError(f"unsupported expression {expr!r} (numbers, parameter names, + - * / ** and "
                        f"{', '.join(_FUNCS)} only)")
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError:
        raise UserError(f"cannot parse expression {expr!r}") from None
    try:
        return ev(tree)
    except (ZeroDivisionError, OverflowError, ValueError, TypeError) as e:
        raise UserError(f"cannot evaluate {expr!r}: {e}") from None


def substitute(value, names: dict, src: Source, keypath: tuple):
    """Replace ``$name`` and ``${expr}`` in strings, recursively; a string that is one reference keeps its type."""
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
            ast.parse(as_expr.strip(), mode="eval")
        except SyntaxError:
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


# ---------------------------------------------------------------------- building
def load(path, overrides=None) -> Diagram:
    """Read a diagram file, apply ``--set`` overrides, and build and check the diagram."""
    src = read_yaml(path)
    return build(src, overrides, base_dir=Path(path).parent)


def loads(text: str, overrides=None, name: str = "<string>", base_dir=".") -> Diagram:
    """Build a diagram from YAML text (for tests and notebooks)."""
    return build(parse_yaml(text, name), overrides, base_dir=Path(base_dir))


def build(src: Source, overrides=None, base_dir: Path = Path(".")) -> Diagram:
    data = apply_overrides(src.data, overrides)
    src.overridden += [tuple(o.partition("=")[0].strip().split(".")) for o in overrides or ()]
    # An empty section ("wires:" with nothing under it) means an empty one, not an error.
    data = {k: v for k, v in data.items() if not (v is None and k in ("params", "subsystems", "wires"))}
    raw_params = data.get("params", {})
    if not isinstance(raw_params, dict):
        raise UserError(f"params must be a mapping of names to values, got {raw_params!r}", src.where(("params",)))
    names = _params(raw_params, src, ("params",))
    # Substitute first, so that $names work in top-level fields too; subsystems substitute per instance.
    resolved = {k: (v if k in ("params", "subsystems") else substitute(v, names, src, (k,)))
                for k, v in data.items()}
    resolved["params"] = dict(names)
    try:
        spec = DiagramFile.model_validate({k: v for k, v in resolved.items() if k != "checks"})
    except ValidationError as e:
        raise _pydantic_error(e, src) from None
    d = Diagram(spec.name, dt=spec.dt, duration=spec.duration, seed=spec.seed, ensemble=spec.ensemble,
                log=spec.log)
    ctx = _Context(src, spec.subsystems, resolved.get("subsystems", {}), base_dir)
    ctx.fill(d, resolved["blocks"], resolved.get("wires", []), ("blocks",), ("wires",), names)
    d.source = resolved
    try:
        flat = d.flatten()
    except UserError as e:
        raise (e if e.where else e.at(src.path)) from None
    if d.log is not None:
        from .engine import select_signals
        try:
            select_signals(flat, d.log)
        except UserError as e:
            raise e.at(src.where(("log",))) from None
    _load_checks(d, flat, resolved.get("checks"), src)
    return d


def _load_checks(d: Diagram, flat, raw, src: Source) -> None:
    """Parse ``checks:`` and require every signal they read to be logged (sim/checks.py)."""
    from .checks import parse_checks, validate_signals
    from .engine import select_signals
    d.checks = parse_checks(raw, src.where)

    def shape(name):
        ref = flat.resolve_output(name)
        block, _, port = ref.rpartition(".")
        b = flat.blocks.get(block)
        return None if b is None or port not in b.outputs else b.outputs[port].shape
    if d.checks:
        validate_signals(d.checks, select_signals(flat, d.log), shape, src.where)


def _params(params: dict, src: Source, keypath: tuple, outer: dict | None = None) -> dict:
    names = dict(outer or {})
    for k, v in params.items():
        if not isinstance(k, str) or not k.isidentifier():
            raise UserError(f"parameter names must be identifiers, got {k!r}", src.where(keypath + (k,)))
        names[k] = substitute(v, names, src, keypath + (k,))
    return names


class _Context:
    def __init__(self, src: Source, subsystems: dict, raw_subsystems: dict, base_dir: Path):
        self.src, self.subsystems, self.raw_subsystems, self.base_dir = src, subsystems, raw_subsystems, base_dir
        self.stack: list[str] = []

    def fill(self, d: Diagram, blocks: dict, wires: list, bpath: tuple, wpath: tuple, names: dict) -> None:
        for bname, entry in blocks.items():
            kp = bpath + (bname,)
            d.add(str(bname), self.make_block(str(bname), entry, kp, names), where=self.src.where(kp))
        for i, w in enumerate(wires):
            where = self.src.where(wpath + (i,))
            if not isinstance(w, str) or w.count("->") != 1:
                raise UserError(f"a wire is 'src.port -> dst.port', got {w!r}", where)
            a, b = (s.strip() for s in w.split("->"))
            for ref in (a, b):
                split_ref(ref, where)
            d.connect(a, b, where=where)

    def make_block(self, name: str, entry, kp: tuple, names: dict):
        where = self.src.where(kp)
        if not isinstance(entry, dict) or "type" not in entry:
            raise UserError("a block is a mapping with a 'type' (e.g. {type: PID, kp: 1.0})", where)
        type_name = entry["type"]
        params = {k: v for k, v in entry.items() if k not in RESERVED_BLOCK_KEYS}
        if type_name in self.subsystems:
            block = self.make_subsystem(type_name, params, kp, names)
        else:
            if not isinstance(type_name, str):
                raise UserError(f"type must be a block type name, got {type_name!r}", self.src.where(kp + ("type",)))
            try:
                cls = registry.lookup(type_name)
            except UserError as e:
                if self.subsystems:
                    near = difflib.get_close_matches(type_name, list(self.subsystems), n=1)
                    if near:
                        e = UserError(f"unknown block type {type_name!r}; did you mean subsystem {near[0]}?")
                raise e.at(self.src.where(kp + ("type",))) from None
            block = self.construct(cls, params, kp)
        for key in ("period", "offset"):
            if key in entry:
                v = entry[key]
                if isinstance(v, bool) or not isinstance(v, int) or v < (1 if key == "period" else 0):
                    raise UserError(f"{key} must be an integer {'>= 1' if key == 'period' else '>= 0'} "
                                    f"(base steps), got {v!r}", self.src.where(kp + (key,)))
                setattr(block, key, v)
        return block

    def construct(self, cls, params: dict, kp: tuple):
        sig = cls.parameters()
        takes_any = any(p.kind == p.VAR_KEYWORD for p in inspect.signature(cls.__init__).parameters.values())
        if not takes_any:
            for key in params:
                if key not in sig:
                    raise UserError(f"unknown parameter of {cls.type_name()}{_near(key, sig)} "
                                    f"(parameters: {', '.join(sig) or 'none'})", self.src.where(kp + (key,)))
        missing = [k for k, p in sig.items() if p.default is inspect.Parameter.empty and k not in params]
        if missing:
            raise UserError(f"{cls.type_name()} needs parameter {missing[0]!r}", self.src.where(kp))
        for key in getattr(cls, "path_params", ()):
            if isinstance(params.get(key), str):
                p = Path(params[key])
                params[key] = str(p if p.is_absolute() else self.base_dir / p)
        try:
            return cls(**params)
        except UserError as e:
            # point at the parameter the message is about: named in it, or its value quoted in it
            bad = next((k for k in params if re.search(rf"\b{re.escape(str(k))}\b", e.message)), None) or \
                next((k for k, v in params.items() if isinstance(v, str) and len(v) > 2 and v in e.message), None)
            raise e.at(self.src.where(kp + ((bad,) if bad else ()))) from None

    def make_subsystem(self, type_name: str, params: dict, kp: tuple, outer: dict) -> Diagram:
        if type_name in self.stack:
            raise UserError(f"subsystem {type_name} contains itself ({' -> '.join(self.stack + [type_name])})",
                            self.src.where(kp))
        spec = self.subsystems[type_name]
        raw = self.raw_subsystems[type_name]
        spath = ("subsystems", type_name)
        for key in params:
            if key not in spec.params:
                raise UserError(f"unknown parameter of subsystem {type_name}{_near(key, spec.params)} "
                                f"(parameters: {', '.join(spec.params) or 'none'})", self.src.where(kp + (key,)))
        names = _params(spec.params, self.src, spath + ("params",), outer)
        names.update(params)
        blocks = substitute(raw.get("blocks", {}), names, self.src, spath + ("blocks",))
        sub = Diagram(type_name)
        self.stack.append(type_name)
        self.fill(sub, blocks, raw.get("wires", []), spath + ("blocks",), spath + ("wires",), names)
        self.stack.pop()
        for ein, targets in spec.inputs.items():
            try:
                sub.export_input(ein, targets)
            except UserError as e:
                raise e.at(self.src.where(spath + ("inputs", ein))) from None
        for eout, source in spec.outputs.items():
            try:
                sub.export_output(eout, source)
            except UserError as e:
                raise e.at(self.src.where(spath + ("outputs", eout))) from None
        return sub


def _pydantic_error(e: ValidationError, src: Source) -> UserError:
    errors = e.errors()
    # An unknown key explains a "missing" one (a typo), so report it first.
    err = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
    loc = tuple(err["loc"])
    kind = err["type"]
    if kind == "extra_forbidden":
        fields = _fields_at(loc[:-1])
        return UserError(f"unknown key{_near(loc[-1], fields)} (expected one of: {', '.join(fields)})",
                         src.where(loc))
    if kind == "missing":
        return UserError(f"missing required key {loc[-1]!r}", src.where(loc[:-1]) if loc[:-1] else
                         f"{src.path}:1:1")
    value = err.get("input")
    return UserError(f"{err['msg'].lower()}, got {value!r}", src.where(loc))


def _fields_at(loc: tuple) -> list[str]:
    if not loc:
        return list(DiagramFile.model_fields)
    if loc[0] == "subsystems" and len(loc) == 2:
        return list(SubsystemSpec.model_fields)
    return []


def schema() -> dict:
    """JSON Schema of the diagram format, with one entry per registered block type and its parameters."""
    from pydantic import TypeAdapter
    base = DiagramFile.model_json_schema()
    variants = []
    for name, cls in sorted(registry.block_types().items()):
        docs = cls.parameter_docs()
        props = {"type": {"const": name}, "period": {"type": "integer", "minimum": 1},
                 "offset": {"type": "integer", "minimum": 0}}
        try:
            hints = typing.get_type_hints(cls.__init__)
        except Exception:   # an annotation that does not resolve: fall back to the defaults' types
            hints = {}
        for pname, p in cls.parameters().items():
            prop: dict = {}
            ann = hints.get(pname, inspect.Parameter.empty)
            if ann is not inspect.Parameter.empty:
                try:
                    prop = TypeAdapter(ann).json_schema()
                except Exception:
                    prop = {}
            elif p.default is not inspect.Parameter.empty and p.default is not None:
                prop = _schema_from_default(p.default)
            if p.default is not inspect.Parameter.empty:
                try:
                    import json
                    json.dumps(p.default)
                    prop["default"] = p.default
                except TypeError:
                    pass
            desc = docs.get(pname)
            # any value may also be a $name / ${expression} reference, resolved at load time
            prop = {"anyOf": [prop, _REFERENCE]} if prop else {}
            if desc:
                prop["description"] = desc
            props[pname] = prop
        required = ["type"] + [k for k, p in cls.parameters().items() if p.default is inspect.Parameter.empty]
        doc = (inspect.getdoc(cls) or "").split("\n\n")[0]
        variants.append({"type": "object", "title": name, "description": doc, "properties": props,
                         "required": required, "additionalProperties": False})
    subsystem = {"type": "object", "title": "subsystem instance", "required": ["type"],
                 "properties": {"type": {"type": "string", "not": {"enum": sorted(registry.block_types())}}}}
    block_schema = {"oneOf": variants + [subsystem]}
    base["properties"]["blocks"]["additionalProperties"] = block_schema
    from .checks import schema as checks_schema
    checks = checks_schema()
    base.setdefault("$defs", {}).update(checks.pop("$defs", {}))
    base["properties"]["checks"] = {**checks, "description": base["properties"]["checks"].get("description", "")}
    base["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    base["title"] = "graspsim diagram file"
    return base


_REFERENCE = {"type": "string", "pattern": r"\$", "description": "a $name or ${expression} reference"}


def _schema_from_default(default) -> dict:
    if isinstance(default, bool):
        return {"type": "boolean"}
    if isinstance(default, int):
        return {"type": "integer"}
    if isinstance(default, float):
        return {"type": "number"}
    if isinstance(default, str):
        return {"type": "string"}
    if isinstance(default, (list, tuple)):
        return {"type": "array"}
    if isinstance(default, dict):
        return {"type": "object"}
    return {}


__all__ = ["load", "loads", "build", "schema", "DiagramFile", "SubsystemSpec", "evaluate", "apply_overrides"]
