"""Composing diagram files: ``include: [path, ...]`` (libraries of subsystems) and ``extends: path`` (variants).

A diagram file (or a library) may list library files under ``include``. A path is relative to the folder of the
file that names it. A library holds ``subsystems`` (and its own ``include``) only; its subsystems become usable as
block types exactly as if they were written under the including file's ``subsystems``. Errors inside a library are
located in the library (``lib/grasp.yaml:12:7: subsystems.x.blocks.pid.kp: ...``); an include cycle, a missing
file or a subsystem defined twice is one located line.

A *variant* names one base diagram under ``extends`` (relative to the variant's folder) and states only what
differs: its mapping is merged over the base's, key by key at every depth (a mapping merges into a mapping; any
other value, a list included, replaces the base's). A variant sits in its base's folder, so every relative path
means the same in both. Every key is located in the file that wrote it. (To pass the JSON Schema in an editor, a
variant restates ``duration`` and the ``type`` of each block it changes.)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationError

from ..errors import UserError, did_you_mean
from .fileformat import Strict, SubsystemSpec, pydantic_error
from .yamlsource import Source, located_os_errors, printable, read_yaml, refuse_control_characters


class LibraryFile(Strict):
    """A file of reusable subsystems, named by another file's ``include``."""
    include: list[str] = Field(default_factory=list,
                               description="further library files, each relative to this file's folder")
    subsystems: dict[str, SubsystemSpec] = Field(default_factory=dict,
                                                 description="reusable diagrams, usable as block types")


@dataclass
class Included:
    """One subsystem defined in a library: its validated spec, its raw data and the file it came from."""
    spec: SubsystemSpec
    raw: dict
    src: Source


def collect(include: Any, src: Source, base_dir: Path, local: dict) -> dict[str, Included]:
    """Every subsystem reachable through ``include`` of the file ``src`` (whose folder is ``base_dir``).

    ``local`` are the names the including file defines itself; a library may not redefine them (nor may two
    libraries define one name).
    """
    found: dict[str, Included] = {}
    _walk(include, src, base_dir, [_key(src.path, base_dir, top=True)], set(), found, dict.fromkeys(local, src))
    return found


def compose(path) -> tuple[Source, dict[str, Source]]:
    """A diagram file as the loader composes it, before ``--set`` and ``$names``: the file merged over the base it
    ``extends`` (each key located in the file that wrote it), and for every subsystem it can use, the Source that
    defines it under ``subsystems.NAME`` (the file itself or an included library). For tools that edit the files
    behind a diagram, such as ``graspsim tune --write``."""
    path = Path(path)
    top = extend(read_yaml(path), path.parent)
    local = top.data.get("subsystems") if isinstance(top.data.get("subsystems"), dict) else {}
    defined = {name: top for name in local}
    for name, inc in collect(top.data.get("include"), top, path.parent, local).items():
        defined[name] = inc.src
    return top, defined


def _key(path: str, base_dir: Path, top: bool = False) -> str:
    p = Path(path)
    if top and not p.exists():           # a diagram given as text (``loads``): name it by its folder
        return str((base_dir / "<string>").resolve())
    return str(p.resolve())


