"""Shared test setup: compiled code goes to a cache folder of this test session (never the user's)."""

import os
import tempfile

_CACHE = tempfile.mkdtemp(prefix="graspsim-test-cache-")
os.environ.setdefault("GRASPSIM_CACHE_DIR", _CACHE)
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.environ["GRASPSIM_CACHE_DIR"], "numba"))
