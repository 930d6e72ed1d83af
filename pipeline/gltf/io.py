"""glTF 2.0 files in and out: ``.glb`` containers and ``.gltf`` JSON, for :class:`Asset`.

Why not trimesh: its loader drops skins and morph targets.  This module handles the
file and the GLB container (with bounds checks, so a truncated file is a located error),
:mod:`pipeline.gltf.reader` decodes the document and :mod:`pipeline.gltf.writer` encodes
it; saving serialises through pygltflib and is atomic.

What is carried: the node tree, meshes (all vertex attributes, morph targets and
``extras.targetNames``), materials, textures, images, samplers, skins, animations,
cameras, and every ``extras`` / ``extensions`` object.  Top-level keys the model does
not know are listed in ``Asset.warnings`` (reported by ``inspect``), never dropped
silently.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

from pipeline.errors import InputError
from pipeline.files import atomic_write
from pipeline.gltf.asset import Asset
from pipeline.gltf.reader import build_asset
from pipeline.gltf.writer import to_document

GLB_MAGIC = b"glTF"


def load(path) -> Asset:
    """Load a ``.glb`` or ``.gltf`` file.

    Raises
    ------
    InputError
        For anything malformed, unsafe or unsupported, naming the file and the place.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "file not found")
    data = path.read_bytes()
    if data[:4] == GLB_MAGIC or path.suffix.lower() == ".glb":
        doc, bin_chunk = _split_glb(path, data)
    else:
        try:
            doc = json.loads(data.decode("utf-8-sig"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InputError(path, "JSON", f"invalid JSON ({e})") from None
        bin_chunk = None
    if not isinstance(doc, dict):
        raise InputError(path, "JSON", "top level is not an object")
    try:
        return build_asset(path, doc, bin_chunk)
    except InputError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise InputError(path, "document", f"malformed glTF ({type(e).__name__}: {e})") from None


def _split_glb(path: Path, data: bytes) -> tuple[dict, bytes | None]:
    if len(data) < 12:
        raise InputError(path, "GLB header", f"file is {len(data)} bytes, shorter than the 12-byte GLB header (truncated?)")
    magic, version, length = struct.unpack("<4sII", data[:12])
    if magic != GLB_MAGIC:
        raise InputError(path, "GLB header", f"wrong magic {magic!r}, expected b'glTF'")
    if version != 2:
        raise InputError(path, "GLB header", f"GLB version {version} is not supported (need 2)")
    if length > len(data):
        raise InputError(path, "GLB header", f"header says {length} bytes but the file has {len(data)} (truncated)")
    pos = 12
    json_chunk = None
    bin_chunk = None
    ci = 0
    while pos < length:
        if pos + 8 > length:
            raise InputError(path, f"GLB chunk {ci}", "chunk header cut short (truncated)")
        clen, ctype = struct.unpack("<I4s", data[pos : pos + 8])
        if pos + 8 + clen > length:
            raise InputError(path, f"GLB chunk {ci}", f"chunk of {clen} bytes runs past the end of the file (truncated)")
        chunk = data[pos + 8 : pos + 8 + clen]
        if ctype == b"JSON" and json_chunk is None:
            json_chunk = chunk
        elif ctype == b"BIN\x00" and bin_chunk is None:
            bin_chunk = chunk
        pos += 8 + clen
        ci += 1
    if json_chunk is None:
        raise InputError(path, "GLB chunk 0", "no JSON chunk")
    try:
        doc = json.loads(json_chunk.decode("utf-8").rstrip(" \x00"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(path, "GLB JSON chunk", f"invalid JSON ({e})") from None
    return doc, bin_chunk


def to_glb_bytes(asset: Asset) -> bytes:
    """Serialise to GLB bytes via pygltflib (the same input always gives the same bytes)."""
    import warnings

    import pygltflib

    doc, blob = to_document(asset)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g = pygltflib.GLTF2.from_dict(doc)
    g.set_binary_blob(blob)
    return b"".join(g.save_to_bytes())


def save(asset: Asset, path, *, refuse: list | None = None) -> None:
    """Save as ``.glb`` (binary) or ``.gltf`` (JSON with embedded data URIs), atomically.

    ``refuse`` lists paths that must not be overwritten (the input of a run).
    """
    path = Path(path)
    for p in refuse or []:
        if p is not None and Path(p).resolve() == path.resolve():
            raise InputError(path, None, "refusing to overwrite the input file; choose another output")
    if path.suffix.lower() == ".gltf":
        doc, blob = to_document(asset)
        if blob:
            doc["buffers"] = [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")}]
        atomic_write(path, json.dumps(doc, indent=1, sort_keys=False).encode("utf-8"))
    else:
        atomic_write(path, to_glb_bytes(asset))
