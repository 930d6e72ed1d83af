"""``avatar-pipeline make-reference [OUT.glb]``: generate the reference avatar."""

from __future__ import annotations

import json
import time
from pathlib import Path


def _run(args) -> int:
    from pipeline.errors import InputError
    from pipeline.files import atomic_write, check_output_file
    from pipeline.gltf.io import to_glb_bytes
    from pipeline.reference import DEFAULT_PATH, build_reference

    out = Path(args.out) if args.out else DEFAULT_PATH
    if out.suffix.lower() != ".glb":
        raise InputError(out, None, "make-reference: output must be a .glb file")
    check_output_file(out)
    t0 = time.perf_counter()
    asset = build_reference()
    data = to_glb_bytes(asset)
    atomic_write(out, data)
    secs = time.perf_counter() - t0
    counts = {m.name: sum(p.triangle_count for p in m.primitives) for m in asset.meshes}
    if args.json:
        print(json.dumps({"file": str(out), "bytes": len(data), "seconds": round(secs, 2), "triangles": counts}))
    else:
        print(f"make-reference: wrote {out} ({len(data) / 1e6:.2f} MB, {sum(counts.values())} triangles) in {secs:.1f} s")
        for k, v in counts.items():
            print(f"  {k:<10} {v:>6}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("make-reference", help="generate the reference avatar GLB (deterministic)")
    p.add_argument("out", nargs="?", default=None, help="output .glb (default assets_src/reference_avatar.glb)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=_run)
