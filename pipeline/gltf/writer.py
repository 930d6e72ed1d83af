"""Encode an :class:`Asset` as a glTF 2.0 document: a JSON dict and one binary buffer.

Deterministic by construction (attributes in a fixed order, no timestamps), so the same
asset always gives the same bytes; defaults are left out as glTF-Transform does.  Each
``_write_*`` stage emits one top-level array.  How geometry is encoded is a
:class:`MeshEncoding`: float (the default), quantized
(:mod:`~pipeline.gltf.extensions.khr_mesh_quantization`) or quantized and
meshopt-compressed (:mod:`~pipeline.gltf.extensions.ext_meshopt_compression`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from pipeline.gltf import extensions
from pipeline.gltf.asset import Asset, Material, Mesh, Node, Primitive, TextureRef
from pipeline.gltf.extensions import ext_meshopt_compression, khr_mesh_quantization
from pipeline.gltf.reader import COMPONENT_DTYPES

_COMPONENT_TYPES = {np.dtype(v): k for k, v in COMPONENT_DTYPES.items()}
MESH_MODES = ("none", "quantize", "meshopt")


@dataclass(frozen=True)
class MeshEncoding:
    """How the writer stores geometry.

    Attributes
    ----------
    mode
        ``"none"``: float attributes, every reader takes them.  ``"quantize"``:
        KHR_mesh_quantization (required by the output; bounds in its module).
        ``"meshopt"``: quantized, then every accessor view EXT_meshopt_compression-encoded
        (required too): gltfpack ``-c``'s output, read by three.js's MeshoptDecoder,
        Babylon.js and Unity's glTFast, not by readers without the extension.
    position_bits
        Position grid precision in bits (1..16) when quantizing; 14 as gltfpack.
    """

    mode: Literal["none", "quantize", "meshopt"] = "none"
    position_bits: int = khr_mesh_quantization.POSITION_BITS


_ATTRIBUTE_ORDER = ["POSITION", "NORMAL", "TANGENT", "TEXCOORD_0", "TEXCOORD_1", "COLOR_0", "JOINTS_0", "WEIGHTS_0"]


class _Writer:
    def __init__(self):
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        v = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if target is not None:
            v["target"] = target
        self.blob.extend(data)
        self.views.append(v)
        return len(self.views) - 1

    def accessor(self, arr: np.ndarray, kind: str | None = None, target: int | None = None, minmax: bool = False, normalized: bool = False) -> int:
        arr = np.ascontiguousarray(arr)
        if arr.ndim == 1:
            arr = arr[:, None]
        if kind is None:
            kind = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}[arr.shape[1]]
        ctype = _COMPONENT_TYPES[arr.dtype]
        raw = np.ascontiguousarray(arr.astype(arr.dtype.newbyteorder("<"))).view(np.uint8).reshape(len(arr), -1)
        stride = -(-raw.shape[1] // 4) * 4
        if target == 34962 and stride != raw.shape[1]:  # vertex elements start on 4-byte boundaries
            raw = np.pad(raw, ((0, 0), (0, stride - raw.shape[1])))
        vi = self.view(raw.tobytes(), target)
        if stride != arr.dtype.itemsize * arr.shape[1] and target == 34962:
            self.views[vi]["byteStride"] = stride
        a = {"bufferView": vi, "componentType": ctype, "count": int(len(arr)), "type": kind}
        if normalized:
            a["normalized"] = True
        if minmax and len(arr):
            a["min"] = [float(x) for x in arr.min(axis=0)]
            a["max"] = [float(x) for x in arr.max(axis=0)]
        self.accessors.append(a)
        return len(self.accessors) - 1


def _clean(d: dict) -> dict:
    return {k: v for k, v in d.items() if v is not None and v != {} and v != []}


def to_document(asset: Asset, encoding: MeshEncoding = MeshEncoding()) -> tuple[dict, bytes]:
    """Serialise to a glTF JSON dict and the GLB's binary buffer (deterministic)."""
    w = _Writer()
    grids = khr_mesh_quantization.plan(asset, encoding.position_bits) if encoding.mode != "none" else None
    doc: dict[str, Any] = {"asset": dict(asset.asset_info)}
    doc["asset"].setdefault("version", "2.0")
    doc["asset"]["generator"] = "avatar-pipeline"
    if asset.scenes:
        doc["scenes"] = asset.scenes
        doc["scene"] = asset.scene if asset.scene is not None else 0
    doc["nodes"] = [_write_node(n, grids.nodes.get(i) if grids else None) for i, n in enumerate(asset.nodes)]
    blend = {i: mat.alpha_mode == "BLEND" for i, mat in enumerate(asset.materials)}
    doc["meshes"] = [_write_mesh(w, m, grids.grids.get(i) if grids else None, grids is not None, blend) for i, m in enumerate(asset.meshes)]
    doc["materials"] = [_write_material(m) for m in asset.materials]
    doc["textures"] = [_clean({"source": t.source, "sampler": t.sampler, "name": t.name, "extras": t.extras, "extensions": t.extensions}) for t in asset.textures]
    doc["images"] = [_clean({"bufferView": w.view(im.data), "mimeType": im.mime_type, "name": im.name, "extras": im.extras}) for im in asset.images]
    doc["samplers"] = [
        _clean({"magFilter": s.mag_filter, "minFilter": s.min_filter, "wrapS": s.wrap_s if s.wrap_s != 10497 else None, "wrapT": s.wrap_t if s.wrap_t != 10497 else None, "name": s.name, "extras": s.extras})
        for s in asset.samplers
    ]
    doc["skins"] = [_write_skin(w, s, grids.skins.get(i) if grids else None) for i, s in enumerate(asset.skins)]
    doc["animations"] = [_write_animation(w, a) for a in asset.animations]
    doc["cameras"] = asset.cameras
    doc["accessors"] = w.accessors
    doc["bufferViews"] = w.views
    if w.blob:
        while len(w.blob) % 4:
            w.blob.append(0)
        doc["buffers"] = [{"byteLength": len(w.blob)}]
    doc["extras"] = asset.extras
    doc["extensions"] = asset.extensions
    present = _extension_names(doc)
    added = _encoding_extensions(doc, encoding)
    doc["extensionsUsed"] = sorted((set(asset.extensions_used) & present) | added)
    doc["extensionsRequired"] = sorted((set(asset.extensions_required) & present) | added)
    blob = bytes(w.blob)
    if encoding.mode == "meshopt" and doc.get("accessors"):
        blob = ext_meshopt_compression.compress(doc, blob)
    return _clean(doc), blob


