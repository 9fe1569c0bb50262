"""Whatever a diagram file holds, loading it either builds a diagram or raises one located UserError."""

import copy
import random
import re
import shutil
import time
import tracemalloc
import warnings
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

import sim
from sim.errors import UserError
from sim.loader import loads, read_yaml
from sim.loader.yamlsource import MAX_FILE_BYTES

scalars = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from(["", "$kp", "${1/0}", "a.y -> b.u", "g.y -> s.u1", "src.y", "Gain", "PID",
                                     "LTI", "Constant", "-", "->", "$", "${", "x.y.z"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(st.sampled_from(
                                                           ["type", "k", "value", "period", "offset", "sys",
                                                            "tf", "blocks", "wires", "u", "y", "signs"]),
                                                           inner, max_size=3)), max_leaves=8)
block = st.fixed_dictionaries({"type": st.sampled_from(["Gain", "Constant", "Sum", "LTI", "PID", "Nope", "sub"])},
                              optional={"k": values, "value": values, "signs": values, "sys": values,
                                        "period": values, "kp": values})
files = st.fixed_dictionaries(
    {"duration": st.one_of(st.just(0.01), scalars)},
    optional={"dt": st.one_of(st.just(0.001), scalars), "params": st.dictionaries(st.sampled_from(["kp", "x"]),
                                                                               values, max_size=2),
              "blocks": st.dictionaries(st.sampled_from(["g", "s", "src", "1", "a b"]), st.one_of(block, values),
                                        max_size=3),
              "wires": st.one_of(st.lists(st.sampled_from(["src.y -> g.u", "g.y -> s.u1", "s.y -> g.u", "x -> y",
                                                           "src.y -> src.y"]), max_size=3), values),
              "log": values, "subsystems": st.one_of(values, st.just({"sub": {"blocks": {"g": {"type": "Gain"}},
                                                                                "inputs": {"u": "g.u"},
                                                                                "outputs": {"y": "g.y"}}})),
              "seed": scalars, "ensemble": scalars})


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(files)
def test_loading_never_raises_anything_but_a_user_error(data):
    text = yaml.safe_dump(data)
    try:
        loads(text, name="f.yaml")
    except UserError as e:
        assert "\n" not in str(e) and str(e)


valid_header = st.fixed_dictionaries(
    {"duration": st.just(0.01), "blocks": st.dictionaries(st.sampled_from(["g", "s", "src"]), block, min_size=1,
                                                         max_size=3)},
    optional={"params": st.dictionaries(st.sampled_from(["kp", "x"]), values, max_size=2),
              "wires": st.lists(st.sampled_from(["src.y -> g.u", "g.y -> s.u1", "s.y -> g.u", "x -> y",
                                                 "src.y -> src.y", "g.y -> s.u2", "src.y -> s.u1"]), max_size=4),
              "subsystems": st.just({"sub": {"blocks": {"g": {"type": "Gain"}}, "inputs": {"u": "g.u"},
                                             "outputs": {"y": "g.y"}}}),
              "log": st.lists(st.sampled_from(["*", "g.*", "nope", "s.y"]), max_size=2)})


@settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(valid_header)
def test_blocks_and_wires_never_raise_anything_but_a_user_error(data):
    import sim
    try:
        d = loads(yaml.safe_dump(data), name="f.yaml")
    except UserError as e:
        assert "\n" not in str(e) and str(e)
        return
    try:
        sim.run(d)
    except UserError as e:      # e.g. a NaN parameter reaching a signal
        assert "\n" not in str(e)


# ---------------------------------------------------------------------- resource bombs and malformed files
# Each class of hostile file must give one located UserError, fast, in bounded memory. The generators below are
# shared with bench/fuzz.py (10,000 files).

BASE = "duration: 0.01\nblocks:\n  c: {type: Constant, value: 1.0}\n  g: {type: Gain, k: 2.0}\nwires: [c.y -> g.u]\n"
LOCATED = re.compile(r"^(f\.yaml:\d+:\d+|--set [\w.]+)(: |$)")


