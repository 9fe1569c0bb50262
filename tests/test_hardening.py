"""Regression tests of the hardening findings: every one is a located one-line error (a UserError or a
ParameterError naming the block and the parameter), never a hang, a huge allocation or a traceback.

- counts and times a block turns into state slots or ports are bounded through ``sim.block.check_int(maximum=)``
  and the one seconds -> samples conversion ``sim.block.samples`` (ForceEstimator N: 1e8 allocated ~23 GB);
- ``Diagram.export_input`` refuses an empty target list (was IndexError) and targets of different shapes (was a
  TypeError in the run);
- ``n_ticks`` of an infinite quotient is a UserError (was OverflowError); a Python title with control characters
  reaches no file name (NUL reached ``compile()``);
- the tuner's margins do not leak scipy's BadCoefficients;
- the LTI block builds and discretizes the YAML forms without python-control, to python-control's own matrices;
  the registry imports only the module of the type looked up;
- HandPlant's ``L_range: .inf`` is documented.
"""

import math
import os
import pickle
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import sim
from sim.block import MAX_BUFFER, MAX_INPUTS, check_int, samples
from sim.errors import DiagramError, ParameterError, UserError
from sim.loader import loads

ROOT = Path(__file__).resolve().parents[1]


def error_of(text: str) -> str:
    with pytest.raises(UserError) as e:
        loads(text, name="f.yaml")
    msg = str(e.value)
    assert "\n" not in msg, msg
    return msg


# ---------------------------------------------------------------------- 1. ForceEstimator's sample counts
@pytest.mark.parametrize("value", [1e8, 1e18, 1e308, 10 ** 30])
@pytest.mark.parametrize("pname", ["N", "guard", "speed_window"])
def test_force_estimator_counts_are_bounded_before_allocating(pname, value):
    from blocks.force import ForceEstimator, KalmanForceEstimator
    t0 = time.perf_counter()
    with pytest.raises(ParameterError, match=rf"^ForceEstimator: {pname} must be at most 1,000,000 samples, got "):
        ForceEstimator(**{pname: value})
    if pname != "N":
        with pytest.raises(ParameterError, match=rf"^KalmanForceEstimator: {pname} must be at most 1,000,000"):
            KalmanForceEstimator(**{pname: value})
    assert time.perf_counter() - t0 < 1.0


def test_force_estimator_count_in_a_file_is_located():
    msg = error_of("duration: 0.01\nblocks:\n  f: {type: ForceEstimator, N: 1.0e+8}\n")
    assert msg.startswith("f.yaml:3:") and "blocks.f.N: ForceEstimator: N must be at most 1,000,000 samples" in msg
    assert "must be an integer" in error_of("duration: 0.01\nblocks:\n  f: {type: ForceEstimator, N: .inf}\n")


def test_force_estimator_count_aware_window_sums_are_fsum_in_linear_time():
    """The count-aware denominators were fsum(w[:k]) for every k (quadratic: N = 1e6 would never finish)."""
    from blocks.force import ForceEstimator, _prefix_fsums
    rng = np.random.default_rng(1)
    for w in ([0.8 ** i for i in range(500)], list(rng.normal(size=300) * 1e6), [1.0, 1e100, 1.0, -1e100] * 20):
        assert _prefix_fsums(w) == [math.fsum(w[:k]) for k in range(len(w) + 1)]
    b = ForceEstimator(N=7, guard=3, start="count_aware", weights="exponential", decay=0.5)
    assert b.den[:4] == [math.inf] * 4 and b.den[4:] == [math.fsum(b.w[:min(7, c - 3)]) for c in range(4, 11)]
    t0 = time.perf_counter()
    ForceEstimator(N=MAX_BUFFER, guard=0, start="count_aware")
    assert time.perf_counter() - t0 < 30.0