def _encoding_extensions(doc: dict, encoding: MeshEncoding) -> set[str]:
    """The extensions a mesh encoding adds; both must be required (no reader can ignore them)."""
    if encoding.mode == "none" or not doc.get("meshes"):
        return set()
    return {khr_mesh_quantization.NAME} | ({ext_meshopt_compression.NAME} if encoding.mode == "meshopt" and doc.get("accessors") else set())


def _extension_names(doc: dict) -> set[str]:
    """Names of the extension objects the document holds: the output declares what it uses.

    An op that drops the last WebP or KTX2 texture (merging into PNG atlases) must not
    leave ``EXT_texture_webp`` / ``KHR_texture_basisu`` required by a file that no longer
    has one; an image of a format only an extension enables keeps it declared.
    """
    by_mime = {e.image_mime: e.names[0] for e in extensions.image_extensions()}
    names = {by_mime[im["mimeType"]] for im in doc.get("images", []) if im.get("mimeType") in by_mime}
    stack: list = [doc]
    while stack:
        obj = stack.pop()
        if isinstance(obj, dict):
            names.update(obj.get("extensions") or {})
            stack.extend(v for k, v in obj.items() if k != "extras")
        elif isinstance(obj, list):
            stack.extend(obj)
    return names


def _write_node(n: Node, grid: np.ndarray | None = None) -> dict:
    """A node; ``grid`` (a position dequantization) is folded into its matrix."""
    d: dict[str, Any] = {"name": n.name, "children": n.children or None, "mesh": n.mesh, "skin": n.skin, "camera": n.camera}
    if grid is not None:
        d["matrix"] = [float(x) for x in (n.local_matrix() @ grid).T.reshape(-1)]
    elif n.matrix is not None:
        d["matrix"] = [float(x) for x in np.asarray(n.matrix).T.reshape(-1)]
    else:
        d["translation"] = list(map(float, n.translation)) if n.translation is not None else None
        d["rotation"] = list(map(float, n.rotation)) if n.rotation is not None else None
        d["scale"] = list(map(float, n.scale)) if n.scale is not None else None
    d["weights"] = n.weights
    d["extras"] = n.extras
    d["extensions"] = n.extensions
    return _clean(d)


