"""Benchmark: the source avatar, our output and gltfpack's at the same triangles, in three.js.

Not a test: one run prints, for each model as three.js r187 draws it in headless Chromium
(SwiftShader WebGL, ``pipeline.client.browser``), its draw calls and triangles
(``renderer.info.render``), its first-frame time and its median frame time, static and
with the skeleton animated, then the ratios ours/source and ours/gltfpack (issue 15 item 5).

Models
  source     ``assets_src/reference_avatar.glb``
  ours       ``recipes/realtime.toml``'s output (run here into a temporary folder, or ``--ours``)
  gltfpack   ``gltfpack -i source -o out -si R`` with R = ours' triangles / the source's (its
             defaults otherwise: quantized, uncompressed); ``-sa`` added where the error limit
             stopped it more than 2% above our count
  ours+1pass, ours+tex512, ours-morphs, gltfpack-morphs: experiments to see what a frame time
             depends on: three.js's ``forceSinglePass`` on every material (its double-sided BLEND
             drawn once instead of back faces then front), every texture downsized to <= 512 px,
             morph targets dropped (three.js morphs every vertex of a mesh that has any)
  ours|gp-noq, ours|gp: our output through gltfpack without simplification: its index and vertex
             reordering (vertex cache, overdraw, fetch) alone (``-noq``), and with its quantization

First frame: in a fresh tab (new WebGL context, GPU program cache off) per model, from the
GLB bytes in memory to a finished first frame (parse, texture decode, shader compile, texture
upload, draw; ``gl.finish`` + ``readPixels``); the median of ``--first-repeats`` tabs in
rotating order.  Frame times: every model loaded in one tab and drawn in turn, frame by
frame (so machine load falls on all alike), each frame timed to a finished ``readPixels``;
median of ``--rounds`` frames, static, then with arm/spine/neck bones rotated every frame.
Canvas ``--size`` px square, the whole avatar framed.

Run:  python bench/client.py [--ours OUT.glb] > bench/client.txt
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REFERENCE, ROOT, load_average, machine_lines  # noqa: E402

from pipeline.client.browser import Browser  # noqa: E402
from pipeline.client.bundle import CACHE, three_dir, three_version  # noqa: E402
from pipeline.gltf import io as gltf_io  # noqa: E402
from pipeline.gltf.stats import totals  # noqa: E402

GLTFPACK = CACHE.parent / "gltfpack" / "node_modules" / ".bin" / "gltfpack"
EXPERIMENTS = {"ours+1pass": {"single_pass": True}, "ours+tex512": {"max_texture": 512}, "ours-morphs": {"no_morphs": True},
               "gltfpack-morphs": {"no_morphs": True}}


def _parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--ours", type=Path, help="our output GLB (default: run recipes/realtime.toml into a temporary folder)")
    ap.add_argument("--ours-from", default="", help="how the --ours file was made (printed with the results)")
    ap.add_argument("--size", type=int, default=512, help="canvas px, square (default 512)")
    ap.add_argument("--rounds", type=int, default=40, help="frames per model, static and animated each (default 40)")
    ap.add_argument("--first-repeats", type=int, default=3, help="fresh tabs per model for the first frame (default 3)")
    return ap.parse_args(argv)


def _ours(args, tmp: Path) -> Path:
    if args.ours:
        return args.ours
    from pipeline.recipe.runner import run_recipe

    _, _, out_dir = run_recipe(ROOT / "recipes" / "realtime.toml", tmp / "ours", quiet=True, progress=False)
    return out_dir / "reference_realtime.glb"


def _ours_origin(args, ours: Path) -> str:
    """Where our output came from: the file given (and how it was made), or this checkout's commit."""
    if args.ours:
        return f"{ours} ({args.ours_from or 'given with --ours'})"
    r = subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty"], capture_output=True, text=True)
    return f"recipes/realtime.toml run now at commit {r.stdout.strip() or 'unknown'}"


def _gltfpack(src: Path, target: int, out: Path) -> tuple[Path, str]:
    """gltfpack's output at our triangle count and the command that made it."""
    ratio = target / totals(gltf_io.load(src))["triangles"]
    cmd = [str(GLTFPACK), "-i", str(src), "-o", str(out), "-si", f"{ratio:.4f}"]
    subprocess.run(cmd, check=True, capture_output=True)
    if totals(gltf_io.load(out))["triangles"] > 1.02 * target:
        cmd.append("-sa")
        subprocess.run(cmd, check=True, capture_output=True)
    return out, " ".join(["gltfpack", *cmd[1:]]).replace(str(src), src.name).replace(str(out), out.name)


def _inspect_tris(path: Path) -> int | str:
    """Triangles as ``inspect`` counts them, or the loader's refusal (printed below the table)."""
    from pipeline.errors import InputError

    try:
        return totals(gltf_io.load(path))["triangles"]
    except InputError as e:
        REFUSED.append(f"{path.name}: {e}")
        return "refused"


REFUSED: list[str] = []


def _repacked(ours: Path, tmp: Path) -> dict[str, Path]:
    """Our output re-packed by gltfpack without simplifying: its vertex-cache/overdraw/fetch
    ordering alone (``-noq``), and with its quantization too (defaults)."""
    out = {}
    for name, extra in (("ours|gp-noq", ["-noq"]), ("ours|gp", [])):
        out[name] = tmp / f"{name.replace('|', '_')}.glb"
        subprocess.run([str(GLTFPACK), "-i", str(ours), "-o", str(out[name]), *extra], check=True, capture_output=True)
    return out


