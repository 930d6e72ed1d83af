"""``encode_textures``: store the selected parts' textures as KTX2 (Basis Universal) or WebP.

A step rather than a write option so that what follows it sees the lossy texels: the
validation renders decode the KTX2/WebP images (:func:`pipeline.texture.images.decode_image`),
so the image diff measures the encoding's loss together with the geometry's.  Put it last
(after ``merge``, which bakes PNG atlases).

KTX2 goes in ``KHR_texture_basisu`` (ETC1S for colour and other maps, UASTC for normal
maps, whose smooth gradients ETC1S's shared endpoints smear), WebP in
``EXT_texture_webp`` (lossy for colour, lossless for normal maps).

Every image the selected parts' materials show is encoded, in every texture that shows it
(a texture shared with unselected parts changes for them too); textures only material
extensions use (KHR_materials_*, MToon) are left as they are, with a warning in the report.

Fallback: by default none is kept, so the extension is required and a client without it
cannot show the texture; gltfpack ``-tc``/``-tw`` and glTF-Transform do the same.  The
real-time clients this tool targets (three.js with KTX2Loader, Babylon.js, Unity's
glTFast and UniGLTF, VRChat's importers through Unity) all read both extensions, and a
PNG fallback would cost the PNG's bytes again (on the reference avatar more than the
whole KTX2 + meshopt file).  ``fallback = true`` keeps the original PNG/JPEG as the
texture's ``source`` (the extension is then only used) for clients that lack it.

Texture memory figures (``texture_mb``, ``vrchat_pc_texture_mb``, ``vrchat_mobile_texture_mb``)
are read from the new images' headers: same sizes, and alpha only where some texel is
not opaque, so they stay what they were for images whose alpha channel was used.
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.gltf.asset import Asset, Image, SubMesh
from pipeline.gltf.extensions import image_extensions, texture_image
from pipeline.gltf.extensions.khr_materials import texture_infos
from pipeline.mesh.prune import prune
from pipeline.ops.base import OpContext, OpError, StepOptions
from pipeline.texture.images import decode_image, encode_webp
from pipeline.texture.ktx2 import encode_ktx2

NAME = "encode_textures"
EXTENSION = {"ktx2": ("KHR_texture_basisu", "image/ktx2"), "webp": ("EXT_texture_webp", "image/webp")}
SRGB_SLOTS = {"baseColorTexture", "emissiveTexture"}


class Options(StepOptions):
    """Options of ``encode_textures``; every texture the selected parts' materials use is encoded."""

    op: Literal["encode_textures"] = Field(description="Encode the selected parts' textures as KTX2 or WebP.")
    format: Literal["ktx2", "webp"] = Field("ktx2", description="KTX2 (KHR_texture_basisu, GPU-compressed in memory too) or WebP (EXT_texture_webp, smaller download, RGBA8 in memory). Default ktx2.")
    color_codec: Literal["etc1s", "uastc"] = Field("etc1s", description="KTX2 codec for every map but normal maps. Default etc1s.")
    normal_codec: Literal["etc1s", "uastc"] = Field("uastc", description="KTX2 codec for normal maps. Default uastc.")
    quality: int = Field(75, ge=1, le=100, description="Basis Universal quality, 1..100. Default 75.")
    effort: int = Field(3, ge=0, le=10, description="Basis Universal effort, 0..10 (time, not size). Default 3.")
    mipmaps: bool = Field(True, description="KTX2: store the full mip chain (a third more texels). Default true.")
    webp_quality: int = Field(90, ge=0, le=100, description="Lossy WebP quality for colour maps, 0..100 (normal maps are lossless). Default 90.")
    threads: int = Field(4, ge=1, le=64, description="Encoder threads; fixed, because UASTC's bytes depend on it. Default 4.")
    fallback: bool = Field(False, description="Keep the PNG/JPEG as the texture's core source for clients without the extension (costs its bytes again). Default false.")


