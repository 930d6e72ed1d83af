"""Render frame time of an original avatar against its optimized version.

The point of the optimization is that the real-time avatar draws faster.  Both are
drawn with the same rig, view and resolution on a scene built once; the first frame
(shader compile, uploads) is discarded and the median of many frames is reported.
Software GL (Mesa llvmpipe) is CPU-bound, so absolute numbers are far from a GPU's,
but the ratio still reflects vertex and fragment work.

Usage: python bench/render_speed.py ORIGINAL.glb OPTIMIZED.glb [--frames 30] [--size 512]
"""

from __future__ import annotations

import argparse
import os
import platform

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("original")
    ap.add_argument("optimized")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--views", default="upper_body,face")
    ap.add_argument("--rig", default="three_point_fill")
    args = ap.parse_args()
    from pipeline.gltf import io as gltf_io
    from pipeline.gltf.stats import totals
    from pipeline.render import time_rig
    from pipeline.render.cameras import avatar_frame

    a = gltf_io.load(args.original)
    b = gltf_io.load(args.optimized)
    frame = avatar_frame(a)
    ta, tb = totals(a), totals(b)
    print(f"machine: {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, {platform.python_version()}; GL: software (EGL)")
    print(f"original : {ta['triangles']:>7,} triangles {ta['draw_calls']:>3} draw calls")
    print(f"optimized: {tb['triangles']:>7,} triangles {tb['draw_calls']:>3} draw calls")
    print(f"{'view':<12} {'rig':<17} {'original ms':>12} {'optimized ms':>13} {'speed-up':>9}")
    for view in args.views.split(","):
        for rig in (args.rig, "six_point") if args.rig != "six_point" else ("six_point",):
            ra = time_rig(a, rig, view, args.size, args.frames, frame=frame)
            rb = time_rig(b, rig, view, args.size, args.frames, frame=frame)
            print(f"{view:<12} {rig:<17} {ra['median_ms']:>12.2f} {rb['median_ms']:>13.2f} {ra['median_ms'] / rb['median_ms']:>8.2f}x")


if __name__ == "__main__":
    main()
