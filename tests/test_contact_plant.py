"""End to end with the hand plant (skipped if it is absent): bends -> export -> learn-contact -> detect a touch run."""

import csv
import os
import re

import numpy as np
import pytest

from sim.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
pytest.importorskip("blocks.hand")


def test_plant_bends_touch_run(tmp_path, capsys):
    bend = os.path.join(ROOT, "diagrams", "finger_bend.yaml")
    touch = os.path.join(ROOT, "diagrams", "finger_touch.yaml")
    if not (os.path.exists(bend) and os.path.exists(touch)):
        pytest.skip("finger_bend/finger_touch diagrams not present")
    assert main(["run", bend, "--ensemble", "6", "--out", str(tmp_path / "bends")]) == 0
    assert main(["export", str(tmp_path / "bends"), "--csv", str(tmp_path / "csv"), "--fingers", "1"]) == 0
    model = str(tmp_path / "f1.npz")
    assert main(["learn-contact", str(tmp_path / "csv" / "finger1.csv"), "--out", model]) == 0
    # held-out touch run: a different seed from the bends
    text = open(touch).read()
    text = re.sub(r"(?m)^seed: *\d+", "seed: 4242", text)
    tpath = tmp_path / "touch.yaml"
    tpath.write_text(text)
    assert main(["run", str(tpath), "--out", str(tmp_path / "touch")]) == 0
    assert main(["export", str(tmp_path / "touch"), "--csv", str(tmp_path / "tcsv"), "--fingers", "1",
                 "--unique", "none"]) == 0
    flagged = str(tmp_path / "flagged.csv")
    assert main(["detect", model, str(tmp_path / "tcsv" / "finger1.csv"), "--out", flagged]) == 0
    capsys.readouterr()
    with open(flagged) as f:
        rows = list(csv.DictReader(f))
    c = np.array([int(r["contact"]) for r in rows])
    E = np.array([float(r["E"]) for r in rows])
    # both touches (E ~ 25 and ~ 49 mm) are flagged; few flags elsewhere (the lock zone may have some)
    assert c[(E > 25.5) & (E < 28)].mean() > 0.5
    assert c[(E > 49.2) & (E < 51)].mean() > 0.3
    outside = (E < 24) | ((E > 31) & (E < 43))
    assert c[outside].mean() < 0.01
