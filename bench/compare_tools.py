"""Benchmark: our ``decimate`` kernel against gltfpack and glTF-Transform's ``simplify``.

Not a test: one run prints, per mesh and target ratio, the triangles each tool kept, its
time and its geometric error, side by side with ratios against ours, then a summary.

Meshes: every sub-mesh of at least ``--min-triangles`` (default 1000) of the MakeHuman
avatar and of the reference avatar (``assets_src/reference_avatar.glb``, when present),
each written alone to a GLB with its POSITION, NORMAL and TEXCOORD_0 in mesh space
(skin and morphs dropped, since the npm tools would need the whole skeleton; every
method gets exactly this primitive).

Methods, at ratios 0.5 and 0.25
  ours        ``pipeline.decimation.decimate_primitive(prim, ratio=R, error_samples=100)``
              in process (weld, simplify with collapse replay, attribute carry); its time
              includes the kernel's own error estimate (100 samples + up to 20k vertices)
  gltfpack    ``gltfpack -i in.glb -o out.glb -si R -noq -kn -km`` (meshoptimizer;
              default error limit ``-se 0.01``: it may stop before R)
  gt          ``gltf-transform simplify in.glb out.glb --ratio R --vertex-layout separate``
              (separate: see GT_LAYOUT) with its default
              ``--error 0.0001`` (fraction of mesh radius): it stops at that error limit,
              so the ratio it reached is shown
  gt e=0.05   the same with a generous ``--error 0.05``, so it can reach R

The npm tools are timed as whole processes (Node/WASM start + GLB read/write); the
``net`` column subtracts each tool's floor, the same process copying the same file with
no simplification (``gltfpack`` without ``-si``; ``gltf-transform copy``).  Times are
the minimum of ``--repeats`` runs.

Error: symmetric sampled Hausdorff between the source primitive and each output as
loaded by ``pipeline.gltf_io`` (``pipeline.geom_error.sample_surface``: 20k seeded
samples plus the vertices per side; exact point-to-surface distances from
``bench/_common.exact_distance_to_surface``, since the k-nearest-centroid shortcut
over-estimates on hair cards), relative to the source's bounding-box diagonal.
Identical for every method.

Run:  python bench/compare_tools.py [--repeats 3] [--only NAME] > bench/compare_tools.txt
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from fnmatch import fnmatchcase
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import MAKEHUMAN, REFERENCE, load_average, machine_lines, npm_bin, surface, surface_error, tool_version  # noqa: E402

from pipeline import gltf_io  # noqa: E402
from pipeline.asset import Asset, Material, Mesh, Node, Primitive  # noqa: E402
from pipeline.decimation import decimate_primitive  # noqa: E402

RATIOS = (0.5, 0.25)
KEEP = ("POSITION", "NORMAL", "TEXCOORD_0")
#: gltf-transform writes interleaved vertex buffers by default; pipeline.gltf_io (at the
#: time of writing) fails on a strided accessor that ends at the end of its buffer, so
#: ask for one buffer view per attribute (same data, no effect on the simplifier).
GT_LAYOUT = ("--vertex-layout", "separate")


def standalone(prim: Primitive, name: str) -> Asset:
    """One node, one mesh, one material: the primitive's geometry and UVs alone."""
    p = Primitive(attributes={k: prim.attributes[k].copy() for k in KEEP if k in prim.attributes}, indices=prim.triangles().reshape(-1).astype(np.uint32), material=0)
    a = Asset()
    a.materials = [Material(name=name)]
    a.meshes = [Mesh(name, [p])]
    a.nodes = [Node(name=name, mesh=0)]
    a.scenes = [{"nodes": [0]}]
    return a


def meshes(min_tris: int, only: str | None) -> list[tuple[str, str, Primitive]]:
    out = []
    for label, path in (("MakeHuman", MAKEHUMAN), ("reference", REFERENCE)):
        if not path.is_file():
            print(f"note: {label} avatar not found at {path}; skipped")
            continue
        asset = gltf_io.load(path)
        seen = set()
        for sm in asset.submeshes():
            prim = asset.primitive(sm)
            if (sm.mesh, sm.primitive) in seen or prim.mode != 4 or prim.triangle_count < min_tris:
                continue
            if only and not fnmatchcase(sm.name, only):
                continue
            seen.add((sm.mesh, sm.primitive))
            out.append((label, sm.name, prim))
    return out


