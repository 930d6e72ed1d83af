"""pytest plugin (``pytest11`` entry point ``avatar_pipeline``): golden-image render tests.

Fixtures
--------
``avatar_render``
    ``avatar_render(asset_or_path, view="face", rig=None, size=None, supersample=None,
    pose="rest") -> (H, W, 3) uint8``: a headless render; ``None`` takes the validation
    defaults (``three_point_fill``, 256 px, 2x supersampling) from :mod:`pipeline.render`.
``golden_image``
    ``golden_image.check(image, name, fail=None, failpercent=None, hardfail=None,
    flip_max=None)``: compare with the golden ``<test dir>/<test module>/<name>.png``.
    On a mismatch it writes ``<name>.obtained.png`` and ``<name>.diff.png`` beside the
    golden and fails with the numbers.  A missing golden is created and the test fails
    (so a new golden is always looked at once); ``--update-golden`` rewrites goldens
    from the obtained images and fails for the same reason.

The layout follows pytest-regressions (a folder named after the test module) and the
thresholds follow idiff / Blender's render tests.  The module imports nothing heavy:
pytest loads it in every session of every project that installs the tool.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest


def pytest_addoption(parser):
    group = parser.getgroup("avatar-pipeline")
    group.addoption(
        "--update-golden",
        action="store_true",
        default=False,
        help="avatar-pipeline: rewrite golden images from the obtained renders (the tests still fail so someone looks).",
    )


class GoldenImage:
    """Compares images with goldens stored beside the test module."""

    def __init__(self, folder: Path, update: bool, nodeid: str):
        self.folder = folder
        self.update = update
        self.nodeid = nodeid

    def path(self, name: str) -> Path:
        if not re.fullmatch(r"[A-Za-z0-9_.@=-]+", name):
            raise ValueError(f"golden_image: name {name!r} must be a plain file stem (letters, digits, _ . - @ =)")
        return self.folder / f"{name}.png"

    def check(self, image, name: str, fail: float | None = None, failpercent: float | None = None, hardfail: float | None = None, flip_max: float | None = None) -> dict:
        """Assert ``image`` matches the golden ``name``; returns the comparison numbers.

        ``fail``/``failpercent`` default to idiff's thresholds in :mod:`pipeline.render.imgdiff`
        (resolved here, not in the signature: the plugin loads in every pytest session and
        must not import the renderer until a test asks for it).
        """
        import numpy as np

        from pipeline.render.imgdiff import DEFAULT_FAIL, DEFAULT_FAILPERCENT, as_float_rgb, compare_images, diff_image, flip_map
        from pipeline.texture.images import write_rgba

        fail = DEFAULT_FAIL if fail is None else fail
        failpercent = DEFAULT_FAILPERCENT if failpercent is None else failpercent

        golden = self.path(name)
        obtained = golden.with_name(f"{name}.obtained.png")
        diffp = golden.with_name(f"{name}.diff.png")
        img = as_float_rgb(image)
        self.folder.mkdir(parents=True, exist_ok=True)
        if not golden.is_file() or self.update:
            existed = golden.is_file()
            write_rgba(golden, img)
            for p in (obtained, diffp):
                p.unlink(missing_ok=True)
            why = "rewritten (--update-golden)" if existed else "was missing and has been created"
            pytest.fail(f"golden image {golden} {why}; look at it, commit it, and run the test again", pytrace=False)
        ref = as_float_rgb(golden)
        if ref.shape != img.shape:
            write_rgba(obtained, img)
            pytest.fail(
                f"golden image {golden} is {ref.shape[1]}x{ref.shape[0]}, obtained {img.shape[1]}x{img.shape[0]} "
                f"(written to {obtained}); run pytest --update-golden to accept it",
                pytrace=False,
            )
        # compare the 8-bit images both sides will have on disk
        img8 = np.clip(np.rint(img * 255), 0, 255) / 255.0
        flip = flip_map(ref, img8)
        r = compare_images(ref, img8, fail=fail, failpercent=failpercent, hardfail=hardfail, flip_max=flip_max, flip=flip)
        if r["passed"]:
            for p in (obtained, diffp):
                p.unlink(missing_ok=True)
            return r
        write_rgba(obtained, img)
        write_rgba(diffp, diff_image(ref, img8, flip))
        pytest.fail(
            f"image differs from golden {golden}: {r['failed_pixel_pct']:.3f}% of pixels over {fail} (limit {failpercent}%), "
            f"mean FLIP {r['flip_mean']:.5f}{'' if flip_max is None else f' (limit {flip_max})'}, PSNR {r['psnr']:.2f} dB, "
            f"max {r['max_error']:.4f}; wrote {obtained.name} and {diffp.name}; if the change is intended run pytest --update-golden",
            pytrace=False,
        )


@pytest.fixture()
def golden_image(request) -> GoldenImage:
    """Golden-image assertions stored in ``<test dir>/<test module>/<name>.png``."""
    mod = Path(str(request.node.fspath))
    return GoldenImage(mod.parent / mod.stem, bool(request.config.getoption("--update-golden")), request.node.nodeid)


@pytest.fixture()
def avatar_render():
    """Render an asset (``Asset`` or path) headless; see the module docstring."""

    def _render(asset, view: str = "face", rig: str | None = None, size: int | None = None, supersample: int | None = None, pose: str = "rest", frame=None):
        from pipeline.anim.posespec import resolve_pose_spec
        from pipeline.gltf import io as gltf_io
        from pipeline.render import render_asset
        from pipeline.render.cameras import SUPERSAMPLE, VALIDATION_SIZE
        from pipeline.render.rigs import DEFAULT_RIG

        rig, size = rig or DEFAULT_RIG, size or VALIDATION_SIZE
        supersample = SUPERSAMPLE if supersample is None else supersample

        if isinstance(asset, (str, Path)):
            asset = gltf_io.load(asset)
        world, morphs = resolve_pose_spec(asset, pose, source="avatar_render", place="pose")
        return render_asset(asset, view=view, rig=rig, size=size, supersample=supersample, world=world, morphs=morphs, frame=frame)

    return _render
