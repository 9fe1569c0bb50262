"""numba glue: where compiled code is cached, and block kernels compiled once per process.

numba is imported only here and only when something is compiled, so a cold interpreted run never pays its import
(about 0.4 s). Compiled code is cached on disk per user, in :func:`cache_dir`:

- ``$GRASPSIM_CACHE_DIR`` when set, else ``$XDG_CACHE_HOME/graspsim``, else ``~/.cache/graspsim``;
- never inside the repository or next to a diagram: numba's own cache files go there too (``NUMBA_CACHE_DIR`` is
  pointed at ``cache_dir()/numba`` before numba is imported, unless the user set it).

Kernels (the plain functions blocks define, see ``sim/block.py``) are compiled without numba's per-function cache:
the generated diagram loop that calls them is cached as a whole (``sim/compiled.py``), keyed by the source text of
every module it depends on, so an edited block recompiles even when the edit is in a helper of another module.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir", "numba", "jit_kernel", "numba_available", "cache_info", "clear_cache"]

_jitted: dict = {}          # plain function -> numba dispatcher
_registered: set = set()    # helpers already registered with numba


def cache_dir() -> Path:
    """The per-user folder of compiled code (see the module docstring)."""
    env = os.environ.get("GRASPSIM_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "graspsim"


def numba_available() -> bool:
    try:
        import importlib.util
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


def numba():
    """The numba module, imported with its cache folder set to ours."""
    os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_dir() / "numba"))
    import numba as nb
    return nb


def _register_helpers() -> None:
    from .block import KERNEL_FUNCTIONS
    nb = numba()
    for func in KERNEL_FUNCTIONS:
        if func not in _registered:
            nb.extending.register_jitable(func)
            _registered.add(func)


def jit_kernel(func):
    """The numba dispatcher of a block kernel (compiled lazily, on its first call, once per process)."""
    disp = _jitted.get(func)
    if disp is None:
        _register_helpers()
        disp = _jitted[func] = numba().njit(func)
    return disp


def cache_info() -> dict:
    """The cache folder, its compiled loops (title, date) newest first, and the bytes it takes."""
    import datetime
    folder = cache_dir()
    loops = sorted((folder / "loops").glob("loop_*.ok"), key=lambda p: p.stat().st_mtime, reverse=True) \
        if (folder / "loops").exists() else []
    entries = []
    for ok in loops:
        when = datetime.datetime.fromtimestamp(ok.stat().st_mtime).strftime("%Y-%m-%d %H:%M")
        entries.append((ok.read_text().strip() or ok.stem, when))
    size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file()) if folder.exists() else 0
    return {"folder": str(folder), "loops": len(loops), "entries": entries, "bytes": size}


def clear_cache() -> tuple[int, int]:
    """Delete the cache folder's compiled code; (loops removed, bytes freed)."""
    import shutil
    info = cache_info()
    folder = cache_dir()
    for sub in ("loops", "numba"):
        if (folder / sub).exists():
            shutil.rmtree(folder / sub, ignore_errors=True)
    return info["loops"], info["bytes"]
