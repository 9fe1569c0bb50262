"""Monte Carlo ensembles in bounded memory (sim/montecarlo.py and its CLI glue), tested from outside: every
reduction equals the same number computed on a full in-memory run (``sim.run`` + ``sim.checks.evaluate``), bit for
bit, whatever the chunking and wherever the chunks ran; peak memory stays flat in N; the Wilson interval against its
closed form; the kept-member ranking against a brute force; a member that stops; the rerun commands; the CLI files.

Everything runs interpreted on small diagrams (a noisy PID loop of 800 ticks), except one test comparing the
compiled backend's rows and the memory test, which share one numba compilation of the same diagram structure.
"""

import csv
import json
import math
import shlex
import subprocess
import sys
import time
from pathlib import Path
from statistics import NormalDist

import numpy as np
import pytest

import sim
from sim.checks import evaluate, wilson_interval
from sim.errors import SimulationError, UserError
from sim.montecarlo import FIRST_KEPT, WORKING_FACTOR, decimate, plan_ensemble, run_ensemble

ROOT = Path(__file__).resolve().parent.parent

#: a noisy PID loop: each member has its own measurement noise; three checks of three kinds, each failing for some
#: members (about 26 % of members pass all three at seed 0); 4 signals x 800 ticks = 25,600 bytes per member
SMALL = """
name: mc-loop
dt: 1.0e-3
duration: 0.8
params: {kp: 4.0}
blocks:
  ref:   {type: Constant, value: 1.0}
  noise: {type: Noise, std: 0.05}
  meas:  {type: Sum, signs: '++'}
  pid:   {type: PID, kp: $kp, ki: 2.0, kd: 0.05, N: 100.0}
  plant: {type: LTI, sys: {tf: [[10.0], [1.0, 4.0, 10.0]]}}
wires: [ref.y -> pid.r, plant.y -> meas.u1, noise.y -> meas.u2, meas.y -> pid.y, pid.u -> plant.u]
log: [plant.y, pid.u, meas.y, noise.y]
checks:
  - {name: rise, kind: step, signal: plant.y, final: 1.0, rise_time: {max: 0.3}, overshoot: {max: 16.6}}
  - {name: effort, kind: bounds, signal: pid.u, start: 0.05, max: 4.75, min: -1.55}
  - {name: react, kind: latency, trigger: "meas.y > 0.2", response: "plant.y > 0.8", latency: {max: 0.19}}
"""
#: the same loop with looser limits: only a few members fail (6 of 120 at seed 0), so the kept members include
#: the passing ones closest to a limit
LOOSE = (SMALL.replace("overshoot: {max: 16.6}", "overshoot: {max: 17.05}")
         .replace("max: 4.75, min: -1.55", "max: 5.1, min: -1.95").replace("latency: {max: 0.19}",
                                                                          "latency: {max: 0.21}"))
#: one member blows up: boom.y = 1 / gate.y, and gate.y drops to 0 on the tick the member's noise first reaches
#: THRESHOLD (set between the largest and second-largest noise sample of the ensemble: one member only)
STOP_BLOCKS = """  zero:  {type: Constant, value: 0.0}
  one:   {type: Constant, value: 1.0}
  gate:  {type: Switch, threshold: THRESHOLD}
  boom:  {type: Product, ops: '*/'}
wires:"""
STOP_WIRES = ("pid.u -> plant.u,\n        zero.y -> gate.u1, noise.y -> gate.control, one.y -> gate.u2, "
              "one.y -> boom.u1, gate.y -> boom.u2]")
