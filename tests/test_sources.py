"""Sources against hand-written expressions (integer tick arithmetic for the edges) and, for Noise, against the
streams sim/block.py documents; every source's kernels on both backends, bit for bit."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from blocks.sources import Constant, Noise, Pulse, Ramp, RampTo, Step
from sim.errors import ParameterError
from sim.testing import assert_backends_agree, drive_block


def outputs(block, dt, K, seed=0, name="src", member=0):
    """The block's outputs over K ticks (interpreted kernels), member ``member`` of block ``name``."""
    block.name = name
    return drive_block(block, [()] * K, dt, seed=seed, member=member)[0]


def test_sources_have_no_inputs_and_no_feedthrough():
    for b in (Constant(), Constant(value=[1, 2]), Step(), Ramp(), Pulse(), Noise()):
        assert b.inputs == {} and b.outputs["y"].feedthrough == ()
        assert list(b.outputs) == ["y"]
        assert b.is_kernel_block() and b.is_stateless() and b.state_names == ()


def test_every_source_agrees_on_both_backends():
    for b in (Constant(value=2.5), Constant(value=[1, 2, 3]), Step(step_time=0.0105, initial=-1.0, final=3.0),
              Ramp(slope=2.0, start_time=0.005, initial=1.0), Pulse(amplitude=2.0, pulse_period=0.007, width=0.003,
                                                                     delay=0.002, baseline=-0.5),
              Noise(mean=0.2, std=0.3), Noise(mean=-1.0, std=2.0, kind="uniform")):
        assert_backends_agree(b, [()] * 40, dt=1e-3, seed=4, member=2)


def test_constant():
    assert outputs(Constant(value=2.5), 1e-3, 3) == [2.5, 2.5, 2.5]
    assert type(outputs(Constant(value=2), 1e-3, 1)[0]) is float
    v = Constant(value=[1, 2, 3])
    assert v.outputs["y"].shape == (3,) and v.constant_output
    y = outputs(v, 1e-3, 2)
    assert np.array_equal(y[0], [1.0, 2.0, 3.0])
    y[0][0] = 9.0                                   # a vector output is a new array: the parameter is untouched
    assert np.array_equal(v.value, [1.0, 2.0, 3.0]) and not v.value.flags.writeable
    with pytest.raises(ParameterError, match="Constant: value must be finite, got nan"):
        Constant(value=float("nan"))
    with pytest.raises(ParameterError, match="Constant: value must be a number"):
        Constant(value="one")


@pytest.mark.parametrize("dt", [1e-3, 0.1, 0.01])
def test_step_fires_exactly_at_its_tick_despite_round_off(dt):
    # k*dt is not exact; the step at k0*dt must still appear at tick k0 for every k0
    K = 400
    for k0 in range(0, K, 7):
        y = outputs(Step(step_time=k0 * (dt * 1.0) if k0 % 2 else k0 / round(1 / dt), initial=-1.0, final=3.0),
                    dt, K)
        assert y == [-1.0] * k0 + [3.0] * (K - k0), k0
    # between ticks: the first tick after the step time
    assert outputs(Step(step_time=0.0105), 1e-3, 14) == [0.0] * 11 + [1.0] * 3


def test_ramp():
    dt = 0.01
    y = outputs(Ramp(slope=2.0, start_time=0.5, initial=1.0), dt, 100)
    assert y == [1.0 + 2.0 * max(0.0, k * dt - 0.5) for k in range(100)]
    assert outputs(Ramp(), 0.1, 3) == pytest.approx([0.0, 0.1, 0.2])


