"""Sweeps and split ensembles (sim/sweep.py): the same table or the same bits wherever and in whatever order the
work ran (1 process, 2 local processes, a Dask LocalCluster), resume, seeds, errors."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import sim
from sim.cli import main
from sim.errors import SimulationError, UserError
from sim.sweep import chunks, point_seed, points, load_sweep, read_table, run_split, run_sweep

ROOT = Path(__file__).resolve().parent.parent
FINGER_BEND = ROOT / "diagrams" / "finger_bend.yaml"

LOOP = """
name: noisy-loop
dt: 1.0e-3
duration: 1.5
params: {kp: 2.0, kd: 0.05}
blocks:
  ref:   {type: Constant, value: 1.0}
  noise: {type: Noise, std: 0.02}
  meas:  {type: Sum, signs: '++'}
  pid:   {type: PID, kp: $kp, ki: 1.0, kd: $kd, N: 100.0}
  plant: {type: LTI, sys: {tf: [[1.0], [1.0, 2.0, 1.0]]}}
wires: [ref.y -> pid.r, plant.y -> meas.u1, noise.y -> meas.u2, meas.y -> pid.y, pid.u -> plant.u]
log: [plant.y, pid.u]
checks:
  - {name: rise, kind: step, signal: plant.y, final: 1.0, rise_time: {max: 0.9}, overshoot: {max: 15}}
