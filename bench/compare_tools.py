"""Benchmark: our ``decimate`` kernel against gltfpack and glTF-Transform's ``simplify``.

Not a test: one run prints, per mesh and target ratio, the triangles each tool kept, its
time and its geometric error, side by side with ratios against ours, then a summary.

Meshes: every sub-mesh of at least ``--min-triangles`` (default 1000) of the MakeHuman
avatar and of the reference avatar (``assets_src/reference_avatar.glb``, when present),
each written alone to a GLB with its POSITION, NORMAL and TEXCOORD_0 in mesh space
(skin and morphs dropped, since the npm tools would need the whole skeleton; every
method gets exactly this primitive).  Large meshes: MakeHuman's Body and the reference
Hair 1:4-subdivided twice (``pipeline.mesh.subdivide``, 16x the triangles on the same
surface), where simplification rather than process start dominates the npm tools' time.

Methods, at ratios 0.5 and 0.25
  ours        ``pipeline.mesh.decimation.decimate_primitive(prim, ratio=R, error_samples=100)``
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
loaded by ``pipeline.gltf.io`` (``pipeline.mesh.geom_error.sample_surface``: 20k seeded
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

from pipeline.gltf import io as gltf_io  # noqa: E402
from pipeline.gltf.asset import Asset, Material, Mesh, Node, Primitive  # noqa: E402
from pipeline.mesh.decimation import decimate_primitive  # noqa: E402
from pipeline.mesh.geom_error import hausdorff  # noqa: E402
from pipeline.mesh.subdivide import subdivide_primitive  # noqa: E402

RATIOS = (0.5, 0.25)
#: sub-meshes also benchmarked 2x 1:4-subdivided (16x the triangles, same surface), where
#: simplification rather than process start dominates the npm tools' time.
LARGE = {"MakeHuman": ("Body",), "reference": ("Hair",)}
KEEP = ("POSITION", "NORMAL", "TEXCOORD_0")
#: gltf-transform writes interleaved vertex buffers by default; pipeline.gltf.io (at the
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


def meshes(min_tris: int, only: str | None, large: bool) -> list[tuple[str, str, str, Primitive]]:
    """(group, avatar, name, primitive) for every benchmarked mesh."""
    out, big = [], []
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
            out.append(("sub-meshes", label, sm.name, prim))
            if large and sm.name in LARGE.get(label, ()):
                big.append(("large", label, f"{sm.name} x16", subdivide_primitive(prim, 2)))
    return out + big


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


NOISE_S = 0.02


def comparable(a: int, b: int) -> bool:
    """Errors compare only at about the same triangle count (within 10%)."""
    return abs(a - b) <= 0.1 * max(a, b)


def tri_count(asset: Asset) -> int:
    return sum(asset.primitive(sm).triangle_count for sm in asset.submeshes())


def net_ok(r: dict) -> bool:
    """A net time is signal only when it clearly exceeds the floor's run-to-run noise."""
    return r["net"] >= max(NOISE_S, 0.1 * r["floor"])


def fmt_row(method: str, tris: int, n_in: int, secs: float, r: dict | None, err: dict) -> str:
    net_s = f"{'':>8}" if r is None else (f"{r['net']:>8.3f}" if net_ok(r) else f"{'~0':>8}")
    return f"    {method:<12}{tris:>9,}{tris / n_in:>7.3f}{secs:>9.3f}{net_s}{err['mean_rel']:>12.6f}{err['max_rel']:>11.5f}"


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line; defaults are the settings of the published comparison."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--repeats", type=int, default=3, help="runs per method; the fastest is reported (default 3)")
    ap.add_argument("--min-triangles", type=int, default=1000, help="smallest sub-mesh benchmarked (default 1000)")
    ap.add_argument("--only", help="glob on sub-mesh names (e.g. 'Hair*')")
    ap.add_argument("--no-large", action="store_true", help="skip the 16x-subdivided large meshes")
    ap.add_argument("--samples", type=int, default=20000, help="Hausdorff samples per side (default 20000)")
    return ap.parse_args(argv)


def _print_title() -> None:
    """Title and machine first, so they show while the npm tools may still be installing."""
    print("bench/compare_tools.py: decimation speed and error, ours vs gltfpack vs gltf-transform simplify")
    print("\n".join(machine_lines()))


def _print_method_notes(args: argparse.Namespace, gp: Path | None, gt: Path | None) -> None:
    """Tool versions and how each method is run and timed, so a saved output says how it was made."""
    print(f"tools: gltfpack {tool_version(gp, ['-h']).replace('gltfpack ', '') if gp else 'not available'}; "
          f"gltf-transform {tool_version(gt, ['--version']) if gt else 'not available'} (npm, cached in {gp.parents[2] if gp else '-'}); "
          f"ours: pipeline.mesh.decimation (fast-simplification backend)")
    print("gltf-transform simplify stops at its --error limit (default 0.0001 of the mesh radius), so it is run twice:")
    print("  'gt' with its default error, 'gt e=0.05' with a generous --error 0.05; 'kept' is the ratio each really reached.")
    print("gltfpack -si R stops at its default -se 0.01 error limit. Times: fastest of "
          f"{args.repeats}; 'net' = total minus the tool's no-simplify copy of the same file (process start + I/O).")
    print(f"error: symmetric sampled Hausdorff vs the source sub-mesh ({args.samples} samples + vertices per side, exact distances), / bbox diagonal")
    print()


