"""The whole recipe's time on the reference avatar, split per step.

Runs ``recipes/realtime.toml`` (or ``--recipe``) through the same runner as
``avatar-pipeline run`` and prints each step's seconds and share, plus the validation
(render + diff) time, from one run.

Usage: python bench/recipe_time.py [--recipe recipes/realtime.toml] [--no-validation]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--recipe", default=str(Path(__file__).resolve().parents[1] / "recipes" / "realtime.toml"))
    args = ap.parse_args()
    from pipeline.recipe.runner import run_recipe

    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), platform.processor()) if os.path.exists("/proc/cpuinfo") else platform.processor()
    print(f"machine: {cpu}, {os.cpu_count()} cores; python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        code, report, _ = run_recipe(args.recipe, out, quiet=True, progress=False)
        total = time.perf_counter() - t0
    steps = sum(s["seconds"] for s in report["steps"])
    print(f"recipe: {args.recipe} (exit {code})")
    print(f"{'step':<24} {'op':<18} {'seconds':>8} {'share':>6} {'triangles':>20}")
    for s in report["steps"]:
        print(f"{s['name']:<24} {s['op']:<18} {s['seconds']:>8.2f} {s['seconds'] / total:>6.1%} {s['before']['triangles']:>9,} -> {s['after']['triangles']:>8,}")
    rest = total - steps
    print(f"{'load, budget, validation, write':<43} {rest:>8.2f} {rest / total:>6.1%}")
    print(f"{'total':<43} {total:>8.2f}")


if __name__ == "__main__":
    main()
