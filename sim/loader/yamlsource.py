"""YAML text -> plain data plus the line:col of every key path (:class:`Source`).

One reader for diagram files and ``--set`` values (:func:`parse_yaml`, :func:`parse_value`), following the YAML 1.2
core schema: ``1e-3`` is a float, ``010`` is ten, ``yes``/``on``/``1_000``/``2024-01-01`` are strings; only
``true``/``false`` are booleans. Only plain data is accepted: mappings, lists, strings, numbers, booleans and null.
A tag that would construct anything else (``!!python/object``, ``!!binary``, ``!!set``, a custom ``!tag``) is
refused with its location, and nothing in a file can construct an object or run code.

Merge keys are supported, so a file can share settings: ``pid2: {<<: *pid_defaults, kp: 3}`` (keys written in the
mapping win over merged ones, and earlier merged mappings over later ones).

Bounds, so that a hostile or broken file gives one located line quickly and in bounded memory:

- ``MAX_FILE_BYTES``: files larger than this are refused before they are read (large data belongs in ``.npz``);
- ``MAX_DEPTH``: mappings and lists nest at most this deep;
- ``MAX_VALUES``: the values of a file, counted after aliases (``*name``) and ``$name`` references to lists or
  mappings are expanded, are at most this many (a "billion laughs" file stops here);
- integers are at most ``MAX_INT_DIGITS`` digits (larger numbers are floats: ``1e30``).
"""

from __future__ import annotations

import re
from contextlib import contextmanager
from pathlib import Path

import yaml
from yaml.nodes import MappingNode, ScalarNode, SequenceNode

from ..errors import DataError, UserError

MAX_FILE_BYTES = 256 * 1024
MAX_DEPTH = 64
MAX_VALUES = 100_000
MAX_INT_DIGITS = 18

_TAG = "tag:yaml.org,2002:"
_MERGE = _TAG + "merge"


class _Yaml12Loader(yaml.SafeLoader):
    """PyYAML's safe loader with the YAML 1.2 core schema's implicit types, and a nesting bound."""

    yaml_implicit_resolvers: dict = {}      # not PyYAML's 1.1 ones: filled below with the 1.2 core schema

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def fetch_flow_collection_start(self, TokenClass):
        # The scanner reads a whole flow collection ahead (it could be a key) in time quadratic in its depth:
        # stop at the bound before that.
        if self.flow_level >= MAX_DEPTH:
            mark = self.get_mark()
            raise UserError(f"mappings and lists nest more than {MAX_DEPTH} levels deep",
                            f"{mark.name}:{mark.line + 1}:{mark.column + 1}")
        super().fetch_flow_collection_start(TokenClass)

    def compose_node(self, parent, index):
        # PyYAML composes recursively: bound the depth before Python's recursion limit is reached.
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise UserError(f"mappings and lists nest more than {MAX_DEPTH} levels deep",
                                f"{mark.name}:{mark.line + 1}:{mark.column + 1}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


for _tag, _pattern, _first in (
        ("null", r"^(?:~|null|Null|NULL|)$", ["~", "n", "N", ""]),
        ("bool", r"^(?:true|True|TRUE|false|False|FALSE)$", list("tTfF")),
        ("int", r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$", list("-+0123456789")),
        ("float", r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)"
                  r"|\.(?:nan|NaN|NAN))$", list("-+.0123456789")),
        ("merge", r"^(?:<<)$", ["<"])):
    _Yaml12Loader.add_implicit_resolver(_TAG + _tag, re.compile(_pattern), _first)


def _int(text: str) -> int:
    sign = -1 if text.startswith("-") else 1
    body = text.lstrip("+-")
    base = 8 if body.startswith("0o") else 16 if body.startswith("0x") else 10
    digits = body[2:] if base != 10 else body
    if len(digits.lstrip("0")) > MAX_INT_DIGITS:    # checked before int(): converting is quadratic in length
        raise ValueError(f"integer with more than {MAX_INT_DIGITS} digits (write large numbers as floats, "
                         f"e.g. 1e30)")
    return sign * int(digits, base)


def _float(text: str) -> float:
    low = text.lower()
    if low.endswith(".inf"):
        return float("-inf") if low.startswith("-") else float("inf")
    if low == ".nan":
        return float("nan")
    return float(text)


_SCALARS = {_TAG + "null": lambda s: None, _TAG + "bool": lambda s: s.lower() == "true", _TAG + "int": _int,
            _TAG + "float": _float, _TAG + "str": str}


_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f]")


def printable(text) -> str:
    """``text`` with its control characters (a NUL, a newline ...) written as escapes, so a message about it
    stays one line."""
    text = str(text)
    if not _CONTROL.search(text):
        return text
    return _CONTROL.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


