"""``include: [path, ...]``: subsystems from library files, relative paths, located errors, cycles."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import sim
from sim.errors import UserError

LIB = """\
subsystems:
  scaled:
    params: {gain: 1.0}
    inputs: {u: g.u}
    outputs: {y: g.y}
    blocks:
      g: {type: Gain, k: $gain}
"""

MAIN = """\
name: inc
duration: 0.01
include: [lib/scaled.yaml]
blocks:
  src: {type: Ramp, slope: 10.0}
  a: {type: scaled, gain: 3.0}
wires: [src.y -> a.u]
"""

INLINE = """\
name: inc
duration: 0.01
subsystems:
  scaled:
    params: {gain: 1.0}
    inputs: {u: g.u}
    outputs: {y: g.y}
    blocks:
      g: {type: Gain, k: $gain}
blocks:
  src: {type: Ramp, slope: 10.0}
  a: {type: scaled, gain: 3.0}
wires: [src.y -> a.u]
"""


def write(root: Path, files: dict) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_included_subsystems_work_like_inline_ones(tmp_path):
    write(tmp_path, {"lib/scaled.yaml": LIB, "main.yaml": MAIN})
    r = sim.run(sim.load(tmp_path / "main.yaml"))
    ref = sim.run(sim.loader.loads(INLINE))
    np.testing.assert_array_equal(r["a.y"], ref["a.y"])
    assert r["a.y"][-1] == pytest.approx(3.0 * 10.0 * 0.009)


def test_paths_are_relative_to_the_file_that_names_them(tmp_path):
    nested = "include: [inner/gain2.yaml]\n" + LIB.replace("g: {type: Gain, k: $gain}",
                                                          "g: {type: twice, k2: $gain}")
    inner = "subsystems:\n  twice:\n    params: {k2: 1.0}\n    inputs: {u: g.u}\n    outputs: {y: g.y}\n" \
            "    blocks:\n      g: {type: Gain, k: '${2*k2}'}\n"
    write(tmp_path, {"lib/scaled.yaml": nested, "lib/inner/gain2.yaml": inner, "main.yaml": MAIN})
    r = sim.run(sim.load(tmp_path / "main.yaml"))
    assert r["a.y"][-1] == pytest.approx(6.0 * 10.0 * 0.009)
    # loads() resolves against base_dir
    assert sim.run(sim.loader.loads(MAIN, base_dir=tmp_path))["a.y"][-1] == pytest.approx(0.54)


def test_an_error_inside_a_library_is_located_in_the_library(tmp_path):
    write(tmp_path, {"lib/scaled.yaml": LIB.replace("k: $gain", "kk: $gain"), "main.yaml": MAIN})
    with pytest.raises(UserError) as e:
        sim.load(tmp_path / "main.yaml")
    lib = str(tmp_path / "lib" / "scaled.yaml")
    assert str(e.value).startswith(f"{lib}:7:")
    assert "subsystems.scaled.blocks.g.kk: unknown parameter of Gain; did you mean k?" in str(e.value)
    # a bad wire inside the library, and an unknown instance parameter (located at the instance)
    write(tmp_path, {"lib/scaled.yaml": LIB.replace("outputs: {y: g.y}", "outputs: {y: g.z}")})
    with pytest.raises(UserError, match=rf"^{lib}:5:\d+: subsystems\.scaled\.outputs\.y"):
        sim.load(tmp_path / "main.yaml")
    write(tmp_path, {"lib/scaled.yaml": LIB, "main.yaml": MAIN.replace("gain: 3.0", "gian: 3.0")})
    with pytest.raises(UserError, match=r"main\.yaml:6:\d+: blocks\.a\.gian: unknown parameter of subsystem "
                                        r"scaled; did you mean gain\?"):
        sim.load(tmp_path / "main.yaml")


def test_missing_file_cycles_and_bad_libraries_give_one_located_line(tmp_path):
    write(tmp_path, {"main.yaml": MAIN})
    with pytest.raises(UserError, match=r"main\.yaml:3:\d+: include\.0: included file 'lib/scaled\.yaml' not found"):
        sim.load(tmp_path / "main.yaml")
    # a -> b -> a
    write(tmp_path, {"lib/scaled.yaml": "include: [b.yaml]\n" + LIB, "lib/b.yaml": "include: [scaled.yaml]\n"})
    with pytest.raises(UserError, match=r"b\.yaml:1:\d+: include\.0: include cycle: scaled\.yaml -> b\.yaml -> "
                                        r"scaled\.yaml"):
        sim.load(tmp_path / "main.yaml")
    # a file including itself
    write(tmp_path, {"self.yaml": MAIN.replace("lib/scaled.yaml", "self.yaml")})
    with pytest.raises(UserError, match=r"self\.yaml:3:\d+: include\.0: include cycle: self\.yaml -> self\.yaml"):
        sim.load(tmp_path / "self.yaml")
    # a library with blocks in it
    write(tmp_path, {"lib/scaled.yaml": LIB + "blocks: {}\n"})
    with pytest.raises(UserError, match=r"scaled\.yaml:8:1: blocks: unknown key 'blocks' in an included file "
                                        r"\(a library holds include and subsystems only\)"):
        sim.load(tmp_path / "main.yaml")
    # not a list
    write(tmp_path, {"lib/scaled.yaml": LIB, "bad.yaml": MAIN.replace("[lib/scaled.yaml]", "lib/scaled.yaml")})
    with pytest.raises(UserError, match=r"bad\.yaml:3:\d+: include: .*valid list"):
        sim.load(tmp_path / "bad.yaml")


def test_a_subsystem_defined_twice_is_refused_but_a_shared_library_is_not(tmp_path):
    write(tmp_path, {"lib/scaled.yaml": LIB, "lib/other.yaml": LIB,
                     "two.yaml": MAIN.replace("[lib/scaled.yaml]", "[lib/scaled.yaml, lib/other.yaml]")})
    with pytest.raises(UserError, match=r"other\.yaml:2:3: subsystems\.scaled: subsystem scaled is already "
                                        r"defined in .*scaled\.yaml:2:3"):
        sim.load(tmp_path / "two.yaml")
    local = INLINE.replace("name: inc\n", "name: inc\ninclude: [lib/scaled.yaml]\n")
    write(tmp_path, {"local.yaml": local})
    with pytest.raises(UserError, match="subsystem scaled is already defined in .*local.yaml"):
        sim.load(tmp_path / "local.yaml")
    # a diamond: two libraries include the same third one
    write(tmp_path, {"lib/x.yaml": "include: [scaled.yaml]\n", "lib/y.yaml": "include: [scaled.yaml]\n",
                     "diamond.yaml": MAIN.replace("[lib/scaled.yaml]", "[lib/x.yaml, lib/y.yaml]")})
    assert sim.run(sim.load(tmp_path / "diamond.yaml"))["a.y"][-1] == pytest.approx(0.27)


def test_the_saved_configuration_stands_alone(tmp_path):
    write(tmp_path, {"lib/scaled.yaml": LIB, "main.yaml": MAIN})
    d = sim.load(tmp_path / "main.yaml")
    assert "include" not in d.source and "scaled" in d.source["subsystems"]
    again = sim.loader.loads(yaml.safe_dump(d.source), base_dir=tmp_path / "elsewhere")
    np.testing.assert_array_equal(sim.run(again)["a.y"], sim.run(d)["a.y"])


def test_schema_and_cli(tmp_path):
    props = sim.loader.schema()["properties"]
    assert props["include"]["type"] == "array" and "relative" in props["include"]["description"]
    write(tmp_path, {"lib/scaled.yaml": LIB.replace("k: $gain", "k: nope"), "main.yaml": MAIN})
    p = subprocess.run([sys.executable, "-m", "sim.cli", "validate", str(tmp_path / "main.yaml")],
                       capture_output=True, text=True, cwd=Path(__file__).resolve().parent.parent)
    assert p.returncode == 2 and p.stdout == ""
    assert len(p.stderr.strip().splitlines()) == 1 and "scaled.yaml:7:" in p.stderr


def test_set_reaches_an_included_subsystem_like_an_inline_one(tmp_path):
    """``--set subsystems.NAME...`` changes the run's copy of a library's subsystem, exactly as it changes an
    inline one (the reference: the same override on the inline file, a path the loader had before)."""
    write(tmp_path, {"lib/scaled.yaml": LIB, "main.yaml": MAIN})
    sets = ["subsystems.scaled.blocks.g.k=5.0"]
    d = sim.load(tmp_path / "main.yaml", overrides=sets)
    r = sim.run(d)
    ref = sim.run(sim.loader.loads(INLINE, overrides=sets))
    np.testing.assert_array_equal(r["a.y"], ref["a.y"])
    assert r["a.y"][-1] == pytest.approx(5.0 * 10.0 * 0.009)
    assert (tmp_path / "lib/scaled.yaml").read_text() == LIB           # the library file is not touched
    assert sim.run(sim.load(tmp_path / "main.yaml"))["a.y"][-1] == pytest.approx(3.0 * 10.0 * 0.009)
    # the saved configuration carries the changed definition
    again = sim.loader.loads(yaml.safe_dump(d.source), base_dir=tmp_path)
    np.testing.assert_array_equal(sim.run(again)["a.y"], r["a.y"])
    # the whole definition replaced
    whole = ["subsystems.scaled={params: {gain: 1.0}, inputs: {u: g.u}, outputs: {y: g.y}, "
             "blocks: {g: {type: Gain, k: '${-gain}'}}}"]
    assert sim.run(sim.load(tmp_path / "main.yaml", overrides=whole))["a.y"][-1] == pytest.approx(-0.27)
    # a whole inner block replaced (here by another type), with $names of the subsystem
    swap = ["subsystems.scaled.blocks.g={type: Gain, k: '${2*gain}'}"]
    assert sim.run(sim.load(tmp_path / "main.yaml", overrides=swap))["a.y"][-1] == pytest.approx(0.54)


@pytest.mark.parametrize("item, message", [
    ("subsystems.scaledd.blocks.g.k=1", "--set subsystems.scaledd.blocks.g.k: no subsystem 'scaledd' in the file "
                                        "or its included libraries; did you mean scaled?"),
    ("subsystems.scaled.blocks.h.k=1", "--set subsystems.scaled.blocks.h.k: no key 'h' under "
                                       "subsystems.scaled.blocks"),
    ("subsystems.scaled.blockz=1", "--set subsystems.scaled.blockz: unknown key; did you mean blocks?"),
    ("subsystems.scaled.blocks.g.kk=1", "--set subsystems.scaled.blocks.g.kk: unknown parameter of Gain"),
    ("subsystems.scaled.blocks.g.k=abc", "--set subsystems.scaled.blocks.g.k"),
    ("subsystems..x=1", "has an empty part"),
    ("subsystems.scaled=3", "--set subsystems.scaled: a subsystem is a mapping with blocks"),
    ("subsystems.scaled={inputs: {u: g.u}}", "--set subsystems.scaled: missing required key 'blocks'"),
])
def test_set_errors_in_an_included_subsystem_name_the_option(tmp_path, item, message):
    write(tmp_path, {"lib/scaled.yaml": LIB, "main.yaml": MAIN})
    with pytest.raises(UserError) as e:
        sim.run(sim.load(tmp_path / "main.yaml", overrides=[item]))
    assert message in str(e.value) and "\n" not in str(e.value)


# ---------------------------------------------------------------------- extends: variants of a diagram
def test_a_variant_states_only_what_differs(tmp_path):
    write(tmp_path, {"lib/scaled.yaml": LIB, "main.yaml": MAIN,
                     "fast.yaml": "extends: main.yaml\nname: fast\nblocks:\n  a: {gain: 5.0}\n  src: {slope: 20.0}\n",
                     "twice.yaml": "extends: fast.yaml\nduration: 0.02\n"})
    r = sim.run(sim.load(tmp_path / "fast.yaml"))
    assert r["a.y"][-1] == pytest.approx(5.0 * 20.0 * 0.009)
    d = sim.load(tmp_path / "twice.yaml")
    assert d.title == "fast" and d.duration == 0.02 and "extends" not in d.source
    assert sim.run(d)["a.y"][-1] == pytest.approx(5.0 * 20.0 * 0.019)
    # --set still works on the merged file
    assert sim.run(sim.load(tmp_path / "fast.yaml", overrides=["blocks.a.gain=1"]))["a.y"][-1] == \
        pytest.approx(20.0 * 0.009)


def test_variant_errors_are_located_in_the_file_that_wrote_the_key(tmp_path):
    write(tmp_path, {"lib/scaled.yaml": LIB, "main.yaml": MAIN,
                     "bad.yaml": "extends: main.yaml\nblocks:\n  a: {gian: 5.0}\n"})
    with pytest.raises(UserError, match=r"bad\.yaml:3:\d+: blocks\.a\.gian: unknown parameter"):
        sim.load(tmp_path / "bad.yaml")
    write(tmp_path, {"main2.yaml": MAIN.replace("slope: 10.0", "slope: ten"),
                     "v.yaml": "extends: main2.yaml\nname: v\n"})
    with pytest.raises(UserError, match=r"main2\.yaml:5:\d+: blocks\.src\.slope"):
        sim.load(tmp_path / "v.yaml")
    write(tmp_path, {"c1.yaml": "extends: c2.yaml\n", "c2.yaml": "extends: c1.yaml\n"})
    with pytest.raises(UserError, match=r"c2\.yaml:1:\d+: extends: extends cycle: c1\.yaml -> c2\.yaml -> c1\.yaml"):
        sim.load(tmp_path / "c1.yaml")
    write(tmp_path, {"sub/v.yaml": "extends: ../main.yaml\n"})
    with pytest.raises(UserError, match=r"v\.yaml:1:\d+: extends: a variant must sit in the folder"):
        sim.load(tmp_path / "sub" / "v.yaml")
    write(tmp_path, {"nope.yaml": "extends: gone.yaml\n"})
    with pytest.raises(UserError, match=r"nope\.yaml:1:\d+: extends: extended file 'gone\.yaml' not found"):
        sim.load(tmp_path / "nope.yaml")


def test_compose_names_the_file_defining_each_subsystem(tmp_path):
    """sim.loader.compose: the merged file and, per subsystem, the Source of the file that defines it."""
    write(tmp_path, {"lib/scaled.yaml": LIB, "main.yaml": MAIN,
                     "variant.yaml": "extends: main.yaml\nduration: 0.02\n"})
    top, defined = sim.loader.compose(tmp_path / "variant.yaml")
    assert top.data["duration"] == 0.02 and top.data["include"] == ["lib/scaled.yaml"]
    assert top.where(("duration",)).startswith(str(tmp_path / "variant.yaml"))
    assert top.where(("blocks", "a")).startswith(str(tmp_path / "main.yaml"))
    assert set(defined) == {"scaled"} and defined["scaled"].path == str(tmp_path / "lib" / "scaled.yaml")
    assert defined["scaled"].where(("subsystems", "scaled", "blocks", "g")).endswith(
        "scaled.yaml:7:7: subsystems.scaled.blocks.g")