def _walk(include, src: Source, base_dir: Path, stack: list[str], seen: set, found: dict, owner: dict) -> None:
    if include is None:
        return
    if not isinstance(include, list) or not all(isinstance(p, str) for p in include):
        raise UserError(f"include must be a list of file paths, got {include!r}", src.where(("include",)))
    for i, rel in enumerate(include):
        where = src.where(("include", i))
        refuse_control_characters(rel, "an included file's path", where)
        path = Path(rel) if Path(rel).is_absolute() else base_dir / rel
        with located_os_errors(f"included file {rel[:80]!r}", where):
            key = str(path.resolve())
            is_file = path.is_file()
        if key in stack:
            names = [Path(s).name for s in stack[stack.index(key):]] + [Path(key).name]
            raise UserError(f"include cycle: {' -> '.join(names)}", where)
        if key in seen:                  # included twice through different files: its subsystems are already in
            continue
        if not is_file:
            raise UserError(f"included file {rel!r} not found (looked for {path})", where)
        lib = read_yaml(path)
        for k in lib.data:
            if k not in LibraryFile.model_fields:
                raise UserError(f"unknown key {k!r} in an included file{did_you_mean(k, LibraryFile.model_fields)} "
                                f"(a library holds include and subsystems only)", lib.where((k,)))
        try:
            spec = LibraryFile.model_validate(lib.data)
        except ValidationError as e:
            raise pydantic_error(e, lib) from None
        seen.add(key)
        _walk(lib.data.get("include"), lib, path.parent, stack + [key], seen, found, owner)
        for name, sub in spec.subsystems.items():
            if name in owner:
                first = owner[name]
                raise UserError(f"subsystem {name} is already defined in {first.where(('subsystems', name))}",
                                lib.where(("subsystems", name)))
            owner[name] = lib
            found[name] = Included(sub, lib.data["subsystems"][name], lib)


# ---------------------------------------------------------------------- extends
class MergedSource(Source):
    """A variant merged over its base: each key path is located in the file that wrote it."""

    def __init__(self, data, marks: dict, files: dict, path: str):
        super().__init__(path, data, marks)
        self.files = files

    def where(self, keypath: tuple = ()) -> str:
        kp = tuple(keypath)
        if any(kp[:len(o)] == o for o in self.overridden):
            return super().where(kp)
        while kp and kp not in self.marks:
            kp = kp[:-1]
        line, col = self.marks.get(kp, (1, 1))
        dotted = ".".join(printable(k) for k in keypath)
        return f"{self.files.get(kp, self.path)}:{line}:{col}" + (f": {dotted}" if dotted else "")


def extend(src: Source, base_dir: Path, stack: tuple = ()) -> Source:
    """``src`` merged over the file it ``extends`` (recursively), or ``src`` itself when it extends nothing."""
    rel = src.data.get("extends")
    if rel is None:
        return src
    where = src.where(("extends",))
    if not isinstance(rel, str):
        raise UserError(f"extends must be the path of one diagram file, got {rel!r}", where)
    refuse_control_characters(rel, "the extended file's path", where)
    path = Path(rel) if Path(rel).is_absolute() else base_dir / rel
    me = _key(src.path, base_dir, top=True)
    with located_os_errors(f"extended file {rel[:80]!r}", where):
        key = str(path.resolve())
        is_file = path.is_file()
    chain = stack + (me,)
    if key in chain:
        names = [Path(s).name for s in chain[chain.index(key):]] + [Path(key).name]
        raise UserError(f"extends cycle: {' -> '.join(names)}", where)
    if not is_file:
        raise UserError(f"extended file {rel!r} not found (looked for {path})", where)
    if path.resolve().parent != base_dir.resolve():
        raise UserError(f"a variant must sit in the folder of the file it extends (the base's relative paths "
                        f"stay valid only there), got {rel!r}", where)
    base = extend(read_yaml(path), path.parent, chain)
    files = dict(getattr(base, "files", {}))
    files.update({kp: base.path for kp in base.marks if kp not in files})
    marks = dict(base.marks)
    data = _merge(base.data, {k: v for k, v in src.data.items() if k != "extends"}, (), src, marks, files)
    return MergedSource(data, marks, files, src.path)


def _merge(base, over, kp: tuple, src: Source, marks: dict, files: dict):
    """``over`` merged into a copy of ``base``; the marks of what ``over`` sets come from ``src``."""
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(base.get(k), v, kp + (k,), src, marks, files)
            if kp + (k,) in src.marks:
                marks[kp + (k,)] = src.marks[kp + (k,)]
                files[kp + (k,)] = src.path
        return out
    # a replaced value: forget the base's marks below it, take the variant's
    for old in [p for p in marks if p[:len(kp)] == kp and len(p) > len(kp)]:
        del marks[old]
        files.pop(old, None)
    for p, m in src.marks.items():
        if p[:len(kp)] == kp and len(p) > len(kp):
            marks[p] = m
            files[p] = src.path
    return over
