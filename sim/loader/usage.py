"""Nothing in ``params`` is silently ignored: a parameter that nothing uses is an error, located at it.

The rule ("used"), for the files as written (before ``--set``):

- a top-level parameter is used when a value of the file refers to it (``$name``, or ``name`` inside
  ``${...}``): a block, a top-level setting, ``log``, ``include``, ``checks``, ``plot``, another parameter that is
  itself used, or a subsystem definition (the file's or an included library's, instantiated or not) that does not
  define that name itself; or when a *variant* refers to it, a file in the same folder that ``extends:`` this one
  (directly or through other variants): a base may hold a default that only its variants use;
- a subsystem parameter is used when the subsystem's blocks (or another of its parameters that is used) refer to
  it, or a subsystem it instantiates refers to that name without defining it (a name a subsystem does not define
  is looked up where it is instantiated);
- a file that ``extends:`` a base answers only for the parameters it writes itself: one written in the base is
  checked when the base is loaded (a variant may replace the block that used it, and it cannot delete the key);
- a parameter listed under ``documented: [name, ...]`` (at the top level, or in a subsystem for its own) is a
  note that nothing need use; a saved ``config.yaml`` lists there the parameters whose values it has already
  substituted into the blocks (or that ``--set`` made unused), so that it reruns.

``--set`` is stricter: a parameter set on the command line (``--set params.kp=3``,
``--set subsystems.scaled.params.gain=2``) must be used by the run as built, whatever ``documented`` says, and a
``--set`` under ``subsystems.NAME`` needs a block of type NAME; a name that is not in the file is refused with the
nearest one (``--set params.kpp: no key 'kpp' under params; did you mean kp?``), as a sweep's keys are.

A parameter made unused by ``--set`` itself (``--set blocks.pid.kp=3`` over ``kp: $kp``) is no error: the file as
written uses it.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import UserError
from .expressions import MAX_EXPRESSION_CHARS, _SUBST
from .overrides import no_key_message

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: sibling files read to find the variants of a file (only when one of its parameters would otherwise be unused)
MAX_VARIANT_FILES = 1000


def names_in(value) -> set[str]:
    """The parameter names that the strings in ``value`` (recursively) refer to, as ``$name`` or in ``${...}``."""
    out: set[str] = set()
    todo = [value]
    while todo:
        v = todo.pop()
        if isinstance(v, dict):
            todo.extend(v.values())
        elif isinstance(v, list):
            todo.extend(v)
        elif isinstance(v, str) and "$" in v:
            for m in _SUBST.finditer(v):
                out |= {m.group(2)} if m.group(2) is not None else _expression_names(m.group(1))
    return out


def _expression_names(text: str) -> set[str]:
    if len(text) <= MAX_EXPRESSION_CHARS:
        try:
            return {n.id for n in ast.walk(ast.parse(text.strip(), mode="eval")) if isinstance(n, ast.Name)}
        except (SyntaxError, ValueError, MemoryError, RecursionError):
            pass
    return set(_IDENT.findall(text))


@dataclass
class Scope:
    """One ``params`` section (the file's or a subsystem's) and what refers to its names."""
    edges: dict[str, set[str]] = field(default_factory=dict)   # param -> its own earlier params its value uses
    body: set[str] = field(default_factory=set)      # its params used outside params (blocks, settings ...)
    free: set[str] = field(default_factory=set)      # names it refers to but does not define
    types: set = field(default_factory=set)          # the block types it instantiates (None: a $reference)

    @classmethod
    def of(cls, params, rest: list, blocks) -> "Scope":
        s = cls()
        defined: set[str] = set()
        for k, v in (params.items() if isinstance(params, dict) else ()):
            refs = names_in(v)     # a default may use the parameters before it; any other name is the outer one
            s.edges[k] = refs & defined
            s.free |= refs - defined
            defined.add(k)
        refs = names_in(rest)
        s.body, s.free = refs & defined, s.free | (refs - defined)
        for entry in (blocks.values() if isinstance(blocks, dict) else ()):
            t = entry.get("type") if isinstance(entry, dict) else None
            s.types.add(None if not isinstance(t, str) or "$" in t else t)
        return s

    def unused(self, extra: set[str]) -> list[str]:
        """Its parameters that neither its body, nor ``extra`` (names referred to from elsewhere), nor a used
        parameter's value refers to, in the order written."""
        seen = set(self.body) | (extra & set(self.edges))
        todo = list(seen)
        while todo:
            for nxt in self.edges.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return [k for k in self.edges if k not in seen]


def file_scope(data: dict) -> Scope:
    """The top level of a diagram file: every section but params, subsystems and ``x-`` keys refers to params."""
    rest = [v for k, v in data.items() if k not in ("params", "subsystems", "documented")
            and not (isinstance(k, str) and k.startswith("x-"))]
    return Scope.of(data.get("params"), rest, data.get("blocks"))


