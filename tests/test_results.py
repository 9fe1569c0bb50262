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


@pytest.mark.parametrize("compress", [False, True])
def test_save_round_trip_either_form_and_records_save_time(tmp_path, compress):
    import io
    import json
    import zipfile
    r = sim.run(loads(NOISY), ensemble=3)
    log = io.StringIO()
    r.save(tmp_path / "run", compress=compress, log=log)
    with zipfile.ZipFile(tmp_path / "run" / "signals.npz") as z:     # the form asked for is the form written
        kinds = {i.compress_type for i in z.infolist()}
    assert kinds == ({zipfile.ZIP_DEFLATED} if compress else {zipfile.ZIP_STORED})
    back = sim.results.load(tmp_path / "run")
    assert back.names == r.names and np.array_equal(back.t, r.t)
    for name in r.names:
        assert np.array_equal(back[name], r[name]) and back[name].dtype == r[name].dtype
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["compressed"] is compress
    assert 0 < summary["timings"]["save_s"] < 60 and summary["timings"]["run_s"] > 0
    mb = (r.t.nbytes + sum(v.nbytes for v in r.signals.values())) / 1e6       # 21 kB: "saving 0.0 MB"
    line = log.getvalue()
    assert line.count("\n") == 1 and line.startswith(f"saving {mb:.1f} MB") and "saved in" in line