def with_k(value: str) -> str:
    """BASE with the gain's k written as ``value`` (YAML text)."""
    return BASE.replace("k: 2.0", f"k: {value}")


def nested_lists(depth: int) -> str:
    return "duration: 0.01\nblocks:\n  c: {type: Constant, value: " + "[" * depth + "]" * depth + "}\n"


def nested_mappings(depth: int) -> str:
    return "duration: 0.01\nblocks:\n  c:\n" + "".join("  " * (i + 2) + f"k{i}:\n" for i in range(depth))


def alias_bomb(levels: int, fanout: int) -> str:
    lines = ["duration: 0.01", "x-a0: &a0 [" + ", ".join(["1"] * fanout) + "]"]
    lines += [f"x-a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * fanout) + "]" for i in range(1, levels)]
    return "\n".join(lines) + "\n" + BASE.split("\n", 1)[1]


def reference_bomb(levels: int, fanout: int) -> str:
    lines = ["duration: 0.01", "params:", "  p0: [" + ", ".join(["1"] * fanout) + "]"]
    lines += [f"  p{i}: [" + ", ".join([f"$p{i - 1}"] * fanout) + "]" for i in range(1, levels)]
    return "\n".join(lines) + "\n" + BASE.split("\n", 1)[1]


def subsystem_bomb(levels: int, fanout: int) -> str:
    subs = ["subsystems:", "  s0:", "    blocks: {g: {type: Gain}}", "    inputs: {u: g.u}"]
    for i in range(1, levels):
        inner = ", ".join(f"b{j}: {{type: s{i - 1}}}" for j in range(fanout))
        subs += [f"  s{i}:", f"    blocks: {{{inner}}}", "    inputs: {u: [" +
                 ", ".join(f"b{j}.u" for j in range(fanout)) + "]}"]
    return ("duration: 0.01\n" + "\n".join(subs) + "\nblocks:\n  c: {type: Constant}\n"
            f"  top: {{type: s{levels - 1}}}\nwires: [c.y -> top.u]\n")


def chain_of_subsystems(depth: int) -> str:
    """Subsystem s_i holds one instance of s_{i-1}: ``depth`` levels of nesting."""
    subs = ["subsystems:", "  s0: {blocks: {g: {type: Gain}}, inputs: {u: g.u}, outputs: {y: g.y}}"]
    subs += [f"  s{i}: {{blocks: {{b: {{type: s{i - 1}}}}}, inputs: {{u: b.u}}, outputs: {{y: b.y}}}}"
             for i in range(1, depth)]
    return ("duration: 0.01\n" + "\n".join(subs) + "\nblocks:\n  c: {type: Constant}\n"
            f"  top: {{type: s{depth - 1}}}\nwires: [c.y -> top.u]\n")


def feedthrough_chain(n_tens: int, n_hundreds: int, closed: bool = False) -> str:
    """A chain of 10 * 10 * n_hundreds... Gains built from subsystems: ten = 10 Gains, hundred = 10 tens."""
    def chain(kind, n):
        blocks = ", ".join(f"b{i}: {{type: {kind}}}" for i in range(n))
        wires = ", ".join(f"b{i}.y -> b{i + 1}.u" for i in range(n - 1))
        return f"{{blocks: {{{blocks}}}, wires: [{wires}], inputs: {{u: b0.u}}, outputs: {{y: b{n - 1}.y}}}}"
    top_blocks = "\n".join(f"  h{i}: {{type: hundred}}" for i in range(n_hundreds))
    top_wires = "\n".join(f"  - h{i}.y -> h{i + 1}.u" for i in range(n_hundreds - 1))
    sums = ("  s: {type: Sum}\n", f"  - c.y -> s.u1\n  - h{n_hundreds - 1}.y -> s.u2\n  - s.y -> h0.u\n") if closed \
        else ("", "  - c.y -> h0.u\n")
    return (f"duration: 0.003\nlog: [h{n_hundreds - 1}.y]\nsubsystems:\n  ten: {chain('Gain', 10)}\n"
            f"  hundred: {chain('ten', n_tens)}\nblocks:\n  c: {{type: Constant, value: 1.0}}\n{sums[0]}{top_blocks}\n"
            f"wires:\n{sums[1]}{top_wires}\n")


