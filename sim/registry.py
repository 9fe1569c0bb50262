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

_TYPES: dict[str, type] | None = None     # every registered type (each block module imported), once built
_PLUGINS: dict[str, type] | None = None   # the entry points' types, loaded once (before the library is)
_REGISTERED: dict[str, type] = {}         # types added by register()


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


def _plugin_types() -> dict[str, type]:
    """The block types of the ``graspsim.blocks`` entry points (loaded once; a broken one is one line)."""
    global _PLUGINS
    types: dict[str, type] = {}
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
    _PLUGINS = types
    return types


def block_types() -> dict[str, type]:
    """All registered block classes by type name (loaded once): the library's, then the plugins' (a plugin of a
    library type's name replaces it), then the ones added by :func:`register`."""
    global _TYPES
    if _TYPES is None:
        types: dict[str, type] = {}
        library = importlib.import_module("blocks")
        for mod_name in library.MODULES:      # every module of the package: one that fails to import is a bug
            mod = importlib.import_module(f"blocks.{mod_name}")
            for name in getattr(mod, "__all__", ()):
                _add(types, getattr(mod, name))
        types.update(_plugin_types())
        types.update(_REGISTERED)
        _TYPES = types
    return _TYPES


def register(cls: type) -> type:
    """Register a Block subclass by its class name (usable as a decorator)."""
    _REGISTERED[cls.type_name()] = cls
    if _TYPES is not None:
        _TYPES[cls.type_name()] = cls
    return cls


def _lazy_lookup(type_name: str):
    """The class of ``type_name`` importing only the block module that lists it (its ``__all__`` read from the
    sources by ``blocks``' own lookup, ``blocks._exports``), before the whole registry is built: the same answer
    as :func:`block_types` (register()ed, then plugins, then the library), or None to ask the whole registry."""
    if type_name in _REGISTERED:
        return _REGISTERED[type_name]
    plugins = _PLUGINS if _PLUGINS is not None else _plugin_types()
    if type_name in plugins:
        return plugins[type_name]
    library = importlib.import_module("blocks")
    mod_name = library._exports().get(type_name) if isinstance(type_name, str) else None
    if mod_name is None:
        return None
    obj = getattr(importlib.import_module(f"blocks.{mod_name}"), type_name, None)
    if isinstance(obj, type) and issubclass(obj, Block) and obj.type_name() == type_name:
        return obj
    return None


def lookup(type_name: str) -> type:
    """The class for ``type_name``, or a UserError suggesting the nearest known name: the same name in other
    letter case first (``pid`` -> ``PID``), else the closest spelling (in any case). Names are case-sensitive.
    Until the whole registry is needed (an unknown name, :func:`block_types`), only the module of the type asked
    for is imported."""
    if _TYPES is None:
        found = _lazy_lookup(type_name)
        if found is not None:
            return found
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
