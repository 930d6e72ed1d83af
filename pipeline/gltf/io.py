"""glTF 2.0 files in and out: ``.glb`` containers and ``.gltf`` JSON, for :class:`Asset`.

Why not trimesh: its loader drops skins and morph targets.  This module handles the
file and the GLB container (with bounds checks, so a truncated file is a located error),
:mod:`pipeline.gltf.reader` decodes the document and :mod:`pipeline.gltf.writer` encodes
it; saving is atomic.

What is carried: the node tree, meshes (all vertex attributes, morph targets and
``extras.targetNames``), materials, textures, images, samplers, skins, animations,
cameras, and every ``extras`` / ``extensions`` object.  Top-level keys the model does
not know are listed in ``Asset.warnings`` (reported by ``inspect``), never dropped
silently.
"""

from __future__ import annotations

import base64
import json
import math
import struct
from pathlib import Path

from pipeline.errors import InputError
from pipeline.files import atomic_write
from pipeline.gltf.asset import Asset
from pipeline.gltf.reader import build_asset
from pipeline.gltf.writer import MeshEncoding, to_document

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
        doc, bin_chunk = parse_json(path, data, "JSON", allow_bom=True), None
    try:
        return build_asset(path, doc, bin_chunk)
    except InputError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
        raise InputError(path, "document", f"malformed glTF ({type(e).__name__}: {e})") from None


def parse_json(path: Path, data: bytes, place: str, *, allow_bom: bool = False) -> dict:
    """Strict JSON (RFC 8259): no ``NaN``/``Infinity`` tokens, no numbers that overflow to infinity.

    ``allow_bom`` keeps accepting a UTF-8 byte-order mark on ``.gltf`` files, as before.
    """
    try:
        doc = json.loads(data.decode("utf-8-sig" if allow_bom else "utf-8"), parse_constant=_reject_constant, parse_float=_finite_float)
    except (UnicodeDecodeError, json.JSONDecodeError, ValueError) as e:
        raise InputError(path, place, f"INVALID_JSON: {e}") from None
    except RecursionError:
        raise InputError(path, place, "INVALID_JSON: nested too deeply to parse") from None
    if not isinstance(doc, dict):
        raise InputError(path, place, "INVALID_JSON: the top level is not an object")
    return doc


def _reject_constant(token: str):
    raise ValueError(f"{token} is not a JSON number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text[:20]} is out of the range of a double")
    return value


def _split_glb(path: Path, data: bytes) -> tuple[dict, bytes | None]:
    """JSON and BIN chunks of a GLB container, its framing checked as the validator does."""
    if len(data) < 12:
        raise InputError(path, "GLB header", f"GLB_UNEXPECTED_END_OF_HEADER: file is {len(data)} bytes, shorter than the 12-byte GLB header (truncated?)")
    magic, version, length = struct.unpack("<4sII", data[:12])
    if magic != GLB_MAGIC:
        raise InputError(path, "GLB header", f"GLB_INVALID_MAGIC: wrong magic {magic!r}, expected b'glTF'")
    if version != 2:
        raise InputError(path, "GLB header", f"GLB_INVALID_VERSION: GLB version {version} is not supported (need 2)")
    if length != len(data):
        raise InputError(path, "GLB header", f"GLB_LENGTH_MISMATCH: header says {length} bytes but the file has {len(data)}{' (truncated)' if length > len(data) else ''}")
    chunks = list(_chunks(path, data))
    if not chunks or chunks[0][0] != b"JSON":
        raise InputError(path, "GLB chunk 0", "GLB_UNEXPECTED_FIRST_CHUNK: the first chunk must be JSON")
    bins = [c for c in chunks if c[0] == b"BIN\x00"]
    if len(bins) > 1 or (bins and chunks[1][0] != b"BIN\x00") or sum(c[0] == b"JSON" for c in chunks) > 1:
        raise InputError(path, "GLB chunks", "GLB_DUPLICATE_CHUNK: one JSON chunk, then at most one BIN chunk")
    doc = parse_json(path, chunks[0][1].rstrip(b" "), "GLB JSON chunk")
    return doc, bins[0][1] if bins else None


def _chunks(path: Path, data: bytes):
    """``(type, payload)`` of each chunk; lengths must fit and be 4-byte aligned."""
    pos, ci = 12, 0
    while pos < len(data):
        if pos + 8 > len(data):
            raise InputError(path, f"GLB chunk {ci}", "GLB_UNEXPECTED_END_OF_CHUNK_HEADER: chunk header cut short (truncated)")
        clen, ctype = struct.unpack("<I4s", data[pos : pos + 8])
        if pos + 8 + clen > len(data):
            raise InputError(path, f"GLB chunk {ci}", f"GLB_CHUNK_TOO_BIG: chunk of {clen} bytes runs past the end of the file (truncated)")
        if clen % 4:
            raise InputError(path, f"GLB chunk {ci}", f"GLB_CHUNK_LENGTH_UNALIGNED: chunk length {clen} is not a multiple of 4")
        if clen == 0 and ctype in (b"JSON", b"BIN\x00"):
            raise InputError(path, f"GLB chunk {ci}", "GLB_EMPTY_CHUNK: a chunk cannot have zero length")
        yield ctype, data[pos + 8 : pos + 8 + clen]
        pos += 8 + clen
        ci += 1


def to_glb_bytes(asset: Asset, encoding: MeshEncoding = MeshEncoding()) -> bytes:
    """Serialise to GLB bytes: the JSON chunk (space-padded) and the BIN chunk (zero-padded).

    Written here rather than through pygltflib, which merges every buffer into the BIN
    chunk and so broke a meshopt file's fallback buffer.  The same input always gives
    the same bytes.
    """
    doc, blob = to_document(asset, encoding)
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False).encode("utf-8")
    text += b" " * (-len(text) % 4)
    chunks = struct.pack("<I4s", len(text), b"JSON") + text
    if blob:
        blob += b"\0" * (-len(blob) % 4)
        chunks += struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", GLB_MAGIC, 2, 12 + len(chunks)) + chunks


def save(asset: Asset, path, *, refuse: list | None = None, encoding: MeshEncoding = MeshEncoding()) -> None:
    """Save as ``.glb`` (binary) or ``.gltf`` (JSON with embedded data URIs), atomically.

    ``refuse`` lists paths that must not be overwritten (the input of a run); ``encoding``
    says how geometry is stored (float, quantized, meshopt).
    """
    path = Path(path)
    for p in refuse or []:
        if p is not None and Path(p).resolve() == path.resolve():
            raise InputError(path, None, "refusing to overwrite the input file; choose another output")
    if path.suffix.lower() == ".gltf":
        doc, blob = to_document(asset, encoding)
        if blob:
            doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
        atomic_write(path, json.dumps(doc, indent=1, sort_keys=False).encode("utf-8"))
    else:
        atomic_write(path, to_glb_bytes(asset, encoding))