HOSTILE = {
    # name: (file text, --set overrides, what the message says)
    "power tower": (with_k("'${10**10**10}'"), None, "exceeds 2**63"),
    "integer power 10**400": (with_k("'${10**400}'"), None, "exceeds 2**63"),
    "401-digit integer": (with_k("1" * 401), None, "more than 18 digits"),
    "5000-digit integer": (with_k("9" * 5000), None, "more than 18 digits"),
    "401-digit integer via --set": (BASE, ["blocks.g.k=" + "1" * 401], "more than 18 digits"),
    "power via --set": (BASE, ["blocks.g.k=${10**400}"], "exceeds 2**63"),
    "float power overflow": (with_k("'${10.0**400}'"), None, "beyond the range of floats"),
    "complex power": (with_k("'${(-8)**0.5}'"), None, "not a real number"),
    "list times a big number": ("duration: 0.01\nparams: {l: [1, 2]}\n" + BASE.split("\n", 1)[1].replace(
        "k: 2.0", "k: '${l*10**17}'"), None, "not a number"),
    "long expression": (with_k("'${" + "+".join(["1"] * 400) + "}'"), None, "at most 500"),
    "ensemble 1e9": (BASE.replace("duration: 0.01", "duration: 0.01\nensemble: 1000000000"), None,
                     "less than or equal to 1000000"),
    "ensemble 1e9 via --set": (BASE, ["ensemble=1000000000"], "less than or equal to 1000000"),
    "10,000 nested lists": (nested_lists(10_000), None, "nest more than 64 levels"),
    "200 nested mappings": (nested_mappings(200), None, "nest more than 64 levels"),
    "nested lists via --set": (BASE, ["blocks.g.k=" + "[" * 5000 + "]" * 5000], "nest more than 64 levels"),
    "billion laughs (aliases)": (alias_bomb(9, 10), None, "more than 100,000 values"),
    "billion laughs ($references)": (reference_bomb(9, 10), None, "more than 100,000 values"),
    "subsystem bomb": (subsystem_bomb(7, 12), None, "expands to"),
    "subsystems nested 40 deep": (chain_of_subsystems(40), None, "nest more than 32 deep"),
    "python tag on a list": (BASE.replace("value: 1.0", "value: !!python/object/apply:os.system [1.0]"), None,
                             "tag !!python/object/apply:os.system is not allowed"),
    "python tag on a mapping": (BASE.replace("g: {type", "g: !!python/object:os.system {type"), None,
                                "is not allowed"),
    "custom tag on a scalar": (with_k("!units 2.0"), None, "tag !units is not allowed"),
    "binary tag": (with_k("!!binary aGVsbG8="), None, "tag !!binary is not allowed"),
    "set tag": (with_k("!!set {a: null}"), None, "tag !!set is not allowed"),
    "tag via --set": (BASE, ["blocks.g.k=!!python/name:os.system"], "is not allowed"),
    "merge of a scalar": (BASE.replace("g: {type: Gain, k: 2.0}", "g: {<<: 3, type: Gain}"), None,
                          "'<<' merges a mapping"),
    "offset >= period": (BASE.replace("k: 2.0}", "k: 2.0, period: 2, offset: 2}"), None, "offset must be < period"),
    "duration shorter than a step": (BASE.replace("duration: 0.01", "duration: 0.0001"), None,
                                     "shorter than one step"),
    "duration .inf": (BASE.replace("duration: 0.01", "duration: .inf"), None, "finite number"),
    "absurd tick count": (BASE.replace("duration: 0.01", "duration: 1.0e12"), None, "at most 1,000,000,000"),
    "member outside the ensemble": (BASE.replace("duration: 0.01", "duration: 0.01\nensemble: 2\nmembers: [3]"),
                                    None, "member 3 is outside the ensemble of 2"),
}


