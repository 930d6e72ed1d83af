"""Helpers shared by the benchmark scripts (not part of the package, not tested).

Why here: every benchmark prints the machine it ran on (the numbers mean nothing
without it), finds the npm tools without ``npx`` re-resolving them on every call, and
measures surfaces the same way, so that ratios between methods compare like with like.
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pipeline.gltf.asset import Asset  # noqa: E402

MAKEHUMAN = ROOT.parent / "shared" / "assets" / "makehuman_female" / "mh_female_ponytail.glb"
REFERENCE = ROOT / "assets_src" / "reference_avatar.glb"

#: npm packages the comparison drives, pinned so reruns compare the same tools.
NPM_PACKAGES = ("gltfpack@1.3.0", "@gltf-transform/cli@4.5.1")
NPM_CACHE = Path(os.environ.get("AVATAR_PIPELINE_NPM_CACHE", Path.home() / ".cache" / "avatar-pipeline" / "npm"))


def machine_lines() -> list[str]:
    """CPU model, core count, load, Python/numpy versions: the context of every number."""
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        model = platform.processor() or model
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 0
    try:
        load = " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        load = "n/a"
    return [
        f"machine: {model}, {cores} cores available ({os.cpu_count()} logical), load average {load} "
        f"(shared machine: other processes ran concurrently)",
        f"python {platform.python_version()}, numpy {np.__version__}, {platform.system()} {platform.release()}",
    ]


def load_average() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def npm_bin(name: str) -> Path | None:
    """Path of an npm tool's executable in the cache, installing the pinned set once.

    Returns None (and the caller reports the tool as not run) when npm is missing or
    the install fails, e.g. offline.
    """
    exe = NPM_CACHE / "node_modules" / ".bin" / name
    if exe.is_file():
        return exe
    npm = shutil.which("npm")
    if npm is None:
        return None
    NPM_CACHE.mkdir(parents=True, exist_ok=True)
    r = subprocess.run([npm, "install", "--prefix", str(NPM_CACHE), "--no-audit", "--no-fund", *NPM_PACKAGES], capture_output=True, text=True)
    if r.returncode != 0:
        print(f"npm install failed: {(r.stderr or r.stdout).strip().splitlines()[-1:]}", file=sys.stderr)
    return exe if exe.is_file() else None


def tool_version(exe: Path, args: list[str]) -> str:
    try:
        r = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return "?"
    out = (r.stdout + r.stderr).strip().splitlines()
    return out[0].strip() if out else "?"


def surface(asset: Asset) -> tuple[np.ndarray, np.ndarray]:
    """All triangles of an asset at rest in world space (node transforms, no skinning)."""
    world = asset.world_matrices()
    pts, tris, off = [], [], 0
    for sm in asset.submeshes():
        prim = asset.primitive(sm)
        if prim.mode != 4 or prim.triangle_count == 0:
            continue
        p = prim.positions.astype(np.float64)
        m = world[sm.node]
        p = p @ m[:3, :3].T + m[:3, 3]
        pts.append(p)
        tris.append(prim.triangles().astype(np.int64) + off)
        off += len(p)
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(pts), np.concatenate(tris)


def exact_distance_to_surface(q: np.ndarray, points: np.ndarray, tris: np.ndarray, chunk: int = 8192) -> np.ndarray:
    """Exact distance from each point ``q`` to the surface, for every method alike.

    ``pipeline.mesh.geom_error.distance_to_surface(exact=True)`` checks every triangle that
    could be the closest (the k-nearest-centroid shortcut alone misses long, thin ones).
    """
    from pipeline.mesh.geom_error import distance_to_surface

    return distance_to_surface(q, points, tris, exact=True, chunk=chunk)


def surface_error(ref: tuple[np.ndarray, np.ndarray], out: tuple[np.ndarray, np.ndarray], samples: int = 20000) -> dict:
    """Symmetric sampled Hausdorff of ``out`` against ``ref``, relative to ref's bbox diagonal.

    The same seeded samples (``pipeline.mesh.geom_error.sample_surface``: area-weighted
    points plus vertices) and the same exact distances for every method.
    """
    from pipeline.mesh.geom_error import bbox_diagonal, sample_surface

    pa, ta = ref
    pb, tb = out
    diag = bbox_diagonal(pa[np.unique(ta)])
    if len(tb) == 0:
        return {"mean_rel": float("inf"), "max_rel": float("inf")}
    sa = sample_surface(pa, ta, samples, 0)
    sb = sample_surface(pb, tb, samples, 1)
    dab = exact_distance_to_surface(sa, pb, tb)
    dba = exact_distance_to_surface(sb, pa, ta)
    mean = (dab.sum() + dba.sum()) / (len(dab) + len(dba))
    return {"mean_rel": float(mean / diag), "max_rel": float(max(dab.max(), dba.max()) / diag)}
