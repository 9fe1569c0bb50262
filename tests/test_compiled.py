"""The compiled backend: the same bits as the interpreted one, its cache, its fallbacks and its error messages."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sim
from sim.diagram import Diagram
from sim.errors import BlockFailure, SimulationError, UserError
from blocks.pid import PID
from tests.kernel_blocks import Counter, Lag, Noisy, PythonOnly, Untypable

ROOT = Path(__file__).resolve().parent.parent


def _loop(kind="normal", extra=None, period=1) -> Diagram:
    """PID -> Lag plant -> Noisy measurement -> PID, with a slower counter: floats, bools, vectors, draws,
    held outputs of a period-3 block."""
    d = Diagram("compiled-loop", dt=1e-3, duration=0.7, seed=5)
    d.add("pid", PID(kp=2, ki=1, kd=0.05, N=100, lower=-1.5, upper=1.5, anti_windup="clamping"))
    d.add("plant", Lag(a=0.995, b=0.01))
    d.add("meas", Noisy(std=0.02, kind=kind))
    c = d.add("count", Counter())
    c.period, c.offset = period, (1 if period > 1 else 0)
    d.connect("plant.y", "meas.u")
    d.connect("meas.y", "pid.y")
    d.connect("pid.u", "plant.u")
    if extra:
        extra(d)
    d.log = ["*"]
    return d


def _same(a, b):
    assert a.names == b.names
    for name in a.names:
        assert a[name].dtype == b[name].dtype and a[name].shape == b[name].shape, name
        assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), name


@pytest.mark.parametrize("kind, period", [("normal", 1), ("uniform", 3)])
def test_compiled_equals_interpreted_single_and_ensemble(kind, period):
    d = _loop(kind, period=period)
    single_i = sim.run(d, backend="interpreted")
    single_c = sim.run(d, backend="compiled")
    assert single_c.info["backend"] == "compiled" and single_i.info["backend"] == "interpreted"
    _same(single_i, single_c)
    ens_i = sim.run(d, ensemble=8, backend="interpreted")
    ens_c = sim.run(d, ensemble=8, backend="compiled")
    _same(ens_i, ens_c)
    assert ens_c["meas.w"].shape == (8, 2, 700) and ens_c["meas.positive"].dtype == bool
    for k in (0, 5):                                        # member k equals member k run alone, either way
        alone = sim.run(d, members=[k], backend="interpreted")
        for name in alone.names:
            assert np.array_equal(ens_c[name][k], alone[name]), name
    assert np.ptp(ens_c["plant.y"][:, 0]) > 0              # members differ (their own random initial states)
    if period == 3:
        counts = ens_c["count.y"][0]
        assert counts[:8].tolist() == [0, 0, 0, 0, 1, 1, 1, 2]  # due at ticks 1, 4, 7, ...: held between


def test_one_compilation_serves_every_parameter_value_and_ensemble_size():
    from sim import compiled as comp
    from sim.engine import compile_diagram
    a, b = _loop(), _loop()
    b.blocks["pid"] = PID(kp=5, ki=0.1, kd=0.0, N=50, lower=-1.0, upper=1.0, anti_windup="clamping")
    assert comp.structure_key(compile_diagram(a)) == comp.structure_key(compile_diagram(b))
    c = _loop(period=3)
    assert comp.structure_key(compile_diagram(a)) != comp.structure_key(compile_diagram(c))
    # which signals are logged is data too
    assert comp.structure_key(compile_diagram(a, log=["plant.y"])) == comp.structure_key(compile_diagram(a))
    sim.run(a, backend="compiled")                        # compiles (or loads) the structure once
    r = sim.run(b, ensemble=3, backend="compiled")
    assert comp.is_cached(compile_diagram(b)) and r.info["compile_s"] < 1.0     # the one compilation, reused
    assert np.array_equal(r["pid.u"], sim.run(b, ensemble=3, backend="interpreted")["pid.u"])
    few = sim.run(b, ensemble=3, backend="compiled", log=["meas.w", "count.y"])
    assert few.info["compile_s"] < 1.0 and few.names == ["meas.w", "count.y"]
    _same(few, sim.run(b, ensemble=3, backend="interpreted", log=["meas.w", "count.y"]))


def test_an_edited_kernel_module_compiles_again(tmp_path, monkeypatch):
    """The key covers the source of every module defining a kernel: an edit anywhere in it changes the key."""
    from sim import compiled as comp
    from sim.engine import compile_diagram
    d = _loop()
    key = comp.structure_key(compile_diagram(d))
    real = comp._code_text
    monkeypatch.setattr(comp, "_code_text", lambda f: real(f) + ("# edited" if f.__module__ == "tests.kernel_blocks"
                                                                 else ""))
    assert comp.structure_key(compile_diagram(d)) != key


SCRIPT = """
import json, sys
sys.path.insert(0, {root!r})
import numpy as np, sim
from tests.test_compiled import _loop
r = sim.run(_loop(), ensemble=4, backend=sys.argv[1])
print(json.dumps({{"backend": r.info["backend"], "reason": r.info["backend_reason"],
                  "compile_s": r.info["compile_s"], "sum": float(np.sum(r["pid.u"])),
                  "bits": r["pid.u"].tobytes().hex()[:4000]}}))