def timed(cmd: list[str], repeats: int, out: Path) -> tuple[float, str]:
    """Fastest of ``repeats`` runs of a command (seconds) and its error text ('' if ok)."""
    best = math.inf
    for _ in range(repeats):
        out.unlink(missing_ok=True)
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True)
        t = time.perf_counter() - t0
        if r.returncode != 0 or not out.is_file():
            lines = (r.stderr or r.stdout).strip().splitlines()
            return t, (lines[-1] if lines else f"exit {r.returncode}")
        best = min(best, t)
    return best, ""


def tri_count(asset: Asset) -> int:
    return sum(asset.primitive(sm).triangle_count for sm in asset.submeshes())


def fmt_row(method: str, tris: int, n_in: int, secs: float, net: float | None, err: dict) -> str:
    net_s = f"{net:>8.3f}" if net is not None else f"{'':>8}"
    return f"    {method:<12}{tris:>9,}{tris / n_in:>7.3f}{secs:>9.3f}{net_s}{err['mean_rel']:>12.6f}{err['max_rel']:>11.5f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--repeats", type=int, default=3, help="runs per method; the fastest is reported (default 3)")
    ap.add_argument("--min-triangles", type=int, default=1000, help="smallest sub-mesh benchmarked (default 1000)")
    ap.add_argument("--only", help="glob on sub-mesh names (e.g. 'Hair*')")
    ap.add_argument("--samples", type=int, default=20000, help="Hausdorff samples per side (default 20000)")
    args = ap.parse_args(argv)

    print("bench/compare_tools.py: decimation speed and error, ours vs gltfpack vs gltf-transform simplify")
    print("\n".join(machine_lines()))
    gp, gt = npm_bin("gltfpack"), npm_bin("gltf-transform")
    print(f"tools: gltfpack {tool_version(gp, ['-h']).replace('gltfpack ', '') if gp else 'not available'}; "
          f"gltf-transform {tool_version(gt, ['--version']) if gt else 'not available'} (npm, cached in {gp.parents[2] if gp else '-'}); "
          f"ours: pipeline.decimation (fast-simplification backend)")
    print("gltf-transform simplify stops at its --error limit (default 0.0001 of the mesh radius), so it is run twice:")
    print("  'gt' with its default error, 'gt e=0.05' with a generous --error 0.05; 'kept' is the ratio each really reached.")
    print("gltfpack -si R stops at its default -se 0.01 error limit. Times: fastest of "
          f"{args.repeats}; 'net' = total minus the tool's no-simplify copy of the same file (process start + I/O).")
    print(f"error: symmetric sampled Hausdorff vs the source sub-mesh ({args.samples} samples + vertices per side, exact distances), / bbox diagonal")
    print()

    todo = meshes(args.min_triangles, args.only)
    summary: dict[tuple[float, str], dict] = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for label, name, prim in todo:
            src_asset = standalone(prim, name)
            src = tmp / "in.glb"
            gltf_io.save(src_asset, src)
            ref = surface(src_asset)
            n_in = prim.triangle_count
            out = tmp / "out.glb"
            floor = {}
            if gp:
                floor["gltfpack"], _ = timed([str(gp), "-i", str(src), "-o", str(out), "-noq", "-kn", "-km"], args.repeats, out)
            if gt:
                floor["gt"], _ = timed([str(gt), "copy", str(src), str(out), *GT_LAYOUT], args.repeats, out)
            print(f"{label} / {name}: {n_in:,} triangles, {prim.vertex_count:,} vertices; tool floors (start + I/O): "
                  + ", ".join(f"{k} {v:.3f}s" for k, v in floor.items()))
            for ratio in RATIOS:
                print(f"  ratio {ratio}")
                print(f"    {'method':<12}{'tris':>9}{'kept':>7}{'total s':>9}{'net s':>8}{'hd mean':>12}{'hd max':>11}")
                rows: dict[str, dict] = {}
                # ours, in process
                best, res = math.inf, None
                p_in = src_asset.meshes[0].primitives[0]
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    res, _info = decimate_primitive(p_in, ratio=ratio, error_samples=100)
                    best = min(best, time.perf_counter() - t0)
                ours_asset = standalone(res, name)
                rows["ours"] = {"tris": res.triangle_count, "secs": best, "net": best, "err": surface_error(ref, surface(ours_asset), args.samples)}
                tools = []
                if gp:
                    tools.append(("gltfpack", "gltfpack", [str(gp), "-i", str(src), "-o", str(out), "-si", str(ratio), "-noq", "-kn", "-km"]))
                if gt:
                    tools.append(("gt", "gt", [str(gt), "simplify", str(src), str(out), "--ratio", str(ratio), *GT_LAYOUT]))
                    tools.append(("gt e=0.05", "gt", [str(gt), "simplify", str(src), str(out), "--ratio", str(ratio), "--error", "0.05", *GT_LAYOUT]))
                for method, fkey, cmd in tools:
                    secs, why = timed(cmd, args.repeats, out)
                    if why:
                        print(f"    {method:<12}failed: {why}")
                        continue
                    res_asset = gltf_io.load(out)
                    rows[method] = {"tris": tri_count(res_asset), "secs": secs, "net": max(secs - floor[fkey], 1e-4),
                                    "err": surface_error(ref, surface(res_asset), args.samples)}
                for method, r in rows.items():
                    print(fmt_row(method, r["tris"], n_in, r["secs"], None if method == "ours" else r["net"], r["err"]))
                    s = summary.setdefault((ratio, method), {"tris_in": 0, "tris": 0, "secs": 0.0, "net": 0.0, "mean": [], "max": [], "t_ratio": [], "t_ratio_net": []})
                    s["tris_in"] += n_in
                    s["tris"] += r["tris"]
                    s["secs"] += r["secs"]
                    s["net"] += r["net"]
                    s["mean"].append(r["err"]["mean_rel"])
                    s["max"].append(r["err"]["max_rel"])
                o = rows["ours"]
                parts = []
                for method, r in rows.items():
                    if method == "ours":
                        continue
                    t_ratio, t_net = o["secs"] / r["secs"], o["secs"] / r["net"]
                    summary[(ratio, method)]["t_ratio"].append(t_ratio)
                    summary[(ratio, method)]["t_ratio_net"].append(t_net)
                    parts.append(
                        f"vs {method}: time {t_ratio:.2f}x (net {t_net:.2f}x), "
                        f"mean err {o['err']['mean_rel'] / max(r['err']['mean_rel'], 1e-12):.2f}x, "
                        f"max err {o['err']['max_rel'] / max(r['err']['max_rel'], 1e-12):.2f}x, "
                        f"tris {o['tris'] / max(r['tris'], 1):.2f}x"
                    )
                print("    ours/tool: " + "\n               ".join(parts))
            print()

    print("Summary (sums over all meshes; error ratios are medians of per-mesh ratios; ours/tool < 1 means ours is faster or more accurate)")
    print(f"  {'ratio':<6}{'method':<12}{'tris in':>9}{'tris out':>9}{'kept':>7}{'total s':>9}{'net s':>8}{'med hd mean':>13}{'med hd max':>12}"
          f"{'ours/tool time':>16}{'(net)':>8}{'mean err':>10}{'max err':>9}")
    for ratio in RATIOS:
        ours = summary.get((ratio, "ours"))
        for (r, method), s in summary.items():
            if r != ratio:
                continue
            line = (f"  {ratio:<6}{method:<12}{s['tris_in']:>9,}{s['tris']:>9,}{s['tris'] / s['tris_in']:>7.3f}{s['secs']:>9.2f}"
                    f"{(s['net'] if method != 'ours' else s['secs']):>8.2f}{np.median(s['mean']):>13.6f}{np.median(s['max']):>12.5f}")
            if method != "ours" and ours:
                em = np.median(np.array(ours["mean"]) / np.maximum(s["mean"], 1e-12))
                ex = np.median(np.array(ours["max"]) / np.maximum(s["max"], 1e-12))
                line += f"{ours['secs'] / s['secs']:>15.2f}x{ours['secs'] / s['net']:>7.2f}x{em:>9.2f}x{ex:>8.2f}x"
            print(line)
    print(f"load average at the end: {load_average()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
