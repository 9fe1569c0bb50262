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
