"""graspsim's engine: diagrams, the compiled step loop, YAML loading, results, analysis and the CLI.

    import sim
    d = sim.load("diagrams/pid_step.yaml")
    r = sim.run(d)                      # r["plant.y"], r.t
    r = sim.run(d, ensemble=1000, seed=3)
"""

from .errors import UserError, ParameterError, DiagramError, DataError, SimulationError  # noqa: F401
from .block import Block, Port  # noqa: F401


def __getattr__(name):
    # Lazy so that ``import sim`` stays cheap and ``sim.block`` is importable without the rest.
    if name in ("Diagram",):
        from .diagram import Diagram
        return Diagram
    if name in ("run",):
        from .engine import run
        return run
    if name in ("load",):
        from .loader import load
        return load
    if name in ("results",):
        from . import results
        return results
    raise AttributeError(name)