def _write_mesh(w: _Writer, m: Mesh, grid: np.ndarray | None, quantize: bool, blend: dict[int, bool]) -> dict:
    """Primitives with the smallest index type that fits; morph target names in extras.

    ``quantize`` reorders vertices and triangles (:func:`_reordered`; ``blend`` says which
    materials draw in triangle order) and stores attributes as
    :mod:`~pipeline.gltf.extensions.khr_mesh_quantization` says, positions on ``grid``
    when there is one.
    """
    prims = []
    for p in m.primitives:
        if quantize:
            p = _reordered(p, blend.get(p.material, False))
        stored = _stored_attributes(p.attributes, grid, quantize)
        attrs = {name: w.accessor(arr, target=34962, minmax=(name == "POSITION"), normalized=norm) for name, (arr, norm) in stored.items()}
        d = {"attributes": attrs}
        if p.indices is not None:
            idx = p.indices.astype(np.uint32)
            if p.vertex_count < 65535:
                idx = idx.astype(np.uint16)
            d["indices"] = w.accessor(idx, "SCALAR", target=34963)
        d["material"] = p.material
        if p.mode != 4:
            d["mode"] = p.mode
        if p.targets:
            d["targets"] = [_write_target(w, t, grid, quantize) for t in p.targets]
        d["extras"] = p.extras
        d["extensions"] = p.extensions
        prims.append(_clean(d))
    extras = dict(m.extras)
    if m.target_names:
        extras["targetNames"] = list(m.target_names)
    return _clean({"name": m.name, "primitives": prims, "weights": m.weights, "extras": extras, "extensions": m.extensions})


def _reordered(p: Primitive, blend: bool) -> Primitive:
    """The primitive with vertices in first-use order and triangles in vertex-cache order
    within each ``merged_from`` part (whole if it has none), except under a BLEND
    material, whose triangle order is its draw order.  Same mesh; smaller once encoded."""
    if p.mode != 4 or p.indices is None or not len(p.indices):
        return p
    parts = p.extras.get("merged_from") or [{"first_triangle": 0, "triangles": p.triangle_count}]
    ranges = [(int(s.get("first_triangle", 0)), int(s.get("triangles", 0))) for s in parts if isinstance(s, dict)]
    if blend or sum(c for _, c in ranges) != p.triangle_count:
        ranges = []
    indices, order = ext_meshopt_compression.vertex_order(p.indices[: 3 * p.triangle_count], p.vertex_count, ranges)
    out = copy.copy(p)
    out.attributes = {k: v[order] for k, v in p.attributes.items()}
    out.targets = [{k: v[order] for k, v in t.items()} for t in p.targets]
    out.indices = indices
    return out


def _stored_attributes(attributes: dict[str, np.ndarray], grid: np.ndarray | None, quantize: bool) -> dict[str, tuple[np.ndarray, bool]]:
    """``name -> (array as stored, normalized)`` in writing order; JOINTS_n in the smallest type."""
    out = {}
    for name in sorted(attributes, key=_attr_order):
        arr = attributes[name]
        if name.startswith("JOINTS_"):
            out[name] = arr.astype(np.uint8 if arr.size == 0 or arr.max() < 256 else np.uint16), False
        elif quantize and not name.startswith("WEIGHTS_"):
            out[name] = khr_mesh_quantization.attribute(name, arr, grid)
        else:
            out[name] = arr.astype(np.float32), False
    sets = [n for n in out if n.startswith("WEIGHTS_")]
    if quantize and sets:
        out.update({n: (q, True) for n, q in zip(sets, khr_mesh_quantization.weights([attributes[n] for n in sets]))})
    return out