"""


def _python(args, cache, wait=True):
    env = {**os.environ, "GRASPSIM_CACHE_DIR": str(cache), "NUMBA_CACHE_DIR": str(Path(cache) / "numba")}
    cmd = [sys.executable, "-c", SCRIPT.format(root=str(ROOT)), *args]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    return p if not wait else _done(p)


def _done(p):
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def test_two_processes_compile_at_once_then_a_third_loads_the_cache(tmp_path):
    cache = tmp_path / "cache"
    a, b = _python(["compiled"], cache, wait=False), _python(["compiled"], cache, wait=False)
    ra, rb = _done(a), _done(b)
    assert ra["bits"] == rb["bits"] and ra["backend"] == rb["backend"] == "compiled"
    assert len(list((cache / "loops").glob("loop_*.py"))) == 1
    assert not list((cache / "loops").glob(".*tmp"))
    rc = _python(["auto"], cache)                        # a fresh process: auto takes the cached compilation
    assert rc["backend"] == "compiled" and rc["reason"] == "its compilation is cached"
    assert rc["bits"] == ra["bits"] and rc["compile_s"] < 5.0
    interp = _python(["interpreted"], cache)
    assert interp["bits"] == ra["bits"]
    out = subprocess.run([sys.executable, "-m", "sim.cli", "cache", "info"], capture_output=True, text=True,
                         env={**os.environ, "GRASPSIM_CACHE_DIR": str(cache)}, cwd=ROOT)
    assert "compiled loops: 1" in out.stdout and "compiled-loop" in out.stdout
    out = subprocess.run([sys.executable, "-m", "sim.cli", "cache", "clear"], capture_output=True, text=True,
                         env={**os.environ, "GRASPSIM_CACHE_DIR": str(cache)}, cwd=ROOT)
    assert "removed 1 compiled loop" in out.stdout and not (cache / "loops").exists()


def test_auto_interprets_a_small_cold_run_and_compiles_a_large_one(monkeypatch):
    from sim import engine
    d = _loop()
    monkeypatch.setattr("sim.compiled.is_cached", lambda c: False)
    r = sim.run(d, backend="auto")
    assert r.info["backend"] == "interpreted" and "small cold run" in r.info["backend_reason"]
    monkeypatch.setattr(engine, "AUTO_WORK", 100)
    r = sim.run(d, backend="auto")
    assert r.info["backend"] == "compiled" and "large run" in r.info["backend_reason"]


def test_an_interpreted_only_block_runs_interpreted_and_says_why():
    d = _loop(extra=lambda d: (d.add("twice", PythonOnly()), d.connect("plant.y", "twice.u")))
    r = sim.run(d, ensemble=2, backend="auto")
    assert r.info["backend"] == "interpreted"
    assert "block twice (PythonOnly) is interpreted-only" in r.info["backend_reason"]
    assert np.array_equal(r["twice.y"], 2.0 * r["plant.y"])
    with pytest.raises(UserError, match=r"--backend compiled: block twice \(PythonOnly\) is interpreted-only"):
        sim.run(d, backend="compiled")


def test_a_kernel_numba_cannot_compile_falls_back_naming_the_block(monkeypatch):
    from sim import engine
    d = _loop(extra=lambda d: (d.add("odd", Untypable()), d.connect("plant.y", "odd.u")))
    monkeypatch.setattr(engine, "AUTO_WORK", 1)              # auto tries to compile this small run
    r = sim.run(d, ensemble=2, backend="auto")
    assert r.info["backend"] == "interpreted"
    assert "block odd (Untypable) could not be compiled by numba" in r.info["backend_reason"]
    assert np.array_equal(r["odd.y"], r["plant.y"])
    with pytest.raises(UserError, match=r"block odd \(Untypable\) could not be compiled by numba"):
        sim.run(d, backend="compiled")


def test_a_block_raising_in_compiled_code_is_located_by_an_interpreted_rerun():
    d = _loop(extra=lambda d: d.blocks.__setitem__("count", Counter(fail_at=123)))
    with pytest.raises(BlockFailure) as exc:
        sim.run(d, ensemble=3, backend="compiled")
    msg = str(exc.value)
    assert "count (Counter) raised ValueError: the counter failed at t = 0.123 s (tick 123) (member 0)" in msg, msg
    assert exc.value.result.info["backend"] == "interpreted"
    assert len(exc.value.result.t) == 123


def test_nan_in_compiled_code_names_signal_member_and_tick():
    d = _loop(extra=lambda d: d.blocks.__setitem__("count", Counter(nan_at=40, nan_member=2)))
    with pytest.raises(SimulationError) as ec:
        sim.run(d, ensemble=4, backend="compiled")
    with pytest.raises(SimulationError) as ei:
        sim.run(d, ensemble=4, backend="interpreted")
    assert str(ec.value) == str(ei.value)
    assert str(ec.value).startswith("count.y (member 2) became NaN at t = 0.04 s (tick 40)")
    _same(ec.value.result, ei.value.result)
    assert len(ec.value.result.t) == 41


def test_dump_loop_shows_the_compiled_source():
    out = subprocess.run([sys.executable, "-m", "sim.cli", "run", "diagrams/pid_step.yaml", "--dump-loop",
                          "--backend", "compiled"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "@njit(cache=True)" in out.stdout and "def run_loop(" in out.stdout


# ---------------------------------------------------------------------- every shipped diagram
SHIPPED = sorted(p.name for p in (ROOT / "diagrams").glob("*.yaml"))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_diagram_gives_the_same_bits_compiled(name):
    """Each shipped diagram, compiled and interpreted: a single run over its whole duration, and an ensemble of 8
    over its first 1.5 s (the stable grasp: its whole 8 s), with member 6 of the compiled ensemble equal to member
    6 run alone interpreted. The compiled runs share the blocks' kernels, compiled once in this process."""
    d = sim.load(ROOT / "diagrams" / name)
    single_i = sim.run(d, backend="interpreted")
    single_c = sim.run(d, backend="compiled")
    assert single_c.info["backend"] == "compiled", single_c.info["backend_reason"]
    _same(single_i, single_c)
    short = None if name == "stable_grasp.yaml" else min(1.5, d.duration)
    ens_c = sim.run(d, ensemble=8, duration=short, backend="compiled")
    alone = sim.run(d, members=[6], duration=short, backend="interpreted")
    for sig in alone.names:
        assert np.array_equal(ens_c[sig][6], alone[sig], equal_nan=alone[sig].dtype.kind == "f"), sig
    if name in ("stable_grasp.yaml", "pid_step.yaml", "finger_bend.yaml"):
        _same(ens_c, sim.run(d, ensemble=8, duration=short, backend="interpreted"))


