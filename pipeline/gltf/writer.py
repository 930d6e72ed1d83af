"""Encode an :class:`Asset` as a glTF 2.0 document: a JSON dict and one binary buffer.

Deterministic by construction (attributes in a fixed order, no timestamps), so the same
asset always gives the same bytes; defaults are left out as glTF-Transform does.  Each
``_write_*`` stage emits one top-level array.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.gltf import extensions
from pipeline.gltf.asset import Asset, Material, Mesh, Node, TextureRef
from pipeline.gltf.reader import COMPONENT_DTYPES

_COMPONENT_TYPES = {np.dtype(v): k for k, v in COMPONENT_DTYPES.items()}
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

    def accessor(self, arr: np.ndarray, kind: str | None = None, target: int | None = None, minmax: bool = False) -> int:
        arr = np.ascontiguousarray(arr)
        if arr.ndim == 1:
            arr = arr[:, None]
        if kind is None:
            kind = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}[arr.shape[1]]
        ctype = _COMPONENT_TYPES[arr.dtype]
        vi = self.view(arr.astype(arr.dtype.newbyteorder("<")).tobytes(), target)
        a = {"bufferView": vi, "componentType": ctype, "count": int(len(arr)), "type": kind}
        if minmax and len(arr):
            a["min"] = [float(x) for x in arr.min(axis=0)]
            a["max"] = [float(x) for x in arr.max(axis=0)]
        self.accessors.append(a)
        return len(self.accessors) - 1


def _clean(d: dict) -> dict:
    return {k: v for k, v in d.items() if v is not None and v != {} and v != []}


def to_document(asset: Asset) -> tuple[dict, bytes]:
    """Serialise to a glTF JSON dict and one binary buffer (deterministic)."""
    w = _Writer()
    doc: dict[str, Any] = {"asset": dict(asset.asset_info)}
    doc["asset"].setdefault("version", "2.0")
    doc["asset"]["generator"] = "avatar-pipeline"
    if asset.scenes:
        doc["scenes"] = asset.scenes
        doc["scene"] = asset.scene if asset.scene is not None else 0
    doc["nodes"] = [_write_node(n) for n in asset.nodes]
    doc["meshes"] = [_write_mesh(w, m) for m in asset.meshes]
    doc["materials"] = [_write_material(m) for m in asset.materials]
    doc["textures"] = [_clean({"source": t.source, "sampler": t.sampler, "name": t.name, "extras": t.extras, "extensions": t.extensions}) for t in asset.textures]
    doc["images"] = [_clean({"bufferView": w.view(im.data), "mimeType": im.mime_type, "name": im.name, "extras": im.extras}) for im in asset.images]
    doc["samplers"] = [
        _clean({"magFilter": s.mag_filter, "minFilter": s.min_filter, "wrapS": s.wrap_s if s.wrap_s != 10497 else None, "wrapT": s.wrap_t if s.wrap_t != 10497 else None, "name": s.name, "extras": s.extras})
        for s in asset.samplers
    ]
    doc["skins"] = [_write_skin(w, s) for s in asset.skins]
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
    doc["extensionsUsed"] = sorted(set(asset.extensions_used) & present)
    doc["extensionsRequired"] = sorted(set(asset.extensions_required) & present)
    return _clean(doc), bytes(w.blob)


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


def _write_node(n: Node) -> dict:
    d: dict[str, Any] = {"name": n.name, "children": n.children or None, "mesh": n.mesh, "skin": n.skin, "camera": n.camera}
    if n.matrix is not None:
        d["matrix"] = [float(x) for x in np.asarray(n.matrix).T.reshape(-1)]
    else:
        d["translation"] = list(map(float, n.translation)) if n.translation is not None else None
        d["rotation"] = list(map(float, n.rotation)) if n.rotation is not None else None
        d["scale"] = list(map(float, n.scale)) if n.scale is not None else None
    d["weights"] = n.weights
    d["extras"] = n.extras
    d["extensions"] = n.extensions
    return _clean(d)


def _write_mesh(w: _Writer, m: Mesh) -> dict:
    """Primitives with the smallest index type that fits; morph target names in extras."""
    prims = []
    for p in m.primitives:
        attrs = {}
        for name in sorted(p.attributes, key=_attr_order):
            arr = p.attributes[name]
            if name.startswith("JOINTS_"):
                arr = arr.astype(np.uint8 if arr.size == 0 or arr.max() < 256 else np.uint16)
            else:
                arr = arr.astype(np.float32)
            attrs[name] = w.accessor(arr, target=34962, minmax=(name == "POSITION"))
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
            d["targets"] = [
                {k: w.accessor(t[k].astype(np.float32), target=34962, minmax=(k == "POSITION")) for k in sorted(t, key=_attr_order)}
                for t in p.targets
            ]
        d["extras"] = p.extras
        d["extensions"] = p.extensions
        prims.append(_clean(d))
    extras = dict(m.extras)
    if m.target_names:
        extras["targetNames"] = list(m.target_names)
    return _clean({"name": m.name, "primitives": prims, "weights": m.weights, "extras": extras, "extensions": m.extensions})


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


def _write_skin(w: _Writer, s) -> dict:
    """Skins with column-major inverse bind matrices, as glTF stores them."""
    return _clean(
        {
            "joints": s.joints,
            "inverseBindMatrices": w.accessor(np.asarray(s.inverse_bind_matrices, dtype=np.float64).transpose(0, 2, 1).reshape(-1, 16).astype(np.float32), "MAT4"),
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