def _first_frames(b: Browser, urls: dict[str, str], size: int, repeats: int) -> dict[str, dict]:
    """Per model: median first-frame and parse times over fresh tabs, and the last load's info."""
    names = list(urls)
    times: dict[str, list] = {n: [] for n in names}
    info = {}
    for r in range(repeats):
        for n in names[r % len(names):] + names[: r % len(names)]:
            b.open_harness(size, size)
            info[n] = b.call("load", name=n, url=urls[n], tweaks=EXPERIMENTS.get(n))
            times[n].append((info[n]["first_frame_ms"], info[n]["load_ms"]))
    for n in names:
        info[n]["first_frame_ms"], info[n]["load_ms"] = (float(np.median([t[k] for t in times[n]])) for k in (0, 1))
    return info


def _frame_times(b: Browser, urls: dict[str, str], size: int, rounds: int) -> dict[str, dict]:
    b.open_harness(size, size)
    for n, u in urls.items():
        b.call("load", name=n, url=u, tweaks=EXPERIMENTS.get(n))
    out = {n: {} for n in urls}
    for mode, animate in (("static", False), ("animated", True)):
        for n, ts in b.call("frames", names=list(urls), rounds=rounds, animate=animate).items():
            out[n][mode] = float(np.median(ts))
    return out


def _features(d: dict) -> str:
    mats = d["materials"]
    blend2 = sum(m["transparent"] and m["side"] == "double" for m in mats)
    return (f"{len(mats)} mat ({sum(m['transparent'] for m in mats)} BLEND, {blend2} of them double-sided, "
            f"{sum(m['alphaTest'] > 0 for m in mats)} MASK, {sum(m['transmission'] > 0 for m in mats)} transmission), "
            f"{len(d['textures'])} tex {d['texels'] / 1e6:.2f} MP (largest {max((max(t['width'], t['height']) for t in d['textures']), default=0)} px), "
            f"{d['vertices']:,} vertices ({d['morph_vertices']:,} with {d['max_morph_targets']} morph targets), {d['bones']} bones")


def _print(sizes: dict[str, int], first: dict, frames: dict, tris: dict) -> None:
    print(f"{'model':<16}{'MB':>6}{'inspect tris':>13}{'3js tris':>10}{'calls':>6}{'progs':>6}{'first ms':>10}{'parse ms':>9}"
          f"{'static ms':>10}{'anim ms':>9}  what three.js holds")
    for n, size in sizes.items():
        i, f = first[n], frames[n]
        print(f"{n:<16}{size / 1e6:>6.2f}{tris[n]:>13}{i['triangles']:>10,}{i['calls']:>6}{i['programs']:>6}"
              f"{i['first_frame_ms']:>10.0f}{i['load_ms']:>9.0f}{f['static']:>10.1f}{f['animated']:>9.1f}  {_features(i)}")
    print()
    for a, b in (("ours", "source"), ("ours", "gltfpack"), ("gltfpack", "source"), ("ours+1pass", "ours"), ("ours+tex512", "ours"),
                 ("ours-morphs", "ours"), ("gltfpack-morphs", "gltfpack"), ("ours-morphs", "gltfpack-morphs"),
                 ("ours|gp-noq", "ours"), ("ours|gp", "ours"), ("ours|gp", "gltfpack")):
        fa, fb = frames[a], frames[b]
        print(f"{a + '/' + b:<28} frame static {fa['static'] / fb['static']:.2f}x, animated {fa['animated'] / fb['animated']:.2f}x, "
              f"first frame {first[a]['first_frame_ms'] / first[b]['first_frame_ms']:.2f}x, draw calls {first[a]['calls']}/{first[b]['calls']}")


def main(argv=None) -> int:
    args = _parse_args(argv)
    print("Benchmark: source, our output and gltfpack's at the same triangles, in three.js (headless Chromium, SwiftShader)")
    for line in machine_lines():
        print(line)
    with tempfile.TemporaryDirectory() as d, Browser() as b:
        tmp = Path(d)
        ours = _ours(args, tmp)
        tris_ours = totals(gltf_io.load(ours))["triangles"]
        gp, gp_cmd = _gltfpack(REFERENCE, tris_ours, tmp / "gltfpack.glb")
        files = {"source": REFERENCE, "ours": ours, "gltfpack": gp, **{n: gp if n.startswith("gltfpack") else ours for n in EXPERIMENTS},
                 **_repacked(ours, tmp)}
        tris = {n: _inspect_tris(p) for n, p in files.items()}
        sizes = {n: p.stat().st_size for n, p in files.items()}
        ver = b.tools["chromium"]
        print(f"client: three.js {three_version(three_dir())} (npm), {subprocess.run([str(ver), '--version'], capture_output=True, text=True).stdout.strip()}, "
              f"canvas {args.size}x{args.size}; gltfpack: {gp_cmd}")
        print(f"ours: {_ours_origin(args, ours)}")
        print(f"frame times: median of {args.rounds} frames per model, alternating; first frame: median of {args.first_repeats} fresh tabs")
        print()
        urls = {n: b.serve(p) for n, p in files.items()}
        first = _first_frames(b, urls, args.size, args.first_repeats)
        frames = _frame_times(b, urls, args.size, args.rounds)
        problems = b.problems()
    _print(sizes, first, frames, tris)
    for r in REFUSED:
        print(f"our loader refused {r}")
    print(f"console errors/warnings: {len(problems)}" + (f" (first: {problems[0]['text'][:200]})" if problems else ""))
    print(f"load average at the end: {load_average()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
