"""Benchmark: our ``decimate`` vs raw fast-simplification vs gltfpack's simplifier.

Not a test: prints measured times, triangle counts and errors side by side with ratios.

Inputs
  1. the shared MakeHuman avatar (every sub-mesh, ratio 0.5);
  2. a large mesh: MakeHuman's Body midpoint-subdivided 3 times (~1.08M triangles, with
     UVs and normals interpolated), ratio 0.1.

Methods (same input, same ratio)
  ours    pipeline.mesh.decimation.decimate_primitive (weld, simplify with collapses, replay,
          carry UVs/normals/skin/morphs, re-sample moved vertices); its time includes the
          kernel's own Hausdorff estimate (error_samples=100 plus up to 20k vertices)
  raw     fast_simplification.simplify on each primitive's index buffer as stored
          (no weld, no attributes: the floor our overhead is measured against)
  gltfpack  ``npx -y gltfpack -i in.glb -o out.glb -si R -noq -kn -km`` (meshoptimizer,
          attribute-aware; it stops early at its default error limit ``-se 0.01``); its
          time includes process start and GLB I/O, so it is an upper bound

Error: symmetric Hausdorff (sampled, ``pipeline.mesh.geom_error``) between the whole input and
output surfaces in world space at rest, relative to the input's bounding-box diagonal.

Run:  python bench/decimate.py [path/to/mh_female_ponytail.glb]
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.anim.skinning import posed_positions  # noqa: E402
from pipeline.gltf import io as gltf_io  # noqa: E402
from pipeline.gltf.asset import Asset, Material, Mesh, Node, Primitive  # noqa: E402
from pipeline.mesh.decimation import decimate_primitive  # noqa: E402
from pipeline.mesh.geom_error import hausdorff  # noqa: E402

MAKEHUMAN = ROOT.parent / "shared" / "assets" / "makehuman_female" / "mh_female_ponytail.glb"


def world_surface(asset: Asset) -> tuple[np.ndarray, np.ndarray]:
    pts, tris, off = [], [], 0
    world = asset.world_matrices()
    for sm in asset.submeshes():
        prim = asset.primitive(sm)
        if prim.mode != 4 or prim.triangle_count == 0:
            continue
        p = posed_positions(asset, sm, world)
        pts.append(p)
        tris.append(prim.triangles().astype(np.int64) + off)
        off += len(p)
    return np.concatenate(pts), np.concatenate(tris)


def unique_prims(asset: Asset):
    seen = set()
    for sm in asset.submeshes():
        if (sm.mesh, sm.primitive) in seen:
            continue
        seen.add((sm.mesh, sm.primitive))
        yield sm


def run_ours(asset: Asset, ratio: float) -> tuple[Asset, float]:
    import copy

    out = copy.deepcopy(asset)
    t = 0.0
    for sm in unique_prims(asset):
        prim = asset.primitive(sm)
        t0 = time.perf_counter()
        new, _ = decimate_primitive(prim, ratio=ratio, error_samples=100)
        t += time.perf_counter() - t0
        # the kernel's own error estimate (100 samples) is part of the timing; it is small
        out.meshes[sm.mesh].primitives[sm.primitive] = new
    return out, t


def run_raw(asset: Asset, ratio: float) -> tuple[int, float]:
    import fast_simplification

    t, tris_out = 0.0, 0
    for sm in unique_prims(asset):
        prim = asset.primitive(sm)
        tri = prim.triangles().astype(np.int32)
        t0 = time.perf_counter()
        _, f = fast_simplification.simplify(prim.positions.astype(np.float64), tri, target_reduction=1.0 - ratio)
        t += time.perf_counter() - t0
        tris_out += len(f)
    return tris_out, t


def run_gltfpack(src: Path, ratio: float, tmp: Path) -> tuple[Asset | None, float, str]:
    npx = shutil.which("npx")
    if npx is None:
        return None, float("nan"), "npx not found"
    out = tmp / f"gltfpack_{src.stem}.glb"
    cmd = [npx, "-y", "gltfpack", "-i", str(src), "-o", str(out), "-si", str(ratio), "-noq", "-kn", "-km"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    t = time.perf_counter() - t0
    if r.returncode != 0 or not out.is_file():
        return None, t, (r.stderr or r.stdout).strip().splitlines()[-1:] and (r.stderr or r.stdout).strip().splitlines()[-1]
    return gltf_io.load(out), t, ""


def tri_count(asset: Asset) -> int:
    return sum(asset.primitive(sm).triangle_count for sm in unique_prims(asset))


def big_mesh(mh: Asset) -> Asset:
    import trimesh

    sm = next(s for s in mh.submeshes() if s.name == "Body")
    prim = mh.primitive(sm)
    v, f = prim.positions.astype(np.float64), prim.triangles().astype(np.int64)
    attrs = {"uv": prim.attributes["TEXCOORD_0"].astype(np.float64), "n": prim.attributes["NORMAL"].astype(np.float64)}
    for _ in range(3):
        v, f, attrs = trimesh.remesh.subdivide(v, f, vertex_attributes=attrs)
    n = attrs["n"] / np.linalg.norm(attrs["n"], axis=1, keepdims=True)
    p = Primitive(
        attributes={"POSITION": v.astype(np.float32), "NORMAL": n.astype(np.float32), "TEXCOORD_0": attrs["uv"].astype(np.float32)},
        indices=f.reshape(-1).astype(np.uint32),
        material=0,
    )
    a = Asset()
    a.materials = [Material(name="body")]
    a.meshes = [Mesh("BodySubdiv", [p])]
    a.nodes = [Node(name="BodySubdiv", mesh=0)]
    a.scenes = [{"nodes": [0]}]
    return a


def bench(label: str, asset: Asset, path: Path, ratio: float, tmp: Path, samples: int) -> list[str]:
    ref_p, ref_t = world_surface(asset)
    n_in = tri_count(asset)
    ours, t_ours = run_ours(asset, ratio)
    raw_tris, t_raw = run_raw(asset, ratio)
    gp, t_gp, why = run_gltfpack(path, ratio, tmp)
    rows = []

    def err(a):
        p, t = world_surface(a)
        return hausdorff(ref_p, ref_t, p, t, samples=samples)

    e_ours = err(ours)
    rows.append(f"{label}: input {n_in:,} triangles, target ratio {ratio}")
    rows.append(f"  {'method':<10}{'triangles':>12}{'kept':>8}{'seconds':>10}{'hd mean/diag':>14}{'hd max/diag':>13}")
    rows.append(f"  {'ours':<10}{tri_count(ours):>12,}{tri_count(ours) / n_in:>8.3f}{t_ours:>10.3f}{e_ours['mean_rel']:>14.6f}{e_ours['max_rel']:>13.5f}")
    rows.append(f"  {'raw fs':<10}{raw_tris:>12,}{raw_tris / n_in:>8.3f}{t_raw:>10.3f}{'(no attributes; not measured)':>27}")
    if gp is not None:
        e_gp = err(gp)
        rows.append(f"  {'gltfpack':<10}{tri_count(gp):>12,}{tri_count(gp) / n_in:>8.3f}{t_gp:>10.3f}{e_gp['mean_rel']:>14.6f}{e_gp['max_rel']:>13.5f}")
        rows.append(
            f"  ratios: ours/raw time {t_ours / t_raw:.2f}x (overhead of weld + replay + attribute carry); "
            f"ours/gltfpack time {t_ours / t_gp:.2f}x; max error ours/gltfpack {e_ours['max_rel'] / max(e_gp['max_rel'], 1e-12):.2f}x; "
            f"mean error ours/gltfpack {e_ours['mean_rel'] / max(e_gp['mean_rel'], 1e-12):.2f}x; "
            f"triangles kept ours/gltfpack {tri_count(ours) / max(tri_count(gp), 1):.2f}x"
        )
    else:
        rows.append(f"  gltfpack: not run ({why})")
        rows.append(f"  ratios: ours/raw time {t_ours / t_raw:.2f}x")
    return rows


def main(argv: list[str]) -> int:
    src = Path(argv[1]) if len(argv) > 1 else MAKEHUMAN
    if not src.is_file():
        print(f"bench/decimate.py: {src} not found (pass the MakeHuman GLB path)")
        return 2
    mh = gltf_io.load(src)
    lines = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        lines += bench("MakeHuman avatar (all sub-meshes)", mh, src, 0.5, tmp, samples=20000)
        big = big_mesh(mh)
        big_path = tmp / "body_subdiv.glb"
        gltf_io.save(big, big_path)
        lines += [""] + bench("Large mesh (MakeHuman Body subdivided x3)", big, big_path, 0.1, tmp, samples=20000)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
