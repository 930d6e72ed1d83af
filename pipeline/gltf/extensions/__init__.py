"""Registry of the glTF extensions the tool understands, one module per extension.

Every extension module defines ``EXTENSION``, an :class:`Extension` that states how the
extension is read, how it is written and what an op that merges or removes geometry must
remap, so that a new codec or vendor extension has one obvious place to live and the
reader, the writer and the ops ask the registry instead of keeping their own lists.  Add
one by creating ``pipeline/gltf/extensions/<name>.py`` and appending it to
``EXTENSION_MODULES``.

Extensions not in the registry are carried through untouched in the ``extensions``
dict of the object they sit on (and their names in ``extensionsUsed`` /
``extensionsRequired``), never dropped silently.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from functools import cache

EXTENSION_MODULES = [
    "ext_meshopt_compression",
    "khr_draco_mesh_compression",
    "khr_mesh_quantization",
    "khr_texture_transform",
    "khr_materials",
    "ext_texture_webp",
    "khr_texture_basisu",
    "vrmc_vrm",
    "vrmc_springbone",
    "vrmc_node_constraint",
    "vrmc_materials_mtoon",
    "vrm0",
]


@dataclass(frozen=True)
class Extension:
    """What the tool does with one glTF extension (or a family sharing one behaviour).

    Attributes
    ----------
    names
        Exact extension names, or name prefixes ending in ``_`` (``KHR_materials_``).
    read
        How loading treats it: ``"decoded"`` (into plain arrays), ``"carried"`` (kept in
        the owning object's ``extensions``) or ``"refused"`` (an input error).
    write
        How saving treats it, in words (the writer emits what the model holds).
    remap
        What an op that merges, removes or re-indexes geometry, materials or textures
        must update, in words; ``""`` when nothing.
    refused_as
        For ``read == "refused"``: what the data is, for the message
        (``"meshopt-compressed"``); the reader adds where and what to do.
    image_mime
        For a texture extension whose object names an image (``{"source": i}``): that
        image's MIME type (``"image/webp"``); ``""`` otherwise.  Such an image is the one
        decoders read (:func:`texture_image`), and an image of this type needs the
        extension declared.
    """

    names: tuple[str, ...]
    read: str
    write: str
    remap: str = ""
    refused_as: str = ""
    image_mime: str = ""

    def matches(self, name: str) -> bool:
        return any(name == n or (n.endswith("_") and name.startswith(n)) for n in self.names)


@cache
def registry() -> tuple[Extension, ...]:
    """Every registered extension, in ``EXTENSION_MODULES`` order."""
    return tuple(importlib.import_module(f"{__name__}.{m}").EXTENSION for m in EXTENSION_MODULES)


def lookup(name: str) -> Extension | None:
    """The registered behaviour of extension ``name``, or None for an unknown one (carried)."""
    return next((e for e in registry() if e.matches(name)), None)


def refused(names) -> tuple[str, str] | None:
    """``(name, refused_as)`` of the first refused extension among ``names``, else None."""
    for n in names:
        ext = lookup(n)
        if ext is not None and ext.read == "refused":
            return n, ext.refused_as
    return None


def image_extensions() -> tuple[Extension, ...]:
    """The texture extensions whose object names an image, in preference order."""
    return tuple(e for e in registry() if e.image_mime)


def _extension_sources(tex) -> list[int]:
    """Image indices the texture's image extensions name, in preference order."""
    found = (tex.extensions.get(e.names[0]) for e in image_extensions())
    return [ext["source"] for ext in found if isinstance(ext, dict) and ext.get("source") is not None]


def texture_image(tex) -> int | None:
    """The image to decode for texture ``tex``: an extension's image first, else the core ``source``.

    Files written by gltfpack ``-tw``/``-tc`` or glTF-Transform's ``webp``/``uastc`` keep
    the real texture in ``EXT_texture_webp`` / ``KHR_texture_basisu`` and at most a
    fallback (often none) in ``source``; reading only ``source`` rendered them white.
    Every image format named here is decoded (:func:`pipeline.texture.images.decode_rgba`).
    """
    return next(iter(_extension_sources(tex)), tex.source)


def texture_images(tex) -> set[int]:
    """Every image texture ``tex`` refers to (fallback and extension images), for pruning."""
    return {i for i in (tex.source, *_extension_sources(tex)) if i is not None}


def remap_texture_images(tex, img_map: dict[int, int]) -> None:
    """Rewrite the image indices in the texture's image extensions after images were dropped or reordered.

    The core ``source`` is the caller's (it remaps it with its own rules).
    """
    for e in image_extensions():
        ext = tex.extensions.get(e.names[0])
        if isinstance(ext, dict) and ext.get("source") is not None:
            ext["source"] = img_map[ext["source"]]