# ---------------------------------------------------------------------- 2. one bound, one conversion
def test_check_int_maximum_and_samples_are_the_shared_helpers():
    import blocks.discrete
    import blocks.grasp
    import blocks.linear
    assert check_int("B", "n", 3.0, minimum=1, maximum=3) == 3
    with pytest.raises(ParameterError, match=r"^B: n must be at most 10,000 inputs, got 1e\+308$"):
        check_int("B", "n", 1e308, minimum=1, maximum=MAX_INPUTS, unit="inputs")
    assert blocks.grasp.samples is samples and blocks.discrete.to_samples is samples
    assert not hasattr(blocks.linear, "check_n_inputs")        # the local copy is gone
    assert samples("B", "delay", 0.0015, 1e-3) == 2 and samples("B", "delay", 0.0, 1e-3) == 0
    for bad in (math.inf, math.nan, 1e308):
        with pytest.raises(ParameterError, match=r"^B: delay = \S+ s is more than 1,000,000,000 samples"):
            samples("B", "delay", bad, 1e-3)
    with pytest.raises(ParameterError, match=r"more than 1,000,000 samples of 0\.001 s \(the most this block "):
        samples("B", "delay", 1001.0, 1e-3, maximum=MAX_BUFFER)


@pytest.mark.parametrize("block, expect", [
    ("{type: MinMax, n_inputs: 1.0e+8}", "blocks.b.n_inputs: MinMax: n_inputs must be at most 10,000 inputs"),
    ("{type: MinMax, n_inputs: 1.0e+308}", "MinMax: n_inputs must be at most 10,000 inputs, got 1e+308"),
    ("{type: Product, ops: 100000000}", "blocks.b.ops: Product: ops must be at most 10,000 inputs"),
    ("{type: Product, ops: '" + "*" * 10_001 + "'}", "Product: ops must be at most 10,000 inputs, got 10001"),
    ("{type: Sum, signs: '" + "+" * 10_001 + "'}", "Sum: signs must be at most 10,000 inputs, got 10001"),
    ("{type: PhaseSelect, n_inputs: 20000}", "PhaseSelect: n_inputs must be at most 10,000 inputs"),
    ("{type: TransportDelay, delay_samples: 1.0e+8}",
     "blocks.b.delay_samples: TransportDelay: delay_samples must be at most 1,000,000 samples"),
    ("{type: TransportDelay, delay_samples: 1.0e+308}", "delay_samples must be at most 1,000,000 samples"),
    ("{type: TransportDelay, delay: 1.0e+308}", "TransportDelay: delay = 1e+308 s is more than 1,000,000 samples"),
    ("{type: TransportDelay, delay: 1001.0}", "TransportDelay: delay = 1001 s is more than 1,000,000 samples of "
                                              "0.001 s"),
])
def test_counts_from_a_file_are_bounded_and_located(block, expect):
    t0 = time.perf_counter()
    msg = error_of(f"duration: 0.01\nblocks:\n  b: {block}\n")
    assert msg.startswith("f.yaml:3:") and expect in msg, msg
    assert time.perf_counter() - t0 < 5.0


def test_counts_at_the_bound_still_work():
    from blocks.discrete import TransportDelay
    from blocks.nonlinear import MinMax
    from blocks.tables import Product
    assert len(MinMax(n_inputs=MAX_INPUTS).inputs) == MAX_INPUTS
    assert len(Product(ops=MAX_INPUTS).inputs) == MAX_INPUTS
    d = TransportDelay(delay=0.01)
    d.configure(1e-3)
    assert d.samples == 10
    d = TransportDelay(delay=0.0026)
    d.configure(1e-3)
    assert d.samples == 3                      # halves up, as OnDelay


# ---------------------------------------------------------------------- 3. exported inputs
def _subsystem():
    from blocks import Gain, UnitDelay
    d = sim.Diagram("sub", dt=1e-3)
    d.add("g", Gain())
    d.add("h", Gain())
    d.add("v", UnitDelay(initial=[0.0, 0.0]))
    return d


def test_export_input_with_no_target_is_a_diagram_error():
    d = _subsystem()
    with pytest.raises(DiagramError, match=r"^sub\.yaml:3: exported input 'x' drives no input"):
        d.export_input("x", [], where="sub.yaml:3")
    with pytest.raises(DiagramError, match="drives no input"):
        d.export_input("x", ())


def test_export_input_of_targets_of_different_shapes_is_refused_at_build_time():
    d = _subsystem()
    with pytest.raises(DiagramError, match=r"exported input 'x' drives inputs of different kinds: g\.u is float but "
                                           r"v\.u is float\[2\]"):
        d.export_input("x", ["g.u", "v.u"])
    d.export_input("x", ["g.u", "h.u"])        # the same kind: one wire drives both
    assert d.inputs["x"].shape == () and d.exported_inputs["x"] == ["g.u", "h.u"]


