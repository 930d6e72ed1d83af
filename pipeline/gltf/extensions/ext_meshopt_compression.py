"""EXT_meshopt_compression / KHR_meshopt_compression: meshoptimizer-compressed buffer views.

Read: decoded on load with the ``meshoptimizer`` package (vertex and index codecs, then
the octahedral, quaternion or exponential filter), so the reader sees a plain buffer
view of ``count * byteStride`` bytes; fallback buffers (``fallback: true``, usually no
data) are never read.  Ready Player Me, VRoid Hub and gltfpack deliver avatars this
way, so refusing them would refuse most avatars users bring.

Written: when the writer is asked for ``mesh = "meshopt"``
(:class:`pipeline.gltf.writer.MeshEncoding`), after quantization, as gltfpack ``-c``
does: every accessor's buffer view (vertex attributes, morph deltas, indices, inverse
bind matrices, animation keys) is encoded into the GLB's buffer 0, and the view points
into a fallback buffer 1 with no data (``fallback: true``), so the extension is required.
Images are left as they are (they are already compressed).  Before quantizing, the
writer reorders each primitive with :func:`vertex_order` (as gltfpack does), which both
compresses better and draws faster.  Vertex codec version 0 (the
one EXT_meshopt_compression defines), index codec version 1; no filters, so decoding
gives back exactly the bytes encoded.  Views whose element is not a multiple of 4 bytes
(which the vertex codec cannot take) stay uncompressed.
"""

from __future__ import annotations

import numpy as np

from pipeline.gltf.extensions import Extension

NAMES = ("EXT_meshopt_compression", "KHR_meshopt_compression")
EXTENSION = Extension(
    names=NAMES,
    read="decoded",
    write="written on request (mesh = meshopt): accessor views encoded into buffer 0, a fallback buffer 1 without data",
)
NAME = NAMES[0]
MODES = {"ATTRIBUTES", "TRIANGLES", "INDICES"}
FILTERS = {"NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL"}
_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def compression(obj: dict) -> dict | None:
    """The extension object on a buffer view or buffer, or None."""
    ext = obj.get("extensions", {})
    return next((ext[n] for n in NAMES if n in ext), None)


def decode(ext: dict, data: bytes) -> bytes:
    """The ``count * byteStride`` bytes a compressed view stands for.

    Raises
    ------
    ValueError
        When the compressed bytes do not decode (the codec reports an error code).
    """
    import meshoptimizer

    count, stride, mode = ext["count"], ext["byteStride"], ext["mode"]
    try:
        if mode == "ATTRIBUTES":
            out = meshoptimizer.decode_vertex_buffer(count, stride, data)
        elif mode == "TRIANGLES":
            out = meshoptimizer.decode_index_buffer(count, stride, data)
        else:
            out = meshoptimizer.decode_index_sequence(count, stride, data)
        raw = np.frombuffer(np.ascontiguousarray(out).tobytes(), np.uint8)
        filt = ext.get("filter", "NONE")
        if filt != "NONE":
            fn = {"OCTAHEDRAL": meshoptimizer.decode_filter_oct, "QUATERNION": meshoptimizer.decode_filter_quat, "EXPONENTIAL": meshoptimizer.decode_filter_exp}[filt]
            raw = fn(raw.copy(), count, stride)
    except RuntimeError as e:
        raise ValueError(str(e)) from None
    return np.ascontiguousarray(raw).tobytes()


def cache_order(indices: np.ndarray, vertex_count: int, ranges: list[tuple[int, int]]) -> np.ndarray:
    """A copy of ``indices`` with the triangles of each ``(first triangle, count)`` range in vertex-cache order.

    Triangles never leave their range, so ranges that mean something (merged parts) stay
    whole; triangles outside every range keep their place.
    """
    import meshoptimizer

    idx = np.array(indices, dtype=np.uint32).reshape(-1)  # a copy: the caller's indices are not ours to change
    for first, count in ranges:
        part = np.ascontiguousarray(idx[3 * first : 3 * (first + count)])
        out = np.zeros_like(part)
        meshoptimizer.optimize_vertex_cache(out, part, len(part), vertex_count)
        idx[3 * first : 3 * (first + count)] = out
    return idx


