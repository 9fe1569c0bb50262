"""The block contract, checked for every registered built-in block type (in the style of scikit-learn's
``check_estimator``): each check is parametrized by type name, so a new block in ``blocks/`` is checked without
writing a test for it.

- it constructs with its defaults, or with the documented minimal parameters of ``REQUIRED``;
- every port has a type (``Port.describe()``) and shows in ``graspsim blocks NAME`` (``describe_block``), and every
  constructor parameter is documented in the class docstring's ``Parameters`` section and listed there too;
- every float parameter set to NaN and to inf is refused at construction with a :class:`sim.errors.UserError`
  naming the block type and the parameter (``INF_MEANINGFUL`` lists the parameters where inf is a value), and so
  is a NaN or inf inside a list parameter or among the documented keys of a dict parameter;
- for a block written to the compiled contract, member k of an ensemble equals member k run alone, bit for bit,
  with its defaults and in the configurations of ``VARIANTS`` (interpreted backend: the compiled one gives the
  same bits, see test_compiled.py, and costs compile time).

Known contract violations in block files are marked ``xfail(strict=True)`` in ``KNOWN_BUGS`` below: fixing one turns
its mark into a failure, to be removed with the fix.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import sim
from sim.block import Block
from sim.commands import describe_block
from sim.diagram import Diagram
from sim.errors import UserError
from sim.registry import block_types

ROOT = Path(__file__).resolve().parent.parent
MODEL = str(ROOT / "diagrams" / "models" / "finger1.npz")

#: built-in block types only: plugins from other installed packages follow their own rules
LIBRARY = {name: cls for name, cls in sorted(block_types().items()) if cls.__module__.split(".")[0] == "blocks"}

#: the documented minimal parameters of the types that have no default for one of them
REQUIRED = {
    "ContactDetector": {"model": MODEL},                 # a fitted contact model (graspsim learn-contact)
    "LTI": {"sys": {"tf": [[1.0], [0.1, 1.0]]}},         # the system is required
    "TransportDelay": {"delay": 0.003},                  # exactly one of delay_samples and delay
}

#: float parameters where an infinity is a documented, meaningful value (not refused): (type, parameter) -> reason
INF_MEANINGFUL = {
    ("DiscreteIntegrator", "lower"): "default -inf: no lower limit",
    ("DiscreteIntegrator", "upper"): "default inf: no upper limit",
    ("PID", "lower"): "default -inf: no lower output limit",
    ("PID", "upper"): "default inf: no upper output limit",
    ("PID", "N"): "documented 'None or inf: no filter'",
    ("RateLimiter", "rising"): "documented 'may be inf' (no limit on the rate of increase)",
    ("RateLimiter", "falling"): "documented 'may be -inf' (no limit on the rate of decrease)",
    ("Saturation", "lower"): "documented 'may be -inf'",
    ("Saturation", "upper"): "documented 'may be inf'",
    ("SqueezeSchedule", "grip"): "documented '.inf: no schedule, F = F2'",
    ("HandPlant", "L_range"): "documented '.inf: no load-cell saturation' (params.py types it NumInf, gt=0)",
    ("PhaseLogic", "P_approach"): "default inf: never fail (the paper's logic)",
}

#: scalar inputs of the ensemble check: noise N(1, 1) per member and tick, except where the block needs other
#: levels to run, or to give members that differ: type -> {input: (mean, std)}
INPUT_LEVELS = {
    "PhaseSelect": {"phase": (2.0, 0.0)},                                 # a valid phase
    "ContactDetector": {"E": (30.0, 10.0), "L": (0.7, 0.5)},              # around finger 1's band: both answers
    "SqueezeSchedule": {"phase": (3.0, 0.0), "ref1": (0.0, 0.0), "ref3": (0.0, 0.0), "F2": (2.0, 0.5)},
}

#: vector inputs of the ensemble check (constant; default: 1, 1.5, 2, ...): type -> {input: value}
INPUT_VECTORS = {
    "VirtualFrame": {"X1": [-40.0, 60.0], "X2": [0.0, 40.0], "X3": [40.0, 60.0]},   # a valid grasp geometry
}

#: the contract violations found in block files, not fixed here: (check, type[, parameter, value]) -> reason
KNOWN_BUGS: dict[tuple, str] = {
}


def build(name: str, **overrides) -> Block:
    kwargs = dict(REQUIRED.get(name, {}))
    kwargs.update(overrides)
    return LIBRARY[name](**kwargs)


def marked(key: tuple, *values, id: str | None = None):
    """A pytest.param for ``values``, xfail(strict) when ``key`` is a known bug."""
    marks = [pytest.mark.xfail(strict=True, reason=KNOWN_BUGS[key])] if key in KNOWN_BUGS else []
    return pytest.param(*values, marks=marks, id=id)


# ---------------------------------------------------------------------- which parameters are floats
def _is_float_doc(doc: str) -> bool:
    """The type of a numpy-style parameter doc (``"float or None — ..."``) names float."""
    kind = doc.split(" —", 1)[0]
    return bool(re.match(r"float\b", kind.strip()))


def float_parameters(cls) -> list[str]:
    """Scalar float parameters: a float default (not a bool) or a documented type that starts with ``float``."""
    docs = cls.parameter_docs()
    out = []
    for pname, p in cls.parameters().items():
        d = p.default
        if (isinstance(d, float) and not isinstance(d, bool)) or _is_float_doc(docs.get(pname, "")):
            out.append(pname)
    return out


def inf_is_documented(cls, pname: str) -> bool:
    """inf is a meaningful value of ``pname``: its default is infinite or its doc mentions inf as a value."""
    d = cls.parameters()[pname].default
    if isinstance(d, float) and math.isinf(d):
        return True
    return bool(re.search(r"(?<![\w])[-+.]?inf\b", cls.parameter_docs().get(pname, "")))


# ---------------------------------------------------------------------- construction and documentation
def test_the_library_is_checked_whole():
    assert len(LIBRARY) >= 36
    assert set(REQUIRED) <= set(LIBRARY)
    assert {t for t, _ in INF_MEANINGFUL} <= set(LIBRARY)


@pytest.mark.parametrize("name", [marked(("construct", n), n, id=n) for n in LIBRARY])
def test_constructs_with_defaults_or_the_documented_required_parameters(name):
    cls = LIBRARY[name]
    if name in REQUIRED:
        with pytest.raises(UserError, match=name):
            cls()                                        # no defaults: refused in one line naming the type
    block = build(name)
    assert isinstance(block, Block) and type(block).type_name() == name


@pytest.mark.parametrize("name", [marked(("document", n), n, id=n) for n in LIBRARY])
def test_ports_and_parameters_are_documented(name, run_cli):
    cls = LIBRARY[name]
    code, text, err = run_cli("blocks", name)                  # what `graspsim blocks NAME` prints
    assert code == 0, err
    assert text.rstrip("\n") == describe_block(cls) and text.startswith(f"{name}\n"), text[:80]
    shown = cls if name in REQUIRED else cls()   # describe_block shows a default instance's ports, else the class's
    for kind, ports in (("input", shown.inputs), ("output", shown.outputs)):
        for pname, port in ports.items():
            described = port.describe()
            assert described or port.doc, f"{name}: {kind} {pname} has neither a type nor a doc"
            assert re.search(rf"^  {re.escape(pname)}\s+{re.escape(described)}", text, re.M), \
                f"{name}: {kind} {pname} missing from `graspsim blocks {name}`"
    docs = cls.parameter_docs()
    for pname in cls.parameters():
        assert re.search(rf"^  {re.escape(pname)}\s+(required|default )", text, re.M), \
            f"{name}: parameter {pname} missing from `graspsim blocks {name}`"
        assert docs.get(pname), f"{name}: parameter {pname} is not documented in the class docstring"
    assert set(docs) <= set(cls.parameters()), f"{name}: documents parameters it does not take"


# ---------------------------------------------------------------------- NaN and inf are refused
def assert_refused(name: str, pname: str, value, *named):
    """``name(pname=value)`` raises a UserError whose message names the type, the parameter and ``named``."""
    with pytest.raises(UserError) as e:
        build(name, **{pname: value})
    message = str(e.value)
    assert all(word in message for word in (name, pname, *named)), message


def test_the_inf_exemptions_are_exactly_the_documented_ones():
    documented = {(n, p) for n, cls in LIBRARY.items() for p in float_parameters(cls) if inf_is_documented(cls, p)}
    assert documented == set(INF_MEANINGFUL), "a float parameter's doc or default says inf is a value: list it " \
                                              "in INF_MEANINGFUL with the reason, or fix its doc"


def _nonfinite_cases():
    for name, cls in LIBRARY.items():
        for pname in float_parameters(cls):
            for value in (math.nan, math.inf):
                if math.isinf(value) and (name, pname) in INF_MEANINGFUL:
                    continue
                key = ("nonfinite", name, pname, str(value))
                yield marked(key, name, pname, value, id=f"{name}-{pname}={value}")


@pytest.mark.parametrize("name, pname, value", list(_nonfinite_cases()))
def test_a_nonfinite_float_parameter_is_refused_naming_the_type_and_the_parameter(name, pname, value):
    assert_refused(name, pname, value)


def _is_float_list(v) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and \
        all((isinstance(e, float) and not isinstance(e, bool)) or _is_float_list(e) for e in v)


def _poisoned(default, value):
    """``default`` (a list of floats, or of lists of floats) with its first number replaced by ``value``."""
    out = [list(e) if isinstance(e, (list, tuple)) else e for e in default]
    if isinstance(out[0], list):
        out[0] = _poisoned(out[0], value)
    else:
        out[0] = value
    return out


def _nonfinite_list_cases():
    """List-valued float parameters: a list default (HandPlant's per-finger lists, Lookup1D's table), or a scalar
    float default whose documented type allows a list (Constant's value: then a vector)."""
    for name, cls in LIBRARY.items():
        docs = cls.parameter_docs()
        for pname, p in cls.parameters().items():
            d = p.default
            if _is_float_list(d):
                make = lambda v, d=d: _poisoned(d, v)              # noqa: E731
            elif isinstance(d, float) and "list" in docs.get(pname, "").split(" —", 1)[0]:
                make = lambda v, d=d: [d, v, d]                     # noqa: E731
            else:
                continue
            for value in (math.nan, math.inf):
                key = ("nonfinite-list", name, pname, str(value))
                yield marked(key, name, pname, make(value), id=f"{name}-{pname}-with-{value}")


@pytest.mark.parametrize("name, pname, value", list(_nonfinite_list_cases()))
def test_a_nonfinite_number_in_a_list_parameter_is_refused(name, pname, value):
    assert_refused(name, pname, value)


def _nonfinite_key_cases():
    """Numeric keys of dict-valued parameters, as their docs list them (``Keys: radius (30): ...; mass (0.3):
    ...``): HandPlant's object, contact, support, disturbance, rotation and touches (a list of dicts)."""
    for name, cls in LIBRARY.items():
        for pname, doc in cls.parameter_docs().items():
            kind, _, text = doc.partition(" —")
            if "Keys:" not in text:
                continue
            for key, _default in re.findall(r"(?:Keys: |; )(\w+) \((-?[\d.]+(?:e-?\d+)?)\)", text):
                for value in (math.nan, math.inf):
                    arg = [{key: value}] if kind.strip().startswith("list") else {key: value}
                    k = ("nonfinite-key", name, pname, key, str(value))
                    yield marked(k, name, pname, key, arg, id=f"{name}-{pname}.{key}={value}")


@pytest.mark.parametrize("name, pname, key, value", list(_nonfinite_key_cases()))
def test_a_nonfinite_number_in_a_dict_parameter_is_refused(name, pname, key, value):
    assert_refused(name, pname, value, key)


# ---------------------------------------------------------------------- ensemble member k == member k alone
def tiny_diagram(name: str, **kwargs) -> Diagram:
    """The block under test with every input that has no default driven by its own noise source (bools: the
    noise thresholded by an OnDelay; vectors: constants), so members differ; 30 ticks of 1 ms."""
    from blocks import Constant, Noise, OnDelay
    block = build(name, **kwargs)
    d = Diagram(f"contract-{name}", dt=1e-3, duration=0.03, seed=11)
    d.add("dut", block)
    levels = INPUT_LEVELS.get(name, {})
    for pname, port in block.inputs.items():
        if port.default is not None:
            continue
        if port.shape != ():
            value = INPUT_VECTORS.get(name, {}).get(pname, [1.0 + 0.5 * i for i in range(port.shape[0])])
            d.add(f"src_{pname}", Constant(value=value))
        else:
            mean, std = levels.get(pname, (1.0, 1.0))
            d.add(f"src_{pname}", Noise(mean=mean, std=std))
        if port.dtype is bool:
            d.add(f"bool_{pname}", OnDelay(delay=0.0, threshold=1.0))
            d.connect(f"src_{pname}.y", f"bool_{pname}.u")
            d.connect(f"bool_{pname}.y", f"dut.{pname}")
        else:
            d.connect(f"src_{pname}.y", f"dut.{pname}")
    return d


def _is_kernel_type(name: str) -> bool:
    try:
        return build(name).is_kernel_block()
    except Exception:        # test_constructs_with_defaults_or_the_documented_required_parameters reports it
        return False


KERNEL_TYPES = [n for n in LIBRARY if _is_kernel_type(n)]

#: further configurations of the ensemble check, beside every kernel type's defaults: options that change the
#: state, the kernels or the random draws
VARIANTS = [
    ("Noise", {"kind": "uniform"}),
    ("ContactDetector", {"latch": True}),
    ("ContactDetector", {"index": "grid", "side": "above"}),
    ("PID", {"kd": 0.5, "lower": -1.0, "upper": 1.0, "anti_windup": "back_calculation", "tracking": True}),
    ("DiscreteIntegrator", {"method": "trapezoidal", "lower": -0.01, "upper": 0.01}),
    ("ForceEstimator", {"weights": "exponential", "drag": "nominal"}),
    ("HandPlant", {"object": {}, "disturbance": {}}),
    ("HandPlant", {"deterministic": True}),
    ("OnDelay", {"delay": 0.005, "latch": False}),
    ("RateLimiter", {"rising": 1000.0, "falling": -1000.0}),
    ("SqueezeSchedule", {"hold": 0.0, "timeout": 0.01, "ramp": 0.01}),
]


def _ensemble_cases():
    for n in KERNEL_TYPES:
        yield marked(("ensemble", n), n, {}, id=n)
    for n, kw in VARIANTS:
        vid = ",".join(f"{k}={v}" for k, v in kw.items())
        yield marked(("ensemble", n, vid), n, kw, id=f"{n}-{vid}")


@pytest.mark.parametrize("name, kwargs", list(_ensemble_cases()))
def test_ensemble_member_k_equals_member_k_run_alone(name, kwargs):
    d = tiny_diagram(name, **kwargs)
    whole = sim.run(d, ensemble=5, backend="interpreted")
    alone = sim.run(d, ensemble=5, members=[3], backend="interpreted")
    outputs = [s for s in whole.names if s.startswith("dut.")]
    assert outputs, whole.names
    for s in outputs:
        a, b = np.asarray(whole[s])[3], np.asarray(alone[s])
        assert a.dtype == b.dtype and a.shape == b.shape, s
        assert a.tobytes() == b.tobytes(), f"{s}: member 3 of the ensemble differs from member 3 run alone"