def refuse_control_characters(value, what: str, where: str | None) -> None:
    """Refuse a name or a path holding a control character (a NUL cannot reach a file name or a compiled
    title; a newline would break the one-line messages and summaries about it)."""
    if isinstance(value, str) and _CONTROL.search(value):
        raise UserError(f"{what} must not contain control characters, got {value[:80]!r}", where)


@contextmanager
def located_os_errors(what: str, where: str | None):
    """An OSError of the file system while a path from the file is looked at (a name too long for it, a folder
    without permission) as one located line."""
    try:
        yield
    except OSError as e:
        raise UserError(f"{what}: {e.strerror or e}", where) from None


class Source:
    """The data of one diagram file and the line:col of every key path in it.

    ``budget`` counts the file's values (see ``MAX_VALUES``); the loader also charges ``$name`` expansions to it.
    """

    def __init__(self, path: str, data, marks: dict, budget: "ValueBudget | None" = None):
        self.path, self.data, self.marks = path, data, marks
        self.overridden: list[tuple] = []    # key paths set from the command line (--set)
        self.budget = budget or ValueBudget(path)

    def where(self, keypath: tuple = ()) -> str:
        """``file:line:col: key.path`` of the nearest marked ancestor of ``keypath`` (``--set key`` if overridden)."""
        kp = tuple(keypath)
        dotted = ".".join(printable(k) for k in kp)
        if any(kp[:len(o)] == o for o in self.overridden):
            return f"--set {dotted}"
        while kp and kp not in self.marks:
            kp = kp[:-1]
        line, col = self.marks.get(kp, (1, 1))
        return f"{self.path}:{line}:{col}" + (f": {dotted}" if dotted else "")


class ValueBudget:
    """At most ``MAX_VALUES`` values per file, counting every expansion of an alias or a reference."""

    def __init__(self, name: str, limit: int | None = None):
        self.name, self.limit, self.used = name, MAX_VALUES if limit is None else limit, 0
        self._sizes: dict[int, int] = {}

    def charge(self, count: int, where: str | None = None) -> None:
        self.used += count
        if self.used > self.limit:
            raise UserError(f"the file expands to more than {self.limit:,} values (through YAML aliases *name or "
                            f"$name references to lists and mappings)", where)

    def charge_value(self, value, where: str | None = None) -> None:
        """Charge the size of a list or mapping that a reference copies into another place."""
        if isinstance(value, (list, dict)):
            self.charge(self.size(value), where)

    def size(self, value) -> int:
        key = id(value)
        if key not in self._sizes:
            items = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
            self._sizes[key] = 1 + sum(self.size(v) for v in items)
        return self._sizes[key]


