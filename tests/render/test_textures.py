"""Textures of every encoding render the colour they hold; normal maps shade in the frame glTF defines.

Each texture kind is a flat colour in one PNG/JPEG encoding (odd sizes, 1x1, 3-channel,
16-bit, palette with and without tRNS, 1/2-bit, grey+alpha, CMYK JPEG).  It is rendered on
a quad and compared with the same quad carrying the colour as a plain RGBA8 PNG, so the
check covers decoding, the upload (GL reads rows 4-byte aligned) and sRGB handling alike.
"""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest
from PIL import Image as PILImage

from pipeline.gltf.asset import Material
from pipeline.render import render_asset
from pipeline.texture.images import decode_rgba, encode_png
from tests.builders import png_raw, quad

RGB = (200, 120, 90)
GREY = 150
ALPHA = 128
SIZE = 48


def _pil(mode: str, size: tuple[int, int], colour, fmt: str = "PNG", **save) -> bytes:
    im = PILImage.new(mode, size, colour)
    buf = io.BytesIO()
    im.save(buf, format=fmt, **({"quality": 100, "subsampling": 0} if fmt == "JPEG" else {}), **save)
    return buf.getvalue()


def _palette(size: tuple[int, int], bits: int = 8, trns: bytes | None = None) -> bytes:
    im = PILImage.new("P", size, 0)
    im.putpalette([*RGB, 0, 0, 0])
    buf = io.BytesIO()
    im.save(buf, format="PNG", bits=bits, **({"transparency": trns} if trns is not None else {}))
    return buf.getvalue()


def _rows(texel: bytes, w: int, h: int) -> list[bytes]:
    return [texel * w] * h


def _w16(*v: int) -> bytes:
    return struct.pack(f">{len(v)}H", *(x * 257 for x in v))


KINDS = {
    # name: (encoded bytes, RGBA8 it holds)
    "rgb-2x2-png": (_pil("RGB", (2, 2), RGB), (*RGB, 255)),
    "rgb-2x2-jpeg": (_pil("RGB", (2, 2), RGB, "JPEG"), (*RGB, 255)),
    "rgb-3x5": (_pil("RGB", (3, 5), RGB), (*RGB, 255)),
    "rgb-1x1": (_pil("RGB", (1, 1), RGB), (*RGB, 255)),
    "rgb-7x3": (_pil("RGB", (7, 3), RGB), (*RGB, 255)),
    "rgb-6x10-npot": (_pil("RGB", (6, 10), RGB), (*RGB, 255)),
    "rgba-3x3": (_pil("RGBA", (3, 3), (*RGB, ALPHA)), (*RGB, ALPHA)),
    "rgb-key-trns": (png_raw(_rows(bytes(RGB), 3, 3), 3, 3, 8, 2, {b"tRNS": struct.pack(">3H", *RGB)}), (*RGB, 0)),
    "rgb16-3x5": (png_raw(_rows(_w16(*RGB), 3, 5), 3, 5, 16, 2), (*RGB, 255)),
    "rgba16-3x2": (png_raw(_rows(_w16(*RGB, ALPHA), 3, 2), 3, 2, 16, 6), (*RGB, ALPHA)),
    "grey-3x3": (_pil("L", (3, 3), GREY), (GREY, GREY, GREY, 255)),
    "grey1-5x3": (_pil("1", (5, 3), 1), (255, 255, 255, 255)),
    "grey2-5x3": (png_raw(_rows(bytes([0b10101010, 0b10000000]), 1, 3), 5, 3, 2, 0), (170, 170, 170, 255)),
    "grey16-3x2": (_pil("I;16", (3, 2), GREY * 257), (GREY, GREY, GREY, 255)),
    "grey16-key-trns": (png_raw(_rows(_w16(GREY), 3, 2), 3, 2, 16, 0, {b"tRNS": _w16(GREY)}), (GREY, GREY, GREY, 0)),
    "grey-alpha-5x2": (_pil("LA", (5, 2), (GREY, ALPHA)), (GREY, GREY, GREY, ALPHA)),
    "grey-alpha16-3x3": (png_raw(_rows(_w16(GREY, ALPHA), 3, 3), 3, 3, 16, 4), (GREY, GREY, GREY, ALPHA)),
    "palette-3x3": (_palette((3, 3)), (*RGB, 255)),
    "palette-trns-3x3": (_palette((3, 3), trns=bytes([ALPHA])), (*RGB, ALPHA)),
    "palette-1bit-5x3": (_palette((5, 3), bits=1), (*RGB, 255)),
    # naive CMYK -> RGB: (255 - C) * (255 - K) / 255 per channel, as Pillow decodes it
    "cmyk-jpeg-3x5": (_pil("CMYK", (3, 5), (0, 100, 140, 55), "JPEG"), (200, 122, 90, 255)),
}


def _tolerance(data: bytes) -> int:
    return 3 if data[:2] == b"\xff\xd8" else 1


@pytest.mark.parametrize("kind", KINDS)
def test_every_encoding_decodes_to_the_rgba_it_holds(kind):
    data, want = KINDS[kind]
    got = np.rint(decode_rgba(data) * 255).astype(int)
    assert got.ndim == 3 and got.shape[2] == 4
    assert np.abs(got - np.array(want)).max() <= _tolerance(data), f"{kind}: decoded {got[0, 0]}, want {want}"


def _render(data: bytes, alpha: int) -> np.ndarray:
    mode = "OPAQUE" if alpha == 255 else "BLEND"
    return render_asset(quad(Material(alpha_mode=mode), image=data), "full", size=SIZE)[16:32, 16:32].astype(int)