"""


@pytest.fixture(scope="module")
def loop_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    (d / "loop.yaml").write_text(LOOP)
    (d / "grid.yaml").write_text("diagram: loop.yaml\nseed: 11\ngrid:\n  params.kp: [1.0, 3.0, 6.0]\n"
                                 "  params.kd: {start: 0.0, stop: 0.1, num: 2}\n")
    (d / "lhs.yaml").write_text("diagram: loop.yaml\nseed: 5\nensemble: 3\nset: [duration=1.0]\n"
                                "sample:\n  n: 4\n  ranges: {params.kp: [1.0, 6.0], params.kd: [0.0, 0.1]}\n")
    return d


@pytest.fixture(scope="module")
def grid_once(loop_dir, tmp_path_factory):
    """The grid sweep on 1 worker (this process), run once for the module: (summary, out folder)."""
    out = tmp_path_factory.mktemp("grid") / "a"
    return run_sweep(loop_dir / "grid.yaml", out=out, workers=1), out


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
                                  silence_logs=40) as c:
        yield c


def test_grid_table_identical_on_1_and_2_workers_and_dask(loop_dir, tmp_path, cluster, grid_once):
    a, a_out = grid_once
    run_sweep(loop_dir / "grid.yaml", out=tmp_path / "b", workers=2)
    run_sweep(loop_dir / "grid.yaml", out=tmp_path / "c", scheduler=cluster.scheduler_address)
    text = (a_out / "results.csv").read_text()
    assert text == (tmp_path / "b" / "results.csv").read_text() == (tmp_path / "c" / "results.csv").read_text()
    assert a["points"] == 6 and a["ran"] == 6
    rows = read_table(a_out / "results.csv")
    assert [(float(r["params.kp"]), float(r["params.kd"])) for r in rows] == \
        [(kp, kd) for kp in (1.0, 3.0, 6.0) for kd in (0.0, 0.1)]
    # each row is exactly the run of its point: its overrides and its seed
    r = rows[3]
    d = sim.load(loop_dir / "loop.yaml", overrides=[f"params.kp={r['params.kp']}", f"params.kd={r['params.kd']}"])
    res = sim.run(d, seed=int(r["seed"]))
    y = res["plant.y"]
    assert float(r["rise.overshoot"]) == pytest.approx(max(0.0, 100 * (y.max() - 1.0)), abs=1e-12)
    assert r["rise.passed"] == str(bool(y.max() <= 1.15 and float(r["rise.rise_time"]) <= 0.9))
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(a_out / "results.parquet").to_pylist()
    assert [t["rise.overshoot"] for t in table] == [float(x["rise.overshoot"]) for x in rows]
    assert (a_out / "summary.png").stat().st_size > 1000


def test_point_seeds_come_from_the_sweep_seed_and_coordinates_only(loop_dir, tmp_path, grid_once):
    spec, _ = load_sweep(loop_dir / "grid.yaml")
    rows = read_table(grid_once[1] / "results.csv")
    # the same points listed in another order give the same rows
    (loop_dir / "grid_reversed.yaml").write_text(
        "diagram: loop.yaml\nseed: 11\ngrid:\n  params.kp: [6.0, 3.0, 1.0]\n  params.kd: [0.1, 0.0]\n")
    rev = read_table(run_sweep(loop_dir / "grid_reversed.yaml", out=tmp_path / "b")["files"][0])
    key = lambda r: (r["params.kp"], r["params.kd"])                            # noqa: E731
    strip = lambda r: {k: v for k, v in r.items() if k != "point"}              # noqa: E731
    assert sorted(map(strip, rows), key=key) == sorted(map(strip, rev), key=key)
    for r, c in zip(rows, points(spec)):
        assert int(r["seed"]) == point_seed(11, c)
    assert len({r["seed"] for r in rows}) == len(rows)
    assert point_seed(12, points(spec)[0]) != point_seed(11, points(spec)[0])


def test_resume_skips_finished_points(loop_dir, tmp_path, grid_once):
    first, done = grid_once
    out = tmp_path / "s"
    shutil.copytree(done, out)
    text = (out / "results.csv").read_text()
    (out / "points" / "00002.json").unlink()                    # interrupted before this point finished
    (out / "points" / "00004.json").write_text("{not json")     # ... or while writing it
    again = run_sweep(loop_dir / "grid.yaml", out=out)
    assert (first["ran"], again["ran"], again["resumed"]) == (6, 2, 4)
    assert (out / "results.csv").read_text() == text
    # a changed diagram invalidates every point
    (loop_dir / "loop2.yaml").write_text(LOOP.replace("std: 0.02", "std: 0.03"))
    (loop_dir / "grid2.yaml").write_text((loop_dir / "grid.yaml").read_text().replace("loop.yaml", "loop2.yaml"))
    shutil.copytree(out, tmp_path / "s2")
    assert run_sweep(loop_dir / "grid2.yaml", out=tmp_path / "s2")["ran"] == 6


def test_latin_hypercube_with_ensembles(loop_dir, tmp_path):
    s = run_sweep(loop_dir / "lhs.yaml", out=tmp_path / "l")
    rows = read_table(tmp_path / "l" / "results.csv")
    assert s["points"] == 4 and len(rows) == 4
    kp = sorted(float(r["params.kp"]) for r in rows)
    # Latin hypercube: one point in each quarter of every range
    assert [int((k - 1.0) / 5.0 * 4) for k in kp] == [0, 1, 2, 3]
    assert {"rise.pass_rate", "rise.overshoot.median", "rise.overshoot.p95"} <= set(rows[0])
    r = rows[0]
    res = sim.run(sim.load(loop_dir / "loop.yaml", overrides=["duration=1.0", f"params.kp={r['params.kp']}",
                                                               f"params.kd={r['params.kd']}"]),
                  ensemble=3, seed=int(r["seed"]))
    over = np.maximum(0.0, 100 * (res["plant.y"].max(axis=1) - 1.0))
    assert float(r["rise.overshoot.median"]) == pytest.approx(np.median(over), abs=1e-12)
    assert float(r["rise.overshoot.max"]) == pytest.approx(over.max(), abs=1e-12)


def test_a_point_the_diagram_refuses_is_a_failed_row(loop_dir, tmp_path):
    (loop_dir / "badpoint.yaml").write_text("diagram: loop.yaml\ngrid:\n  params.kp: [1.0, .inf]\n")
    run_sweep(loop_dir / "badpoint.yaml", out=tmp_path / "e")
    rows = read_table(tmp_path / "e" / "results.csv")
    assert rows[0]["error"] == "" and rows[0]["passed"] in ("True", "False")
    assert rows[1]["passed"] == "False" and "kp" in rows[1]["error"]


@pytest.mark.parametrize("text, message", [
    ("diagram: loop.yaml\ngrid: {params.kq: [1]}\n", "bad.yaml:2:8: grid.params.kq: loop.yaml has no key 'kq' "
                                                      "under params; did you mean kp?"),
    ("diagram: loop.yaml\ngrid: {params.kp: [1]}\nset: [blocks.pid.kq=1]\n", "unknown parameter of PID"),
    ("diagram: loop.yaml\n", "exactly one of grid or sample"),
    ("diagram: nope.yaml\ngrid: {params.kp: [1]}\n", "no diagram file"),
    ("diagram: loop.yaml\ngird: {params.kp: [1]}\n", "did you mean grid?"),
    ("diagram: loop.yaml\nsample: {n: 3, ranges: {params.kp: [2, 1]}}\n", "low <= high"),
    ("diagram: loop.yaml\ngrid: {params.kp: {start: 0, stop: 1}}\n", "num"),
])
def test_bad_sweep_files_exit_2(loop_dir, tmp_path, capsys, text, message):
    p = loop_dir / "bad.yaml"
    p.write_text(text)
    code = main(["sweep", str(p), "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1, err


def test_swept_keys_may_come_from_a_base_or_an_included_library(tmp_path):
    """A variant's inherited params and a library's subsystem are swept like the file's own keys (the same
    key paths --set takes); a typo inside the library is named with the library's file."""
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "scaled.yaml").write_text(
        "subsystems:\n  scaled:\n    inputs: {u: g.u}\n    outputs: {y: g.y}\n    blocks:\n"
        "      g: {type: Gain, k: 1.0}\n")
    (tmp_path / "base.yaml").write_text(
        "duration: 0.01\ninclude: [lib/scaled.yaml]\nparams: {v: 1.0}\nblocks:\n  src: {type: Constant, value: $v}\n"
        "  a: {type: scaled}\nwires: [src.y -> a.u]\n")
    (tmp_path / "variant.yaml").write_text("extends: base.yaml\nduration: 0.02\n")
    (tmp_path / "ok.yaml").write_text("diagram: variant.yaml\ngrid:\n  params.v: [1.0, 2.0]\n"
                                      "  subsystems.scaled.blocks.g.k: [3.0, 5.0]\n")
    spec, _ = load_sweep(tmp_path / "ok.yaml")
    assert len(points(spec)) == 4
    (tmp_path / "typo.yaml").write_text("diagram: variant.yaml\ngrid: {subsystems.scaled.blocks.g.kk: [1]}\n")
    with pytest.raises(UserError, match="scaled.yaml has no key 'kk' under subsystems.scaled.blocks.g; did you "
                                        "mean k"):
        load_sweep(tmp_path / "typo.yaml")


