"""The block library, one module per family.

Every module (or subpackage) of this package whose name does not start with ``_`` is a block module: the registry
(``sim.registry``) offers the public block classes it lists in ``__all__`` under their class names. ``MODULES`` is
read from the package's folder, so it names exactly the modules that exist. Modules are imported only when the
registry is first used, and a module with heavy imports (scikit-learn) imports them inside the functions that need
them.

In Python every name a block module lists in ``__all__`` is also a name of this package, so the block classes
import without their module::

    from blocks import PID, LTI, Step          # the classes blocks.pid.PID, blocks.linear.LTI, blocks.sources.Step

``import blocks`` stays cheap: the lookup (PEP 562 ``__getattr__``) reads each module's ``__all__`` from its
source without importing it, then imports only the module that holds the name asked for. A module whose
``__all__`` is not a literal list of strings (or grows by ``+=``) is imported to read it. When two modules list the
same name, the later one in ``MODULES`` wins, as in the registry. ``blocks.pid`` (a module name) imports that
module; ``dir(blocks)`` lists the modules and every public name; an unknown name raises AttributeError with the
nearest known one. Block classes from other packages (the ``graspsim.blocks`` entry points) are not names of this
package: ``sim.registry.lookup(type_name)`` finds every registered type.
"""

import pkgutil as _pkgutil

MODULES = tuple(sorted(m.name for m in _pkgutil.iter_modules(__path__) if not m.name.startswith("_")))

_EXPORTS = None      # public name -> block module (its name in MODULES), read on first use


def _exports() -> dict:
    """Every name listed in a block module's ``__all__`` -> that module, read from the sources when possible."""
    global _EXPORTS
    if _EXPORTS is None:
        exports = {}
        for mod_name in MODULES:
            for name in _listed_names(mod_name):
                exports[name] = mod_name
        _EXPORTS = exports
    return _EXPORTS


def _listed_names(mod_name: str) -> list:
    """The ``__all__`` of block module ``mod_name``: parsed from its source, else read by importing it."""
    import ast
    import importlib
    import importlib.util
    spec = importlib.util.find_spec(f"{__name__}.{mod_name}")
    try:
        with open(spec.origin, encoding="utf-8") as f:
            tree = ast.parse(f.read(), spec.origin)
    except (OSError, TypeError, ValueError, SyntaxError):   # no source file (a compiled module): import it
        tree = None
    body = tree.body if tree is not None else ()
    if any(isinstance(node, ast.AugAssign) and getattr(node.target, "id", None) == "__all__" for node in body):
        body = ()                         # __all__ += [...]: ask the module itself
        tree = None
    for node in body:
        targets = node.targets if isinstance(node, ast.Assign) else \
            [node.target] if isinstance(node, ast.AnnAssign) and node.value is not None else []
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            try:
                names = ast.literal_eval(node.value)
            except ValueError:            # computed: ask the module itself
                break
            if isinstance(names, (list, tuple)) and all(isinstance(n, str) for n in names):
                return list(names)
            break
    else:
        if tree is not None:              # no __all__ at all: no public names (what the registry reads too)
            return []
    return list(getattr(importlib.import_module(f"{__name__}.{mod_name}"), "__all__", ()))


def __getattr__(name: str):
    import importlib
    if name.startswith("__"):             # dunder probes (copy, pickle, inspect, doctest) never scan the sources
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    if name in MODULES:
        return importlib.import_module(f"{__name__}.{name}")
    exports = _exports()
    if name in exports:
        value = getattr(importlib.import_module(f"{__name__}.{exports[name]}"), name)
        globals()[name] = value           # the next lookup is a plain attribute
        return value
    import difflib
    near = difflib.get_close_matches(name, list(exports) + list(MODULES), n=1)
    hint = f"; did you mean {near[0]!r}?" if near else f" (block modules: {', '.join(MODULES)})"
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}{hint}")


def __dir__() -> list:
    public = {n for n in globals() if n.startswith("__") or not n.startswith("_")}
    return sorted(public | set(MODULES) | set(_exports()))
