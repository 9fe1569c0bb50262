"""The shipped contact models (diagrams/models/finger1..3.npz) are exactly what ``graspsim models`` builds.

The rebuild (200 finger bends, three Algorithm 1 fits: about 30 s of CPU) runs once per code version: its result
is remembered in pytest's cache under a digest of every input of the pipeline (the Python sources of ``blocks``,
``sim`` and the pipeline, the bend diagram, numpy's version). When the code changes, or on a fresh checkout (CI),
the models are rebuilt and compared byte for byte. ``GRASPSIM_REBUILD_MODELS=1`` forces the rebuild.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

from blocks.contact import ContactModel
from reports import grasp_models

ROOT = Path(__file__).resolve().parents[1]
CACHE_KEY = "graspsim/shipped-models"


def pipeline_digest() -> str:
    h = hashlib.sha256(np.__version__.encode())
    files = sorted([*(ROOT / "blocks").rglob("*.py"), *(ROOT / "sim").rglob("*.py"),
                    ROOT / "reports" / "grasp_models.py", ROOT / "reports" / "hand_cli.py",
                    grasp_models.BENDS_DIAGRAM])
    for p in files:
        h.update(str(p.relative_to(ROOT)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def shipped() -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(grasp_models.MODELS_DIR.glob("finger*.npz"))}


def test_shipped_models_are_reproducible(request, tmp_path_factory):
    have = shipped()
    assert sorted(have) == ["finger1.npz", "finger2.npz", "finger3.npz"]
    key = pipeline_digest()
    cached = request.config.cache.get(CACHE_KEY, None)
    if cached == {"key": key, "models": have} and not os.environ.get("GRASPSIM_REBUILD_MODELS"):
        pytest.skip("the shipped models were rebuilt bit for bit by this code in an earlier session "
                    "(GRASPSIM_REBUILD_MODELS=1 rebuilds them)")
    out = tmp_path_factory.mktemp("models")
    grasp_models.build_models(out, echo=lambda text: None)
    rebuilt = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(out.glob("finger*.npz"))}
    assert rebuilt == have, "diagrams/models is stale: run 'graspsim models' and commit the result"
    request.config.cache.set(CACHE_KEY, {"key": key, "models": have})


def test_shipped_models_load_and_differ_per_finger():
    models = [ContactModel.load(grasp_models.MODELS_DIR / f"finger{i}.npz") for i in (1, 2, 3)]
    for m in models:
        assert m.n_points_ > 100_000 and m.max_pts == 20 and m.resolution == (0.01, 0.01)
    assert len({(m.t_eps_, m.t_min_pts_, m.n_points_) for m in models}) == 3


def test_models_command_errors(capsys):
    from sim.cli import main
    assert main(["models", "--ensemble", "1"]) == 2
    assert "--ensemble must be >= 2" in capsys.readouterr().err
    assert main(["models", "--bends", "no/such/folder", "--out", "unused"]) == 2
    assert "no/such/folder: no such results folder" in capsys.readouterr().err
