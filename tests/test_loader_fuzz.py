"""Whatever a diagram file holds, loading it either builds a diagram or raises one located UserError."""

import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from sim.errors import UserError
from sim.loader import loads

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
import re
import time
import tracemalloc

import pytest

import sim
from sim.loader import read_yaml
from sim.loader.yamlsource import MAX_FILE_BYTES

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
    return ("duration: 0.01\n" + "\n".join(subs) + f"\nblocks:\n  c: {{type: Constant}}\n  top: {{type: s{depth - 1}}}\n"
            "wires: [c.y -> top.u]\n")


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