def test_split_ensemble_and_sweep_compiled_equal_one_process(tmp_path):
    """Members split over 2 worker processes, compiled (the workers share the cache folder: one compiles, the
    other loads or compiles the same file), equal the one-process interpreted ensemble bit for bit."""
    from sim.sweep import run_split
    path = ROOT / "diagrams" / "pid_step.yaml"
    text = path.read_text().replace("  ref:   {type: Constant, value: 1.0}",
                                    "  ref:   {type: Constant, value: 1.0}\n  w:     {type: Noise, std: 0.01}\n"
                                    "  sum:   {type: Sum, signs: '++'}").replace(
        "  - plant.y -> pid.y", "  - plant.y -> sum.u1\n  - w.y -> sum.u2\n  - sum.y -> pid.y").replace(
        "log: [plant.y, pid.u, ref.y, sat.y]", "log: [plant.y, pid.u, ref.y, sat.y, w.y]")
    f = tmp_path / "noisy_pid.yaml"
    f.write_text(text)
    d = sim.load(f)
    one = sim.run(d, ensemble=6, backend="interpreted")
    split, _ = run_split(f, ensemble=6, workers=2, backend="compiled")
    for sig in one.names:
        assert np.array_equal(one[sig], split[sig]), sig
    assert np.ptp(one["w.y"]) > 0


def test_a_fresh_process_loads_a_generated_kernel_diagram_from_the_cache():
    """The hand plant's kernels are generated (exec'd) functions: their compiled code is cached with the loop and
    a fresh process loads it instead of compiling (this session's cache holds finger_bend from the tests above,
    or this test compiles it first)."""
    path = ROOT / "diagrams" / "finger_bend.yaml"
    sim.run(sim.load(path), duration=0.01, backend="compiled")
    script = (f"import sys, json; sys.path.insert(0, {str(ROOT)!r}); import sim; "
              f"r = sim.run(sim.load({str(path)!r}), duration=0.01, backend='compiled'); "
              f"print(json.dumps([r.info['backend'], r.info['compile_s']]))")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    backend, compile_s = json.loads(out.stdout.strip().splitlines()[-1])
    assert backend == "compiled" and compile_s < 5.0, (compile_s, out.stderr[-2000:])
