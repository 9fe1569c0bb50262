"""The block library, one module per family.

Every module (or subpackage) of this package whose name does not start with ``_`` is a block module: the registry
(``sim.registry``) offers the public block classes it lists in ``__all__`` under their class names. ``MODULES`` is
read from the package's folder, so it names exactly the modules that exist. Modules are imported only when the
registry is first used, and a module with heavy imports (scikit-learn) imports them inside the functions that need
them.
"""

import pkgutil as _pkgutil

MODULES = tuple(sorted(m.name for m in _pkgutil.iter_modules(__path__) if not m.name.startswith("_")))
