"""Core commands: ``inspect``, ``run``, ``budget``, ``schema``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pipeline.errors import InputError
from pipeline.files import atomic_write
from pipeline.gltf import io as gltf_io
from pipeline.gltf.stats import measure


def register(sub) -> None:
    p = sub.add_parser("inspect", help="Per sub-mesh and total counts of a glTF/GLB.")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="Print the JSON document of DESIGN.md.")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("run", help="Run a recipe: steps, budget gate, validation, reports.")
    p.add_argument("recipe")
    p.add_argument("--out", help="Output folder (default: the recipe's out_dir).")
    p.add_argument("--json", action="store_true", help="Print report.json to stdout.")
    p.add_argument("--no-progress", action="store_true", help="No progress bars.")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("budget", help="Check a file against a budget preset or a recipe's [budget].")
    p.add_argument("file")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--preset", help="Preset name, e.g. vrchat-pc-good.")
    g.add_argument("--recipe", help="Use this recipe's [budget] section.")
    p.add_argument("--json", action="store_true")
    p.add_argument("--junit", help="Write JUnit XML here (one testcase per metric).")
    p.set_defaults(func=cmd_budget)

    p = sub.add_parser("schema", help="Print the recipe JSON Schema.")
    p.set_defaults(func=cmd_schema)


def cmd_inspect(args) -> int:
    asset = gltf_io.load(args.file)
    doc = measure(asset, file=args.file)
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"{args.file}")
    print(f"{'name':<34} {'triangles':>10} {'vertices':>9}  {'alpha':<6} {'skin':<4} {'morphs':>6}  material")
    for m in doc["meshes"]:
        print(f"{m['name'][:34]:<34} {m['triangles']:>10,} {m['vertices']:>9,}  {m['alpha_mode']:<6} {'yes' if m['skinned'] else 'no':<4} {m['morph_targets']:>6}  {m['material']}")
    t = doc["totals"]
    print(
        f"{'TOTAL':<34} {t['triangles']:>10,} {t['vertices']:>9,}  draw calls {t['draw_calls']}, materials {t['materials']}, "
        f"textures {t['textures']} ({t['texture_mb']:.2f} MiB), bones {t['bones']}, morph targets {t['morph_targets']}"
    )
    for w in doc.get("warnings", []):
        print(f"warning: {w}")
    return 0


def cmd_run(args) -> int:
    from pipeline.recipe.runner import run_recipe

    code, report, out_dir = run_recipe(args.recipe, args.out, progress=not args.no_progress)
    if args.json:
        print(json.dumps(report, indent=2, default=str))
    return code


def cmd_budget(args) -> int:
    from pipeline.budget.check import BudgetSpec, check, format_table, junit_xml

    if args.preset:
        spec = BudgetSpec(preset=args.preset)
        source = "--preset"
    else:
        from pipeline.recipe.schema import load_recipe

        rec, _ = load_recipe(args.recipe)
        if rec.budget is None:
            raise InputError(args.recipe, "budget", "recipe has no [budget] section")
        spec = rec.budget
        source = args.recipe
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


def cmd_schema(args) -> int:
    from pipeline.recipe.schema import json_schema

    print(json.dumps(json_schema(), indent=2))
    return 0