@pytest.mark.parametrize("initial,final,rate", [(0.0, 52.0, 10.0), (5.0, -1.0, 3.0), (2.0, 2.0, 1.0)])
def test_ramp_to_and_its_rate(initial, final, rate):
    """y is the clamped line from (start, initial) at +-rate; rate its slope while it moves: against the closed
    form, on both backends; its rate integrates (rectangle rule) to the distance travelled."""
    dt, start, K = 1e-3, 0.2, 8000
    b = RampTo(start_time=start, initial=initial, final=final, rate=rate)
    assert list(b.outputs) == ["y", "rate"] and b.is_stateless() and b.inputs == {}
    got = assert_backends_agree(b, [()] * K, dt=dt)
    span = final - initial
    for k in range(0, K, 37):
        t = k * dt
        frac = min(max((t - start) * rate / abs(span), 0.0), 1.0) if span else 1.0
        y, r = got[k]
        assert y == pytest.approx(initial + frac * span, abs=1e-12), k
        if frac in (0.0, 1.0) and abs(t - start) > dt and (not span or abs(t - start - abs(span) / rate) > dt):
            assert r == 0.0, k                                   # before the start, after the end
        elif 0.0 < frac < 1.0 and min(abs(t - start), abs(t - start - abs(span) / rate)) > dt:
            assert r == math.copysign(rate, span), k             # moving
    assert sum(r for _, r in got) * dt == pytest.approx(span, abs=rate * dt)
    assert got[-1] == (final, 0.0)
    with pytest.raises(ParameterError, match="RampTo: rate must be"):
        RampTo(rate=0.0)


@pytest.mark.parametrize("dt,per,width,delay", [(1e-3, 0.1, 0.03, 0.05), (0.01, 0.2, 0.1, 0.0),
                                                (0.1, 0.7, 0.3, 0.2)])
def test_pulse_against_integer_tick_arithmetic(dt, per, width, delay):
    kp, kw, kd = round(per / dt), round(width / dt), round(delay / dt)
    K = 5 * kp + kd
    y = outputs(Pulse(amplitude=2.0, pulse_period=per, width=width, delay=delay, baseline=-0.5), dt, K)
    ref = [1.5 if k >= kd and (k - kd) % kp < kw else -0.5 for k in range(K)]
    assert y == ref


def test_pulse_phase_is_fmod():
    # the kernel takes tau % period (numba compiles %, not math.fmod): for tau >= 0 they are the same number
    rng = np.random.default_rng(3)
    for tau, per in zip(rng.uniform(0, 1e4, 2000), rng.uniform(1e-3, 3, 2000)):
        assert tau % per == math.fmod(tau, per)


def test_pulse_duty_and_limits():
    dt = 0.01
    y = outputs(Pulse(pulse_period=0.1, duty=0.25), dt, 40)
    assert y == [1.0 if k % 10 < 3 else 0.0 for k in range(40)]   # high for 0.025 s: ticks 0, 1, 2
    assert outputs(Pulse(pulse_period=0.1, duty=1.0), dt, 30) == [1.0] * 30
    assert outputs(Pulse(pulse_period=0.1, width=0.0), dt, 30) == [0.0] * 30
    with pytest.raises(ParameterError, match="Pulse: width must be <= pulse_period, got 2.0 > 1.0"):
        Pulse(width=2.0)
    with pytest.raises(ParameterError, match="Pulse: duty must be between 0 and 1, got 1.5"):
        Pulse(duty=1.5)
    with pytest.raises(ParameterError, match="Pulse: pulse_period must be > 0, got 0.0"):
        Pulse(pulse_period=0)