def _tool_floors(gp: Path | None, gt: Path | None, src: Path, out: Path, repeats: int) -> dict[str, float]:
    """Each npm tool's time to copy the file without simplifying (process start + I/O).

    The npm tools are timed as whole processes; subtracting this floor leaves the
    simplification itself, which is what compares with our in-process time.
    """
    floor = {}
    if gp:
        floor["gltfpack"], _ = timed([str(gp), "-i", str(src), "-o", str(out), "-noq", "-kn", "-km"], repeats, out)
    if gt:
        floor["gt"], _ = timed([str(gt), "copy", str(src), str(out), *GT_LAYOUT], repeats, out)
    return floor


def _bench_ours(p_in: Primitive, name: str, ratio: float, args: argparse.Namespace, ref) -> tuple[dict, float, float]:
    """Our kernel's row, its fastest time and the time of its own internal error estimate.

    The kernel's time includes a small Hausdorff estimate the tools do not make, so
    that estimate is timed separately and reported beside the result.
    """
    best, res = math.inf, None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        res, _info = decimate_primitive(p_in, ratio=ratio, error_samples=100)
        best = min(best, time.perf_counter() - t0)
    t0 = time.perf_counter()
    hausdorff(p_in.positions, p_in.triangles().astype(np.int64), res.positions, res.triangles().astype(np.int64), samples=100, seed=0)
    own_err = time.perf_counter() - t0  # the same estimate the kernel makes inside
    ours_asset = standalone(res, name)
    row = {"tris": res.triangle_count, "secs": best, "net": best, "err": surface_error(ref, surface(ours_asset), args.samples)}
    return row, best, own_err


def _tool_commands(gp: Path | None, gt: Path | None, src: Path, out: Path, ratio: float) -> list[tuple[str, str, list[str]]]:
    """``(method, floor key, command)`` per npm tool run at ``ratio``.

    gltf-transform runs twice: its default error limit stops it early, a generous one
    lets it reach the ratio, and both are worth seeing.
    """
    tools = []
    if gp:
        tools.append(("gltfpack", "gltfpack", [str(gp), "-i", str(src), "-o", str(out), "-si", str(ratio), "-noq", "-kn", "-km"]))
    if gt:
        tools.append(("gt", "gt", [str(gt), "simplify", str(src), str(out), "--ratio", str(ratio), *GT_LAYOUT]))
        tools.append(("gt e=0.05", "gt", [str(gt), "simplify", str(src), str(out), "--ratio", str(ratio), "--error", "0.05", *GT_LAYOUT]))
    return tools


def _bench_tools(tools: list, out: Path, floor: dict[str, float], ref, args: argparse.Namespace, rows: dict[str, dict]) -> None:
    """Run each npm tool and add its row; a failing tool is printed and skipped.

    Outputs are read back with our loader so every method's error is measured the
    same way on the same surface sampling.
    """
    for method, fkey, cmd in tools:
        secs, why = timed(cmd, args.repeats, out)
        if why:
            print(f"    {method:<12}failed: {why}")
            continue
        res_asset = gltf_io.load(out)
        rows[method] = {"tris": tri_count(res_asset), "secs": secs, "net": secs - floor[fkey], "floor": floor[fkey],
                        "err": surface_error(ref, surface(res_asset), args.samples)}


def _print_rows(rows: dict[str, dict], n_in: int, best: float, group: str, ratio: float, summary: dict) -> None:
    """Print one ratio's rows and add them to the group's summary sums.

    Ours has no process floor, so its net time is its total time.
    """
    for method, r in rows.items():
        print(fmt_row(method, r["tris"], n_in, r["secs"], None if method == "ours" else r, r["err"]))
        s = summary.setdefault((group, ratio, method), {"tris_in": 0, "tris": 0, "secs": 0.0, "net": 0.0, "mean": [], "max": [], "ours_secs": 0.0})
        s["tris_in"] += n_in
        s["tris"] += r["tris"]
        s["secs"] += r["secs"]
        s["net"] += r["net"] if method != "ours" else r["secs"]
        s["ours_secs"] += best
        s["mean"].append(r["err"]["mean_rel"])
        s["max"].append(r["err"]["max_rel"])


