"""The block registry: the library's modules as they exist, and other packages' blocks through entry points."""

import importlib
import sys
from pathlib import Path

import pytest

import blocks
import sim
from sim import registry
from sim.errors import UserError
from sim.loader import loads


def test_modules_are_exactly_the_block_modules_that_exist():
    folder = Path(blocks.__file__).parent
    on_disk = {p.stem for p in folder.glob("*.py") if not p.stem.startswith("_")} | \
        {p.name for p in folder.iterdir() if (p / "__init__.py").exists()}
    assert set(blocks.MODULES) == on_disk
    for name in blocks.MODULES:                   # each imports (a broken module is an error, not skipped)
        importlib.import_module(f"blocks.{name}")


PLUGIN = '''
import sim

class Doubler(sim.Block):
    """Twice its input."""
    inputs = {"u": sim.Port()}
    outputs = {"y": sim.Port(feedthrough=("u",))}

    def output(self, t, x, u):
        return 2.0 * u
'''


def _install_plugin(tmp_path, monkeypatch, value: str, module_text: str = PLUGIN):
    """A distribution on sys.path with one ``graspsim.blocks`` entry point, as ``pip install`` would leave it."""
    (tmp_path / "labblocks.py").write_text(module_text)
    info = tmp_path / "labblocks-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: labblocks\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[graspsim.blocks]\nlab = {value}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    monkeypatch.setattr(registry, "_TYPES", None)        # reload the registry with the plugin
    monkeypatch.delitem(sys.modules, "labblocks", raising=False)


def test_an_entry_point_plugin_block_runs_in_a_diagram(tmp_path, monkeypatch):
    _install_plugin(tmp_path, monkeypatch, "labblocks:Doubler")
    d = loads("duration: 0.003\nblocks:\n  c: {type: Constant, value: 1.5}\n  x: {type: Doubler}\n"
              "wires: [c.y -> x.u]\n")
    assert sim.run(d)["x.y"].tolist() == [3.0, 3.0, 3.0]
    assert "Doubler" in registry.block_types() and "Gain" in registry.block_types()


@pytest.mark.parametrize("value, module_text, expect", [
    ("labblocks:Nope", PLUGIN, r"block plugin 'lab' \(labblocks:Nope\) of package labblocks cannot be loaded: "
                               r"AttributeError"),
    ("labblocks:Doubler", "raise ImportError('needs a lab driver')", r"cannot be loaded: ImportError: needs a lab"),
    ("labblocks:VALUE", PLUGIN + "\nVALUE = 3\n", r"is not a Block subclass or a dict of them"),
])
def test_a_broken_plugin_is_one_line_naming_it(tmp_path, monkeypatch, value, module_text, expect):
    _install_plugin(tmp_path, monkeypatch, value, module_text)
    with pytest.raises(UserError, match=expect) as e:
        registry.block_types()
    assert "\n" not in str(e.value)
