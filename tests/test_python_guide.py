"""docs/guide/python.md: every ```python block runs, in the order of the page.

The blocks share one namespace, like a session typed from the top of the page. The blocks that call
``to_pandas``/``to_xarray`` need pandas and xarray (``pip install 'graspsim[pydata]'``): the others run first, in
order, without them (so they must not use a name only a pandas block defines), then the pandas/xarray blocks run,
in order, when both are installed, else that test is skipped. The page writes only under ``runs/`` of the working
directory, here a temporary folder.
"""

import os
import re
from pathlib import Path

import pytest

GUIDE = Path(__file__).resolve().parent.parent / "docs" / "guide" / "python.md"
PYDATA = re.compile(r"\bto_pandas\(|\bto_xarray\(|^\s*import (pandas|xarray)\b|^\s*from (pandas|xarray)\b", re.M)


def python_blocks(text: str) -> list[tuple[int, str]]:
    """(line of the opening fence, code) of every ```python block."""
    out = []
    for m in re.finditer(r"^```python[ \t]*\n(.*?)^```[ \t]*$", text, re.S | re.M):
        out.append((text.count("\n", 0, m.start()) + 1, m.group(1)))
    return out


BLOCKS = python_blocks(GUIDE.read_text(encoding="utf-8"))
CORE = [b for b in BLOCKS if not PYDATA.search(b[1])]
WITH_PYDATA = [b for b in BLOCKS if PYDATA.search(b[1])]


def _run(blocks, namespace: dict) -> None:
    for line, code in blocks:
        exec(compile(code, f"{GUIDE}:{line}", "exec"), namespace)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """The namespace after every block that needs neither pandas nor xarray, run in a temporary folder."""
    folder = tmp_path_factory.mktemp("python-guide")
    here = os.getcwd()
    os.chdir(folder)
    try:
        namespace = {"__name__": "python_guide"}
        _run(CORE, namespace)
        yield namespace
    finally:
        os.chdir(here)


def test_the_guide_has_both_kinds_of_blocks():
    assert len(CORE) >= 5 and len(WITH_PYDATA) >= 3, (len(CORE), len(WITH_PYDATA))


def test_building_running_and_checking_blocks_run(session):
    assert session["r"].n_members == 1 and session["ens"].n_members == 10
    assert all(o.ok for o in session["outcomes"])


def test_pandas_and_xarray_blocks_run(session, tmp_path, monkeypatch):
    pytest.importorskip("pandas")
    pytest.importorskip("xarray")
    monkeypatch.chdir(tmp_path)
    namespace = dict(session)
    _run(WITH_PYDATA, namespace)
    assert (tmp_path / "runs" / "pid-ensemble" / "summary.json").exists()
    assert namespace["ds"].sizes["member"] == 10
