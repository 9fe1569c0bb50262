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
    c = np.array([int(r["contact"]) for r in rows]).astype(bool)
    E = np.array([float(r["E"]) for r in rows])
    # the plant's ground truth: the touch force on fingertip 1 and the lock engagement, sample by sample
    from sim import results
    truth = results.load(tmp_path / "touch")
    F, lam = np.asarray(truth["hand.Ftip1"]), np.asarray(truth["hand.lam1"])
    assert F.shape == c.shape and np.array_equal(np.round(np.asarray(truth["hand.E1"]), 2), E)
    pre, post = (F >= 0.5) & (lam < 0.5), (F >= 1.0) & (lam >= 0.5)
    assert pre.sum() > 100 and post.sum() > 100                    # both touches happened
    msg = (f"pre-lock flagged {c[pre].mean():.3f} of {pre.sum()}, post-lock {c[post].mean():.3f} of {post.sum()}, "
           f"false flags at Ftip = 0: {int((c & (F == 0)).sum())} at E {np.round(E[c & (F == 0)], 2).tolist()[:8]}")
    print(msg)
    # a model from only 6 bends: every touch sample above half a newton is flagged, before and after the lock
    assert c[pre].mean() >= 0.95 and c[post].mean() >= 0.95, msg
    # and no sample of the approach is flagged while nothing touches, away from the lock zone (6 bends do not
    # cover every lock position, so the lock zone may hold a few)
    outside = (F == 0) & ((E < 24) | ((E > 31) & (E < 43)) | (E > 47))
    assert not c[outside].any(), msg
