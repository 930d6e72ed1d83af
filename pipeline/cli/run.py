"""``avatar-pipeline run RECIPE [--out DIR] [--json]``: run a recipe.

The run itself is :func:`pipeline.recipe.runner.run_recipe`.  It is imported when the
command runs, not at start-up: it pulls in pydantic and every op, which ``--help`` and the
other commands do not need.
"""

from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser("run", help="Run a recipe: steps, budget gate, validation, reports.")
    p.add_argument("recipe")
    p.add_argument("--out", help="Output folder (default: the recipe's out_dir).")
    p.add_argument("--json", action="store_true", help="Print report.json to stdout.")
    p.add_argument("--no-progress", action="store_true", help="No progress bars.")
    p.add_argument("--mesh", choices=["none", "quantize", "meshopt"], help="Geometry encoding of the output GLB (overrides the recipe's [write] mesh).")
    p.set_defaults(func=cmd_run)


def cmd_run(args) -> int:
    from pipeline.recipe.runner import run_recipe  # lazy: pydantic and the ops

    code, report, out_dir = run_recipe(args.recipe, args.out, progress=not args.no_progress, mesh=args.mesh)
    if args.json:
        print(json.dumps(report, indent=2, default=str))
    return code