def test_export_input_of_different_shapes_in_a_file_is_located():
    text = ("duration: 0.01\nsubsystems:\n  s:\n    inputs: {x: [g.u, v.u]}\n    blocks:\n"
            "      g: {type: Gain}\n      v: {type: UnitDelay, initial: [0.0, 0.0]}\n"
            "blocks:\n  c: {type: Constant}\n  i: {type: s}\nwires: [c.y -> i.x]\n")
    msg = error_of(text)
    assert msg.startswith("f.yaml:") and "drives inputs of different kinds" in msg, msg


# ---------------------------------------------------------------------- 4. tick counts and titles
def test_n_ticks_of_an_infinite_quotient_is_a_user_error():
    from blocks import Constant
    from sim.engine import n_ticks
    assert n_ticks(10.0, 1e-3) == 10_000
    for duration, dt in ((1e308, 1e-3), (1.0, 1e-320), (1e300, 1e-300)):
        with pytest.raises(UserError, match="is not a finite number of steps"):
            n_ticks(duration, dt)
    d = sim.Diagram("t", dt=1e-3)
    d.add("c", Constant(value=1.0))
    with pytest.raises(UserError, match=r"^duration 1e\+308 s is not a finite number of steps of dt = 0\.001 s"):
        sim.run(d, duration=1e308)


@pytest.mark.parametrize("backend", ["interpreted", "compiled"])
def test_a_title_with_control_characters_reaches_no_file_name(backend):
    from blocks import Constant
    from sim.engine import compile_diagram, loop_title
    if backend == "compiled":
        pytest.importorskip("numba")
    d = sim.Diagram("a\x00b\nc", dt=1e-3)
    d.add("c", Constant(value=1.0))
    r = sim.run(d, duration=0.003, backend=backend)
    assert r["c.y"].tolist() == [1.0, 1.0, 1.0] and r.info["diagram"] == "a\x00b\nc"
    name = compile_diagram(d).filename
    assert name.isprintable() and name.endswith(": a\\x00b\\nc>")
    assert loop_title("pid-step") == "pid-step" and loop_title("") == "" and loop_title("ä é") == "ä é"


# ---------------------------------------------------------------------- 5. the tuner's warnings
def test_margins_do_not_leak_bad_coefficients():
    control = pytest.importorskip("control")
    from scipy.signal import BadCoefficients
    from sim.tune.analysis import _margin_numerics
    L = control.tf([1e-20, 0.5, 0.1], [1.0, -1.5, 0.56, 0.0], 1e-3)      # a ~0 leading numerator coefficient
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        control.stability_margins(L, method="frd")
    assert any(issubclass(w.category, BadCoefficients) for w in caught)  # the warning the tuner met
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with _margin_numerics():
            margins = control.stability_margins(L, method="frd")
    assert len(margins) == 6


# ---------------------------------------------------------------------- 6. LTI without python-control
SYSTEMS = [
    {"tf": [[1.0], [1.0, 1.0]]},
    {"tf": [[1.0], [1.0, 2.0, 1.0]]},
    {"tf": [[2.0, 6.0], [1.0, 2.0, 5.0]]},
    {"tf": [[3.0, 1.0, 2.0], [2.0, 3.0, 7.0]]},                           # biproper, den[0] != 1
    {"tf": [[0.5, 1.0, 2.0, 1.0, 3.0], [1.0, 4.0, 6.0, 4.0, 1.0]]},
    {"tf": [[1e-15, 1.0, 1.0], [1.0, 3.0, 3.0, 1.0]]},                   # normalize drops the ~0 coefficient
    {"tf": [[0.0, 0.0, 4.0], [0.0, 2.0, 1.0, 0.0]]},                     # leading zeros, an integrator
    {"tf": [[0.0], [1.0, 2.0]]},                                         # zero: the static gain 0
    {"tf": [[4.0], [2.0]]},                                              # static
    {"tf": [[1e-12], [1e-6, 1e3, 1e9]]},
    {"zpk": [[-1.0], ["-1+2j", "-1-2j", -3.0], 2.0]},
    {"zpk": [[], [-0.5, -2.0], 0.7]},
    {"zpk": [[-1.0, -2.0], [-3.0, -4.0], 0.0]},
    {"ss": [[[0.0, 1.0], [-10.0, -3.0]], [[0.0], [10.0]], [[1.0, 0.0]], [[0.0]]]},
    {"ss": [[[-1.0, 0.5], [0.0, -2.0]], [[1.0, 0.0], [0.0, 1.0]], [[1.0, 1.0], [0.0, 2.0], [1.0, 0.0]],
            [[0.0, 0.1], [0.0, 0.0], [0.2, 0.0]]]},
    {"ss": [[], [], [], 2.5]},
]
METHODS = ["zoh", "foh", "tustin", "euler", "backward_diff"]


