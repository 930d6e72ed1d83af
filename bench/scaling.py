"""Benchmark: does the recipe's time grow no worse than linearly with the input size?

Not a test: one run prints, for the avatar with its hair and lashes subdivided 0, 1 and
2 times (1:4 midpoint subdivision, ``pipeline.mesh.subdivide``: 1x, 4x, 16x their
triangles, surface, skin and morphs unchanged), the recipe's total time and each step's
time, with the growth ratio time(k)/time(1x) beside the size ratio and the growth
exponent log(time ratio) / log(size ratio) (1 = linear, < 1 = better than linear).

How: the recipe (default ``recipes/realtime.toml``) is copied to a temporary folder with
``input`` pointing at the subdivided GLB, ``out_dir`` at a temporary folder and its
``[validation]`` section dropped (render validation costs the same at every size;
``--with-validation`` keeps it), then run (``--repeats`` times, fastest kept) with
``pipeline.recipe.runner.run_recipe(recipe, out_dir, quiet=True, progress=False)``.  When the
recipe file does not exist a built-in minimal recipe over the reference avatar (or the
MakeHuman one) is used instead, and the output says so.

Sizes: ``total`` is the whole input's triangles; a step's size is the input triangles
of the sub-meshes it matched (so the hair step's size grows 16x while merge's grows
with the whole avatar).  A budget gate failing at 16x is expected and only reported.

Run:  python bench/scaling.py [--recipe recipes/realtime.toml] [--select 'Hair*,Eyelash*'] [--levels 0,1,2]
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import tempfile
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import MAKEHUMAN, REFERENCE, ROOT, load_average, machine_lines  # noqa: E402

from pipeline.gltf import io as gltf_io  # noqa: E402
from pipeline.gltf.select import select  # noqa: E402
from pipeline.mesh.subdivide import subdivide_primitive  # noqa: E402
from pipeline.recipe.runner import run_recipe  # noqa: E402

DEFAULT_RECIPE = ROOT / "recipes" / "realtime.toml"

#: used when the recipe file is missing: the paper's section-4 steps on the reference avatar.
FALLBACK_REFERENCE = """\
version = 1
input = "reference_avatar.glb"
output = "scaling.glb"
out_dir = "out"

[[steps]]
name = "eyelash cards"
op = "cards"
kind = "eyelashes"
select = ["Eyelashes"]

[[steps]]
name = "teeth cards"
op = "cards"
kind = "teeth"
select = ["Teeth"]

[[steps]]
name = "tongue"
op = "decimate"
select = ["Tongue"]
ratio = 0.3

[[steps]]
name = "hair (guarded)"
op = "guarded_decimate"
select = ["Hair"]
min_ratio = 0.3

[[steps]]
name = "merge draw calls"
op = "merge"
"""

FALLBACK_MAKEHUMAN = """\
version = 1
input = "mh.glb"
output = "scaling.glb"
out_dir = "out"

[[steps]]
name = "teeth cards"
op = "cards"
kind = "teeth"
select = ["Teeth.teeth_base"]

[[steps]]
name = "hair (guarded)"
op = "guarded_decimate"
select = ["Hair.ponytail01"]

