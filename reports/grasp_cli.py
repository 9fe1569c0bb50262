"""Command ``graspsim models``: learn the shipped contact models (the pipeline is :mod:`reports.grasp_models`).
``graspsim report grasp`` is reports/grasp_report_cli.py's."""

from __future__ import annotations

from reports.grasp_models import MODELS_DIR, SETTINGS
from sim.errors import UserError


def cmd_models(args) -> int:
    from reports.grasp_models import build_models
    if args.ensemble < 2:
        raise UserError(f"--ensemble must be >= 2 bends, got {args.ensemble}")
    build_models(args.out, bends=args.bends, ensemble=args.ensemble, seed=args.seed)
    return 0


def add_models(commands):
    p = commands.add_parser(
        "models", help="learn the shipped contact models (diagrams/models/finger1..3.npz) from 200 bends",
        description="Run diagrams/finger_approach.yaml (the grasp's approach) as an ensemble of bends, clean "
                    "each finger's samples as 'graspsim export' does and learn one contact model per finger "
                    "(Algorithm 1, MaxPts 20, FoS 1.5, lattice 0.01 mm x 0.01 N). Reproducible bit for bit.")
    p.add_argument("--out", default=str(MODELS_DIR), help="output folder (default: diagrams/models)")
    p.add_argument("--bends", default=None, metavar="RESULTS",
                   help="use this finger_approach results folder instead of running the bends")
    p.add_argument("--ensemble", type=int, default=SETTINGS["ensemble"], help="number of bends (default 200)")
    p.add_argument("--seed", type=int, default=None, help="seed of the bends (default: the diagram's, 1)")
    return p
