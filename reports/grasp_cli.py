"""Commands of the stable grasp: ``graspsim models`` (the shipped contact models)."""

from __future__ import annotations


def register(commands, reports) -> None:
    from reports import grasp_models
    grasp_models.register(commands)
