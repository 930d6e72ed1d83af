"""Card bake time for the reference eyelashes (and teeth), §4.1.

Runs the ``cards`` op on the reference avatar's ``Eyelashes`` (17k triangles of
lash tubes) and ``Teeth`` with the op's default options and prints, per sub-mesh:
triangles before/after, the fit+carry time, the bake time, the number of rays, rays
per second and the ray engine (``embree`` with embreex, else trimesh's numpy
fallback).  Falls back to the shared MakeHuman avatar when the reference avatar is
missing.  The machine may be shared: the minimum over ``--repeat`` runs is the
better estimate.

Usage: ``python bench/bake.py [--file GLB] [--texture-size 512] [--supersample 3] [--repeat 1]``
"""

from __future__ import annotations

import argparse
import copy
import platform
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    warnings.filterwarnings("ignore")
    from pipeline.gltf.io import load
    from pipeline.ops import cards

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--file", default=None)
    ap.add_argument("--texture-size", type=int, default=512)
    ap.add_argument("--supersample", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    ref = ROOT / "assets_src" / "reference_avatar.glb"
    mh = ROOT.parent / "shared" / "assets" / "makehuman_female" / "mh_female_ponytail.glb"
    path = Path(args.file) if args.file else (ref if ref.is_file() else mh)
    if not path.is_file():
        print(f"no input: {path} (generate the reference avatar or pass --file)")
        return 2
    asset = load(path)
    jobs = [("eyelashes", ("Eyelashes", "Eyelashes.eyelashes01")), ("teeth", ("Teeth", "Teeth.teeth_base"))]
    print(f"file: {path.name}  python {platform.python_version()}  texture {args.texture_size}px  supersample {args.supersample}")
    for kind, names in jobs:
        sm = next((s for s in asset.submeshes() if s.name in names), None)
        if sm is None:
            continue
        opts = cards.Options(op="cards", kind=kind, texture_size=args.texture_size, supersample=args.supersample, write_textures=False)
        best = None
        for _ in range(max(1, args.repeat)):
            a = copy.deepcopy(asset)
            t0 = time.perf_counter()
            m = cards.card_submesh(a, sm, opts)
            total = time.perf_counter() - t0
            if best is None or m["bake_seconds"] < best[0]["bake_seconds"]:
                best = (m, total)
        m, total = best
        print(
            f"{sm.name}: triangles {m['triangles_before']} -> {m['triangles_after']} ({m['cards']} cards)  "
            f"bake {m['bake_seconds']:.2f} s  fit+carry {total - m['bake_seconds']:.2f} s  total {total:.2f} s  "
            f"rays {m['rays']:,}  ({m['rays'] / max(m['bake_seconds'], 1e-9) / 1e6:.2f} M rays/s, {m['engine']})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