def subsystem_scope(raw) -> Scope:
    raw = raw if isinstance(raw, dict) else {}
    return Scope.of(raw.get("params"), [v for k, v in raw.items() if k not in ("params", "documented")],
                    raw.get("blocks"))


class StaticUse:
    """The rule of the module docstring over one composed file and the subsystems it can use."""

    def __init__(self, data: dict):
        self.top = file_scope(data)
        self.subsystems: dict[str, Scope] = {}
        for name, raw in (data.get("subsystems") or {}).items() if isinstance(data.get("subsystems"), dict) else ():
            self.subsystems[name] = subsystem_scope(raw)
        self._up: dict[str, set[str]] | None = None

    def add_library(self, name: str, raw) -> None:
        self.subsystems.setdefault(name, subsystem_scope(raw))
        self._up = None

    def unused_top(self, extra: set[str] = frozenset()) -> list[str]:
        free = set().union(*(s.free for s in self.subsystems.values())) if self.subsystems else set()
        return self.top.unused(free | set(extra))

    def unused_in(self, name: str) -> list[str]:
        return self.subsystems[name].unused(self._below(name))

    def _below(self, name: str) -> set[str]:
        """The names that the subsystems ``name`` instantiates (at any depth) leave to it to define; a block
        whose type is a $reference may be any subsystem: every subsystem's free names count."""
        up = self._leave_up()
        scope = self.subsystems[name]
        out = set().union(*(up[t] for t in scope.types if t in up)) if scope.types else set()
        if None in scope.types:
            out |= set().union(*(s.free for s in self.subsystems.values()))
        return out

    def _leave_up(self) -> dict[str, set[str]]:
        """Subsystem name -> the names it (with what it instantiates) leaves to where it is instantiated, in one
        iterative post-order pass (a cycle, refused when built, contributes nothing past itself)."""
        if self._up is not None:
            return self._up
        subs, up, visiting = self.subsystems, {}, set()
        children = {n: [t for t in s.types if t in subs] for n, s in subs.items()}
        for root in subs:
            if root in up:
                continue
            stack = [(root, iter(children[root]))]
            visiting.add(root)
            while stack:
                n, it = stack[-1]
                child = next((c for c in it if c not in up and c not in visiting), None)
                if child is not None:
                    visiting.add(child)
                    stack.append((child, iter(children[child])))
                    continue
                stack.pop()
                visiting.discard(n)
                below = set().union(*(up.get(c, ()) for c in children[n]))
                up[n] = (subs[n].free | below) - set(subs[n].edges)
        self._up = up
        return up


def variant_names(path: str) -> set[str]:
    """The parameter names used by the variants of the file at ``path``: files in its folder that extend it,
    directly or through one another (unreadable or broken files are skipped: they are not being loaded)."""
    from .yamlsource import MAX_FILE_BYTES, parse_yaml
    me = Path(path)
    if not me.is_file():
        return set()
    me = me.resolve()
    extends: dict[Path, tuple[Path, dict]] = {}
    candidates = sorted(p for pattern in ("*.yaml", "*.yml") for p in me.parent.glob(pattern))
    for p in candidates[:MAX_VARIANT_FILES]:
        try:
            if p.resolve() == me or p.stat().st_size > MAX_FILE_BYTES:
                continue
            text = p.read_text(encoding="utf-8")
            if "extends" not in text:
                continue
            data = parse_yaml(text, str(p)).data
        except (OSError, UnicodeDecodeError, ValueError, UserError):
            continue
        base = data.get("extends")
        if isinstance(base, str) and "\x00" not in base:
            extends[p.resolve()] = ((p.parent / base).resolve(), data)
    names: set[str] = set()
    reach, grew = {me}, True
    while grew:
        grew = False
        for p, (base, data) in extends.items():
            if base in reach and p not in reach:
                reach.add(p)
                names |= names_in({k: v for k, v in data.items() if k != "extends"})
                grew = True
    return names