def test_sweep_cli_prints_counts(loop_dir, tmp_path, capsys):
    code = main(["sweep", str(loop_dir / "lhs.yaml"), "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert code == 0 and "4 points" in out and "results.csv" in out


# ---------------------------------------------------------------------- split ensembles
def test_chunks_cover_every_member_once():
    for n in (1, 2, 7, 2000):
        for k in (1, 2, 3, 8):
            c = chunks(n, k)
            assert sum(c, []) == list(range(n)) and len(c) == min(n, k)
            assert max(map(len, c)) - min(map(len, c)) <= 1


@pytest.fixture(scope="module")
def bend_one_process():
    d = sim.load(FINGER_BEND, overrides=["duration=0.4"])
    return sim.run(d, ensemble=5, seed=3)


@pytest.mark.parametrize("workers", [2, 3, 5])
def test_split_ensemble_is_bit_identical_to_one_process(bend_one_process, workers):
    r, _ = run_split(FINGER_BEND, ["duration=0.4"], ensemble=5, seed=3, workers=workers)
    assert r.names == bend_one_process.names
    for name in r.names:
        a, b = r[name], bend_one_process[name]
        assert a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b), name
        assert a.tobytes() == np.ascontiguousarray(b).tobytes(), name


def test_split_ensemble_on_dask_is_bit_identical(bend_one_process, cluster):
    r, _ = run_split(FINGER_BEND, ["duration=0.4"], ensemble=5, seed=3, scheduler=cluster.scheduler_address)
    assert r.info["workers"] == 2
    for name in r.names:
        assert r[name].tobytes() == np.ascontiguousarray(bend_one_process[name]).tobytes(), name


def test_run_cli_with_workers_saves_the_same_results(tmp_path, capsys, loop_dir):
    path = str(loop_dir / "loop.yaml")
    assert main(["run", path, "--ensemble", "6", "--seed", "2", "--out", str(tmp_path / "one")]) == 0
    assert main(["run", path, "--ensemble", "6", "--seed", "2", "--workers", "2",
                 "--out", str(tmp_path / "two")]) == 0
    a, b = sim.results.load(tmp_path / "one"), sim.results.load(tmp_path / "two")
    for name in a.names:
        assert np.array_equal(a[name], b[name])
    sa = json.loads((tmp_path / "one" / "summary.json").read_text())["checks"]
    sb = json.loads((tmp_path / "two" / "summary.json").read_text())["checks"]
    assert sa == sb
    assert main(["run", path, "--ensemble", "6", "--workers", "2", "--member", "1"]) == 2


@pytest.mark.parametrize("order", ["forward", "reversed"])
def test_a_split_run_that_blows_up_stops_where_one_process_stops(tmp_path, monkeypatch, order):
    """Huge noise overflows each member at its own tick: the chunks stop at different ticks, arriving in either
    order; the gathered result stops where the one-process run stops, with the same bits."""
    def in_order(self, fn, jobs):
        for i in (range(len(jobs)) if order == "forward" else reversed(range(len(jobs)))):
            yield i, fn(jobs[i])
    monkeypatch.setattr(sim.sweep.Executor, "map_unordered", in_order)
    p = tmp_path / "blow.yaml"
    p.write_text(LOOP.replace("noise: {type: Noise, std: 0.02}", "noise: {type: Noise, std: 1.0e307}"))
    with pytest.raises(SimulationError) as one:
        sim.run(sim.load(p), ensemble=4, seed=1)
    with pytest.raises(SimulationError) as split:
        run_split(p, ensemble=4, seed=1, workers=2)
    a, b = one.value.result, split.value.result
    assert len(a.t) == len(b.t)
    for name in a.names:
        assert np.array_equal(a[name], b[name], equal_nan=True)


def test_a_split_single_run_is_a_single_run(loop_dir):
    r, _ = run_split(loop_dir / "loop.yaml", ensemble=1, seed=2, workers=2)
    one = sim.run(sim.load(loop_dir / "loop.yaml"), seed=2)
    assert r["plant.y"].shape == one["plant.y"].shape == (1500,)
    assert np.array_equal(r["plant.y"], one["plant.y"])


def test_workers_must_be_positive():
    with pytest.raises(UserError, match="--workers"):
        run_split(FINGER_BEND, ensemble=2, workers=0)


def test_check_cli_with_workers_reports_the_same(loop_dir, capsys):
    path = str(loop_dir / "loop.yaml")
    main(["check", path, "--ensemble", "4", "--json"])
    one = capsys.readouterr().out
    main(["check", path, "--ensemble", "4", "--json", "--workers", "2"])
    assert capsys.readouterr().out == one
