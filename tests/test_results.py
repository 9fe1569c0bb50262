"""Results: save/load round trips, atomic writes, vector signals."""

import os

import numpy as np
import pytest

import sim
from sim.errors import DataError
from sim.fileio import atomic_writer
from sim.loader import loads

NOISY = """
dt: 1.0e-3
duration: 0.2
seed: 5
blocks:
  w: {type: Noise, std: 1.0}
  v: {type: Constant, value: [1.0, -2.0, 3.0]}
"""


def test_ensemble_round_trip(tmp_path):
    r = sim.run(loads(NOISY), ensemble=4)
    assert r["w.y"].shape == (4, 200) and r["v.y"].shape == (4, 3, 200)
    r.save(tmp_path / "run")
    back = sim.results.load(tmp_path / "run")
    assert back.names == r.names
    for name in r.names:
        assert np.array_equal(back[name], r[name])
    assert np.array_equal(back.t, r.t) and back.info["seed"] == 5 and back.n_members == 4


def test_vector_signal_single_run_has_time_last():
    r = sim.run(loads(NOISY))
    assert r["v.y"].shape == (3, 200)
    np.testing.assert_array_equal(r["v.y"][:, 17], [1.0, -2.0, 3.0])


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "signals.npz"

    def broken(tmp):
        with open(tmp, "wb") as f:
            f.write(b"half")
        raise RuntimeError("interrupted")
    with pytest.raises(RuntimeError):
        atomic_writer(target, broken)
    assert os.listdir(tmp_path) == []


def test_load_reports_missing_and_corrupt(tmp_path):
    with pytest.raises(DataError, match="no run results"):
        sim.results.load(tmp_path / "nothing")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "signals.npz").write_bytes(b"not a zip")
    with pytest.raises(DataError, match="not a results file"):
        sim.results.load(tmp_path / "bad")


def test_missing_signal_name_suggests():
    r = sim.run(loads(NOISY))
    with pytest.raises(KeyError, match="did you mean 'w.y'"):
        r["w.yy"]


def test_vector_signal_writes_one_csv_column_per_component(tmp_path):
    import csv
    import json
    r = sim.run(loads(NOISY))
    r.save(tmp_path / "run")
    with open(tmp_path / "run" / "signals.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "w.y", "v.y[0]", "v.y[1]", "v.y[2]"]
    assert len(rows) == 1 + 200
    table = np.array(rows[1:], dtype=float)
    np.testing.assert_array_equal(table[:, 0], r.t)
    np.testing.assert_array_equal(table[:, 1], r["w.y"])           # repr() round-trips floats exactly
    np.testing.assert_array_equal(table[:, 2:], np.tile([1.0, -2.0, 3.0], (200, 1)))
    final = json.loads((tmp_path / "run" / "summary.json").read_text())["final"]
    assert final == {"w.y": float(r["w.y"][-1]), "v.y[0]": 1.0, "v.y[1]": -2.0, "v.y[2]": 3.0}


def test_component_labels_are_the_ones_checks_accept():
    from sim.checks import _parse_ref
    r = sim.run(loads(NOISY), ensemble=3)
    labels = [label for label, _ in r.components()]
    assert labels == ["w.y", "v.y[0]", "v.y[1]", "v.y[2]"]
    final = r.summary()["final"]
    assert final["v.y[1]"] == {"mean": -2.0, "min": -2.0, "max": -2.0}
    last = r["w.y"][:, -1]
    assert final["w.y"] == {"mean": float(last.mean()), "min": float(last.min()), "max": float(last.max())}
    for label, series in r.components():      # the checks module reads the same series under each label
        np.testing.assert_array_equal(_parse_ref(label).series(r), series)


def test_run_prints_final_value_per_component(tmp_path, capsys):
    from sim.cli import main
    path = tmp_path / "noisy.yaml"
    path.write_text(NOISY)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert "v.y[0]" in text and "v.y[2]" in text and "final -2" in text