def check_params(static: StaticUse, usage, src, params: dict, documented: list, overrides: list[tuple],
                 defined: dict, raw_subsystems: dict, instantiated: dict) -> None:
    """Refuse, with its location, a ``--set`` that changes nothing and a written parameter that nothing uses.

    ``static``: the files as written (before ``--set``); ``usage``: the build's
    :class:`sim.loader.expressions.Usage`; ``params``: the top-level params as run; ``overrides``: the key paths
    set on the command line; ``defined``: subsystem name -> the Source that defines it; ``raw_subsystems``: the
    subsystem definitions as run; ``instantiated``: the subsystems some block instantiates -> the parameters
    those blocks give.
    """
    used = usage.used()
    for parts in overrides:
        _check_override(parts, static, used, params, documented, defined, raw_subsystems, instantiated)
    for i, name in enumerate(documented):
        if name not in params:
            raise UserError(f"no parameter {name!r} to keep as documentation{_near(name, params)}",
                            src.where(("documented", i)))
    unused = [k for k in static.unused_top() if k in params and k not in documented and _written(src, ("params", k))]
    if unused:
        extra = variant_names(src.path)
        unused = [k for k in unused if k not in extra]
    if unused:
        k = _first(unused, static.top)
        raise UserError(f"nothing uses ${k} (no block, setting, subsystem, check, plot or variant refers to it); "
                        f"delete it, or list it under documented: to keep it as a note", src.where(("params", k)))
    for name in static.subsystems:
        owner, raw = defined.get(name), raw_subsystems.get(name)
        if owner is None or not isinstance(raw, dict):
            continue
        noted = raw.get("documented") or []
        sub_params = raw.get("params") or {}
        for i, k in enumerate(noted):
            if k not in sub_params:
                raise UserError(f"no parameter {k!r} of subsystem {name} to keep as documentation"
                                f"{_near(k, sub_params)}", owner.where(("subsystems", name, "documented", i)))
        unused = [k for k in static.unused_in(name) if k in sub_params and k not in noted
                  and _written(owner, ("subsystems", name, "params", k))]
        if unused:
            k = _first(unused, static.subsystems[name])
            raise UserError(f"nothing in subsystem {name} uses ${k} (none of its blocks or parameters refers to it); "
                            f"delete it", owner.where(("subsystems", name, "params", k)))


def _first(unused: list[str], scope: Scope) -> str:
    """The unused parameter to report first: one that no other parameter's value refers to (``b`` of
    ``{a: 1, b: ${2*a}}``: deleting it makes ``a`` unused next), else the first written."""
    referred = set().union(*scope.edges.values()) if scope.edges else set()
    return next((k for k in unused if k not in referred), unused[0])


def _near(name, options) -> str:
    from ..errors import did_you_mean
    return did_you_mean(name, list(options), cutoff=0.5)


def _written(src, kp: tuple) -> bool:
    """Whether key path ``kp`` was written in the file ``src`` itself (not in the base it extends)."""
    files = getattr(src, "files", None)
    return files is None or files.get(kp, src.path) == src.path


def _check_override(parts: tuple, static: StaticUse, used: set, params: dict, documented: list, defined: dict,
                    raw_subsystems: dict, instantiated: dict) -> None:
    key = ".".join(map(str, parts))
    if parts[0] == "params":
        if len(parts) == 1:
            for k in params:
                if ("params", k) not in used:
                    raise UserError(f"--set {key}: nothing in the diagram uses ${k}, so setting it changes nothing")
            return
        note = " (it is listed under documented:, as a note)" if parts[1] in documented else ""
        _check_param(key, parts, 1, ("params", parts[1]), used, static.top.edges, note, "the diagram")
        return
    if parts[0] != "subsystems" or len(parts) < 2 or parts[1] not in defined:
        return
    name = parts[1]
    if name not in instantiated:
        raise UserError(f"--set {key}: no block of the diagram is a {name}, so setting it changes nothing")
    if len(parts) == 2 or (len(parts) == 3 and parts[2] == "params"):
        raw = raw_subsystems.get(name)
        sub_params = raw.get("params") if isinstance(raw, dict) else None
        for k in sub_params if isinstance(sub_params, dict) else ():     # by its default or an instance's value
            if ("subsystems", name, "params", k) not in used and ("instance", name, k) not in used:
                raise UserError(f"--set {key}: nothing in subsystem {name} uses ${k}, so setting it changes nothing")
    elif len(parts) >= 4 and parts[2] == "params":
        scope = static.subsystems.get(name)
        noted = (raw_subsystems.get(name) or {}).get("documented") or []
        note = f" (every {name} block gives its own {parts[3]})" if parts[3] in instantiated[name] else \
            " (it is listed under documented:, as a note)" if parts[3] in noted else ""
        _check_param(key, parts, 3, ("subsystems", name, "params", parts[3]), used,
                     scope.edges if scope else {}, note, f"subsystem {name}")


def _check_param(key: str, parts: tuple, i: int, origin: tuple, used: set, written, note: str, what: str) -> None:
    if origin in used:
        return
    name = parts[i]
    if name not in written:
        raise UserError(f"--set {key}: {no_key_message(list(parts), i, list(written))} (nothing in {what} uses "
                        f"${name})")
    raise UserError(f"--set {key}: nothing in {what} uses ${name}, so setting it changes nothing{note}")