def _write_target(w: _Writer, target: dict[str, np.ndarray], grid: np.ndarray | None, quantize: bool) -> dict:
    """A morph target's accessors; quantized deltas share the base positions' ``grid`` step."""
    out = {}
    for k in sorted(target, key=_attr_order):
        arr, norm = khr_mesh_quantization.target(k, target[k], grid) if quantize else (target[k].astype(np.float32), False)
        out[k] = w.accessor(arr, target=34962, minmax=(k == "POSITION"), normalized=norm)
    return out


def _write_material(m: Material) -> dict:
    pbr = _clean(
        {
            "baseColorFactor": [float(x) for x in m.base_color_factor] if tuple(m.base_color_factor) != (1, 1, 1, 1) else None,
            "baseColorTexture": _texref_json(m.base_color_texture),
            "metallicFactor": float(m.metallic_factor) if m.metallic_factor != 1.0 else None,
            "roughnessFactor": float(m.roughness_factor) if m.roughness_factor != 1.0 else None,
            "metallicRoughnessTexture": _texref_json(m.metallic_roughness_texture),
        }
    )
    return _clean(
        {
            "name": m.name,
            "pbrMetallicRoughness": pbr,
            "normalTexture": _texref_json(m.normal_texture, "scale"),
            "occlusionTexture": _texref_json(m.occlusion_texture, "strength"),
            "emissiveTexture": _texref_json(m.emissive_texture),
            "emissiveFactor": [float(x) for x in m.emissive_factor] if any(m.emissive_factor) else None,
            "alphaMode": m.alpha_mode if m.alpha_mode != "OPAQUE" else None,
            "alphaCutoff": float(m.alpha_cutoff) if m.alpha_mode == "MASK" else None,
            "doubleSided": True if m.double_sided else None,
            "extras": m.extras,
            "extensions": m.extensions,
        }
    )


def _texref_json(t: TextureRef | None, scale_key: str | None = None) -> dict | None:
    if t is None:
        return None
    d: dict[str, Any] = {"index": t.index}
    if t.tex_coord:
        d["texCoord"] = t.tex_coord
    if scale_key and t.scale is not None:
        d[scale_key] = float(t.scale)
    if t.extras:
        d["extras"] = t.extras
    if t.extensions:
        d["extensions"] = t.extensions
    return d


def _write_skin(w: _Writer, s, grid: np.ndarray | None = None) -> dict:
    """Skins with column-major inverse bind matrices, as glTF stores them; ``grid`` (the
    position dequantization of the skin's meshes) is folded into them (``IBM @ grid``)."""
    ibm = np.asarray(s.inverse_bind_matrices, dtype=np.float64)
    if grid is not None:
        ibm = ibm @ grid
    return _clean(
        {
            "joints": s.joints,
            "inverseBindMatrices": w.accessor(ibm.transpose(0, 2, 1).reshape(-1, 16).astype(np.float32), "MAT4"),
            "skeleton": s.skeleton,
            "name": s.name,
            "extras": s.extras,
            "extensions": s.extensions,
        }
    )


def _write_animation(w: _Writer, a) -> dict:
    samplers = []
    for s in a.samplers:
        out = s.output if s.output.ndim == 2 else s.output[:, None]
        kind = {1: "SCALAR", 3: "VEC3", 4: "VEC4"}.get(out.shape[1], "SCALAR")
        if kind == "SCALAR":
            out = out.reshape(-1, 1)
        samplers.append({"input": w.accessor(s.input.astype(np.float32), "SCALAR", minmax=True), "output": w.accessor(out.astype(np.float32), kind), "interpolation": s.interpolation})
    chans = [_clean({"sampler": c.sampler, "target": _clean({"node": c.node, "path": c.path}), "extras": c.extras, "extensions": c.extensions}) for c in a.channels]
    return _clean({"name": a.name, "channels": chans, "samplers": samplers, "extras": a.extras})


def _attr_order(name: str):
    return (_ATTRIBUTE_ORDER.index(name) if name in _ATTRIBUTE_ORDER else len(_ATTRIBUTE_ORDER), name)