[[steps]]
name = "merge draw calls"
op = "merge"
"""

_HEADER = re.compile(r"^\s*\[")
_VALIDATION = re.compile(r"^\s*\[\[?\s*validation\s*[.\]]")


def rewrite_recipe(text: str, input_path: Path, out_dir: Path, keep_validation: bool) -> str:
    """The recipe with ``input``/``out_dir`` replaced (absolute) and ``[validation]`` dropped.

    Done on the text (no TOML writer in the dependencies) and checked by parsing the
    result, so a recipe this cannot rewrite fails loudly instead of running the original.
    """
    lines = text.splitlines()
    out, in_preamble, skipping, seen = [], True, False, set()
    for line in lines:
        if _HEADER.match(line):
            if in_preamble:
                for key, val in (("input", input_path), ("out_dir", out_dir)):
                    if key not in seen:
                        out.append(f"{key} = {_toml_str(val)}")
                        seen.add(key)
            in_preamble = False
            skipping = (not keep_validation) and bool(_VALIDATION.match(line))
        if skipping:
            continue
        m = re.match(r"^\s*(input|out_dir)\s*=", line) if in_preamble else None
        if m:
            out.append(f"{m.group(1)} = {_toml_str(input_path if m.group(1) == 'input' else out_dir)}")
            seen.add(m.group(1))
            continue
        out.append(line)
    if in_preamble:
        for key, val in (("input", input_path), ("out_dir", out_dir)):
            if key not in seen:
                out.append(f"{key} = {_toml_str(val)}")
    new = "\n".join(out) + "\n"
    data = tomllib.loads(new)
    if Path(data["input"]) != input_path or Path(data["out_dir"]) != out_dir or (not keep_validation and "validation" in data):
        raise SystemExit("bench/scaling.py: could not rewrite the recipe's input/out_dir/validation")
    return new


def _toml_str(p: Path) -> str:
    return '"' + str(p).replace("\\", "\\\\").replace('"', '\\"') + '"'


def subdivided(src: Path, selectors: list[str], level: int, dest: Path) -> tuple[dict[str, int], set[str], float]:
    """Write ``src`` with the selected sub-meshes subdivided ``level`` times.

    Returns triangles per sub-mesh name, the names subdivided, and the seconds taken.
    """
    asset = gltf_io.load(src)
    chosen = select(asset, selectors, [], allow_empty=True, source="--select", place="select")
    t0 = time.perf_counter()
    done = set()
    for sm in chosen:
        if (sm.mesh, sm.primitive) in done:
            continue
        done.add((sm.mesh, sm.primitive))
        prim = asset.primitive(sm)
        if prim.mode == 4:
            asset.meshes[sm.mesh].primitives[sm.primitive] = subdivide_primitive(prim, level)
    secs = time.perf_counter() - t0
    gltf_io.save(asset, dest)
    return {sm.name: asset.primitive(sm).triangle_count for sm in asset.submeshes()}, {sm.name for sm in chosen}, secs


def exponent(t_ratio: float, s_ratio: float) -> float:
    if s_ratio <= 1.0 + 1e-9 or t_ratio <= 0:
        return float("nan")
    return math.log(t_ratio) / math.log(s_ratio)


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line; the defaults time the default recipe at 1x, 4x and 16x."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--recipe", type=Path, default=DEFAULT_RECIPE, help="recipe to time (default recipes/realtime.toml)")
    ap.add_argument("--select", default="Hair*,Eyelash*", help="comma-separated selectors of the parts to subdivide (default 'Hair*,Eyelash*')")
    ap.add_argument("--levels", default="0,1,2", help="subdivision levels (default 0,1,2 = 1x, 4x, 16x)")
    ap.add_argument("--repeats", type=int, default=2, help="runs per level; the fastest total and each step's fastest time are kept (default 2)")
    ap.add_argument("--with-validation", action="store_true", help="keep the recipe's [validation] section")
    return ap.parse_args(argv)


def _recipe_source(recipe: Path) -> tuple[str, Path, str] | None:
    """``(recipe text, input GLB, label)``, falling back to a built-in recipe; ``None`` if no avatar.

    A clone without the recipe can still measure scaling on whichever avatar it has,
    and the label says which was timed so outputs are not compared across recipes.
    """
    if recipe.is_file():
        text = recipe.read_text(encoding="utf-8")
        base = recipe.resolve().parent
        src = (base / tomllib.loads(text)["input"]).resolve()
        try:
            label = str(recipe.resolve().relative_to(ROOT))
        except ValueError:
            label = str(recipe)
        return text, src, label
    if REFERENCE.is_file():
        text, src, label = FALLBACK_REFERENCE, REFERENCE, "built-in minimal recipe on assets_src/reference_avatar.glb"
    elif MAKEHUMAN.is_file():
        text, src, label = FALLBACK_MAKEHUMAN, MAKEHUMAN, "built-in minimal recipe on the MakeHuman avatar"
    else:
        print("no recipe and no avatar found; nothing to run")
        return None
    print(f"NOTE: {recipe} not found; using the {label}")
    return text, src, label


def _print_plan(text: str, label: str, src: Path, selectors: list[str], levels: list[int], with_validation: bool) -> None:
    """What will be timed: the recipe's steps, its input and the subdivision levels."""
    steps = tomllib.loads(text).get("steps", [])
    print(f"recipe: {label} ({len(steps)} steps: {', '.join(s.get('name') or s['op'] for s in steps)}); input {src.name}; "
          f"validation {'kept' if with_validation else 'dropped'}")
    print(f"subdivided: {', '.join(selectors)} at levels {levels} (x{', x'.join(str(4**lv) for lv in levels)} their triangles)")
    print()