def read_yaml(path) -> Source:
    """Read a diagram file from disk (see :func:`parse_yaml`); files over ``MAX_FILE_BYTES`` are refused unread."""
    path = Path(path)
    try:
        missing, folder = not path.exists(), path.is_dir()
    except (OSError, ValueError) as e:
        raise DataError(f"{printable(path)}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    if missing:
        raise DataError(f"{path}: no such file")
    if folder:
        raise DataError(f"{path}: is a folder, expected a diagram file (.yaml)")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise DataError(f"{path}: the file has {size:,} bytes; diagram files are limited to "
                            f"{MAX_FILE_BYTES // 1024} KiB (keep large data in .npz files)")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: cannot read ({e})") from None
    return parse_yaml(text, str(path))


def parse_yaml(text: str, name: str = "<string>") -> Source:
    """Compose ``text`` and convert it to dicts, lists and scalars, remembering where each key path starts."""
    if len(text) > MAX_FILE_BYTES:
        raise UserError(f"the text has {len(text):,} characters; diagram files are limited to "
                        f"{MAX_FILE_BYTES // 1024} KiB (keep large data in .npz files)", f"{name}:1:1")
    node = _compose(text, name)
    if node is None:
        raise UserError("the file is empty; expected a diagram (a mapping with blocks, wires, duration ...)",
                        f"{name}:1:1")
    marks: dict = {}
    budget = ValueBudget(name)
    data = _Converter(name, budget).convert(node, (), marks)
    if not isinstance(data, dict):
        raise UserError(f"expected a mapping at the top of the file (keys blocks, wires, ...), got "
                        f"{type(data).__name__}", f"{name}:1:1")
    return Source(name, data, marks, budget)


def parse_value(text: str, where: str):
    """One value written in YAML (a ``--set`` value): the same reader and rules as a file; ``""`` is null."""
    try:
        node = _compose(text, where)
        return None if node is None else _Converter(where, ValueBudget(where)).convert(node, (), {})
    except UserError as e:      # one line of text: the option names the place better than "1:5"
        raise UserError(e.message, where) from None


def _compose(text: str, name: str):
    loader = None
    try:
        loader = _Yaml12Loader(text)      # the reader already checks the characters
        loader.name = name
        return loader.get_single_node()
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        loc = f"{name}:{mark.line + 1}:{mark.column + 1}" if mark else name
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise UserError(f"not valid YAML: {problem}", loc) from None
    finally:
        if loader is not None:
            loader.dispose()


class _Converter:
    """Composed nodes -> dicts, lists and scalars, with marks, tags checked, merge keys applied, values counted."""

    def __init__(self, name: str, budget: ValueBudget):
        self.name, self.budget = name, budget
        self.seen: set[int] = set()       # nodes converted once: meeting one again is an alias (*name)
        self.charging = True              # off while an alias's expansion, charged in full, is converted
        self._sizes: dict[int, int] = {}

    def loc(self, node) -> str:
        return f"{self.name}:{node.start_mark.line + 1}:{node.start_mark.column + 1}"

    def size(self, n) -> int:
        """Values node ``n`` expands to (memoized per node, so a deep alias chain costs one pass)."""
        key = id(n)
        if key not in self._sizes:
            children = [c for kv in n.value for c in kv] if isinstance(n, MappingNode) else \
                n.value if isinstance(n, SequenceNode) else ()
            self._sizes[key] = 1 + sum(self.size(c) for c in children)
        return self._sizes[key]

    def convert(self, n, path: tuple, marks: dict):
        if self.charging:
            if id(n) in self.seen:         # an alias: charge its whole expansion before building any of it
                self.budget.charge(self.size(n), self.loc(n))
                self.charging = False
                try:
                    return self.convert(n, path, marks)
                finally:
                    self.charging = True
            self.seen.add(id(n))
            self.budget.charge(1, self.loc(n))
        marks[path] = (n.start_mark.line + 1, n.start_mark.column + 1)
        if isinstance(n, MappingNode):
            self.check_tag(n, "map")
            return self.mapping(n, path, marks)
        if isinstance(n, SequenceNode):
            self.check_tag(n, "seq")
            return [self.convert(v, path + (i,), marks) for i, v in enumerate(n.value)]
        return self.scalar(n)

    def check_tag(self, n, kind: str) -> None:
        if n.tag != _TAG + kind:
            self.refuse_tag(n)

    def refuse_tag(self, n):
        tag = "!!" + n.tag[len(_TAG):] if n.tag.startswith(_TAG) else n.tag
        raise UserError(f"tag {tag} is not allowed: a diagram file holds plain data only (mappings, lists, "
                        f"strings, numbers, booleans, null)", self.loc(n))

    def scalar(self, n: ScalarNode):
        make = _SCALARS.get(n.tag)
        if make is None:
            self.refuse_tag(n)
        try:
            return make(n.value)
        except ValueError as e:
            raise UserError(f"bad {n.tag.rpartition(':')[2]} {n.value[:40]!r}: {e}", self.loc(n)) from None

    def key(self, k) -> object:
        if not isinstance(k, ScalarNode):
            raise UserError("mapping keys must be plain scalars", self.loc(k))
        key = self.scalar(k)
        if key is None:
            raise UserError("a mapping key is empty (null)", self.loc(k))
        return key

    def mapping(self, n: MappingNode, path: tuple, marks: dict) -> dict:
        out: dict = {}
        merged = []
        for k, v in n.value:
            if k.tag == _MERGE:
                merged += self.merge_sources(v)
                continue
            key = self.key(k)
            if key in out:
                raise UserError(f"key {key!r} appears twice", self.loc(k))
            out[key] = self.convert(v, path + (key,), marks)
            marks[path + (key,)] = (k.start_mark.line + 1, k.start_mark.column + 1)
        # Merged keys: the mapping's own keys win, then earlier merged mappings over later ones.
        for source in merged:
            sub_marks: dict = {}
            values = self.mapping(source, path, sub_marks)
            for key, value in values.items():
                if key not in out:
                    out[key] = value
                    marks.update({p: m for p, m in sub_marks.items() if p[:len(path) + 1] == path + (key,)})
        return out

    def merge_sources(self, v) -> list:
        sources = [v] if isinstance(v, MappingNode) else list(v.value) if isinstance(v, SequenceNode) else []
        if sources and all(isinstance(x, MappingNode) for x in sources):
            for x in sources:
                self.check_tag(x, "map")
            return sources
        raise UserError("'<<' merges a mapping or a list of mappings (e.g. <<: *pid_defaults)", self.loc(v))
