"""Shared test setup and helpers.

- Compiled code goes to a cache folder of this test session (never the user's).
- ``run_cli``: graspsim's command line in this process, ``code, out, err = run_cli("run", path, "--out", d)``.
- ``expensive``: results built once per test session, by name, for data several test modules use
  (``expensive("band_model")``, or ``expensive(key, build)`` with a builder of your own); ``band_model`` is the
  fixture of the shared one. Cached values are shared between tests: treat them as read-only.
"""

import os
import tempfile

import pytest

_CACHE = tempfile.mkdtemp(prefix="graspsim-test-cache-")
os.environ.setdefault("GRASPSIM_CACHE_DIR", _CACHE)
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.environ["GRASPSIM_CACHE_DIR"], "numba"))


# ---------------------------------------------------------------------- the command line
@pytest.fixture
def run_cli(capsys):
    """``run_cli(*argv) -> (exit code, stdout, stderr)``: ``sim.cli.main`` on ``argv`` (each converted with
    ``str``, so paths are fine; a single list or tuple is taken as the whole argv), with what it printed since the
    last read of ``capsys`` (a test may still use ``capsys`` itself)."""
    from sim.cli import main

    def run(*argv):
        if len(argv) == 1 and isinstance(argv[0], (list, tuple)):
            argv = tuple(argv[0])
        code = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return code, out, err
    return run


# ---------------------------------------------------------------------- expensive data, built once per session
def _band_model():
    """The contact model Algorithm 1 fits on three synthetic bends (tests/bands.py, seed 11, E up to 30 mm, MaxPts
    20, FoS 1.5) and those bends' raw (E, L) points: (model, raw). Used by test_contact_alg2 and test_contact_side."""
    import bands
    from blocks.contact import ContactModel
    raw = bands.points(bands.make_bands(3, seed=11, e_max=30.0))
    return ContactModel(max_pts=20, fos=1.5).fit(raw), raw


#: the named builders of ``expensive``
BUILDERS = {
    "band_model": _band_model,
}


class SessionCache:
    """Values built once per test session, keyed by name: ``get(key)`` builds ``BUILDERS[key]`` on first use,
    ``get(key, build)`` calls ``build()`` on first use of ``key`` (a key names one recipe: give every variant its
    own key, e.g. ``("finger_bend", seed, n)``)."""

    def __init__(self):
        self._values = {}

    def __call__(self, key, build=None):
        if key not in self._values:
            if build is None:
                if key not in BUILDERS:
                    raise KeyError(f"no builder for {key!r}: pass one, or add it to conftest.BUILDERS")
                build = BUILDERS[key]
            self._values[key] = build()
        return self._values[key]

    def __contains__(self, key):
        return key in self._values


_SESSION_CACHE = SessionCache()


@pytest.fixture(scope="session")
def expensive():
    """The session's :class:`SessionCache`: ``expensive("band_model")``, ``expensive(key, build)``."""
    return _SESSION_CACHE


@pytest.fixture(scope="session")
def band_model(expensive):
    """(model, raw points) of :func:`_band_model`, fitted once per session."""
    return expensive("band_model")