def _time_recipe(rpath: Path, out_dir: Path, repeats: int) -> tuple[float, list[float], int, dict]:
    """Fastest total and fastest time per step over ``repeats`` runs, with the last exit code and report.

    Steps are minimised separately, since the fastest run overall need not have the
    fastest of every step on a shared machine.
    """
    total, step_secs = math.inf, None
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        code, report, _ = run_recipe(rpath, out_dir, quiet=True, progress=False)
        total = min(total, time.perf_counter() - t0)
        secs_now = [s["seconds"] for s in report["steps"]]
        step_secs = secs_now if step_secs is None else [min(a, b) for a, b in zip(step_secs, secs_now)]
    return total, step_secs, code, report


def _print_level(run: dict, report: dict) -> None:
    """One level's summary lines: sizes, time, budget failures and guarded-decimation trials.

    Guarded decimation's work depends on how soon its guard settles, not only on
    size, so its trial counts are shown to explain its times.
    """
    lv, code = run["level"], run["code"]
    failed = [f"{b['metric']}{'(' + b['part'] + ')' if b.get('part') else ''} {b['actual']} > {b['limit']}" for b in report["budget"] if not b["ok"]]
    print(f"level {lv} (x{4**lv}): input {run['tris']:,} triangles (subdivided parts {run['parts']:,}), "
          f"output {run['out_tris']:,}; recipe {run['secs']:.2f}s (exit {code}{'; budget failed: ' + ', '.join(failed) if failed else ''}); "
          f"subdivision itself {run['sub_secs']:.2f}s; load average {load_average()}")
    print("  triangles after each step: " + ", ".join(f"{s.get('name') or s['op']} {s['after']['triangles']:,}" for s in report["steps"]))
    trials = [f"{s.get('name') or s['op']}: {m.get('name')} {len(m['tried'])} trial(s), kept {m.get('triangles_after', 0):,}"
              for s in report["steps"] for m in (s.get("metrics") or {}).get("meshes", []) if isinstance(m, dict) and "tried" in m]
    if trials:
        print("  guarded decimation (its work depends on how soon the guard settles): " + "; ".join(trials))


def _run_level(tmp: Path, lv: int, src: Path, selectors: list[str], text: str, args: argparse.Namespace) -> dict:
    """Subdivide, rewrite the recipe for that input, time it, and print the level's lines.

    A step's size is the input triangles of the sub-meshes it matched (or the whole
    input when it matched none by name), so each step is compared with its own input.
    """
    glb = tmp / f"subdiv{lv}.glb"
    tris, chosen, sub_secs = subdivided(src, selectors, lv, glb)
    out_dir = tmp / f"out{lv}"
    rpath = tmp / f"recipe{lv}.toml"
    rpath.write_text(rewrite_recipe(text, glb, out_dir, args.with_validation), encoding="utf-8")
    total, step_secs, code, report = _time_recipe(rpath, out_dir, args.repeats)
    step_rows = []
    for s, secs in zip(report["steps"], step_secs):
        size = sum(tris.get(n, 0) for n in s["matched"]) or s["before"]["triangles"]
        step_rows.append((s.get("name") or s["op"], secs, size))
    run = {"level": lv, "tris": sum(tris.values()), "secs": total, "code": code, "steps": step_rows,
           "out_tris": report["output"]["triangles"], "sub_secs": sub_secs,
           "parts": sum(tris[n] for n in chosen)}
    _print_level(run, report)
    return run