SIGNALS = ["plant.y", "pid.u", "meas.y", "noise.y"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("mc")
    (d / "small.yaml").write_text(SMALL)
    (d / "loose.yaml").write_text(LOOSE)
    return d


@pytest.fixture(scope="module")
def small(folder):
    return folder / "small.yaml"


@pytest.fixture(scope="module")
def full(small):
    """full(n, path=small, seed=0, members=None) -> (RunResult, outcomes): the whole ensemble in memory at once."""
    cache = {}

    def get(n, path=small, seed=0, members=None):
        key = (n, str(path), seed, tuple(members or ()))
        if key not in cache:
            d = sim.load(path)
            r = sim.run(d, ensemble=n, seed=seed, members=members, backend="interpreted")
            cache[key] = (r, evaluate(d.checks, r))
        return cache[key]
    return get


def memory_for(path, n, chunk, keep=0):
    """A budget (bytes) that makes chunks of exactly ``chunk`` members with ``keep`` members' signals kept: from
    one member's log size as the plan computes it (``member_bytes``)."""
    d = sim.load(path)
    p = plan_ensemble(d, list(range(n)), d.duration, memory=2**30, keep=0)
    cost = p.member_bytes * WORKING_FACTOR
    memory = int((n if keep == "all" else keep) * p.kept_member_bytes + chunk * cost + cost / 2)
    assert memory >= 2**20, "below the smallest budget --memory takes: pick a larger chunk"
    plan = plan_ensemble(d, list(range(n)), d.duration, memory=memory, keep=keep)
    assert plan.chunk == chunk, (plan.chunk, chunk)
    return memory


def read_csv(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def num(cell: str) -> float:
    """A members.csv cell as a float: empty is NaN (floats are written as their shortest round-trip repr)."""
    return math.nan if cell == "" else float(cell)


def same(a, b) -> bool:
    return np.array_equal(np.asarray(a, float), np.asarray(b, float), equal_nan=True)


def wilson_by_hand(k: int, n: int) -> tuple[float, float]:
    """The Wilson score interval in its count form: (k + z^2/2 -+ z sqrt(k (n-k) / n + z^2/4)) / (n + z^2)."""
    z = NormalDist().inv_cdf(0.975)
    centre = (k + z * z / 2) / (n + z * z)
    half = z / (n + z * z) * math.sqrt(k * (n - k) / n + z * z / 4)
    return centre - half, centre + half


def hand_margin(outcome, row: int) -> float:
    """The smallest distance of member ``row`` to a limit of its check, relative to the limit; -inf where a limited
    metric is undefined; +inf without limits."""
    out = math.inf
    for metric, lim in outcome.check.limits.items():
        v = float(outcome.metrics[metric][row])
        if math.isnan(v):
            return -math.inf
        if "max" in lim:
            out = min(out, (lim["max"] - v) / max(abs(lim["max"]), 1e-12))
        if "min" in lim:
            out = min(out, (v - lim["min"]) / max(abs(lim["min"]), 1e-12))
    return out


def brute_force_kept(outcomes, members: list, keep: int) -> list:
    """The kept members by the documented rule, over all members at once: the first FIRST_KEPT, then those that
    fail a check (worst margin first), then the rest by smallest margin; ties by member index; in member order."""
    first = set(members[:min(FIRST_KEPT, keep)])
    ranked = []
    for i, m in enumerate(members):
        failing = any(not o.passed[i] for o in outcomes)
        margin = min([hand_margin(o, i) for o in outcomes] + [math.inf])
        ranked.append((0 if m in first else 1 if failing else 2, margin, m))
    return sorted(m for _, _, m in sorted(ranked)[:keep])


def assert_rows_equal_full(mc, r, outcomes, rows=None):
    """Every check's metrics, passed flags and notes, and every final value, equal the full run's (bit for bit);
    ``rows``: the full run's rows of mc's members (default: all, in order)."""
    rows = list(range(r.n_members)) if rows is None else rows
    assert [o.check.name for o in mc.outcomes] == [o.check.name for o in outcomes]
    for got, want in zip(mc.outcomes, outcomes):
        name = want.check.name
        assert set(got.metrics) == set(want.metrics)
        for m, v in want.metrics.items():
            assert same(got.metrics[m], v[rows]), (name, m)
            assert same(mc.columns[f"{name}.{m}"], v[rows]), (name, m)
        assert np.array_equal(got.passed, want.passed[rows]), name
        assert mc.columns[f"{name}.passed"] == want.passed[rows].tolist()
        assert got.notes == [want.notes[i] for i in rows]
    for label, v in r.components():
        assert same(mc.columns[f"final.{label}"], np.asarray(v)[rows, -1]), label


# ---------------------------------------------------------------------- 1. reductions == the full in-memory run
@pytest.mark.parametrize("n, keep, kept, chunk", [
    (50, 0, 0, 27),            # nothing kept: 2 chunks (27 + 23)
    (137, 5, 5, 24),           # 6 chunks, the last of 17
    (173, None, 10, 27),       # the default rule: not all fit half the budget, so DEFAULT_KEEP (10)
    (200, "all", 200, 31),     # every member's signals kept: 7 chunks, the last of 14
])
def test_reductions_equal_the_full_in_memory_run(small, full, n, keep, kept, chunk):
    memory = memory_for(small, n, chunk, kept if keep is None else keep)
    assert n % chunk, "chunks must not divide the ensemble"
    mc = run_ensemble(small, ensemble=n, memory=memory, keep=keep, backend="interpreted")
    r, outcomes = full(n)
    assert mc.plan.chunk == chunk and len(mc.plan.chunks()) == -(-n // chunk)
    assert len(mc.info["timings"]["chunks_s"]) == -(-n // chunk)        # it did run chunk by chunk
    assert mc.columns["member"] == list(range(n)) and mc.n_members == n
    assert_rows_equal_full(mc, r, outcomes)
    assert sum(o.pass_rate for o in mc.outcomes) == sum(o.pass_rate for o in outcomes)
    if kept == 0:
        assert mc.kept is None
        return
    members = mc.kept.info["members"]
    assert len(members) == kept == mc.plan.keep and members == sorted(members)
    assert np.array_equal(mc.kept.t, r.t)
    for name in SIGNALS:
        assert np.array_equal(mc.kept.signals[name], r.signals[name][members]), name


# ---------------------------------------------------------------------- 2. the same whatever chunks and workers
@pytest.fixture(scope="module")
def reference_60(small, tmp_path_factory):
    """60 members, 4 kept, in this process with chunks of 27 members: (members.csv text, RunResult kept)."""
    mc = run_ensemble(small, ensemble=60, seed=9, memory=memory_for(small, 60, 27, 4), keep=4,
                      backend="interpreted")
    out = mc.save(tmp_path_factory.mktemp("ref") / "a")
    return (out / "members.csv").read_text(), mc


def _same_as_reference(reference, mc, out):
    text, ref = reference
    mc.save(out)
    assert (out / "members.csv").read_text() == text
    assert mc.kept.info["members"] == ref.kept.info["members"]
    for name in SIGNALS:
        assert np.array_equal(mc.kept.signals[name], ref.kept.signals[name])
    saved = np.load(out / "signals.npz")
    assert np.array_equal(saved["plant.y"], ref.kept.signals["plant.y"])


def test_identical_rows_whatever_the_chunking_and_local_workers(small, tmp_path, reference_60):
    text = reference_60[0]
    assert len(text.splitlines()) == 61
    one_chunk = run_ensemble(small, ensemble=60, seed=9, keep=4, backend="interpreted")
    assert len(one_chunk.plan.chunks()) == 1
    _same_as_reference(reference_60, one_chunk, tmp_path / "one")
    two = run_ensemble(small, ensemble=60, seed=9, memory=memory_for(small, 60, 27, 4), keep=4, workers=2,
                       backend="interpreted")
    assert two.info["workers"] == 2 and len(two.plan.chunks()) == 3
    _same_as_reference(reference_60, two, tmp_path / "two")


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None,
                                  silence_logs=40) as cluster:
        yield cluster


def test_identical_rows_on_a_dask_cluster(small, tmp_path, reference_60, dask_cluster):
    # workers=None, as the CLI passes it: the cluster's thread count
    mc = run_ensemble(small, ensemble=60, seed=9, memory=memory_for(small, 60, 27, 4), keep=4, workers=None,
                      scheduler=dask_cluster.scheduler_address, backend="interpreted")
    assert mc.info["scheduler"] and mc.info["workers"] == 2 and len(mc.plan.chunks()) == 3
    _same_as_reference(reference_60, mc, tmp_path / "dask")


def test_a_dask_ensemble_is_shared_among_the_clusters_workers(small, dask_cluster):
    mc = run_ensemble(small, ensemble=60, seed=9, keep=0, scheduler=dask_cluster.scheduler_address,
                      backend="interpreted")
    assert len(mc.plan.chunks()) == 2 and mc.info["workers"] == 2


# ---------------------------------------------------------------------- compiled backend: the same rows
@pytest.fixture(scope="module")
def compiled_small(small):
    """SMALL's loop compiled once into this session's cache (tests/conftest.py), shared by the tests below: the
    cache is keyed by the diagram's structure, so a longer --duration loads it."""
    pytest.importorskip("numba")
    r = sim.run(sim.load(small), members=[0], duration=0.01, backend="compiled")
    assert r.info["backend"] == "compiled"
    return small


def test_compiled_backend_gives_the_same_rows(compiled_small, tmp_path):
    memory = memory_for(compiled_small, 40, 27, 3)
    a = run_ensemble(compiled_small, ensemble=40, seed=5, memory=memory, keep=3, backend="compiled")
    b = run_ensemble(compiled_small, ensemble=40, seed=5, memory=memory, keep=3, backend="interpreted")
    assert (a.info["backend"], b.info["backend"]) == ("compiled", "interpreted")
    a.save(tmp_path / "a")
    b.save(tmp_path / "b")
    assert (tmp_path / "a" / "members.csv").read_text() == (tmp_path / "b" / "members.csv").read_text()
    assert a.kept.info["members"] == b.kept.info["members"]
    for name in SIGNALS:
        assert np.array_equal(a.kept.signals[name], b.kept.signals[name])


# ---------------------------------------------------------------------- 3. peak memory flat in N
_PEAK = ("import resource, sys\nfrom sim.cli import main\ncode = main(sys.argv[1:])\n"
         "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\nsys.exit(code)")


def _peak_rss_kib(path, sizes, folder) -> list[int]:
    """The peak resident memory (KiB) of ``graspsim run`` of each ensemble size, run side by side (one process
    each: the two cores)."""
    procs = [subprocess.Popen([sys.executable, "-c", _PEAK, "run", str(path), "--set", "duration=30", "--ensemble",
                               str(n), "--memory", "8MiB", "--keep", "none", "--backend", "compiled", "--quiet",
                               "--out", str(folder / str(n))], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for n in sizes]
    peaks = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        peaks.append(int(out.split()[-1]))
    return peaks


def test_peak_memory_is_flat_in_the_number_of_members(compiled_small, tmp_path):
    """One member logs 4 signals x 30,000 ticks = 960 kB, so 2,000 members' logs are 1.9 GB; --memory 8MiB runs
    them 5 at a time. The interpreter with numpy, scipy and numba's LLVM resident takes about 260 MB, which a
    ratio bound would mostly measure: 1.3x leaves ~80 MB, ten times the budget. So besides the ratio asked for,
    the honest bound is on the growth: from 200 to 2,000 members the peak may grow by at most twice the budget
    (the per-member rows of 2,000 members, 21 values each, and members.csv's text take under 2 MB)."""
    d = sim.load(compiled_small, overrides=["duration=30"])
    p = plan_ensemble(d, list(range(2000)), d.duration, memory="8MiB", keep=0)
    assert 0.9e6 < p.member_bytes < 1.1e6 and p.chunk == 5
    t0 = time.perf_counter()
    small_peak, large_peak = _peak_rss_kib(compiled_small, (200, 2000), tmp_path)
    assert time.perf_counter() - t0 < 60
    assert len(read_csv(tmp_path / "2000" / "members.csv")) == 2000
    assert large_peak <= 1.3 * small_peak, (small_peak, large_peak)
    assert large_peak - small_peak <= 2 * 8 * 1024, (small_peak, large_peak)         # KiB: twice --memory


# ---------------------------------------------------------------------- 4. the Wilson interval
@pytest.mark.parametrize("k, n", [(0, 20), (20, 20), (7, 20), (1, 1), (0, 1), (1, 29), (81, 263), (15, 148),
                                  (999, 1000), (5000, 10000), (3, 1_000_000)])
def test_wilson_interval_against_its_closed_form(k, n):
    lo, hi = wilson_interval(k, n)
    want_lo, want_hi = wilson_by_hand(k, n)
    assert lo == pytest.approx(want_lo, rel=1e-12, abs=1e-15)
    assert hi == pytest.approx(want_hi, rel=1e-12, abs=1e-15)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    z2 = NormalDist().inv_cdf(0.975) ** 2
    if k == 0:       # the closed forms at the ends: [0, z^2/(n+z^2)] and [n/(n+z^2), 1]
        assert lo == 0.0 and hi == pytest.approx(z2 / (n + z2), rel=1e-12)
    if k == n:
        assert hi == 1.0 and lo == pytest.approx(n / (n + z2), rel=1e-12)


def test_wilson_interval_published_values_and_no_trials():
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (score interval without continuity correction)
    for (k, n), (lo, hi) in {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605), (0, 20): (0.0, 0.1611),
                             (1, 29): (0.0061, 0.1718), (7, 20): (0.1812, 0.5671)}.items():
        got = wilson_interval(k, n)
        assert (round(got[0], 4), round(got[1], 4)) == (lo, hi), (k, n, got)
    assert wilson_interval(0, 0) == (0.0, 1.0)


@pytest.mark.parametrize("k, n", [(0, 20), (20, 20), (7, 20), (81, 263), (1, 29)])
def test_wilson_interval_against_statsmodels(k, n):
    proportion = pytest.importorskip("statsmodels.stats.proportion")
    lo, hi = proportion.proportion_confint(k, n, alpha=0.05, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((lo, hi), rel=1e-9, abs=1e-12)


# ---------------------------------------------------------------------- 5. --keep all over budget
def test_keep_all_over_budget_is_refused_before_anything_runs(run_cli, monkeypatch, small, tmp_path):
    import sim.engine

    def no_run(*a, **k):
        raise AssertionError("a member ran although the plan was refused")
    monkeypatch.setattr(sim.engine, "run", no_run)
    out = tmp_path / "never"
    t0 = time.perf_counter()
    code, text, err = run_cli("run", small, "--ensemble", 200, "--keep", "all", "--memory", "1MiB", "--out",
                              out, "--backend", "interpreted")
    assert time.perf_counter() - t0 < 5
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err and text == ""
    # 200 members x 25,600 bytes = 5,120,000 bytes = 4.9 MiB, more than the 1 MiB budget
    assert err.startswith("graspsim: error: --keep all:") and "4.9 MiB" in err and "1.0 MiB" in err
    assert "nothing was run" in err
    assert not out.exists()
    # the same refusal from Python, before any member runs
    with pytest.raises(UserError, match="nothing was run"):
        run_ensemble(small, ensemble=200, keep="all", memory="1MiB", backend="interpreted")


def test_keep_all_refusal_suggests_a_keep_that_fits(run_cli, small, tmp_path):
    code, _, err = run_cli("run", small, "--ensemble", 200, "--keep", "all", "--memory", "1MiB", "--out",
                           tmp_path / "x", "--backend", "interpreted")
    assert code == 2
    fit = int(err.split("Keep at most ")[1].split(" ")[0])
    # (1 MiB - one chunk of 1.5 x 25,600 bytes) / 25,600 bytes per kept member = 39.46
    assert fit == 39
    plan = plan_ensemble(sim.load(small), list(range(200)), 0.8, memory="1MiB", keep=fit)
    assert plan.keep == fit


def test_keep_all_refusal_suggests_a_memory_that_fits(run_cli, small, tmp_path):
    code, _, err = run_cli("run", small, "--ensemble", 40, "--keep", "all", "--memory", "1MiB", "--out",
                           tmp_path / "x", "--backend", "interpreted")
    assert code == 2
    suggested = err.split("raise the memory budget to ")[1].split(",")[0].replace(" ", "")
    plan_ensemble(sim.load(small), list(range(40)), 0.8, memory=suggested, keep="all")     # accepted


# ---------------------------------------------------------------------- 6. a member's rerun command
def _single_run_checks(folder) -> tuple[dict, dict]:
    """(check name -> {passed, metrics}, final values) of a single run's summary.json."""
    s = json.loads((folder / "summary.json").read_text())
    return {c["name"]: c for c in s["checks"]["checks"]}, s["final"]


def _assert_row_reproduced(row: dict, checks: dict, final: dict):
    for name, c in checks.items():
        assert row[f"{name}.passed"] == str(c["passed"]), name
        for m, v in c["metrics"].items():
            assert same(num(row[f"{name}.{m}"]), math.nan if v is None else v), (name, m)
    for label, v in final.items():
        assert num(row[f"final.{label}"]) == v, label


def test_a_members_rerun_command_reproduces_its_row(run_cli, monkeypatch, small, tmp_path):
    out = tmp_path / "ens"
    code, text, err = run_cli("run", small, "--ensemble", 40, "--seed", 3, "--set", "params.kp=4.5", "--keep",
                              2, "--memory", memory_for(small, 40, 27, 2), "--backend", "interpreted", "--out", out)
    assert code == 0, err
    rows = read_csv(out / "members.csv")
    assert [int(r["member"]) for r in rows] == list(range(40)) and {r["seed"] for r in rows} == {"3"}
    summary = json.loads((out / "summary.json").read_text())["ensemble_summary"]
    commands = {w["member"]: w["command"] for c in summary["checks"] for w in c["worst_members"]}
    printed = [line.split("rerun it alone: ")[1] for line in text.splitlines() if "rerun it alone: " in line]
    assert printed and set(printed) <= set(commands.values())
    for m, cmd in commands.items():
        assert cmd.startswith(f"graspsim run {small} --ensemble 40 --seed 3 --member {m} ") and \
            cmd.endswith(" --set params.kp=4.5")
    monkeypatch.chdir(tmp_path)                     # the command writes runs/<diagram name>/ where it runs
    for m in sorted(commands)[:3]:
        code, _, err = run_cli(*shlex.split(commands[m])[1:])
        assert code == 0, err
        _assert_row_reproduced(rows[m], *_single_run_checks(tmp_path / "runs" / "mc-loop"))


def test_a_rerun_command_keeps_the_duration(run_cli, monkeypatch, small, tmp_path):
    out = tmp_path / "ens"
    code, _, err = run_cli("run", small, "--ensemble", 6, "--duration", 0.5, "--keep", "none", "--backend",
                           "interpreted", "--out", out)
    assert code == 0, err
    rows = read_csv(out / "members.csv")
    summary = json.loads((out / "summary.json").read_text())["ensemble_summary"]
    w = summary["checks"][0]["worst_member"]
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(*shlex.split(w["command"])[1:])
    assert code == 0, err
    _assert_row_reproduced(rows[w["member"]], *_single_run_checks(tmp_path / "runs" / "mc-loop"))


# ---------------------------------------------------------------------- 7. a member that stops
@pytest.fixture(scope="module")
def stopping(folder, full):
    """(path, member that stops, its stop tick) of a 40-member loop where one member's 1/0 blows up."""
    r, _ = full(40)
    peak = r["noise.y"].max(axis=1)
    first, second = np.argsort(peak)[::-1][:2]
    threshold = float((peak[first] + peak[second]) / 2)
    text = SMALL.replace("wires:", STOP_BLOCKS.replace("THRESHOLD", repr(threshold)), 1).replace(
        "pid.u -> plant.u]", STOP_WIRES)
    path = folder / "stop.yaml"
    path.write_text(text)
    tick = int(np.argmax(r["noise.y"][first] >= threshold))
    return path, int(first), tick


@pytest.mark.parametrize("chunk", [27, 40])
def test_a_member_that_stops_fails_alone(stopping, full, chunk):
    path, m, tick = stopping
    n = 40
    memory = memory_for(path, n, chunk, "all") if chunk < n else None
    mc = run_ensemble(path, ensemble=n, keep="all", memory=memory, backend="interpreted")
    assert mc.plan.chunk == chunk
    # the diagram does stop that member, at that tick, when it runs alone
    with pytest.raises(SimulationError) as e:
        sim.run(sim.load(path), ensemble=n, members=[m], backend="interpreted")
    assert f"tick {tick})" in e.value.message and len(e.value.result.t) == tick + 1
    # it fails every check with the reason (the run's, naming the member), and is listed with its rerun command
    reason = mc.columns["stopped"][m]
    assert reason == e.value.message.replace(" became", f" (member {m}) became")
    assert sum(map(bool, mc.columns["stopped"])) == 1
    for o in mc.outcomes:
        assert not o.passed[m] and o.notes[m] == f"run stopped: {reason}"
        assert all(math.isnan(v[m]) for v in o.metrics.values())
    assert all(math.isnan(mc.columns[f"final.{s}"][m]) for s in SIGNALS)
    assert mc.stopped_members() == [{"member": m, "reason": reason,
                                     "command": f"graspsim run {path} --ensemble {n} --seed 0 --member {m}"}]
    assert mc.summary_json()["stopped_members"] == mc.stopped_members()
    # the other members' rows are those of the full in-memory run of the others
    others = [k for k in range(n) if k != m]
    r, outcomes = full(n, path=path, members=others)
    mask = [k != m for k in range(n)]
    for got, want in zip(mc.outcomes, outcomes):
        for metric, v in want.metrics.items():
            assert same(np.asarray(got.metrics[metric])[mask], v), (want.check.name, metric)
        assert np.array_equal(got.passed[mask], want.passed)
    for name in SIGNALS:
        assert same(np.asarray(mc.columns[f"final.{name}"])[mask], r.signals[name][:, -1])
        kept = mc.kept.signals[name]
        assert np.array_equal(kept[mask], r.signals[name])
        # its kept signals: what it computed, then NaN
        assert np.array_equal(kept[m, :tick + 1], e.value.result.signals[name])
        assert np.isnan(kept[m, tick + 1:]).all() and kept.shape[-1] == len(r.t)


def test_a_stopped_members_rerun_command_stops_the_same_way(run_cli, monkeypatch, stopping, tmp_path):
    path, m, tick = stopping
    code, text, err = run_cli("run", path, "--ensemble", 40, "--keep", "none", "--backend", "interpreted",
                              "--out", tmp_path / "ens")
    assert code == 0, err
    s = json.loads((tmp_path / "ens" / "summary.json").read_text())["ensemble_summary"]
    (stopped,) = s["stopped_members"]
    assert stopped["member"] == m and f"member {m} stopped: {stopped['reason']}" in text
    assert f"rerun it alone: {stopped['command']}" in text
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(*shlex.split(stopped["command"])[1:])
    assert code == 2 and stopped["reason"].replace(f" (member {m})", "") in err


# ---------------------------------------------------------------------- 8. which members are kept
@pytest.mark.parametrize("diagram, n, keep", [("small.yaml", 120, 8), ("loose.yaml", 120, 10)])
def test_kept_members_are_the_first_then_the_worst(folder, full, diagram, n, keep):
    path = folder / diagram
    r, outcomes = full(n, path=path)
    want = brute_force_kept(outcomes, list(range(n)), keep)
    failing = [i for i in range(n) if any(not o.passed[i] for o in outcomes)]
    assert set(range(FIRST_KEPT)) <= set(want)
    if diagram == "loose.yaml":      # few fail: all of them are kept, and the passing member closest to a limit
        assert len(failing) + FIRST_KEPT < keep and set(failing) <= set(want)
    else:                            # many fail: only the worst of them
        assert len(failing) > keep and set(want) - set(range(FIRST_KEPT)) <= set(failing)
    for chunk in (27, 31, None):
        memory = None if chunk is None else memory_for(path, n, chunk, keep)
        mc = run_ensemble(path, ensemble=n, memory=memory, keep=keep, backend="interpreted")
        assert mc.kept.info["members"] == want, chunk
        assert np.array_equal(mc.kept.signals["plant.y"], r.signals["plant.y"][want])
        assert mc.summary_json()["kept_members"] == want


def test_kept_members_follow_an_explicit_member_list(small, full):
    r, outcomes = full(60)
    members = [59, 3, 41, 7, 22, 58, 0, 33, 12, 45]       # rows in this order; the first three kept first
    mc = run_ensemble(small, ensemble=60, members=members, keep=5, backend="interpreted")
    assert mc.columns["member"] == members
    assert_rows_equal_full(mc, r, outcomes, members)
    sub = [type(o)(o.check, {k: v[members] for k, v in o.metrics.items()}, o.passed[members], members,
                   [o.notes[i] for i in members]) for o in outcomes]
    want = brute_force_kept(sub, members, 5)
    assert mc.kept.info["members"] == [m for m in members if m in want]      # in the run's member order
    assert np.array_equal(mc.kept.signals["pid.u"], r.signals["pid.u"][mc.kept.info["members"]])


# ---------------------------------------------------------------------- 9. the command line
def test_run_ensemble_writes_members_and_the_ensemble_summary(run_cli, small, full, tmp_path):
    out = tmp_path / "r"
    code, text, err = run_cli("run", small, "--ensemble", 50, "--keep", 4, "--backend", "interpreted", "--out",
                              out)
    assert code == 0, err
    r, outcomes = full(50)
    rows = read_csv(out / "members.csv")
    assert len(rows) == 50
    try:
        import pyarrow.parquet as pq
    except ImportError:
        assert not (out / "members.parquet").exists()
    else:
        table = pq.read_table(out / "members.parquet").to_pylist()
        assert [t["rise.overshoot"] for t in table] == [float(x["rise.overshoot"]) for x in rows]
    for o in outcomes:
        name = o.check.name
        assert [x[f"{name}.passed"] == "True" for x in rows] == o.passed.tolist()
        for m, v in o.metrics.items():
            assert same([num(x[f"{name}.{m}"]) for x in rows], v), (name, m)
    s = json.loads((out / "summary.json").read_text())
    e = s["ensemble_summary"]
    assert {"members", "passed", "checks", "rates", "metrics", "stopped_members", "kept_members", "plan"} <= set(e)
    assert e["members"] == 50 and e["stopped_members"] == [] and len(e["kept_members"]) == 4
    for c, o in zip(e["checks"], outcomes):
        k = int(o.passed.sum())
        assert c["pass_rate"] == k / 50
        assert c["pass_rate_ci95"] == pytest.approx(wilson_by_hand(k, 50), rel=1e-12)
        for m, v in o.metrics.items():
            d = c["metrics"][m]
            assert list(d) == ["min", "p05", "median", "p95", "max"]
            ok = v[~np.isnan(v)]
            if len(ok):
                assert [d["min"], d["p05"], d["median"], d["p95"], d["max"]] == pytest.approx(
                    [ok.min(), *np.percentile(ok, [5, 50, 95]), ok.max()], rel=1e-12)
            else:
                assert set(d.values()) == {None}
        lo, hi = c["pass_rate_ci95"]
        assert f"check {o.check.name}: {k:,} of 50 pass ({100 * k / 50:.2f} %, 95 % interval {100 * lo:.2f}-" \
               f"{100 * hi:.2f} %" in text
    assert s["checks"]["checks"] == e["checks"]
    assert np.load(out / "signals.npz")["plant.y"].shape == (4, 800)


def test_run_ensemble_of_the_grasp_reports_rates_and_metric_distributions(run_cli, tmp_path):
    """The grasp's own columns (reports.grasp_summary), its boolean rates and numeric distributions; 5.5 s of the
    stable grasp (Phase 3 starts near 4.4 s with the 10 mm/s approach), 2 members."""
    from reports.grasp_summary import columns, member_metrics
    path = ROOT / "diagrams" / "stable_grasp.yaml"
    out = tmp_path / "g"
    code, text, err = run_cli("run", path, "--ensemble", 2, "--seed", 2, "--duration", 5.5, "--keep", "none",
                              "--backend", "interpreted", "--out", out)
    assert code == 0, err
    r = sim.run(sim.load(path), ensemble=2, seed=2, duration=5.5, backend="interpreted")
    want = [columns(m) for m in member_metrics(r)]
    rows = read_csv(out / "members.csv")
    for key in want[0]:
        if isinstance(want[0][key], bool):
            assert [x[key] for x in rows] == [str(w[key]) for w in want], key
        else:
            assert same([num(x[key]) for x in rows], [math.nan if w[key] is None else w[key] for w in want]), key
    e = json.loads((out / "summary.json").read_text())["ensemble_summary"]
    for key in ("held", "dropped"):
        k = sum(w[key] for w in want)
        assert e["rates"][key]["count"] == k and e["rates"][key]["n"] == 2 and e["rates"][key]["rate"] == k / 2
        assert e["rates"][key]["ci95"] == pytest.approx(wilson_by_hand(k, 2), rel=1e-12, abs=1e-15)
    phase3 = np.array([w["phase3"] for w in want], float)
    assert not np.isnan(phase3).any()
    d = e["metrics"]["phase3"]
    assert [d["min"], d["p05"], d["median"], d["p95"], d["max"]] == pytest.approx(
        [phase3.min(), *np.percentile(phase3, [5, 50, 95]), phase3.max()], rel=1e-12)
    assert set(e["metrics"]) & {"slip", "finger1.detected", "finger1.lag"} and not set(e["metrics"]) & set(e["rates"])
    assert "grasp success rate (object held)" in text


def test_check_ensemble_json_gives_the_pass_rate_interval(run_cli, small, full):
    code, out, err = run_cli("check", small, "--ensemble", 50, "--json", "--backend", "interpreted",
                             "--memory", memory_for(small, 50, 27))
    obj = json.loads(out)
    _, outcomes = full(50)
    assert code == (0 if all(o.ok for o in outcomes) else 1)
    assert obj["members"] == 50 and obj["stopped_members"] == []
    for c, o in zip(obj["checks"], outcomes):
        k = int(o.passed.sum())
        assert c["pass_rate"] == k / 50 and c["failed_members"] == 50 - k
        assert c["pass_rate_ci95"] == pytest.approx(wilson_by_hand(k, 50), rel=1e-12)


def test_log_every_decimates_the_kept_signals_not_the_checks(run_cli, folder, small, full, tmp_path):
    r, outcomes = full(12)
    out = tmp_path / "k"
    code, _, err = run_cli("run", small, "--ensemble", 12, "--keep", "all", "--log-every", 7, "--backend",
                           "interpreted", "--out", out)
    assert code == 0, err
    saved = np.load(out / "signals.npz")
    assert np.array_equal(saved["t"], r.t[::7]) and len(saved["t"]) == 115
    for name in SIGNALS:
        assert np.array_equal(saved[name], r.signals[name][:, ::7])
    rows = read_csv(out / "members.csv")
    coarse = evaluate(sim.load(small).checks, decimate(r, 7))
    differs = False
    for o, c in zip(outcomes, coarse):
        for m, v in o.metrics.items():
            got = [num(x[f"{o.check.name}.{m}"]) for x in rows]
            assert same(got, v), (o.check.name, m)             # every tick, not every 7th
            differs |= not same(got, c.metrics[m])
    assert differs                      # and that is not the same thing here (rise times are in 1 ms, not 7 ms)
    assert same([num(x["final.plant.y"]) for x in rows], r["plant.y"][:, -1])
    # the file's log_every: the same
    (folder / "every7.yaml").write_text(SMALL.replace("log: [", "log_every: 7\nlog: ["))
    code, _, err = run_cli("run", folder / "every7.yaml", "--ensemble", 12, "--keep", "all", "--backend",
                           "interpreted", "--out", tmp_path / "f")
    assert code == 0, err
    assert (tmp_path / "f" / "members.csv").read_text() == (out / "members.csv").read_text()
    assert np.array_equal(np.load(tmp_path / "f" / "signals.npz")["pid.u"], saved["pid.u"])


def test_sweep_with_ensembles_reports_pass_rate_intervals(run_cli, folder, tmp_path):
    sweep = folder / "sweep.yaml"
    sweep.write_text("diagram: small.yaml\nseed: 2\nensemble: 20\ngrid:\n  params.kp: [3.5, 4.5]\n")
    code, _, err = run_cli("sweep", sweep, "--out", tmp_path / "s", "--backend", "interpreted")
    assert code == 0, err
    rows = read_csv(tmp_path / "s" / "results.csv")
    assert len(rows) == 2
    for row in rows:
        d = sim.load(folder / "small.yaml", overrides=[f"params.kp={row['params.kp']}"])
        res = sim.run(d, ensemble=20, seed=int(row["seed"]), backend="interpreted")
        for o in evaluate(d.checks, res):
            k = int(o.passed.sum())
            assert float(row[f"{o.check.name}.pass_rate"]) == k / 20
            assert json.loads(row[f"{o.check.name}.pass_rate_ci95"]) == pytest.approx(wilson_by_hand(k, 20),
                                                                                     rel=1e-12, abs=1e-15)
