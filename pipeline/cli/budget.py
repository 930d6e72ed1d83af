"""``avatar-pipeline budget FILE (--preset NAME | --recipe RECIPE) [--json] [--junit FILE]``.

The check is :func:`pipeline.budget.check.check`; this module picks the budget, prints the
table or JSON, writes JUnit XML and turns a failed limit into exit code 1.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pipeline.files import atomic_write, check_output_file
from pipeline.gltf import io as gltf_io


def register(sub) -> None:
    p = sub.add_parser("budget", help="Check a file against a budget preset or a recipe's [budget].")
    p.add_argument("file")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--preset", help="Preset name, e.g. vrchat-pc-good.")
    g.add_argument("--recipe", help="Use this recipe's [budget] section.")
    p.add_argument("--json", action="store_true")
    p.add_argument("--junit", help="Write JUnit XML here (one testcase per metric).")
    p.set_defaults(func=cmd_budget)


def cmd_budget(args) -> int:
    # lazy: pipeline.budget.check (pydantic) and pipeline.recipe.schema (pydantic, every op)
    # are not needed at start-up
    from pipeline.budget.check import BudgetSpec, check, format_table, junit_xml

    if args.preset:
        spec = BudgetSpec(preset=args.preset)
        source = "--preset"
    else:
        from pipeline.recipe.schema import load_budget

        spec = load_budget(args.recipe)
        source = args.recipe
    if args.junit:
        check_output_file(args.junit)
    asset = gltf_io.load(args.file)
    rows = check(asset, spec, source)
    if args.junit:
        atomic_write(Path(args.junit), junit_xml(rows, file=args.file).encode("utf-8"))
    if args.json:
        print(json.dumps({"file": args.file, "results": rows, "passed": all(r["ok"] for r in rows)}, indent=2))
    else:
        print(format_table(rows))
        bad = [r for r in rows if not r["ok"]]
        print(f"{len(rows) - len(bad)}/{len(rows)} within budget" + (": FAILED " + ", ".join(r["metric"] + (f"({r['part']})" if r["part"] else "") for r in bad) if bad else ""), file=sys.stderr)
    return 0 if all(r["ok"] for r in rows) else 1