def _cell(secs: float, size: float, secs1: float, size1: float) -> tuple[str, float, float, float]:
    """A table cell (seconds, time ratio, size ratio, exponent) against the 1x level, and its numbers."""
    tr, sr = secs / max(secs1, 1e-9), size / max(size1, 1)
    ex = exponent(tr, sr)
    return f"{secs:>10.2f}{tr:>7.2f}{sr:>9.2f}{ex:>6.2f}", tr, sr, ex


def _print_table(runs: list[dict]) -> tuple[list[tuple], list[tuple]]:
    """Print the growth table; returns the whole-run verdicts and the largest level's step verdicts.

    Everything is relative to the first level, so the table reads as growth, and the
    time outside the steps (load, save, report) gets its own row.
    """
    base_run = runs[0]
    print()
    print(f"{'':<22}" + "".join(f"{'x' + str(4 ** r['level']):>32}" for r in runs))
    print(f"{'':<22}" + "".join(f"{'seconds   t/t1  size/s1    exp':>32}" for _ in runs))
    line, verdicts = f"{'total (whole run)':<22}", []
    for r in runs:
        cell, tr, sr, ex = _cell(r["secs"], r["tris"], base_run["secs"], base_run["tris"])
        line += f"{cell:>32}"
        if r is not base_run:
            verdicts.append((r["level"], tr, sr, ex))
    print(line)
    step_verdicts = []
    for i, (name, _, _) in enumerate(base_run["steps"]):
        line = f"{name[:21]:<22}"
        for r in runs:
            _, secs, size = r["steps"][i]
            _, secs1, size1 = base_run["steps"][i]
            cell, tr, sr, ex = _cell(secs, size, secs1, size1)
            line += f"{cell:>32}"
            if r is runs[-1] and len(runs) > 1:
                step_verdicts.append((name, tr, sr, ex))
        print(line)
    other = [r["secs"] - sum(s[1] for s in r["steps"]) for r in runs]
    print(f"{'load/save/report':<22}" + "".join(f"{o:>10.2f}{o / max(other[0], 1e-9):>7.2f}{'':>15}" for o in other))
    print()
    return verdicts, step_verdicts


def _print_verdicts(repeats: int, verdicts: list[tuple], step_verdicts: list[tuple]) -> None:
    """How to read the table, then whether the run and each step grew worse than linearly.

    5% over linear is allowed for timing noise, and a step must also have grown 1.5x
    to be flagged, so fast steps' jitter is not reported as bad scaling.
    """
    print(f"times: fastest of {max(repeats, 1)} runs per level (total and each step separately)")
    print("exp = log(t/t1) / log(size/s1): 1 is linear growth, below 1 better than linear, above 1 worse;")
    print("nan where the size did not change (steps on parts that were not subdivided: their time should stay flat).")
    for lv, tr, sr, ex in verdicts:
        verdict = "no worse than linear" if tr <= sr * 1.05 else "WORSE than linear"
        print(f"x{4 ** lv}: whole input {sr:.2f}x the triangles, time {tr:.2f}x (exponent {ex:.2f}): {verdict}")
    worse = [n for n, tr, sr, ex in step_verdicts if tr > sr * 1.05 and tr > 1.5]
    if step_verdicts:
        print("per step at the largest size: " + "; ".join(f"{n} {tr:.2f}x time for {sr:.2f}x size" for n, tr, sr, ex in step_verdicts))
        print("steps growing worse than linearly in their own input: " + (", ".join(worse) if worse else "none"))


def main(argv: list[str] | None = None) -> int:
    """Time the recipe at every subdivision level, then print the growth table and verdicts."""
    args = _parse_args(argv)
    selectors = [s.strip() for s in args.select.split(",") if s.strip()]
    levels = [int(x) for x in args.levels.split(",")]

    print("bench/scaling.py: recipe time against input size (hair and lashes subdivided)")
    print("\n".join(machine_lines()))
    found = _recipe_source(args.recipe)
    if found is None:
        return 2
    text, src, label = found
    _print_plan(text, label, src, selectors, levels, args.with_validation)

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        runs = [_run_level(tmp, lv, src, selectors, text, args) for lv in levels]
    verdicts, step_verdicts = _print_table(runs)
    _print_verdicts(args.repeats, verdicts, step_verdicts)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