def _reference(sys, method, dt):
    """python-control's realization and discretization of the YAML form (the independent reference)."""
    control = pytest.importorskip("control")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")         # scipy's BadCoefficients of system 5: python-control's own warning
        return _reference_quiet(control, sys, method, dt)


def _reference_quiet(control, sys, method, dt):
    if "tf" in sys:
        ss = control.ss(control.tf(*sys["tf"]))
    elif "zpk" in sys:
        zeros = np.array([complex(z) for z in sys["zpk"][0]], dtype=complex)
        poles = np.array([complex(p) for p in sys["zpk"][1]], dtype=complex)
        ss = control.ss(control.tf(sys["zpk"][2] * np.real(np.poly(zeros)), np.real(np.poly(poles))))
    else:
        A, B, C, D = sys["ss"]
        ss = control.ss(np.array(A, dtype=float).reshape(len(A), len(A)), np.array(B, dtype=float).reshape(len(A), -1)
                        if len(A) else np.zeros((0, 1)), np.array(C, dtype=float).reshape(-1, len(A))
                        if len(A) else np.zeros((1, 0)), D)
    sysd = control.sample_system(ss, dt, method="bilinear" if method == "tustin" else method)
    return ss, sysd


def _close(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * scale)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("k", range(len(SYSTEMS)))
def test_lti_realization_and_discretization_equal_python_control(k, method):
    from blocks.linear import LTI
    sys_, dt = SYSTEMS[k], 1e-3
    ss, sysd = _reference(sys_, method, dt)
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # nothing leaks from the numpy route
        b = LTI(sys=dict(sys_), method=method)
        b.configure(dt)
    for mine, ref in zip(b._abcd, (ss.A, ss.B, ss.C, ss.D)):
        _close(mine, ref)
    for mine, ref in zip((b.Ad, b.Bd, b.Cd, b.Dd), (sysd.A, sysd.B, sysd.C, sysd.D)):
        _close(mine, ref)


def test_lti_discrete_forms_and_views():
    control = pytest.importorskip("control")
    from blocks.linear import LTI
    b = LTI(sys={"tf": [[1.0, 0.5], [1.0, -0.9, 0.2]], "dt": 0.01})
    b.configure(0.01)
    ref = control.ss(control.tf([1.0, 0.5], [1.0, -0.9, 0.2]))
    for mine, r in zip((b.Ad, b.Bd, b.Cd, b.Dd), (ref.A, ref.B, ref.C, ref.D)):
        _close(mine, r)
    assert b.sysd.dt == 0.01 and isinstance(b.sys, control.StateSpace) and b.sys.isctime()
    clone = pickle.loads(pickle.dumps(b))
    assert clone.params() == b.params() and np.array_equal(clone.sysd.A, b.sysd.A)


def test_lti_from_a_file_imports_no_python_control_and_the_registry_only_its_modules():
    code = ("import sys\nfrom sim.loader import load\nd = load('diagrams/pid_step.yaml')\n"
            "from sim import registry\nregistry.lookup('Gain')\n"
            "print('LOADED', *sorted(m for m in ('control', 'scipy.signal', 'matplotlib', 'blocks.hand', "
            "'blocks.force', 'blocks.contact') if m in sys.modules))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert next(line for line in out.stdout.splitlines() if line.startswith("LOADED")).split()[1:] == []


def test_registry_lookup_before_and_after_the_whole_registry(monkeypatch):
    from blocks.linear import Gain
    from sim import registry
    monkeypatch.setattr(registry, "_TYPES", None)
    assert registry.lookup("Gain") is Gain
    with pytest.raises(UserError, match="did you mean PID"):
        registry.lookup("pid")
    assert registry._TYPES is not None and registry.lookup("Gain") is Gain


# ---------------------------------------------------------------------- 7. HandPlant L_range
def test_hand_plant_infinite_load_cell_range_is_documented_and_accepted():
    from blocks.hand import HandPlant
    assert ".inf" in HandPlant.parameter_docs()["L_range"]
    HandPlant(L_range=math.inf)               # no saturation: accepted
    with pytest.raises(UserError, match="L_range"):
        HandPlant(L_range=math.nan)
