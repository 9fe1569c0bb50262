"""YAML text -> plain data plus the line:col of every key path (:class:`Source`).

Composed with PyYAML's safe loader only (no tag constructs an object or runs code), reading numbers the YAML 1.2
way (``1e-3`` is a float, not PyYAML 1.1's string).
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from ..errors import DataError, UserError


class _SafeLoader(yaml.SafeLoader):
    """The safe loader, reading ``1e-3`` and ``1.0e308`` as floats (YAML 1.2), not as strings (PyYAML's 1.1)."""


_SafeLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)(?:[eE][-+]?[0-9]+)$"),
    list("-+0123456789."))


class Source:
    """The data of one diagram file and the line:col of every key path in it."""

    def __init__(self, path: str, data, marks: dict):
        self.path, self.data, self.marks = path, data, marks
        self.overridden: list[tuple] = []    # key paths set from the command line (--set)

    def where(self, keypath: tuple = ()) -> str:
        """``file:line:col: key.path`` of the nearest marked ancestor of ``keypath`` (``--set key`` if overridden)."""
        kp = tuple(keypath)
        dotted = ".".join(str(k) for k in kp)
        if any(kp[:len(o)] == o for o in self.overridden):
            return f"--set {dotted}"
        while kp and kp not in self.marks:
            kp = kp[:-1]
        line, col = self.marks.get(kp, (1, 1))
        return f"{self.path}:{line}:{col}" + (f": {dotted}" if dotted else "")


def read_yaml(path) -> Source:
    """Read a diagram file from disk (see :func:`parse_yaml`)."""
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
    """Compose ``text`` and convert it to dicts, lists and scalars, remembering where each key path starts."""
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
