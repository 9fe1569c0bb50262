"""The engine against independent references: the reference PID loop's published numbers, hand-written loops, the
documented tick semantics, multi-rate holds, ensembles and the NaN guard."""

from pathlib import Path

import math

import numpy as np
import pytest

import sim
from sim.block import Block, Port
from sim.diagram import Diagram
from sim.errors import DiagramError, SimulationError, UserError
from sim.loader import loads

ROOT = Path(__file__).resolve().parent.parent
PID_STEP = ROOT / "diagrams" / "pid_step.yaml"


def test_tick_semantics_example():
    """The example of sim/engine.py's docstring: Constant 1 + UnitDelay(Sum) gives 1, 2, 3, ..."""
    d = loads("""
dt: 0.1
duration: 0.5
blocks:
  one: {type: Constant, value: 1.0}
  add: {type: Sum, signs: "++"}
  z:   {type: UnitDelay, initial: 0.0}
wires: [one.y -> add.u1, z.y -> add.u2, add.y -> z.u]
""")
    r = sim.run(d)
    np.testing.assert_array_equal(r.t, [0.0, 0.1, 0.2, 0.30000000000000004, 0.4])
    np.testing.assert_array_equal(r["add.y"], [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(r["z.y"], [0, 1, 2, 3, 4])


def test_reference_loop_matches_python_control_numbers():
    """The reference PID loop (no saturation): y[k] to 1e-9."""
    d = sim.load(PID_STEP, overrides=["params.u_max=.inf"])
    y = sim.run(d)["plant.y"]
    assert y.shape == (10000,)
    for k, ref in [(1, 3.497667541e-06), (10, 2.887189197e-04), (100, 1.359758573e-02), (1000, 0.5501727561),
                   (9999, 0.997412984841)]:
        assert abs(y[k] - ref) < 1e-9, (k, y[k], ref)
    peak = int(np.argmax(y))
    assert abs(y[peak] - 1.05408) < 1e-5 and abs(peak * 1e-3 - 2.569) < 1.5e-3


def _hand_loop(u_max, steps=10000, Ts=1e-3):
    """The reference loop's difference equations written out, with the actuator saturation between PID and plant."""
    import control
    P = control.c2d(control.ss(control.tf([1.0], [1.0, 2.0, 1.0])), Ts, "zoh")
    A, B, C = np.asarray(P.A), np.asarray(P.B).ravel(), np.asarray(P.C).ravel()
    kp, ki, kd, N = 2.0, 1.0, 0.05, 100.0
    xi = xf = 0.0
    xp = np.zeros(2)
    ys, us = np.empty(steps), np.empty(steps)
    for k in range(steps):
        y = C @ xp
        e = 1.0 - y
        d = N * (kd * e - xf)
        u = kp * e + xi + d
        v = min(max(u, -u_max), u_max)
        ys[k], us[k] = y, u
        xi += ki * Ts * e
        xf += Ts * d
        xp = A @ xp + B * v
    return ys, us


def test_saturated_loop_matches_hand_written_loop():
    r = sim.run(sim.load(PID_STEP))
    ys, us = _hand_loop(5.0)
    np.testing.assert_allclose(r["plant.y"], ys, atol=1e-9, rtol=0)
    np.testing.assert_allclose(r["pid.u"], us, atol=1e-9, rtol=0)
    assert us.max() > 5.0          # the saturation is really active at the start (u(0) = kp + kd*N = 7)


def test_multirate_block_holds_its_output():
    d = loads("""
dt: 0.01
duration: 0.1
blocks:
  ramp: {type: Ramp, slope: 1.0}
  zoh:  {type: ZeroOrderHold, period: 3}
wires: [ramp.y -> zoh.u]
""")
    r = sim.run(d)
    held = np.array([r.t[3 * (k // 3)] for k in range(len(r.t))])
    np.testing.assert_allclose(r["zoh.y"], held, atol=1e-12)


class _Counter(Block):
    """Counts its own updates; used to check that a period-2 block updates every other tick."""
    outputs = {"y": Port(feedthrough=())}

    def init(self, n, rng):
        return 0.0

    def output(self, t, x):
        return x

    def update(self, t, x):
        return x + 1.0


def test_multirate_update_runs_every_period_only():
    d = Diagram("count", dt=1.0, duration=7.0)
    c = d.add("c", _Counter())
    c.period = 2
    r = sim.run(d)
    np.testing.assert_array_equal(r["c.y"], [0, 0, 1, 1, 2, 2, 3])


NOISY = """
dt: 1.0e-3
duration: 0.5
seed: 11
blocks:
  w:     {type: Noise, std: 0.5}
  plant: {type: LTI, sys: {tf: [[1.0], [0.05, 1.0]]}}
  k:     {type: Gain, k: 3.0}
wires: [w.y -> k.u, k.y -> plant.u]
log: [plant.y, w.y]
"""


def test_ensemble_member_is_bit_identical_to_member_run_alone():
    d = loads(NOISY)
    ens = sim.run(d, ensemble=6)
    assert ens["plant.y"].shape == (6, 500)
    for k in (0, 4):
        alone = sim.run(d, ensemble=6, members=[k])
        assert alone["plant.y"].shape == (500,)
        assert np.array_equal(alone["plant.y"], ens["plant.y"][k])
        assert np.array_equal(alone["w.y"], ens["w.y"][k])
    assert not np.array_equal(ens["w.y"][0], ens["w.y"][1])


def test_same_seed_same_bits_other_seed_other_bits():
    d = loads(NOISY)
    a, b = sim.run(d, ensemble=3), sim.run(d, ensemble=3)
    c = sim.run(d, ensemble=3, seed=12)
    assert np.array_equal(a["plant.y"], b["plant.y"])
    assert not np.array_equal(a["plant.y"], c["plant.y"])


def test_nan_guard_names_block_port_and_time_and_keeps_results():
    d = loads("""
dt: 0.01
duration: 1.0
blocks:
  ramp: {type: Ramp, slope: 1.0, start_time: 0.0}
  q:    {type: Gain, k: 1.0e308}
  big:  {type: Gain, k: 10.0}
wires: [ramp.y -> q.u, q.y -> big.u]
""")
    with pytest.raises(SimulationError) as exc:
        sim.run(d)
    e = exc.value
    # ramp(t) * 1e309 first exceeds the largest double (1.797e308) at t = 0.18 s; the sum-of-signals guard
    # overflows earlier (t = 0.09 s), which must not stop the run.
    assert str(e).startswith("big.y became inf at t = 0.18 s (tick 18)")
    assert len(e.result.t) == 19 and np.isinf(e.result["big.y"][18]) and np.isfinite(e.result["big.y"][17])


def test_nan_guard_in_ensemble_names_member():
    d = Diagram("nan", dt=1.0, duration=5.0)

    class Bad(Block):          # interpreted-only: the state is the member's index
        outputs = {"y": Port()}

        def init(self, n, rng):
            return rng.members[0]

        def output(self, t, x):
            return math.nan if t >= 2 and x == 2 else 0.0

        def update(self, t, x):
            return x
    d.add("b", Bad())
    with pytest.raises(SimulationError, match=r"b\.y \(member 2\) became NaN at t = 2 s"):
        sim.run(d, ensemble=4)


def test_log_patterns_select_signals():
    d = loads(NOISY.replace("log: [plant.y, w.y]", "log: ['*.y']"))
    assert sorted(sim.run(d).names) == ["k.y", "plant.y", "w.y"]
    with pytest.raises(DiagramError, match="matches no signal"):
        sim.run(d, log=["plnt.*"])


# ---------------------------------------------------------------------- subsystems
SUB = """
dt: 0.1
duration: 0.3
subsystems:
  scaled:
    params: {gain: 1.0}
    inputs: {u: g.u}
    outputs: {y: g.y}
    blocks:
      g: {type: Gain, k: $gain}
blocks:
  src: {type: Constant, value: 2.0}
  a:   {type: scaled, gain: 3.0}
  b:   {type: scaled}
  s:   {type: Sum, signs: "+-"}
wires: [src.y -> a.u, src.y -> b.u, a.y -> s.u1, b.y -> s.u2]
"""


def test_subsystem_instantiated_twice_with_different_parameters():
    r = sim.run(loads(SUB))
    np.testing.assert_array_equal(r["a.y"], [6, 6, 6])
    np.testing.assert_array_equal(r["b.y"], [2, 2, 2])
    np.testing.assert_array_equal(r["s.y"], [4, 4, 4])
    assert "a.g.y" in sim.engine.select_signals(loads(SUB).flatten(), ["a.*"])


def test_an_unwired_subsystem_input_is_named_as_the_user_wrote_it():
    text = SUB.replace("src.y -> b.u, ", "")
    with pytest.raises(sim.DiagramError, match=r"input b\.u is not connected \(it feeds b\.g\.u, which has no "
                                               r"default; wire something to b\.u\)"):
        sim.run(loads(text))


# ---------------------------------------------------------------------- build-time errors
@pytest.mark.parametrize("wires, match", [
    ("[src.y -> gg.u]", r"wires.0: unknown block 'gg' in 'gg.u'; did you mean 'g'"),
    ("[src.y -> g.uu]", r"block 'g' has no input 'uu'; did you mean 'u'"),
    ("[src.y -> g.y]", r"no input 'y' \('y' is an output\)"),
    ("[]", r"input g\.u is not connected"),
    ("[src.y -> g.u, g.y -> g.u]", r"input g\.u is driven twice"),
    ("[src.y -> g.u, g.y -> s.u1, s.y -> s.u2]", r"algebraic loop: s\.y -> s\.u2 -> s\.y"),
    ("[src.y -> s.u1, s.y -> g.u, g.y -> s.u2]", r"algebraic loop: (g\.u -> g\.y -> s\.u2 -> s\.y -> g\.u|"
                                                  r"s\.u2 -> s\.y -> g\.u -> g\.y -> s\.u2|"
                                                  r"g\.y -> s\.u2 -> s\.y -> g\.u -> g\.y|"
                                                  r"s\.y -> g\.u -> g\.y -> s\.u2 -> s\.y)"),
])
def test_build_errors(wires, match):
    text = f"""
dt: 0.1
duration: 1
blocks:
  src: {{type: Constant, value: 1.0}}
  g:   {{type: Gain, k: 2.0}}
  s:   {{type: Sum, signs: "++"}}
  z:   {{type: Constant, value: 0.0}}
wires: {wires}
"""
    if "s.u1" not in wires and "s." not in wires:
        text = text.replace('  s:   {type: Sum, signs: "++"}\n', "")
    with pytest.raises(DiagramError, match=match):
        loads(text, name="t.yaml")


def test_shape_mismatch():
    d = Diagram("shape")
    d.add("v", Block.__new__(type("V", (Block,), {"outputs": {"y": Port(shape=(2,))},
                                                  "output": lambda s, t, x: np.zeros(2)})))
    d.add("g", type("G", (Block,), {"inputs": {"u": Port()}, "outputs": {"y": Port()},
                                    "output": lambda s, t, x, u: u})())
    d.connect("v.y", "g.u")
    with pytest.raises(DiagramError, match=r"shape mismatch on v\.y -> g\.u: output has shape \(2,\)"):
        d.flatten()


def test_dtype_mismatch_float_into_bool():
    d = Diagram("dtype")
    d.add("c", type("C", (Block,), {"outputs": {"y": Port()}, "output": lambda s, t, x: 1.0})())
    d.add("b", type("B", (Block,), {"inputs": {"flag": Port(dtype=bool)}, "outputs": {"y": Port()},
                                    "output": lambda s, t, x, f: 1.0})())
    d.connect("c.y", "b.flag")
    with pytest.raises(DiagramError, match="a float output cannot drive a bool input"):
        d.flatten()


def test_no_block_parameter_is_named_like_a_reserved_block_key():
    # "type", "period" and "offset" of a block entry are the engine's; a constructor parameter of that name could
    # never be set from a file (a Quantizer "offset" once silently became the block's first tick).
    from sim import registry
    from sim.loader import RESERVED_BLOCK_KEYS
    clashes = {(name, p) for name, cls in registry.block_types().items() for p in cls.parameters()
               if p in RESERVED_BLOCK_KEYS}
    assert clashes <= {("ZeroOrderHold", "period"), ("ZeroOrderHold", "offset")}   # the ZOH's are the engine's own


# ---------------------------------------------------------------------- rates, copies, names
def test_subsystem_period_and_offset_apply_to_its_blocks():
    d = loads("""
duration: 0.012
subsystems:
  slow:
    blocks: {d: {type: UnitDelay, initial: 0.0}, z: {type: ZeroOrderHold, period: 2}}
    wires: [d.y -> z.u]
    inputs: {u: d.u}
    outputs: {y: d.y, held: z.y}
blocks:
  r: {type: Ramp, slope: 1000.0}
  s: {type: slow, period: 3, offset: 1}
wires: [r.y -> s.u]
""")
    flat = d.flatten()
    assert (flat.blocks["s.d"].period, flat.blocks["s.d"].offset) == (3, 1)
    assert (flat.blocks["s.z"].period, flat.blocks["s.z"].offset) == (6, 1)    # 3 * 2 base steps, from tick 1
    r = sim.run(d)
    # d samples the ramp (y_k = k) at ticks 1, 4, 7, 10 and outputs the previous sample there, held in between
    assert r["s.y"].tolist() == [0, 0, 0, 0, 1, 1, 1, 4, 4, 4, 7, 7]
    # z samples d's output at ticks 1 and 7 only
    assert r["s.held"].tolist() == [0, 0, 0, 0, 0, 0, 0, 4, 4, 4, 4, 4]


def test_subsystem_offset_must_be_below_its_period_located():
    with pytest.raises(UserError, match=r"<string>:\d+:\d+: blocks\.s\.offset: offset must be < period"):
        loads("""
duration: 0.01
subsystems: {sub: {blocks: {g: {type: Gain}}, inputs: {u: g.u}}}
blocks:
  c: {type: Constant}
  s: {type: sub, period: 2, offset: 2}
wires: [c.y -> s.u]
""")


def test_one_block_object_at_two_rates_keeps_each_rate():
    from blocks.linear import LTI
    from blocks.sources import Step
    lti = LTI(sys={"tf": [[1.0], [1.0, 1.0]]})           # one object, added twice
    d = Diagram("two", dt=1e-3, duration=0.02)
    d.add("u", Step(step_time=0.0))
    d.add("fast", lti)
    slow = Diagram("slow")
    slow.add("lti", lti)
    slow.export_input("u", "lti.u")
    slow.export_output("y", "lti.y")
    slow.period = 5
    d.add("s", slow)
    d.connect("u.y", "fast.u")
    d.connect("u.y", "s.u")
    r = sim.run(d)
    import control
    for name, Ts, n in (("fast.y", 1e-3, 20), ("s.y", 5e-3, 4)):
        ref = control.forced_response(control.c2d(control.tf([1.0], [1.0, 1.0]), Ts, "zoh"),
                                      T=np.arange(n) * Ts, U=np.ones(n)).outputs
        got = r[name] if name == "fast.y" else r[name][::5]
        assert np.allclose(got, ref, rtol=0, atol=1e-12), name
    assert lti.name == "" and getattr(lti, "sysd", None) is None       # the object added was not configured


def test_blocks_get_their_path_as_name_in_errors():
    from blocks.linear import LTI
    from blocks.sources import Constant
    d = Diagram("named", dt=1e-3, duration=0.01)
    sub = Diagram("sub")
    sub.add("plant", LTI(sys={"tf": [[1.0], [1.0, 1.0]], "dt": 0.01}))
    sub.export_input("u", "plant.u")
    d.add("c", Constant())
    d.add("loop", sub)
    d.connect("c.y", "loop.u")
    with pytest.raises(UserError, match=r"LTI: block loop\.plant: the discrete system has dt = 0\.01 s"):
        sim.run(d)


CHUNKY = """
dt: 1.0e-3
duration: 1.237
seed: 5
blocks:
  w:     {type: Noise, std: 0.5}
  r:     {type: Step, final: 1.0}
  pid:   {type: PID, kp: 2.0, ki: 1.0, kd: 0.01, period: 3, offset: 1}
  hold:  {type: ZeroOrderHold, period: 7, offset: 2}
  u:     {type: Sum, signs: "++"}
  plant: {type: LTI, sys: {tf: [[1.0], [0.05, 1.0]]}}
wires: [r.y -> pid.r, plant.y -> pid.y, pid.u -> hold.u, hold.y -> u.u1, w.y -> u.u2, u.y -> plant.u]
log: [plant.y, w.y, pid.u, hold.y]
"""


def test_chunked_run_with_progress_bar_is_bit_identical_to_one_chunk(monkeypatch, capsys):
    """The engine returns to Python between chunks (Ctrl-C, progress bar): held outputs of slower blocks, their
    offsets and the noise streams carry across chunk ends. Many 64-tick chunks with the progress bar on give the
    same bits as the whole run in one call of the generated loop."""
    from sim import engine
    d = loads(CHUNKY)
    calls = []
    real = engine._run_chunks

    def one_chunk(compiled, loop, K, states, held, bar, interrupted=None):
        calls.append(("one", bar))
        k, bad = loop(0, K, compiled.dt, states, held)
        return k, bad, None

    def counted(compiled, loop, K, states, held, bar, interrupted=None):
        calls.append(("chunked", bar))
        sizes = []

        def counting(k0, k1, *rest):
            sizes.append(k1 - k0)
            return loop(k0, k1, *rest)
        out = real(compiled, counting, K, states, held, bar, interrupted)
        calls.append(sizes)
        return out

    monkeypatch.setattr(engine, "_run_chunks", one_chunk)
    whole = sim.run(d, ensemble=3)
    monkeypatch.setattr(engine, "CHUNK_SECONDS", 0.0)      # never doubles: chunks of 64 ticks, the last partial
    monkeypatch.setattr(engine, "_run_chunks", counted)
    chunked = sim.run(d, ensemble=3, progress=True)
    assert calls[:3] == [("one", None)] * 3                   # members run one after another
    assert calls[3][0] == "chunked" and calls[3][1] is not None
    assert calls[4] == [64] * (1237 // 64) + [1237 % 64]
    assert "tick" in capsys.readouterr().err                 # the tqdm bar was drawn on stderr
    for name in ("plant.y", "w.y", "pid.u", "hold.y"):
        assert whole[name].shape == (3, 1237)
        assert np.array_equal(whole[name], chunked[name]), name
    assert np.std(whole["w.y"]) > 0.1 and np.ptp(whole["hold.y"]) > 0.1       # the signals are not trivial


def test_exported_input_fans_out_to_two_inner_ports_and_through_a_nested_subsystem():
    """One exported input driving two inner ports: both see the outer signal every tick; an outer subsystem whose
    exported input drives an inner subsystem's fan-out input and one of its own blocks reaches all three."""
    d = loads("""
dt: 0.5
duration: 3.0
subsystems:
  pair:
    blocks: {g1: {type: Gain, k: 2.0}, g2: {type: Gain, k: -3.0}, add: {type: Sum, signs: "++"}}
    wires: [g1.y -> add.u1, g2.y -> add.u2]
    inputs: {u: [g1.u, g2.u]}
    outputs: {y1: g1.y, y2: g2.y, sum: add.y}
  outer:
    blocks: {p: {type: pair}, g3: {type: Gain, k: 10.0}}
    inputs: {v: [p.u, g3.u]}
    outputs: {y1: p.y1, y2: p.y2, y3: g3.y}
blocks:
  r: {type: Ramp, slope: 1.0}
  s: {type: pair}
  o: {type: outer}
wires: [r.y -> s.u, r.y -> o.v]
log: [r.y, s.y1, s.y2, s.sum, o.y1, o.y2, o.y3]
""")
    flat = d.flatten()
    assert sorted(flat.resolve_inputs("o.v")) == ["o.g3.u", "o.p.g1.u", "o.p.g2.u"]
    r = sim.run(d)
    ramp = 0.5 * np.arange(6)
    assert np.array_equal(r["r.y"], ramp)
    assert np.array_equal(r["s.y1"], 2.0 * ramp) and np.array_equal(r["s.y2"], -3.0 * ramp)
    assert np.array_equal(r["s.sum"], 2.0 * ramp - 3.0 * ramp)
    assert np.array_equal(r["o.y1"], 2.0 * ramp) and np.array_equal(r["o.y2"], -3.0 * ramp)
    assert np.array_equal(r["o.y3"], 10.0 * ramp)


def test_leaf_blocks_with_an_offset_in_a_run():
    """period p, offset o: due at k mod p = o (docs/method.md section 1), outputs computed at k = 0 as well, held
    otherwise; a stateful block updates only when due."""
    d = loads("""
dt: 1.0
duration: 10.0
blocks:
  r: {type: Ramp, slope: 1.0, initial: 1.0}
  z: {type: ZeroOrderHold, period: 3, offset: 2}
  d: {type: UnitDelay, initial: -1.0, period: 4, offset: 1}
wires: [r.y -> z.u, r.y -> d.u]
log: [r.y, z.y, d.y]
""")
    r = sim.run(d)
    ramp = [1.0 + k for k in range(10)]
    assert r["r.y"].tolist() == ramp
    held, delayed, x = [], [], -1.0
    for k in range(10):            # the tick semantics written out: outputs when due (and at k = 0), then update
        due3, due4 = k % 3 == 2, k % 4 == 1
        held.append(ramp[k] if due3 or k == 0 else held[-1])
        delayed.append(x if due4 or k == 0 else delayed[-1])
        if due4:
            x = ramp[k]
    assert r["z.y"].tolist() == held == [1, 1, 3, 3, 3, 6, 6, 6, 9, 9]
    assert r["d.y"].tolist() == delayed == [-1, -1, -1, -1, -1, 2, 2, 2, 2, 6]


# ---------------------------------------------------------------------- the log and the guard, a piece at a time
class _Turns(Block):
    """y = t, a (2,) vector (t, -t) and a flag t >= 2; y (and the vector's second element) become NaN from tick
    ``at`` (in member ``member`` only, or in every member when None); with ``fail`` the output (or, ``in_update``,
    the update) raises at tick ``fail``. An interpreted-only block: its state is (tick, member)."""

    inputs = {"u": Port(default=0.0)}
    outputs = {"y": Port(feedthrough=()), "v": Port(shape=(2,), feedthrough=()), "f": Port(dtype=bool,
                                                                                       feedthrough=())}

    def __init__(self, at=None, fail=None, in_update=False, vector_at=None, member=None):
        self.at, self.fail, self.in_update, self.vector_at = at, fail, in_update, vector_at
        self.member = member

    def init(self, n, rng):
        return 0, rng.members[0]                       # (tick, member)

    def output(self, t, x, u):
        k, m = x
        if self.fail is not None and k >= self.fail and not self.in_update:
            raise RuntimeError("boom")
        if self.member is not None and m != self.member:
            return float(t), np.array([t, -t]), t >= 2.0
        y = float("nan") if self.at is not None and k >= self.at else float(t)
        v = np.array([t, np.nan if self.vector_at is not None and k >= self.vector_at else -t])
        return y, v, t >= 2.0

    def update(self, t, x, u):
        if self.fail is not None and x[0] >= self.fail and self.in_update:
            raise RuntimeError("boom in update")
        return x[0] + 1, x[1]


def _turns(log=None, **kw):
    from blocks.linear import Gain
    d = Diagram("turns", dt=1.0, duration=40.0)
    d.add("src", _Turns(**kw))
    d.add("g", Gain(k=2.0))
    d.connect("src.y", "g.u")
    if log is not None:
        d.log = log
    return d


@pytest.mark.parametrize("ensemble", [1, 3])
def test_nan_in_a_logged_signal_wins_over_a_later_failure(ensemble):
    """The run goes on past a NaN until the end of its piece of ticks, but reports what the per-tick guard would:
    the NaN at its tick, not the failure it caused two ticks later."""
    with pytest.raises(SimulationError) as exc:
        sim.run(_turns(at=3, fail=5, member=1 if ensemble > 1 else None), ensemble=ensemble)
    assert type(exc.value) is SimulationError
    assert str(exc.value).startswith("src.y" + (" (member 1)" if ensemble > 1 else "")
                                     + " became NaN at t = 3 s (tick 3)")
    r = exc.value.result
    assert len(r.t) == 4 and np.isnan(r["src.y"][..., 3]).any() and np.isfinite(r["g.y"][..., :3]).all()


@pytest.mark.parametrize("in_update, message, ticks", [
    (True, "src.y became NaN at t = 3 s (tick 3)", 4),         # the tick was logged and guarded before the update
    (False, "block src (_Turns) raised RuntimeError: boom at t = 3 s (tick 3)", 3),   # the tick was never logged
])
def test_failure_at_the_tick_a_logged_signal_turns_nan(in_update, message, ticks):
    with pytest.raises(SimulationError) as exc:
        sim.run(_turns(at=3, fail=3, in_update=in_update))
    assert str(exc.value).startswith(message) and len(exc.value.result.t) == ticks


def test_failure_without_nan_saves_every_tick_before_it():
    with pytest.raises(SimulationError) as exc:
        sim.run(_turns(fail=30))
    r = exc.value.result
    assert "raised RuntimeError: boom at t = 30 s (tick 30)" in str(exc.value)
    assert np.array_equal(r["src.y"], np.arange(30.0)) and np.array_equal(r["g.y"], 2 * np.arange(30.0))
    assert np.array_equal(r["src.f"], np.arange(30) >= 2) and np.array_equal(r["src.v"][1], -np.arange(30.0))


@pytest.mark.parametrize("log, first", [
    (["g.y"], "src.y"),          # src (not logged, checked every tick) comes first in evaluation order
    (["src.y"], "src.y"),        # g (not logged) turns NaN at the same tick but comes later
    (["src.f"], "src.y"),        # nothing float logged: the guard in the loop
])
def test_first_nonfinite_in_evaluation_order_logged_or_not(log, first):
    with pytest.raises(SimulationError, match=rf"^{first} became NaN at t = 7 s \(tick 7\)") as exc:
        sim.run(_turns(log=log, at=7))
    assert len(exc.value.result.t) == 8


@pytest.mark.parametrize("ensemble", [1, 2])
def test_nan_in_a_logged_vector_names_its_port(ensemble):
    with pytest.raises(SimulationError) as exc:
        sim.run(_turns(vector_at=12, member=1 if ensemble > 1 else None), ensemble=ensemble)
    assert str(exc.value).startswith("src.v" + (" (member 1)" if ensemble > 1 else "") + " became NaN at t = 12 s")
    assert len(exc.value.result.t) == 13


def test_log_pieces_and_packed_rows_give_the_same_bits(monkeypatch):
    """Pieces of 7 ticks (the log is copied and checked after each) give the bits of pieces of 1024: floats,
    bools, vectors, a signal logged under two names (a subsystem output), held outputs of slower blocks, single
    runs and ensembles."""
    from sim import engine
    text = CHUNKY.replace("log: [plant.y, w.y, pid.u, hold.y]", "log: ['*']").replace(
        "  plant: {type: LTI", "  two:   {type: twice}\n  vec:   {type: Constant, value: [1.5, -2.0]}\n"
        "  plant: {type: LTI").replace("u.y -> plant.u]", "u.y -> plant.u, plant.y -> two.u]") + """
subsystems:
  twice:
    inputs: {u: g.u}
    outputs: {y: g.y, late: late.y}
    blocks:
      g: {type: Gain, k: 2.0}
      late: {type: OnDelay, delay: 0.5, threshold: 0.2}
    wires: [g.y -> late.u]
"""
    d = loads(text)
    runs = {}
    for rows in (1024, 7):
        monkeypatch.setattr(engine, "LOG_ROWS", rows)
        runs[rows] = (sim.run(d), sim.run(d, ensemble=3))
    single, ens = runs[1024]
    assert {"two.y", "two.g.y", "two.late", "two.late.y", "vec.y"} <= set(single.names)
    assert np.array_equal(single["two.y"], single["two.g.y"]) and single["two.late"].dtype == bool
    assert single["two.late"].any() and not single["two.late"].all()
    assert np.array_equal(single["vec.y"], np.tile([1.5, -2.0], (1237, 1)).T)
    for name in single.names:
        assert np.array_equal(single[name], runs[7][0][name]), name
        assert np.array_equal(ens[name], runs[7][1][name]), name
        assert np.array_equal(single[name], ens[name][0]), name


def test_compiling_and_logging_stay_linear_in_the_number_of_signals():
    """A chain of Gains logging every signal: 4x the blocks costs about 4x the time (16x would be quadratic)."""
    import time
    from blocks.linear import Gain
    from blocks.sources import Constant

    def chain(n):
        d = Diagram("chain", dt=1.0, duration=3.0)
        d.add("c", Constant(value=1.0))
        prev = "c.y"
        for i in range(n):
            d.add(f"g{i}", Gain(k=1.0))
            d.connect(prev, f"g{i}.u")
            prev = f"g{i}.y"
        d.log = ["*"]
        t0 = time.process_time()
        r = sim.run(d)
        assert r[prev].tolist() == [1.0, 1.0, 1.0] and len(r.names) == n + 1
        return time.process_time() - t0
    # CPU time, best of two each, measured up to three times: a loaded machine inflates a single reading (seen once
    # at 9x), a quadratic cost would read 16x every time
    for _ in range(3):
        small = min(chain(1500) for _ in range(2))
        large = min(chain(6000) for _ in range(2))
        if large < 9 * small:
            break
    assert large < 9 * small, (small, large)
