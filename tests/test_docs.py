"""The documentation: docs/blocks.md is what `python -m sim.docgen blocks` prints now (a stale page fails), the
docstrings' reStructuredText habits become Markdown for the API reference, and the site builds with
`mkdocs build --strict` (broken links, missing pages and docstring warnings fail) and opens in headless Chromium
with its headings rendered and the theme's JavaScript run. The site tests are skipped without MkDocs (the `docs`
extra) or without Chromium."""

import importlib.util
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim import docgen
from sim.commands import describe_block
from sim.registry import block_types

ROOT = Path(__file__).resolve().parent.parent
BLOCKS_PAGE = ROOT / "docs" / "blocks.md"


def test_blocks_page_is_current():
    out = subprocess.run([sys.executable, "-m", "sim.docgen", "blocks"], cwd=ROOT, capture_output=True, timeout=120)
    assert out.returncode == 0, out.stderr.decode()
    if out.stdout.decode("utf-8") != BLOCKS_PAGE.read_text(encoding="utf-8"):
        pytest.fail(f"docs/blocks.md is stale: run `{docgen.COMMAND}` and commit it")


def test_blocks_page_documents_every_library_block_as_graspsim_blocks_does():
    page = docgen.blocks_page()
    library = {n: c for n, c in block_types().items() if c.__module__.split(".")[0] == "blocks"}
    assert list(docgen.library_blocks()) == sorted(library) and len(library) >= 36
    assert docgen.COMMAND in page
    for name, cls in library.items():
        body = describe_block(cls).split("\n", 2)[2].rstrip()
        section = f"## {name}\n\n`{cls.__module__}.{cls.__qualname__}`\n\n```text\n{body}\n```"
        assert section in page, name
        assert f"| [{name}](#{name.lower()}) |" in page, name        # the summary table links the section
        assert "Parameters (constructor keywords; YAML keys):" in body
    assert page.count("\n## ") == len(library)


def test_reference_blocks_table_has_a_row_for_every_block():
    text = (ROOT / "docs" / "reference.md").read_text(encoding="utf-8")
    table = text[text.index("\n## Blocks\n"):]
    rows = set(re.findall(r"^\| (\w+) \|", table, flags=re.M)) - {"Type"}
    assert rows == set(docgen.library_blocks()), "docs/reference.md's blocks table: add or remove a row"
    assert "](blocks.md)" in table


def test_blocks_page_leaves_out_plugin_blocks(monkeypatch):
    from sim.block import Block

    class PluginGain(Block):
        """A block of another package."""
    PluginGain.__module__ = "someplugin.blocks"
    types = dict(block_types(), PluginGain=PluginGain)
    monkeypatch.setattr("sim.registry.block_types", lambda: types)
    assert "PluginGain" not in docgen.library_blocks()
    assert "PluginGain" not in docgen.blocks_page()


def test_docgen_usage_errors_exit_2(capsys):
    assert docgen.main(["nosuch"]) == 2
    assert docgen.main([]) == 2
    assert "usage: python -m sim.docgen {blocks}" in capsys.readouterr().err


@pytest.mark.parametrize("rst, markdown", [
    ("Returns a :class:`sim.results.RunResult` (:func:`~sim.engine.run`).",
     "Returns a `sim.results.RunResult` (`sim.engine.run`)."),
    ("t_k = k*dt, 10**3 and (a)*(b); ``x*y`` and `u*v` stay; *emphasis* stays.",
     "t_k = k\\*dt, 10\\*\\*3 and (a)\\*(b); ``x*y`` and `u*v` stay; *emphasis* stays."),
    ("A folder holds:\n- one\n  more of one\n- two", "A folder holds:\n\n- one\n  more of one\n- two"),
    ("Example::\n\n    y = k*u\n\nAfter.", "Example:\n\n\n    y = k*u\n\nAfter."),
    ("Shallow::\n\n  y = k*u\n  z\nAfter.", "Shallow:\n\n\n    y = k*u\n    z\nAfter."),
    ("Text.\n\n    x = a*b\n\nMore.", "Text.\n\n    x = a*b\n\nMore."),
    ("v^_k = (E_k - E_{k-m}) and a_b", "v^\\_k = (E_k - E\\_{k-m}) and a_b"),
    ("its count is\n  >= m (the rule)", "its count is\n  \\>= m (the rule)"),
    ("Runs it.\n\nname:  its title.\ndt:    the step, s;\n       the tick.\n\nNote: one line.\n\n"
     "Code::\n\n    x:  1\n    y:  2",
     "Runs it.\n\n- `name`: its title.\n- `dt`: the step, s;\n  the tick.\n\nNote: one line.\n\n"
     "Code:\n\n\n    x:  1\n    y:  2"),
])
def test_rst_habits_become_markdown(rst, markdown):
    assert docgen.rst_to_markdown(rst) == markdown


