"""``render`` and ``diff`` commands (registered in :data:`pipeline.cli.COMMAND_MODULES`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pipeline.errors import InputError
from pipeline.files import check_output_dir, check_output_file


def register(sub) -> None:
    from pipeline.render.cameras import RENDER_SIZE, SUPERSAMPLE, VIEWS
    from pipeline.render.imgdiff import DEFAULT_FAIL, DEFAULT_FAILPERCENT
    from pipeline.render.rigs import DEFAULT_RIG, RIGS

    p = sub.add_parser("render", help="Render named views of a glTF/GLB headless; writes DIR/<view>.png.")
    p.add_argument("file")
    p.add_argument("--view", default="face", help=f"Comma-separated views: {', '.join(VIEWS)}, or 'all' (default face).")
    p.add_argument("--rig", default=DEFAULT_RIG, help=f"Lighting rig: {', '.join(RIGS)} (default {DEFAULT_RIG}).")
    p.add_argument("--out", required=True, help="Output folder.")
    p.add_argument("--size", type=int, default=RENDER_SIZE, help=f"Image edge in pixels (default {RENDER_SIZE}).")
    p.add_argument("--supersample", type=int, default=SUPERSAMPLE, help=f"Render at size x N and box-filter down (default {SUPERSAMPLE}).")
    p.add_argument("--pose", default="rest", help="'rest', morph weights 'blink_L=1,blink_R=1', or a named sign pose 'THINK@0.5'.")
    p.add_argument("--time", action="store_true", help="Also measure the median ms per frame of every rig.")
    p.add_argument("--json", action="store_true", help="Print {file, rig, images, timings} as JSON.")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("diff", help="Compare two images (idiff-style fail/failpercent, PSNR, mean FLIP); exit 1 over threshold.")
    p.add_argument("a", help="Reference image.")
    p.add_argument("b", help="Test image.")
    p.add_argument("--json", action="store_true", help='Print {"flip_mean", "psnr", "rmse", "failed_pixel_pct", "passed"}.')
    p.add_argument("--fail", type=float, default=DEFAULT_FAIL, help=f"Per-channel difference that fails a pixel (default {DEFAULT_FAIL}).")
    p.add_argument("--failpercent", type=float, default=DEFAULT_FAILPERCENT, help=f"Percent of pixels allowed to fail (default {DEFAULT_FAILPERCENT}).")
    p.add_argument("--hardfail", type=float, default=None, help="Fail if any pixel differs by more than this (default off).")
    p.add_argument("--flip-max", type=float, default=None, help="Fail if the mean FLIP error exceeds this (default off).")
    p.add_argument("-o", "--output", help="Write the FLIP heat-map image here.")
    p.set_defaults(func=cmd_diff)


def cmd_render(args) -> int:
    from pipeline.anim.posespec import resolve_pose_spec
    from pipeline.gltf import io as gltf_io
    from pipeline.render import render_views, time_rig
    from pipeline.render.cameras import VALIDATION_SIZE, VIEWS
    from pipeline.render.rigs import RIGS
    from pipeline.texture.images import write_rgba

    views = list(VIEWS) if args.view.strip() == "all" else [v.strip() for v in args.view.split(",") if v.strip()]
    for v in views:
        if v not in VIEWS:
            raise InputError("render", "--view", f"unknown view {v!r}; known: {', '.join(VIEWS)}")
    if args.rig not in RIGS:
        raise InputError("render", "--rig", f"unknown rig {args.rig!r}; known: {', '.join(RIGS)}")
    if not 8 <= args.size <= 8192:
        raise InputError("render", "--size", f"{args.size} out of range 8..8192")
    if not 1 <= args.supersample <= 8:
        raise InputError("render", "--supersample", f"{args.supersample} out of range 1..8")
    out = check_output_dir(args.out)
    for v in views:
        check_output_file(out / f"{v}.png")
    asset = gltf_io.load(args.file)
    world, morphs = resolve_pose_spec(asset, args.pose, source=args.file, place="--pose")
    imgs = render_views(asset, views, args.rig, args.size, args.supersample, world=world, morphs=morphs)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for v, im in imgs.items():
        path = out / f"{v}.png"
        tmp = out / f".{v}.png.tmp.png"
        write_rgba(tmp, im)
        tmp.replace(path)
        written[v] = str(path)
    timings = [time_rig(asset, r, size=min(args.size, VALIDATION_SIZE)) for r in RIGS] if args.time else []
    if args.json:
        print(json.dumps({"file": args.file, "rig": args.rig, "pose": args.pose, "images": written, "timings": timings}, indent=2))
    else:
        for v, path in written.items():
            print(f"{v}: {path}")
        for t in timings:
            print(f"rig {t['rig']}: {t['median_ms']:.1f} ms/frame median of {t['frames']} ({t['lights']} lights, {t['shadow_casters']} shadowed, {t['size']} px)")
    return 0


def _read(path: str, what: str):
    from pipeline.render.imgdiff import as_float_rgb

    if not Path(path).is_file():
        raise InputError(path, None, f"{what} image not found")
    try:
        return as_float_rgb(path)
    except OSError as e:
        raise InputError(path, None, f"cannot read {what} image: {e}") from None


def cmd_diff(args) -> int:
    from pipeline.render.imgdiff import compare_images, diff_image, flip_map
    from pipeline.texture.images import write_rgba

    if args.output:
        check_output_file(args.output)
    a, b = _read(args.a, "reference"), _read(args.b, "test")
    if a.shape != b.shape:
        raise InputError(args.b, None, f"size {b.shape[1]}x{b.shape[0]} differs from {args.a} ({a.shape[1]}x{a.shape[0]})")
    flip = flip_map(a, b)
    r = compare_images(a, b, fail=args.fail, failpercent=args.failpercent, hardfail=args.hardfail, flip_max=args.flip_max, flip=flip)
    if args.output:
        write_rgba(args.output, diff_image(a, b, flip))
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        verdict = "PASS" if r["passed"] else "FAIL"
        print(
            f"{verdict}: flip_mean {r['flip_mean']:.5f}, psnr {r['psnr']:.2f} dB, rmse {r['rmse']:.5f}, "
            f"max {r['max_error']:.4f}, {r['failed_pixels']} pixels failed ({r['failed_pixel_pct']:.3f}% > {args.fail})"
        )
    sys.stdout.flush()
    return 0 if r["passed"] else 1
