"""Per-asset mean FLIP of the project's renderer against Blender's glTF importer + Cycles.

Each scene of ``tests.builders.crosscheck_scenes`` exercises one material feature (alpha
modes, texture transform, vertex colours, emission, skin rest pose, default morph weight,
normal maps on upright and mirrored UVs); see :mod:`pipeline.render.cycles` for how both
renderers are given the same camera, light and colour management.  ``noise`` is Cycles
against itself with another seed; a feature both read alike scores near it.

Needs a Python with ``bpy`` (``AVATAR_PIPELINE_BLENDER_PYTHON``).
Usage: ``python bench/cycles_crosscheck.py [--size 128] [--samples 32] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from _common import machine_lines  # puts the repository on sys.path

from pipeline.render.cycles import crosscheck
from pipeline.texture.images import encode_png
from tests.builders import crosscheck_scenes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--out", type=Path, default=None, help="write <name>.project.png / <name>.cycles.png here")
    args = ap.parse_args(argv)
    print("\n".join(machine_lines()))
    t = time.perf_counter()
    rows = crosscheck(crosscheck_scenes(), args.size, args.samples)
    print(f"{'asset':24s} {'lighting':8s} {'flip':>7s} {'noise':>7s} {'ratio':>6s}")
    for r in rows:
        print(f"{r['name']:24s} {r['lighting']:8s} {r['flip_mean']:7.4f} {r['noise_flip']:7.4f} {r['flip_mean'] / r['noise_flip']:6.2f}")
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            for k, img in r["images"].items():
                (args.out / f"{r['name']}.{k}.png").write_bytes(encode_png(img))
    print(f"{args.size} px, {args.samples} samples, {time.perf_counter() - t:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