def _print_ratios(rows: dict[str, dict], group: str, ratio: float, summary: dict) -> None:
    """Print ours/tool ratios, recording error ratios only where triangle counts compare.

    Errors at different triangle counts say nothing about quality, so those pairs
    are reported as not comparable and left out of the summary's medians.
    """
    o = rows["ours"]
    parts = []
    for method, r in rows.items():
        if method == "ours":
            continue
        txt = f"vs {method}: time {o['secs'] / r['secs']:.2f}x"
        txt += f" (net {o['secs'] / r['net']:.2f}x)" if net_ok(r) else " (net: within start-up noise)"
        if comparable(o["tris"], r["tris"]):
            summary[(group, ratio, method)].setdefault("err_ratio_mean", []).append(o["err"]["mean_rel"] / max(r["err"]["mean_rel"], 1e-12))
            summary[(group, ratio, method)].setdefault("err_ratio_max", []).append(o["err"]["max_rel"] / max(r["err"]["max_rel"], 1e-12))
            txt += (f", mean err {o['err']['mean_rel'] / max(r['err']['mean_rel'], 1e-12):.2f}x"
                    f", max err {o['err']['max_rel'] / max(r['err']['max_rel'], 1e-12):.2f}x")
        else:
            txt += ", errors not comparable (different triangle counts)"
        parts.append(txt + f", tris {o['tris'] / max(r['tris'], 1):.2f}x")
    print("    ours/tool: " + "\n               ".join(parts))


def _bench_mesh(tmp: Path, group: str, label: str, name: str, prim: Primitive, gp: Path | None, gt: Path | None, args: argparse.Namespace, summary: dict) -> None:
    """Benchmark one mesh at every ratio: floors, ours, the tools, then their comparison.

    Every method gets the same standalone GLB, so differences are the simplifiers'.
    """
    src_asset = standalone(prim, name)
    src = tmp / "in.glb"
    gltf_io.save(src_asset, src)
    ref = surface(src_asset)
    n_in = prim.triangle_count
    out = tmp / "out.glb"
    floor = _tool_floors(gp, gt, src, out, args.repeats)
    print(f"{label} / {name}: {n_in:,} triangles, {prim.vertex_count:,} vertices; tool floors (start + I/O): "
          + ", ".join(f"{k} {v:.3f}s" for k, v in floor.items()))
    for ratio in RATIOS:
        print(f"  ratio {ratio}")
        print(f"    {'method':<12}{'tris':>9}{'kept':>7}{'total s':>9}{'net s':>8}{'hd mean':>12}{'hd max':>11}")
        rows: dict[str, dict] = {}
        # ours, in process
        rows["ours"], best, own_err = _bench_ours(src_asset.meshes[0].primitives[0], name, ratio, args, ref)
        _bench_tools(_tool_commands(gp, gt, src, out, ratio), out, floor, ref, args, rows)
        _print_rows(rows, n_in, best, group, ratio, summary)
        _print_ratios(rows, group, ratio, summary)
        print(f"    (ours' time includes its own error estimate, about {own_err:.3f}s of {rows['ours']['secs']:.3f}s)")
    print()


def _print_summary(summary: dict) -> None:
    """The per-group summary table and the caveat about subdivided meshes."""
    print("Summary per group: sums over its meshes; 'ours/tool time' = ours' summed time / the tool's summed total (and net)")
    print("time; error ratios are medians over the meshes where both kept about the same triangles (n = how many);")
    print("below 1 means ours is faster / more accurate.")
    print(f"  {'group':<11}{'ratio':<6}{'method':<12}{'tris in':>10}{'tris out':>10}{'kept':>7}{'total s':>9}{'net s':>8}{'med hd mean':>13}{'med hd max':>12}"
          f"{'ours/tool time':>16}{'(net)':>8}{'mean err':>10}{'max err':>9}{'n':>4}")
    for (group, ratio, method), s in summary.items():
        line = (f"  {group:<11}{ratio:<6}{method:<12}{s['tris_in']:>10,}{s['tris']:>10,}{s['tris'] / s['tris_in']:>7.3f}{s['secs']:>9.2f}"
                f"{s['net']:>8.2f}{np.median(s['mean']):>13.6f}{np.median(s['max']):>12.5f}")
        if method != "ours":
            line += f"{s['ours_secs'] / s['secs']:>15.2f}x{s['ours_secs'] / max(s['net'], 1e-9):>7.2f}x"
            em, ex = s.get("err_ratio_mean", []), s.get("err_ratio_max", [])
            line += f"{np.median(em):>9.2f}x{np.median(ex):>8.2f}x{len(em):>4}" if em else f"{'n/a':>10}{'n/a':>9}{0:>4}"
        print(line)
    print("Note: the large meshes are midpoint-subdivided, so 15 of every 16 vertices are coplanar with zero quadric error;")
    print("meshoptimizer (gltfpack, gltf-transform) undoes such a subdivision almost exactly, fast-simplification does not.")


def main(argv: list[str] | None = None) -> int:
    """Benchmark every mesh against the available tools, then print the summary."""
    args = _parse_args(argv)
    _print_title()
    gp, gt = npm_bin("gltfpack"), npm_bin("gltf-transform")
    _print_method_notes(args, gp, gt)
    todo = meshes(args.min_triangles, args.only, not args.no_large)
    summary: dict[tuple[float, str], dict] = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for group, label, name, prim in todo:
            _bench_mesh(tmp, group, label, name, prim, gp, gt, args, summary)
    _print_summary(summary)
    print(f"load average at the end: {load_average()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
