"""``graspsim export`` and ``graspsim report bends`` on a small ensemble, and their one-line errors."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from sim.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("hand")
    bends, touch = base / "bends", base / "touch"
    assert main(["run", str(ROOT / "diagrams/finger_bend.yaml"), "--ensemble", "4", "--out", str(bends)]) == 0
    assert main(["run", str(ROOT / "diagrams/finger_touch.yaml"), "--out", str(touch)]) == 0
    return base, bends, touch


def read(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_export_writes_clean_per_finger_csv(runs, capsys):
    base, bends, _ = runs
    out = base / "data"
    assert main(["export", str(bends), "--csv", str(out)]) == 0
    printed = capsys.readouterr().out
    z = np.load(bends / "signals.npz")
    for i in (1, 2, 3):
        header, rows = read(out / f"finger{i}.csv")
        assert header == ["E", "L", "run"]
        assert f"finger{i}.csv" in printed
        pts = [(r[0], r[1]) for r in rows]
        assert len(pts) == len(set(pts))                          # duplicates removed over all runs
        assert all(len(r[0].split(".")[1]) == 2 and len(r[1].split(".")[1]) == 2 for r in rows)
        E, L = z[f"hand.E{i}"], z[f"hand.L{i}"]
        lattice = set(zip(np.rint(E.ravel() / 0.01).astype(int), np.rint(L.ravel() / 0.01).astype(int)))
        got = {(round(float(e) / 0.01), round(float(l) / 0.01)) for e, l in pts}
        assert got == lattice                                     # every distinct sample, nothing else
        runs_col = np.array([int(r[2]) for r in rows])
        assert set(runs_col) == {0, 1, 2, 3} and np.all(np.diff(runs_col) >= 0)
    # per-run de-duplication keeps more points, none keeps every sample
    assert main(["export", str(bends), "--csv", str(base / "per_run"), "--unique", "run", "--fingers", "1"]) == 0
    assert main(["export", str(bends), "--csv", str(base / "all"), "--unique", "none", "--fingers", "1"]) == 0
    n_all = len(read(out / "finger1.csv")[1])
    n_run = len(read(base / "per_run" / "finger1.csv")[1])
    n_none = len(read(base / "all" / "finger1.csv")[1])
    assert n_all <= n_run < n_none == z["hand.E1"].size


def test_export_of_a_single_run(runs):
    base, _, touch = runs
    assert main(["export", str(touch), "--csv", str(base / "touch_csv"), "--fingers", "1"]) == 0
    _, rows = read(base / "touch_csv" / "finger1.csv")
    assert {r[2] for r in rows} == {"0"}


def test_report_bends_writes_the_three_figures(runs, capsys):
    base, bends, touch = runs
    out = base / "report"
    assert main(["report", "bends", str(bends), "--touch", str(touch), "--out", str(out)]) == 0
    for name in ("index.html", "report.md", "fig7_single_bend.png", "fig8_bends.png", "fig9_fingers.png"):
        assert (out / name).stat().st_size > 0
    md = (out / "report.md").read_text()
    assert "lock span" in md and "touch before lock" in md
    # the lock draws: the table's numbers are the logged truth of the bends
    assert (out / "lock_draws.png").stat().st_size > 0
    z = np.load(bends / "signals.npz")
    lock, step = z["hand.lock1"][:, -1], z["hand.lockstep1"][:, -1]
    assert f"{lock.mean():.3f}" in md and f"{step.min():.2f} / {step.max():.2f}" in md
    assert np.all(np.abs(lock - 44.6) <= 0.8) and np.all(np.abs(step / 1.5 - 1.0) <= 0.2 + 1e-12)


@pytest.mark.parametrize("argv, needle", [
    (["export", "{base}/nowhere", "--csv", "{base}/x"], "no such results folder"),
    (["export", "{bends}", "--csv", "{base}/x", "--fingers", "4"], "--fingers"),
    (["export", "{bends}", "--csv", "{base}/x", "--res-E", "0"], "--res-E must be a positive"),
    (["report", "bends", "{base}/nowhere", "--out", "{base}/r"], "no such results folder"),
])
def test_bad_input_exits_2_with_one_line(runs, capsys, argv, needle):
    base, bends, _ = runs
    argv = [a.format(base=base, bends=bends) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err


def test_export_without_load_cell_signals(runs, tmp_path, capsys):
    _, bends, _ = runs
    z = dict(np.load(bends / "signals.npz"))
    np.savez(tmp_path / "signals.npz", t=z["t"], **{"hand.E1": z["hand.E1"]})
    assert main(["export", str(tmp_path), "--csv", str(tmp_path / "out"), "--fingers", "1"]) == 2
    err = capsys.readouterr().err
    assert "no logged signal 'hand.L1'" in err and len(err.strip().splitlines()) == 1


def test_export_labels_runs_by_ensemble_member(tmp_path, capsys):
    """A results folder of members 5 and 7 exports run labels 5 and 7, not 0 and 1."""
    from sim.cli import main
    out = tmp_path / "r"
    assert main(["run", str(ROOT / "diagrams/finger_bend.yaml"), "--ensemble", "10", "--member", "5", "--member", "7",
                 "--duration", "0.3", "--out", str(out), "--quiet"]) == 0
    assert main(["export", str(out), "--csv", str(tmp_path / "csv"), "--fingers", "1"]) == 0
    capsys.readouterr()
    import csv
    with open(tmp_path / "csv" / "finger1.csv") as f:
        runs = {int(row["run"]) for row in csv.DictReader(f)}
    assert runs == {5, 7}


def test_export_writes_exact_lattice_values_for_any_resolution(tmp_path):
    from reports.hand_cli import write_csv
    path = write_csv(tmp_path / "f.csv", np.array([1, 3]), np.array([2, -1]), np.array([0, 0]), 0.025, 0.5)
    assert path.read_text().splitlines()[1:] == ["0.025,1.0,0", "0.075,-0.5,0"]