def test_docstring_warnings_only_in_the_strict_modules(tmp_path, caplog):
    griffe = pytest.importorskip("griffe")
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    bad = 'def f(x):\n    """Do.\n\n    Parameters\n    ----------\n    y : int\n        Not a parameter.\n    """\n'
    (pkg / "strict.py").write_text(bad)
    (pkg / "lax.py").write_text(bad)
    loader = griffe.GriffeLoader(extensions=griffe.load_extensions(docgen.RstDocstrings(strict=["pkg.strict"])),
                                 search_paths=[str(tmp_path)], docstring_parser=griffe.Parser("numpy"))
    package = loader.load("pkg")
    with caplog.at_level("WARNING"):
        package["lax.f"].docstring.parse()
    assert "does not appear" not in caplog.text
    with caplog.at_level("WARNING"):
        package["strict.f"].docstring.parse()
    assert "Parameter 'y' does not appear in the function signature" in caplog.text


# ---------------------------------------------------------------------- the site

def _need(module: str) -> None:
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not installed (pip install -e '.[docs]')")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    for module in ("mkdocs", "mkdocstrings", "mkdocstrings_handlers.python", "material"):
        _need(module)
    out = tmp_path_factory.mktemp("site")
    t0 = time.perf_counter()
    build = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)], cwd=ROOT,
                           capture_output=True, text=True, timeout=300, env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))
    seconds = time.perf_counter() - t0
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-5000:]
    assert "WARNING" not in build.stderr, build.stderr[-5000:]
    print(f"\nmkdocs build --strict: {seconds:.1f} s")
    return out


def test_site_has_every_page_and_the_api_from_the_docstrings(site):
    for page in ROOT.joinpath("docs").rglob("*.md"):
        assert (site / page.relative_to(ROOT / "docs").with_suffix(".html")).exists(), page
    api = (site / "api.html").read_text(encoding="utf-8")
    for anchor in ("sim.loader.load", "sim.engine.run", "sim.results.RunResult", "sim.diagram.Diagram",
                   "sim.checks.run_checks", "sim.checks.evaluate", "sim.checks.parse_checks",
                   "sim.montecarlo.run_ensemble", "sim.montecarlo.EnsembleResult", "sim.sweep.run_sweep",
                   "sim.tune.design.tune", "sim.graph.to_dot", "sim.pydata.to_pandas", "blocks.pid.PID",
                   "blocks.hand.HandPlant", "blocks.grasp.VirtualFrame"):
        assert f'id="{anchor}"' in api, anchor
    assert "Difference equations" in api                  # a block's own docstring section, rendered
    assert ":class:`" not in api and ":func:`" not in api  # the roles became code
    # the CLI reference's link to the repository's README goes to the site's home
    assert 'href="index.html"' in (site / "cli.html").read_text(encoding="utf-8")


def _dom(page: Path) -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if exe is None:
        pytest.skip("no chromium on PATH (apt-get install chromium; .ci/run installs it)")
    flags = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000"]
    return subprocess.run(flags + ["--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120).stdout


@pytest.mark.parametrize("page, headings", [
    ("index.html", ['<h1 id="graspsim">graspsim', '<h2 id="the-manual">The manual']),
    ("api.html", ['<h1 id="api-reference">API reference', '<h2 id="loading-and-running">Loading and running',
                  '<h2 id="blocks">Blocks']),
    ("blocks.html", ['<h1 id="blocks-reference">Blocks reference', '<h2 id="pid">PID']),
])
def test_site_renders_in_headless_chromium(site, page, headings):
    dom = _dom(site / page)
    for heading in headings:
        assert heading in dom, (heading, dom[-2000:])
    html_tag = re.search(r"<html[^>]*>", dom).group(0)
    assert "no-js" not in html_tag, html_tag               # the theme's JavaScript ran from the file system
    assert 'class="md-code__button' in dom                  # and added the code blocks' copy buttons