# ---------------------------------------------------------------------- Noise
def _stream(seed, name, member):
    """Member ``member``'s generator of block ``name`` (sim/block.py: SeedSequence(seed, (crc32(name), k)))."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(zlib.crc32(name.encode()),
                                                                                         member))))


def test_noise_draws_one_number_per_tick():
    g, u = Noise(), Noise(kind="uniform")
    assert (g.draws_per_tick, g.draw_kind) == (1, "normal") and (u.draws_per_tick, u.draw_kind) == (1, "uniform")


def test_noise_kernels_give_the_old_formulas_bits():
    # gaussian: mean + std*w; uniform: numpy's Generator.uniform(-a, a) = -a + (a - -a)*v, plus the mean
    K, seed, name = 3000, 3, "sensor.noise"
    y = outputs(Noise(mean=0.2, std=0.05), 1e-3, K, seed=seed, name=name, member=4)
    assert all(type(v) is float for v in y)
    y = np.array(y)
    assert y.tobytes() == (0.2 + _stream(seed, name, 4).standard_normal(K) * 0.05).tobytes()
    y = np.array(outputs(Noise(mean=-0.4, std=0.7, kind="uniform"), 1e-3, K, seed=seed, name=name, member=1))
    a = math.sqrt(3.0) * 0.7
    assert y.tobytes() == (-0.4 + _stream(seed, name, 1).uniform(-a, a, K)).tobytes()


@pytest.mark.parametrize("kind", ["gaussian", "uniform"])
def test_noise_statistics(kind):
    K, mean, std = 20000, -0.4, 0.7
    y = np.array(outputs(Noise(mean=mean, std=std, kind=kind), 1e-3, K, seed=5))
    assert abs(y.mean() - mean) < 4 * std / math.sqrt(K)
    assert abs(y.std() / std - 1) < 0.03
    assert abs(np.corrcoef(y[:-1], y[1:])[0, 1]) < 4 / math.sqrt(K)      # white
    if kind == "uniform":
        half = math.sqrt(3) * std
        assert y.min() >= mean - half and y.max() <= mean + half
    assert outputs(Noise(mean=2.0, std=0.0, kind=kind), 1e-3, 5) == [2.0] * 5


def test_noise_parameter_errors():
    with pytest.raises(ParameterError, match="Noise: std must be >= 0, got -1.0"):
        Noise(std=-1)
    with pytest.raises(ParameterError, match="Noise: kind must be one of .*did you mean 'uniform'"):
        Noise(kind="unifrom")


def test_noise_in_the_engine_member_alone_equals_member_in_ensemble():
    engine = pytest.importorskip("sim.engine")
    from sim.diagram import Diagram
    from blocks.linear import LTI
    d = Diagram("noisy", dt=1e-3, duration=1.5, seed=9)
    d.add("w", Noise(std=0.1))
    d.add("v", Noise(mean=1.0, std=0.3, kind="uniform"))
    d.add("p", LTI(sys={"tf": [[1], [0.05, 1]]}))
    d.add("s", Step(step_time=0.5))
    d.connect("w.y", "p.u")
    ens = engine.run(d, ensemble=4, log=["w.y", "v.y", "p.y", "s.y"])
    assert ens["p.y"].shape == (4, 1500)
    for k in range(4):
        alone = engine.run(d, members=[k], log=["w.y", "v.y", "p.y"])
        for s in ("w.y", "v.y", "p.y"):
            assert np.array_equal(alone[s], ens[s][k]), (s, k)
        # the engine's draws are the documented stream, tick k = draw k
        assert ens["w.y"][k].tobytes() == (0.0 + 0.1 * _stream(9, "w", k).standard_normal(1500)).tobytes()
        a = math.sqrt(3.0) * 0.3
        assert ens["v.y"][k].tobytes() == (1.0 + _stream(9, "v", k).uniform(-a, a, 1500)).tobytes()
    assert not np.array_equal(ens["w.y"][0], ens["w.y"][1])       # members differ from each other
    assert np.array_equal(ens["s.y"], np.tile((np.arange(1500) >= 500).astype(float), (4, 1)))


def test_docstrings_document_parameters_and_module_exports_blocks():
    import blocks.sources as src
    assert set(src.__all__) == {"Constant", "Step", "Ramp", "RampTo", "Pulse", "Noise"}
    for name in src.__all__:
        cls = getattr(src, name)
        docs = cls.parameter_docs()
        assert set(docs) == set(cls.parameters()) and all(docs.values()), name
