"""graspsim's engine: diagrams, the compiled step loop, YAML loading, results, analysis and the CLI.

    import sim
    d = sim.load("diagrams/pid_step.yaml")
    r = sim.run(d)                      # r["plant.y"], r.t
    r = sim.run(d, ensemble=1000, seed=3)
"""

import importlib

from .errors import UserError, ParameterError, DiagramError, DataError, SimulationError  # noqa: F401

# Block and Port are lazy too: the pytest plugin (sim.pytest_plugin) is imported by every pytest session and must
# not pull in numpy unless --graspsim is given.
_LAZY = {"Diagram": ("sim.diagram", "Diagram"), "run": ("sim.engine", "run"), "load": ("sim.loader", "load"),
         "Block": ("sim.block", "Block"), "Port": ("sim.block", "Port")}
_SUBMODULES = ("diagram", "engine", "loader", "results", "registry", "fileio", "cli", "commands", "checks", "sweep")


def __getattr__(name):
    # Lazy, so that ``import sim`` stays cheap and ``sim.block`` is importable without the rest.
    if name in _LAZY:
        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    if name in _SUBMODULES:
        return importlib.import_module(f"sim.{name}")
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