@pytest.mark.parametrize("kind", KINDS)
def test_every_encoding_renders_the_colour_it_holds(kind):
    """Rendered like the same colour in an RGBA8 PNG (a 2x2 RGB texture uploaded as RGB rendered green)."""
    data, want = KINDS[kind]
    reference = _render(encode_png(np.tile(np.array(want, np.uint8), (4, 4, 1))), want[3])
    got = _render(data, want[3])
    assert np.abs(got - reference).max() <= 2 * _tolerance(data), f"{kind}: max channel error {np.abs(got - reference).max()}"


def test_the_colour_check_can_fail():
    """A texture one channel off by 30 levels renders visibly different, so the comparison is not vacuous."""
    off = (RGB[0], RGB[1] + 30, RGB[2], 255)
    a = _render(encode_png(np.tile(np.array((*RGB, 255), np.uint8), (4, 4, 1))), 255)
    b = _render(encode_png(np.tile(np.array(off, np.uint8), (4, 4, 1))), 255)
    assert np.abs(a - b).max() > 10


# ---------------------------------------------------------------- normal maps and tangents
TILT = np.radians(45.0)
UPRIGHT = [[0, 1], [1, 1], [1, 0], [0, 0]]
MIRROR_U = [[1, 1], [0, 1], [0, 0], [1, 0]]
MIRROR_V = [[0, 0], [1, 0], [1, 1], [0, 1]]


def _normal_map(n) -> tuple[bytes, np.ndarray]:
    """A flat normal map of tangent-space normal ``n`` and the unit normal its 8-bit texels decode to."""
    q = np.rint((np.asarray(n, float) * 0.5 + 0.5) * 255)
    png = encode_png(np.tile(np.array([*q, 255], np.uint8), (4, 4, 1)))
    d = q / 255 * 2 - 1
    return png, d / np.linalg.norm(d)


def _lit(asset) -> np.ndarray:
    """Mean colour of the quad's middle: the key light's shadow acne speckles single pixels differently per normal."""
    return render_asset(asset, "full", size=SIZE)[16:32, 16:32].reshape(-1, 3).mean(axis=0)


def _grey_material() -> Material:
    return Material(base_color_factor=(0.8, 0.8, 0.8, 1.0), roughness_factor=0.6, metallic_factor=0.0)


def test_flat_normal_map_renders_as_no_normal_map():
    png, _ = _normal_map((0.0, 0.0, 1.0))
    plain = _lit(quad(_grey_material()))
    for uv in (UPRIGHT, MIRROR_U):
        assert np.abs(_lit(quad(_grey_material(), uv=uv, normal_image=png)) - plain).max() <= 0.5


TANGENT_X = (np.sin(TILT), 0.0, np.cos(TILT))
TANGENT_Y = (0.0, np.sin(TILT), np.cos(TILT))


@pytest.mark.parametrize(
    "uv, tilt, world, tangent",
    [
        (UPRIGHT, TANGENT_Y, (0, 1, 0), None),  # green up the image is up the quad
        (UPRIGHT, TANGENT_X, (1, 0, 0), None),
        (MIRROR_U, TANGENT_Y, (0, 1, 0), None),  # handedness flips (w = -1), green still up
        (MIRROR_U, TANGENT_X, (-1, 0, 0), None),  # the image is mirrored, so is its red
        (MIRROR_V, TANGENT_Y, (0, -1, 0), None),  # the image is upside down, so is its green
        (MIRROR_V, TANGENT_X, (1, 0, 0), None),
        (UPRIGHT, TANGENT_X, (0, 1, 0), (0.0, 1.0, 0.0, 1.0)),  # a TANGENT the primitive ships wins
    ],
    ids=["upright-green", "upright-red", "mirror-u-green", "mirror-u-red", "mirror-v-green", "mirror-v-red", "own-tangent"],
)
def test_normal_map_tilts_shading_toward_its_tangent_frame(uv, tilt, world, tangent):
    """A tilted normal map shades like geometry whose normal is tilted the way glTF's tangent frame says.

    pyrender alone builds a right-handed frame from screen-space UV derivatives, which gets
    mirrored UVs upside down and ignores TANGENT; generated or shipped tangents fix both.
    """
    png, n = _normal_map(tilt)
    along = np.asarray(world, float)
    expected = n[0] * along + n[2] * np.array([0.0, 0.0, 1.0]) if tilt is TANGENT_X else n[1] * along + n[2] * np.array([0.0, 0.0, 1.0])
    opposite = expected * [-1, -1, 1]
    got = _lit(quad(_grey_material(), uv=uv, tangent=tangent, normal_image=png))
    want = _lit(quad(_grey_material(), normal=expected / np.linalg.norm(expected)))
    wrong = _lit(quad(_grey_material(), normal=opposite / np.linalg.norm(opposite)))
    assert np.abs(want - wrong).max() > 8, "the lighting must tell the two tilts apart"
    assert np.abs(got - want).max() <= 1, f"mean colour {got} vs {want} (opposite tilt: {wrong})"


def test_own_tangents_are_posed_with_the_node():
    """A shipped TANGENT turns with its node, as generated tangents (made from posed vertices) do."""
    png, _ = _normal_map(TANGENT_X)
    quarter = (0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4))
    own = quad(_grey_material(), tangent=(1.0, 0.0, 0.0, 1.0), normal_image=png)
    generated = quad(_grey_material(), normal_image=png)
    for a in (own, generated):
        a.nodes[0].rotation = quarter
    got, want = _lit(own), _lit(generated)
    assert np.abs(got - want).max() <= 1, f"{got} vs {want}"
    assert np.abs(want - _lit(quad(_grey_material(), normal_image=png))).max() > 8, "the turn changes the shading"