def load_bounded(text: str, overrides=None):
    """(error or None, seconds, peak MiB) of loading ``text`` as f.yaml."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        loads(text, overrides, name="f.yaml")
        err = None
    except UserError as e:
        err = e
    finally:
        seconds = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    return err, seconds, peak


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_file_gives_one_located_line_fast_in_bounded_memory(case):
    text, overrides, expect = HOSTILE[case]
    err, seconds, peak = load_bounded(text, overrides)
    assert err is not None, f"{case}: loaded"
    msg = str(err)
    assert "\n" not in msg and expect in msg, msg
    assert LOCATED.match(msg), f"not located: {msg}"
    assert seconds < 5 and peak < 300, (case, seconds, peak)


def test_file_over_the_size_cap_is_refused_unread(tmp_path):
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:          # a sparse 50 MB file: refused by its size, never read
        f.truncate(50 * 2**20)
    t0 = time.perf_counter()
    with pytest.raises(UserError, match=r"big\.yaml: the file has 52,428,800 bytes; diagram files are limited to "
                                        r"256 KiB"):
        read_yaml(big)
    assert time.perf_counter() - t0 < 0.5
    with pytest.raises(UserError, match="limited to 256 KiB"):
        loads("#" * (MAX_FILE_BYTES + 1), name="f.yaml")


def test_ensemble_bomb_from_python_is_refused_before_any_allocation():
    d = loads(BASE, name="f.yaml")
    with pytest.raises(UserError, match="ensemble must be between 1 and 1,000,000, got 1000000000"):
        sim.run(d, ensemble=1_000_000_000)


def test_out_of_memory_while_allocating_is_one_line(monkeypatch):
    import sim.engine

    def no_memory(*args):
        raise MemoryError
    monkeypatch.setattr(sim.engine, "_log_buffers", no_memory)
    with pytest.raises(UserError, match="not enough memory for 3 members over 10 ticks"):
        sim.run(loads(BASE, name="f.yaml"), ensemble=3)


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(
    st.integers(65, 100_000).map(nested_lists),
    st.integers(65, 300).map(nested_mappings),
    st.tuples(st.integers(6, 12), st.integers(8, 12)).map(lambda a: alias_bomb(*a)),
    st.tuples(st.integers(6, 12), st.integers(8, 12)).map(lambda a: reference_bomb(*a)),
    st.tuples(st.integers(6, 8), st.integers(12, 20)).map(lambda a: subsystem_bomb(*a)),
    st.integers(33, 80).map(chain_of_subsystems),
    st.tuples(st.integers(2, 99), st.integers(20, 9999)).map(lambda a: with_k(f"'${{{a[0]}**{a[1]}**{a[1]}}}'")),
    st.integers(19, 6000).map(lambda n: with_k("7" * n)),
    st.sampled_from(["!!python/object/apply:os.system", "!!python/name:os.system", "!foo", "!!binary",
                     "!!omap", "!!pairs", "!!set", "!!timestamp", "!<tag:example.com,2000:x>"]).map(
        lambda tag: with_k(f"{tag} [1]")),
))
def test_generated_hostile_files_give_one_located_line(text):
    err, seconds, peak = load_bounded(text)
    assert err is not None and "\n" not in str(err) and LOCATED.match(str(err)), err
    assert seconds < 5 and peak < 300, (seconds, peak)


# ---------------------------------------------------------------------- YAML 1.2, one reader for files and --set
@pytest.mark.parametrize("text, value", [
    ("1e-4", 1e-4), ("1.0e+3", 1000.0), ("-2E2", -200.0), (".5", 0.5), ("010", 10), ("0o17", 15), ("0x1f", 31),
    ("-7", -7), (".inf", float("inf")), ("-.Inf", float("-inf")), ("true", True), ("False", False), ("~", None),
    ("null", None), ("yes", "yes"), ("on", "on"), ("1_000", "1_000"), ("2024-01-01", "2024-01-01"),
    ("1:30", "1:30"), ("'1e-4'", "1e-4"), ("[1, 2.5, x]", [1, 2.5, "x"]), ("{a: 1}", {"a": 1}),
])
def test_files_and_set_read_values_the_same_yaml_1_2_way(text, value):
    from sim.loader import parse_yaml
    from sim.loader.yamlsource import parse_value
    from_file = parse_yaml(f"v: {text}\n", "f.yaml").data["v"]
    from_set = parse_value(text, "--set v")
    for got in (from_file, from_set):
        assert got == value and type(got) is type(value), (text, got)


def test_set_dt_in_exponent_form_is_a_float():
    d = loads(BASE, ["dt=1e-4", "duration=1e-2"], name="f.yaml")
    assert d.dt == 1e-4 and sim.run(d).t.shape == (100,)


# ---------------------------------------------------------------------- merge keys
def test_merge_keys_share_settings_and_explicit_keys_win():
    text = ("duration: 0.01\nx-gains:\n  - &two {type: Gain, k: 2.0}\n  - &three {type: Gain, k: 3.0}\n"
            "blocks:\n  c: {type: Constant, value: 1.0}\n  a: {<<: *two}\n  b: {<<: *two, k: 5.0}\n"
            "  e: {<<: [*three, *two]}\nwires: [c.y -> a.u, c.y -> b.u, c.y -> e.u]\n")
    r = sim.run(loads(text, name="f.yaml"))
    assert (r["a.y"][-1], r["b.y"][-1], r["e.y"][-1]) == (2.0, 5.0, 3.0)   # earlier merged mappings win


def test_error_in_a_merged_key_points_at_the_anchor_line():
    text = ("duration: 0.01\nx-pid: &pid {type: Gain, kk: 2.0}\n"
            "blocks:\n  c: {type: Constant, value: 1.0}\n  g: {<<: *pid}\nwires: [c.y -> g.u]\n")
    with pytest.raises(UserError, match=r"^f\.yaml:2:26: blocks\.g\.kk: unknown parameter of Gain"):
        loads(text, name="f.yaml")


def test_extension_keys_are_ignored_and_not_saved():
    d = loads("x-note: anything\n" + BASE, name="f.yaml")
    assert "x-note" not in d.source


# ---------------------------------------------------------------------- long chains: no recursion anywhere
def test_a_3000_block_feedthrough_chain_validates_and_runs():
    d = loads(feedthrough_chain(10, 30), name="f.yaml")      # 3000 Gains in one feedthrough chain
    flat = d.flatten()
    assert len(flat.blocks) == 3001
    order = flat.schedule()
    assert order.index("h0.b0.b0") < order.index("h29.b9.b9")
    r = sim.run(d)
    assert r["h29.y"].tolist() == [1.0, 1.0, 1.0]


def test_closing_a_3000_block_chain_is_an_algebraic_loop_in_one_line():
    with pytest.raises(UserError, match=r"algebraic loop: .* \(\d+ more ports\) \.\.\.") as e:
        loads(feedthrough_chain(10, 30, closed=True), name="f.yaml")
    assert "\n" not in str(e.value) and len(str(e.value)) < 1000


# ---------------------------------------------------------------------- real diagrams, mutated
# Generators shared with bench/fuzz.py: each takes a random.Random and returns what to load. They start from the
# shipped diagrams (diagrams/*.yaml), so the mutations reach the paths real files take: subsystems from
# lib/grasp.yaml, variants through extends:, model files, checks and plot.

DIAGRAMS = Path(__file__).resolve().parent.parent / "diagrams"

#: values that replace a scalar: out-of-range numbers, other types, references, text
ODD_VALUES = [1e308, -1e308, 1e-308, -1e-308, 0, 0.0, -1, 1e18, 2**62, float("nan"), float("inf"), float("-inf"),
              True, None, "", "x", "$", "${", "$nope", "${1/0}", "${1e308*10}", [], [1.0], [[1.0]], {}, {"a": 1}]
#: strings that replace a string or a key: control characters, escapes, paths, YAML syntax, format strings,
#: Unicode that renders oddly, references
HOSTILE_STRINGS = ["\x00", "a\x00b", "\n", "a\nb", "\r\n", "\t", "\x1b[31mred\x1b[0m", "\x7f", "\x85", "\u2028",
                   "\u202eevil", "e\u0301", "\U0001d518", "\ufeff", " ", "", ".", "..", "/", "../../../../etc/passwd",
                   "/dev/null", "models/finger1.npz", "nope.npz", "C:\\x\\y", "{0}", "%s%n", "{}", "[]", "- a",
                   "a: b", "#", "&a", "*a", "!!python/object:os.system", "<<", "$", "$$", "${", "${}", "$kp",
                   "${__import__('os')}", "${kp.real}", "-> ->", "a.b.c.d", "*", "?", "[a-", "x" * 5000,
                   "blocks", "type", "__class__", "NaN", "1e999", "-0", "true", "null", "~"]
#: the shipped diagrams that the generators start from, and the variants among them (files with extends:)
SHIPPED = ["pid_step.yaml", "finger_bend.yaml", "finger_touch.yaml", "force_touch.yaml", "squeeze_lift.yaml",
           "stable_grasp.yaml"]
VARIANTS = ["grasp_push.yaml", "grasp_prelock.yaml", "grasp_postlock.yaml", "grasp_mixed.yaml"]


def shipped_data(name: str) -> dict:
    return read_yaml(DIAGRAMS / name).data


def _nodes(data, path=()):
    """(key path, value) of every node below ``data`` (iteratively: no recursion on a deep value)."""
    out, todo = [], [(path, data)]
    while todo:
        p, v = todo.pop()
        out.append((p, v))
        if isinstance(v, dict):
            todo.extend((p + (k,), x) for k, x in v.items())
        elif isinstance(v, list):
            todo.extend((p + (i,), x) for i, x in enumerate(v))
    return out


def _get(data, path):
    for k in path:
        data = data[k]
    return data


def _set(data, path, value):
    _get(data, path[:-1])[path[-1]] = value


def structural_mutation(rng: random.Random, data: dict) -> dict:
    """``data`` (a diagram's data) with 1 to 4 structural edits: a key deleted, renamed or moved, a block renamed,
    duplicated or given another type, wires dropped, duplicated or rerouted, a node replaced by another node of the
    file, wrapped in a list, or by an odd value."""
    from sim import registry
    data = copy.deepcopy(data)
    types = sorted(registry.block_types())
    for _ in range(rng.randint(1, 4)):
        nodes = _nodes(data)
        path, value = rng.choice(nodes[1:]) if len(nodes) > 1 else ((), data)
        op = rng.randrange(10)
        blocks = data.get("blocks") if isinstance(data.get("blocks"), dict) else None
        wires = data.get("wires") if isinstance(data.get("wires"), list) else None
        if op == 0 and path:                                     # delete a key or a list item
            del _get(data, path[:-1])[path[-1]]
        elif op == 1 and path and isinstance(_get(data, path[:-1]), dict):     # rename a key
            parent = _get(data, path[:-1])
            parent[rng.choice([str(path[-1]) + "x", str(path[-1]).upper(), "", "1", "x-" + str(path[-1])])] = \
                parent.pop(path[-1])
        elif op == 2 and blocks:                                 # rename, duplicate or retype a block
            name = rng.choice(list(blocks))
            what = rng.randrange(3)
            if what == 0:
                blocks[name + "2"] = blocks.pop(name)
            elif what == 1:
                blocks[name + "_copy"] = copy.deepcopy(blocks[name])
            elif isinstance(blocks[name], dict):
                blocks[name]["type"] = rng.choice(types + ["fingertip_controller", "angle_controller", {}, [],
                                                           None, 1, "$type"])
        elif op == 3 and wires:                                  # drop, duplicate, reverse or reroute wires
            i = rng.randrange(len(wires))
            what = rng.randrange(4)
            if what == 0:
                wires.pop(i)
            elif what == 1:
                wires.append(wires[i])
            elif what == 2 and isinstance(wires[i], str) and "->" in wires[i]:
                a, _, b = wires[i].partition("->")
                wires[i] = f"{b.strip()} -> {a.strip()}"
            else:
                ends = [w.partition("->")[2].strip() for w in wires if isinstance(w, str)]
                wires[i] = f"{rng.choice(ends or ['x.y'])} -> {rng.choice(ends or ['x.u'])}"
        elif op == 4 and path:                                   # replace by another node of the file
            other = rng.choice(nodes)[1]
            _set(data, path, copy.deepcopy(other) if other is not data else {})
        elif op == 5 and path:                                   # wrap in a list or a mapping
            _set(data, path, [value] if rng.random() < 0.5 else {"value": value})
        elif op == 6 and isinstance(value, dict):               # an unknown key
            value[rng.choice(["kpp", "tpye", "period", "offset", "params", "blocks", "x-a", "0"])] = \
                rng.choice(ODD_VALUES)
        elif op == 7 and blocks and len(blocks) > 1:            # move a parameter to another block
            a, b = rng.sample(list(blocks), 2)
            if isinstance(blocks[a], dict) and isinstance(blocks[b], dict):
                keys = [k for k in blocks[a] if k != "type"]
                if keys:
                    k = rng.choice(keys)
                    blocks[b][k] = blocks[a].pop(k)
        elif op == 8:                                            # a top-level section removed or emptied
            key = rng.choice(["params", "wires", "log", "checks", "plot", "include", "subsystems", "blocks", "dt"])
            if key in data:
                data[key] = rng.choice([None, {}, []]) if rng.random() < 0.5 else data.pop(key) and None
                if data.get(key) is None:
                    data.pop(key, None)
        elif path:                                               # an odd value
            _set(data, path, copy.deepcopy(rng.choice(ODD_VALUES)))
    return data


def hostile_string_mutation(rng: random.Random, data: dict) -> dict:
    """``data`` with 1 to 3 strings, keys or numbers replaced by hostile strings (:data:`HOSTILE_STRINGS`)."""
    data = copy.deepcopy(data)
    for _ in range(rng.randint(1, 3)):
        nodes = [(p, v) for p, v in _nodes(data) if p]
        strings = [(p, v) for p, v in nodes if isinstance(v, str)]
        path, _ = rng.choice(strings if strings and rng.random() < 0.7 else nodes)
        s = rng.choice(HOSTILE_STRINGS)
        if rng.random() < 0.3 and isinstance(_get(data, path[:-1]), dict):       # as a key
            parent = _get(data, path[:-1])
            parent[s] = parent.pop(path[-1])
        else:
            old = _get(data, path)
            _set(data, path, (old[:rng.randint(0, len(old))] + s if rng.random() < 0.5 else s)
                 if isinstance(old, str) else s)
    return data


def dump(data) -> str:
    return yaml.safe_dump(data, allow_unicode=True, sort_keys=False, width=10**6)


def copy_of_diagrams(folder: Path) -> Path:
    """The shipped diagrams, their library and models copied into ``folder`` (mutated there, never in place)."""
    target = folder / "diagrams"
    if not target.exists():
        shutil.copytree(DIAGRAMS, target)
    return target


def composed_mutation(rng: random.Random) -> tuple[str, str, object, list | None]:
    """A value mutation where composition reaches it: (file to change, file to load, the mutated data of the
    first, --set overrides). Inside the base a variant extends (stable_grasp.yaml under grasp_*.yaml), inside
    the library's subsystem definitions (lib/grasp.yaml), inside a variant's own edits, or through
    ``--set subsystems.NAME.blocks...`` into an included definition."""
    kind = rng.randrange(4)
    variant = rng.choice(VARIANTS)
    if kind == 0:
        target, load_name = "stable_grasp.yaml", variant
    elif kind == 1:
        target, load_name = "lib/grasp.yaml", rng.choice(VARIANTS + ["stable_grasp.yaml", "squeeze_lift.yaml"])
    else:
        target, load_name = variant, variant
    data = shipped_data(target)
    if kind == 3:                                # --set into a library definition, the files left as they are
        lib = shipped_data("lib/grasp.yaml")["subsystems"]
        name = rng.choice(list(lib))
        leaves = [p for p, v in _nodes(lib[name]["blocks"]) if p and not isinstance(v, (dict, list))]
        path = rng.choice(leaves)
        value = rng.choice([v for v in ODD_VALUES if not isinstance(v, (dict, list))] + ["1e308", "[1, 2]"])
        text = "null" if value is None else str(value).lower() if isinstance(value, bool) else \
            (".nan" if value != value else ".inf" if value == float("inf") else "-.inf" if value == float("-inf")
             else repr(value) if isinstance(value, str) else str(value))
        key = ".".join(["subsystems", name, "blocks"] + [str(p) for p in path])
        return target, load_name, None, [f"{key}={text}"]
    leaves = [(p, v) for p, v in _nodes(data) if p and p[0] in ("params", "blocks", "subsystems") and
              not isinstance(v, (dict, list))]
    for _ in range(rng.randint(1, 2)):
        path, _ = rng.choice(leaves)
        _set(data, path, copy.deepcopy(rng.choice(ODD_VALUES + HOSTILE_STRINGS[:12])))
    return target, load_name, data, None


def run_briefly(d):
    """A few ticks: the run must start cleanly."""
    return sim.run(d, duration=min(d.duration, 20 * d.dt))


def loads_and_runs_or_one_located_line(text: str, overrides=None, base_dir=DIAGRAMS, name="f.yaml",
                                       load=None) -> str:
    """'ok', or 'error' for one UserError in one non-empty line; anything else raises. No warning may reach the
    user either: every warning during the load and the short run fails."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            d = load() if load is not None else loads(text, overrides, name=name, base_dir=base_dir)
            run_briefly(d)
            outcome = "ok"
        except UserError as e:
            msg = str(e)
            assert msg and "\n" not in msg and "\r" not in msg and "\x00" not in msg, repr(msg)
            outcome = "error"
    assert not caught, [f"{w.category.__name__}: {w.message} ({w.filename}:{w.lineno})" for w in caught]
    return outcome


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(SHIPPED), st.integers(0, 2**32 - 1))
def test_structural_mutations_of_real_diagrams_load_and_run_or_give_one_line(name, seed):
    data = structural_mutation(random.Random(seed), shipped_data(name))
    loads_and_runs_or_one_located_line(dump(data))


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(SHIPPED), st.integers(0, 2**32 - 1))
def test_hostile_strings_in_real_diagrams_give_one_line(name, seed):
    data = hostile_string_mutation(random.Random(seed), shipped_data(name))
    loads_and_runs_or_one_located_line(dump(data))


@pytest.fixture(scope="module")
def diagrams_copy(tmp_path_factory):
    return copy_of_diagrams(tmp_path_factory.mktemp("fuzz"))


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1))
def test_value_mutations_inside_extends_include_and_subsystems_give_one_line(diagrams_copy, seed):
    target, load_name, data, overrides = composed_mutation(random.Random(seed))
    path = diagrams_copy / target
    original = path.read_text()
    try:
        if data is not None:
            path.write_text(dump(data))
        loads_and_runs_or_one_located_line("", load=lambda: sim.load(diagrams_copy / load_name,
                                                                     overrides=overrides))
    finally:
        path.write_text(original)