def vertex_order(indices: np.ndarray, vertex_count: int, ranges: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """``(new indices, order)``: triangles reordered for the GPU's vertex cache, vertices by first use.

    Triangles move only inside each ``(first triangle, count)`` range, so ranges that
    mean something stay whole (``merge``'s ``merged_from`` parts); no range keeps the
    triangle order (a BLEND primitive draws in it).  ``order[k]`` is the old index of new
    vertex ``k``; vertices no triangle uses go last, kept.
    """
    import meshoptimizer

    idx = cache_order(indices, vertex_count, ranges)
    remap = np.zeros(vertex_count, np.uint32)
    meshoptimizer.optimize_vertex_fetch_remap(remap, idx, len(idx), vertex_count)
    used = remap != np.iinfo(np.uint32).max
    order = np.empty(vertex_count, np.int64)
    order[remap[used]] = np.flatnonzero(used)
    order[int(used.sum()) :] = np.flatnonzero(~used)
    new = np.empty(vertex_count, np.int64)
    new[order] = np.arange(vertex_count)
    return new[idx].astype(np.uint32), order


def _modes(doc: dict) -> dict[int, tuple[str, int, int]]:
    """``view -> (mode, count, byteStride)`` for every view an accessor reads and the codec can take."""
    accessors = doc.get("accessors", [])
    indices = {p["indices"]: p.get("mode", 4) for m in doc.get("meshes", []) for p in m["primitives"] if p.get("indices") is not None}
    out = {}
    for ai, a in enumerate(accessors):
        view = doc["bufferViews"][a["bufferView"]]
        elem = _COMPONENT_BYTES[a["componentType"]] * _COMPONENTS[a["type"]]
        stride = view.get("byteStride", elem)
        if ai in indices:
            if elem in (2, 4):
                out[a["bufferView"]] = ("TRIANGLES" if indices[ai] == 4 and a["count"] % 3 == 0 else "INDICES", a["count"], elem)
        elif stride % 4 == 0 and stride <= 256:
            out[a["bufferView"]] = ("ATTRIBUTES", a["count"], stride)
    return out


def encode(data: bytes, mode: str, count: int, stride: int) -> bytes:
    """The meshopt stream of ``count`` elements of ``stride`` bytes, as :func:`decode` reads it back."""
    import meshoptimizer

    if mode == "ATTRIBUTES":
        meshoptimizer.encode_vertex_version(0)
        return meshoptimizer.encode_vertex_buffer(np.frombuffer(data, np.uint8).reshape(count, stride), count, stride)
    meshoptimizer.encode_index_version(1)
    idx = np.frombuffer(data, np.uint16 if stride == 2 else np.uint32).astype(np.uint32)
    fn = meshoptimizer.encode_index_buffer if mode == "TRIANGLES" else meshoptimizer.encode_index_sequence
    return fn(idx, count, int(idx.max(initial=0)) + 1)


def compress(doc: dict, blob: bytes) -> bytes:
    """Rewrite ``doc``'s accessor views as compressed ones; returns the new buffer 0.

    The uncompressed layout stays as it was, in the fallback buffer 1 (no data), so
    accessors and views keep their offsets; buffer 0 holds the compressed streams and
    the views left as they were (images), each 4-byte aligned.
    """
    modes = _modes(doc)
    out = bytearray()
    for vi, v in enumerate(doc.get("bufferViews", [])):
        start = v.get("byteOffset", 0)
        data = blob[start : start + v["byteLength"]]
        while len(out) % 4:
            out.append(0)
        if vi not in modes:
            v["byteOffset"] = len(out)
            out.extend(data)
            continue
        mode, count, stride = modes[vi]
        packed = encode(data, mode, count, stride)
        v["buffer"] = 1
        v.setdefault("extensions", {})[NAME] = {"buffer": 0, "byteOffset": len(out), "byteLength": len(packed), "byteStride": stride, "mode": mode, "count": count}
        out.extend(packed)
    while len(out) % 4:
        out.append(0)
    doc["buffers"] = [{"byteLength": len(out)}, {"byteLength": len(blob), "extensions": {NAME: {"fallback": True}}}]
    return bytes(out)
