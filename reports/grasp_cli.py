"""Commands of the stable grasp: ``graspsim models`` (the shipped contact models) and ``graspsim report grasp``."""

from __future__ import annotations


def register(commands, reports) -> None:
    from reports import grasp_models
    grasp_models.register(commands)
    from reports import grasp_report_cli
    grasp_report_cli.register(commands, reports)
