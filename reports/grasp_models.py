"""The shipped contact models: ``diagrams/models/finger1..3.npz``, learned by one reproducible pipeline.

``graspsim models`` runs ``diagrams/finger_approach.yaml`` (the grasp's own Phase-1 approach, a 10 mm/s ramp, over
the stroke to 58 mm) as an ensemble of 200 bends (seed 1, the file's), cleans
each finger's (E, L) samples as ``graspsim export`` does (rounded to the sensor lattice, duplicates over all bends
removed), learns one contact model per finger with Algorithm 1 (``fast``, MaxPts 20, FoS 1.5, lattice
0.01 mm x 0.01 N: the settings of ``graspsim learn-contact``'s defaults) and saves them. Every step is seeded and
exact, and the .npz files carry no timestamps, so the same code gives the same bytes: the test suite rebuilds the
models and compares them with the shipped files.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:                   # the annotations only: sim.cli reads SETTINGS and MODELS_DIR without numpy
    import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BENDS_DIAGRAM = ROOT / "diagrams" / "finger_approach.yaml"
MODELS_DIR = ROOT / "diagrams" / "models"

#: the pipeline's settings (changing one changes the shipped models)
SETTINGS = {"ensemble": 200, "max_pts": 20, "fos": 1.5, "resolution": (0.01, 0.01)}


def run_bends(ensemble: int = SETTINGS["ensemble"], seed: int | None = None):
    """The finger-bend ensemble (only E and L logged)."""
    import sim
    d = sim.load(BENDS_DIAGRAM)
    return sim.run(d, ensemble=ensemble, seed=seed, log=["hand.E1", "hand.E2", "hand.E3",
                                                          "hand.L1", "hand.L2", "hand.L3"])


def finger_points(result, finger: int) -> np.ndarray:
    """(n, 2) [E, L] of one finger after the paper's cleaning (what ``graspsim export`` writes)."""
    import numpy as np      # here, not at the top: sim.cli reads SETTINGS and MODELS_DIR for graspsim models' parser
    from reports.bends_data import clean_bends, finger_signals
    dE, dL = SETTINGS["resolution"]
    E, L = finger_signals(result, finger)
    iE, iL, _ = clean_bends(E, L, dE, dL, "all", members=result.info.get("members"))
    return np.column_stack([iE * dE, iL * dL])


def learn(points: np.ndarray):
    from blocks.contact import ContactModel
    return ContactModel(max_pts=SETTINGS["max_pts"], fos=SETTINGS["fos"],
                        resolution=SETTINGS["resolution"]).fit(points)


def build_models(out=MODELS_DIR, bends=None, ensemble: int = SETTINGS["ensemble"], seed: int | None = None,
                 echo=print) -> list[Path]:
    """Run (or load) the bends, learn finger1..3.npz into ``out``; returns the paths written."""
    if bends is None:
        echo(f"running {BENDS_DIAGRAM.name} with {ensemble} members ...")
        result = run_bends(ensemble, seed)
    else:
        from reports.bends_data import load_results
        result = load_results(bends)
    paths = []
    for i in (1, 2, 3):
        model = learn(finger_points(result, i))
        path = model.save(Path(out) / f"finger{i}.npz")
        s = model.summary()
        echo(f"{_shown(path)}: {s['n_points']} points; Eps = {s['eps']:g}, MinPts = {s['min_pts']}; "
             f"tEps = {s['t_eps']:g}, tMinPts = {s['t_min_pts']}")
        paths.append(path)
    return paths


def _shown(path: Path) -> str:
    """The path relative to the working folder when it lies below it (as the user typed it), else absolute."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
