"""Benchmark: the output GLB's size in each output encoding, against gltfpack at the same triangle count.

Not a test: one run prints a table of file sizes (image bytes and the rest apart), triangles
and draw calls, with ratios against gltfpack's default output (issue 15, done-when 2).

What is measured
  ours        ``recipes/realtime.toml`` on the reference avatar (``assets_src/reference_avatar.glb``),
              run once with ``run_recipe``; its output is then written again in every
              combination of textures (as merged: PNG; ``encode_textures`` KTX2 at its
              defaults: ETC1S colour / UASTC normal maps, quality 75, mipmaps; WebP at its
              defaults) and geometry (``[write] mesh`` none / quantize / meshopt).  Encoding
              times are in-process, single run.
  gltfpack    ``gltfpack -i source -o out.glb -si R`` with R = our output's triangles / the
              source's (its default: quantized, not compressed, textures copied), then with
              ``-c`` (meshopt) and ``-cc``; ``-tc`` (KTX2) where the build supports it (the npm
              build does not: no BasisU in its WASM).  Its triangles are counted from the
              file (it may stop short of R at its default error limit ``-se 0.01``).
  recipes     every ``recipes/realtime*.toml`` other than the default one is run as well
              (the KTX2 + meshopt recipe), with its validation verdict and file size.

Run:  python bench/output_size.py > bench/output_size.txt
"""

from __future__ import annotations

import copy
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REFERENCE, ROOT, machine_lines, npm_bin, tool_version  # noqa: E402

from pipeline.gltf import io as gltf_io  # noqa: E402
from pipeline.gltf.stats import totals  # noqa: E402
from pipeline.gltf.writer import MESH_MODES, MeshEncoding  # noqa: E402
from pipeline.ops import encode_textures  # noqa: E402
from pipeline.ops.base import OpContext  # noqa: E402
from pipeline.recipe.runner import run_recipe  # noqa: E402

RECIPE = ROOT / "recipes" / "realtime.toml"
GLTFPACK_FLAGS = ([], ["-c"], ["-cc"], ["-cc", "-tc"])


def _row(label: str, path: Path, seconds: float | None = None) -> dict:
    a = gltf_io.load(path)
    t = totals(a)
    images = sum(len(im.data) for im in a.images)
    return {"label": label, "bytes": path.stat().st_size, "images": images, "triangles": t["triangles"], "calls": t["draw_calls"], "texture_mb": t["texture_mb"], "seconds": seconds}


def _ours(out: Path, work: Path) -> list[dict]:
    """The recipe's output written in every texture x geometry encoding."""
    plain = gltf_io.load(out)
    rows = []
    for tex in ("png", "ktx2", "webp"):
        asset = copy.deepcopy(plain)
        t0 = time.perf_counter()
        if tex != "png":
            encode_textures.run(asset, asset.submeshes(), encode_textures.Options(op="encode_textures", format=tex), OpContext())
        tex_s = time.perf_counter() - t0
        for mode in MESH_MODES:
            path = work / f"ours_{tex}_{mode}.glb"
            t0 = time.perf_counter()
            gltf_io.save(asset, path, encoding=MeshEncoding(mode))
            rows.append(_row(f"ours: textures {tex}, mesh {mode}", path, tex_s + time.perf_counter() - t0))
    return rows


def _gltfpack(ratio: float, work: Path) -> tuple[list[dict], list[str]]:
    exe = npm_bin("gltfpack")
    if exe is None:
        return [], ["gltfpack: not run (npm or the package is missing)"]
    rows, notes = [], [f"gltfpack: {tool_version(exe, ['-h'])}, -si {ratio:.5f}"]
    for flags in GLTFPACK_FLAGS:
        path = work / f"gltfpack{''.join(flags)}.glb"
        t0 = time.perf_counter()
        r = subprocess.run([str(exe), "-i", str(REFERENCE), "-o", str(path), "-si", f"{ratio:.5f}", *flags], capture_output=True, text=True)
        label = "gltfpack -si R" + "".join(f" {f}" for f in flags) + (" (default)" if not flags else "")
        if r.returncode != 0 or not path.is_file():
            notes.append(f"{label}: failed ({(r.stderr or r.stdout).strip().splitlines()[:1]})")
            continue
        rows.append(_row(label, path, time.perf_counter() - t0))
    return rows, notes


def _recipes(work: Path) -> list[str]:
    """The other realtime recipes: size, validation verdict and time."""
    lines = []
    for recipe in sorted((ROOT / "recipes").glob("realtime?*.toml")):
        t0 = time.perf_counter()
        code, report, _ = run_recipe(recipe, work / recipe.stem, quiet=True, progress=False)
        failed = [r for r in report["validation"] if not r.get("passed", True)]
        lines.append(f"  {recipe.relative_to(ROOT)}: exit {code}, {report['write']['bytes']:,} bytes (mesh {report['write']['mesh']}), "
                     f"{report['output']['triangles']:,} triangles, validation {'passed' if not failed else f'{len(failed)} rows failed'}, {time.perf_counter() - t0:.0f} s")
    return lines


def _tree() -> str:
    """The commit measured, and the files changed on top of it (a shared checkout may have some)."""
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--short", "-uno"], capture_output=True, text=True).stdout.split("\n")
    changed = [line[3:] for line in dirty if line.strip()]
    return f"tree: {head or '?'}" + (f" plus uncommitted changes to {', '.join(changed)}" if changed else " (clean)")


def main() -> None:
    print("bench/output_size.py: output GLB size per encoding, ours vs gltfpack at the same triangles")
    print("\n".join(machine_lines()))
    print(_tree())
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        t0 = time.perf_counter()
        code, report, out_dir = run_recipe(RECIPE, work / "plain", quiet=True, progress=False)
        print(f"recipe: {RECIPE.relative_to(ROOT)} exit {code} in {time.perf_counter() - t0:.0f} s (validation {'passed' if report['passed'] else 'FAILED'})")
        source = _row("source (reference avatar)", REFERENCE)
        ours = _ours(Path(report["output_file"]), work)
        ratio = ours[0]["triangles"] / source["triangles"]
        packed, notes = _gltfpack(ratio, work)
        print("\n".join(notes))
        base = packed[0]["bytes"] if packed else None
        print(f"\n{'file':<40} {'bytes':>10} {'images':>10} {'rest':>9} {'tris':>7} {'calls':>5} {'tex MiB':>7} {'vs gltfpack':>11} {'s':>6}")
        for r in [source, *packed, *ours]:
            vs = f"{r['bytes'] / base:.2f}x" if base else "-"
            secs = f"{r['seconds']:.1f}" if r["seconds"] is not None else ""
            print(f"{r['label']:<40} {r['bytes']:>10,} {r['images']:>10,} {r['bytes'] - r['images']:>9,} {r['triangles']:>7,} {r['calls']:>5} {r['texture_mb']:>7.2f} {vs:>11} {secs:>6}")
        print("\nrest = geometry, skin, animation and JSON; tex MiB = texture_mb (uncompressed RGBA8 + mips, as inspect counts)")
        print("other recipes:")
        print("\n".join(_recipes(work)) or "  none")


if __name__ == "__main__":
    main()
