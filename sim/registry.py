"""Block types by name: the built-in library plus blocks from other packages.

A diagram file names a block ``type``; this registry maps it to a class. The built-in types are the public classes
of the modules listed in ``blocks.MODULES``; other packages add theirs through the entry-point group
``graspsim.blocks`` (each entry point loads a Block subclass, or a dict of them; one that does not load is reported
in one line, naming it). A diagram file never names an
import path, so loading a file cannot run arbitrary code.
"""

from __future__ import annotations

import difflib
import importlib
from importlib import metadata

from .block import Block
from .errors import UserError

_TYPES: dict[str, type] | None = None


def _add(types: dict, obj) -> None:
    if isinstance(obj, dict):
        for v in obj.values():
            _add(types, v)
    elif isinstance(obj, type) and issubclass(obj, Block):
        types[obj.type_name()] = obj


def _is_block_or_dict(obj) -> bool:
    if isinstance(obj, dict):
        return all(_is_block_or_dict(v) for v in obj.values())
    return isinstance(obj, type) and issubclass(obj, Block)


def block_types() -> dict[str, type]:
    """All registered block classes by type name (loaded once)."""
    global _TYPES
    if _TYPES is None:
        types: dict[str, type] = {}
        library = importlib.import_module("blocks")
        for mod_name in library.MODULES:      # every module of the package: one that fails to import is a bug
            mod = importlib.import_module(f"blocks.{mod_name}")
            for name in getattr(mod, "__all__", ()):
                _add(types, getattr(mod, name))
        for ep in metadata.entry_points(group="graspsim.blocks"):
            try:
                obj = ep.load()
            except Exception as e:         # another package's plugin: the user's environment, named in one line
                dist = f" of package {ep.dist.name}" if getattr(ep, "dist", None) else ""
                raise UserError(f"block plugin {ep.name!r} ({ep.value}){dist} cannot be loaded: "
                                f"{type(e).__name__}: {e}") from None
            if not _is_block_or_dict(obj):
                raise UserError(f"block plugin {ep.name!r} ({ep.value}) is not a Block subclass or a dict of them")
            _add(types, obj)
        _TYPES = types
    return _TYPES


def register(cls: type) -> type:
    """Register a Block subclass by its class name (usable as a decorator)."""
    block_types()[cls.type_name()] = cls
    return cls


def lookup(type_name: str) -> type:
    """The class for ``type_name``, or a UserError suggesting the nearest known name: the same name in other
    letter case first (``pid`` -> ``PID``), else the closest spelling (in any case). Names are case-sensitive."""
    types = block_types()
    if type_name in types:
        return types[type_name]
    by_fold = {t.casefold(): t for t in sorted(types)}
    fold = str(type_name).casefold()
    near = [by_fold[fold]] if fold in by_fold else \
        difflib.get_close_matches(type_name, list(types), n=1) or \
        [by_fold[m] for m in difflib.get_close_matches(fold, list(by_fold), n=1)]
    hint = f"; did you mean {near[0]}?" if near else f" (known: {', '.join(sorted(types))})"
    raise UserError(f"unknown block type {type_name!r}{hint}")