def test_run_cli_announces_the_save_and_compress_flag(tmp_path, capsys):
    import json
    import zipfile
    from sim.cli import main
    path = tmp_path / "noisy.yaml"
    path.write_text(NOISY)
    assert main(["run", str(path), "--out", str(tmp_path / "a"), "--compress"]) == 0
    out, err = capsys.readouterr()
    assert "saving" in err and "saved in" in err and "(saved in" in out
    with zipfile.ZipFile(tmp_path / "a" / "signals.npz") as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_DEFLATED}
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["timings"]["save_s"] > 0
    assert main(["run", str(path), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert out == "" and err == ""



def test_plot_groups_by_unit_labels_units_and_draws_5_95_bands():
    import matplotlib.pyplot as plt
    r = sim.run(loads(NOISY), ensemble=40)
    r.info["units"] = {"w.y": "N", "v.y": "mm"}
    r.signals["v2.y"] = r.signals["v.y"]               # a second block: one figure per block
    r.signals["w.z"] = 3.0 * r.signals["w.y"]
    r.info["units"]["w.z"] = "N"
    r.signals["w.q"] = r.signals["w.y"] + 1.0           # no unit declared
    figs = dict(r.figures())
    assert set(figs) == {"w", "v", "v2"}
    w_axes = figs["w"].axes
    assert [ax.get_ylabel() for ax in w_axes] == ["[N]", "value"]       # w.y and w.z share the N axis
    assert [line.get_label() for line in w_axes[0].get_lines()] == ["w.y", "w.z"]
    assert [line.get_label() for line in figs["v"].axes[0].get_lines()] == ["v.y[0]", "v.y[1]", "v.y[2]"]
    # the mean line and the 5-95 % band, against numpy on the members directly
    line = w_axes[0].get_lines()[0]
    np.testing.assert_allclose(line.get_ydata(), r["w.y"].mean(axis=0))
    band = w_axes[0].collections[0].get_paths()[0].vertices
    lo, hi = np.percentile(r["w.y"], [5, 95], axis=0)
    assert np.isclose(band[:, 1].min(), lo.min()) and np.isclose(band[:, 1].max(), hi.max())
    assert len(w_axes[0].collections) == 2
    for fig in figs.values():
        plt.close(fig)


SCOPED = """\
name: scoped
duration: 0.05
blocks:
  r: {type: Constant, value: 1.0}
  g: {type: Gain, k: 2.0}
  h: {type: Gain, k: 3.0}
wires: [r.y -> g.u, g.y -> h.u]
log: [r.y, g.y, h.y]
plot:
  first: [h.y, r.y]     # in this order, on one axis
  gains: 'g.*'
"""


def test_plot_section_draws_one_axis_per_scope_in_order(tmp_path):
    import matplotlib.pyplot as plt
    from sim.cli import main
    path = tmp_path / "scoped.yaml"
    path.write_text(SCOPED)
    assert sim.load(path).plot == {"first": ["h.y", "r.y"], "gains": ["g.y"]}
    out = tmp_path / "o"
    assert main(["run", str(path), "--out", str(out), "--plot", "--quiet"]) == 0
    assert sorted(p.name for p in out.glob("*.png")) == ["plot.png"]
    r = sim.results.load(out)                          # the scopes come back with the folder
    figs = dict(r.figures())
    assert list(figs) == ["plot"]
    axes = figs["plot"].axes
    assert [ax.get_title(loc="left") for ax in axes] == ["first", "gains"]
    assert [line.get_label() for line in axes[0].get_lines()] == ["h.y", "r.y"]
    np.testing.assert_array_equal(axes[0].get_lines()[0].get_ydata(), np.full(50, 6.0))
    assert [line.get_label() for line in axes[1].get_lines()] == ["g.y"]
    plt.close(figs["plot"])
    # an ensemble: each scope's lines are the members' mean with a 5-95 % band
    ens = sim.run(sim.load(path), ensemble=3)
    ens.info["scopes"] = sim.load(path).plot
    fig = dict(ens.figures())["plot"]
    assert len(fig.axes[0].collections) == 2 and "3 members" in fig._suptitle.get_text()
    plt.close(fig)


LOG = "log: [r.y, g.y, h.y]\n"


@pytest.mark.parametrize("section, message", [
    (LOG + "plot:\n  first: [h.y, q.y]\n", "scoped.yaml:10:16: plot.first.1: 'q.y' matches no logged signal"),
    ("log: [r.y, g.y]\nplot:\n  first: [h.y]\n", "scoped.yaml:10:11: plot.first.0: signal h.y is not logged "
                                                  "(add it to log:)"),
    (LOG + "plot:\n  first: []\n", "scoped.yaml:10:3: plot.first: a scope lists at least one signal"),
    (LOG + "plot:\n  first: 3\n", "scoped.yaml:10:3: plot.first: input should be a valid"),
    (LOG + "plot:\n  first: [h.y, 3]\n", "scoped.yaml:10:16: plot.first.1: input should be a valid string, got 3"),
    (LOG + "plot:\n  1: [h.y]\n", "scoped.yaml:10:3: plot.1: input should be a valid string, got 1"),
    (LOG + "plot: [h.y]\n", "scoped.yaml:9:1: plot: input should be a valid dictionary"),
])
def test_plot_section_errors_are_located(tmp_path, section, message):
    from sim.errors import UserError
    path = tmp_path / "scoped.yaml"
    path.write_text(SCOPED.split("log:")[0] + section)
    with pytest.raises(UserError) as e:
        sim.load(path)
    assert message in str(e.value), str(e.value)


def test_run_records_port_units_and_plots(tmp_path):
    import json
    from pathlib import Path
    from sim.cli import main
    bend = Path(__file__).resolve().parent.parent / "diagrams" / "finger_bend.yaml"
    out = tmp_path / "o"
    assert main(["run", str(bend), "--out", str(out), "--plot", "--quiet", "--duration", "0.05"]) == 0
    units = json.loads((out / "summary.json").read_text())["units"]
    assert (units["hand.E1"], units["hand.L1"], units["hand.v1"]) == ("mm", "N", "mm/s")   # HandPlant's ports
    assert (out / "hand.png").stat().st_size > 0
    r = sim.results.load(out)                        # units come back with the folder: a replot has its labels
    fig = dict(r.figures())["hand"]
    assert {"[mm]", "[N]", "[mm/s]"} <= {ax.get_ylabel() for ax in fig.axes}