def _uses(asset: Asset, targets: list[SubMesh]) -> dict[int, set[str]]:
    """Image shown -> material slots that use it, over the selected parts' materials."""
    uses: dict[int, set[str]] = {}
    for sm in targets:
        mat = asset.material_of(asset.primitive(sm))
        for slot, ref in (mat.texture_refs() if mat is not None else {}).items():
            img = texture_image(asset.textures[ref.index])
            if img is not None:
                uses.setdefault(img, set()).add(slot)
    return uses


def _left(asset: Asset, targets: list[SubMesh], uses: dict[int, set[str]], mime: str) -> list[str]:
    """Warnings for images only material extensions show (their slot's colour space is unknown here)."""
    left = set()
    for sm in targets:
        mat = asset.material_of(asset.primitive(sm))
        for info in texture_infos(mat.extensions if mat is not None else {}):
            img = texture_image(asset.textures[info["index"]]) if info["index"] < len(asset.textures) else None
            if img is not None and img not in uses and asset.images[img].mime_type != mime:
                left.add(img)
    return [f"{NAME}: images[{i}] ({asset.images[i].name or 'unnamed'}) is used only by material extensions; left as {asset.images[i].mime_type}" for i in sorted(left)]


def _encode(asset: Asset, index: int, slots: set[str], o: Options) -> tuple[bytes, dict]:
    """The encoded bytes of one image and its report row."""
    pixels = np.clip(np.rint(decode_image(asset, index) * 255), 0, 255).astype(np.uint8)
    normal = "normalTexture" in slots
    srgb = bool(slots & SRGB_SLOTS)
    t0 = time.perf_counter()
    if o.format == "ktx2":
        codec = o.normal_codec if normal else o.color_codec
        data = encode_ktx2(pixels, codec=codec, srgb=srgb, quality=o.quality, effort=o.effort, mipmaps=o.mipmaps, threads=o.threads)
    else:
        codec = "lossless" if normal else f"lossy q{o.webp_quality}"
        data = encode_webp(pixels, quality=o.webp_quality, lossless=normal)
    row = {
        "image": asset.images[index].name or f"images[{index}]", "slots": sorted(slots), "size": list(pixels.shape[1::-1]), "codec": codec,
        "srgb": srgb, "bytes_before": len(asset.images[index].data), "bytes_after": len(data), "seconds": round(time.perf_counter() - t0, 3),
    }
    return data, row


def _repoint(asset: Asset, old: int, new: int, ext_name: str, fallback: bool) -> None:
    """Every texture showing image ``old`` shows ``new`` through the extension; other image
    extensions' entries go, and the core source stays only as a PNG/JPEG fallback."""
    for tex in asset.textures:
        if texture_image(tex) != old:
            continue
        for e in image_extensions():
            tex.extensions.pop(e.names[0], None)
        tex.extensions[ext_name] = {"source": new}
        core = tex.source if tex.source is not None else old
        tex.source = core if fallback and asset.images[core].mime_type in ("image/png", "image/jpeg") else None


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    ext_name, mime = EXTENSION[options.format]
    uses = _uses(asset, targets)
    warnings = _left(asset, targets, uses, mime)
    rows, kept = [], []
    for k, (index, slots) in enumerate(sorted(uses.items())):
        ctx.report_progress(k / max(len(uses), 1), f"image {index}")
        if asset.images[index].mime_type == mime:
            kept.append(asset.images[index].name or f"images[{index}]")
            continue
        try:
            data, row = _encode(asset, index, slots, options)
        except ValueError as e:
            raise OpError(f"{NAME}: images[{index}]: {e}") from None
        asset.images.append(Image(data, mime, asset.images[index].name, extras=dict(asset.images[index].extras)))
        _repoint(asset, index, len(asset.images) - 1, ext_name, options.fallback)
        rows.append(row)
    if rows:
        asset.extensions_used = sorted(set(asset.extensions_used) | {ext_name})
        if not options.fallback:
            asset.extensions_required = sorted(set(asset.extensions_required) | {ext_name})
    pruned = prune(asset)
    return {
        "format": options.format, "images": rows, "already_encoded": kept, "pruned": pruned, "warnings": warnings,
        "bytes_before": sum(r["bytes_before"] for r in rows), "bytes_after": sum(r["bytes_after"] for r in rows),
    }
