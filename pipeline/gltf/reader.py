"""Decode a glTF 2.0 document (JSON dict + GLB binary chunk) into an :class:`Asset`.

The document is first checked by :mod:`pipeline.gltf.checks` (sizes, indices, formats),
so the reader may trust it; decoded values are checked as they are read.  Quantised or
normalised attributes and sparse accessors are decoded to float arrays, meshopt buffer
views and Draco primitives are decompressed, and other extensions are handled as
:mod:`pipeline.gltf.extensions` declares.  Each ``_read_*`` stage reads one top-level
array, in dependency order (images before textures before materials before meshes).
"""

from __future__ import annotations

import base64
from pathlib import Path
from urllib.parse import unquote, unquote_to_bytes

import numpy as np

from pipeline.errors import InputError
from pipeline.gltf import extensions
from pipeline.gltf.asset import (
    Animation,
    AnimationChannel,
    AnimationSampler,
    Asset,
    Image,
    Material,
    Mesh,
    Node,
    Primitive,
    Sampler,
    Skin,
    Texture,
    TextureRef,
)
from pipeline.gltf.checks import Doc, check_document, values
from pipeline.gltf.checks.layout import NUM_COMPONENTS
from pipeline.gltf.extensions import ext_meshopt_compression, khr_draco_mesh_compression

COMPONENT_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
KNOWN_TOP_LEVEL = {
    "asset", "scene", "scenes", "nodes", "meshes", "accessors", "bufferViews", "buffers",
    "materials", "textures", "images", "samplers", "skins", "animations", "cameras",
    "extensionsUsed", "extensionsRequired", "extras", "extensions",
}


# ---------------------------------------------------------------- accessors
class _Reader:
    """Bytes of buffers, views and accessors; sizes and indices are already checked."""

    def __init__(self, path: Path, doc: dict, bin_chunk: bytes | None, checked: Doc):
        self.path = path
        self.doc = doc
        self.bin_chunk = bin_chunk
        self.checked = checked
        self._buffers: dict[int, bytes] = {}
        self._decoded: dict[int, bytes] = {}  # buffer view -> decompressed bytes
        self._draco: dict[int, np.ndarray] = {}  # accessor -> values decoded from a Draco stream

    def err(self, place: str, msg: str) -> InputError:
        return InputError(self.path, place, msg)

    def resolve_uri(self, uri: str, place: str) -> bytes:
        if uri.startswith("data:"):
            try:
                head, payload = uri.split(",", 1)
                if ";base64" in head:
                    return base64.b64decode(payload, validate=True)
                return unquote_to_bytes(payload)
            except Exception as e:  # noqa: BLE001 - any decode error is bad input
                raise self.err(place, f"bad data URI ({e})") from None
        if "://" in uri or uri.startswith("/") or uri.startswith("\\"):
            raise self.err(place, f"URI {uri!r} is not a relative path inside the asset's folder; refused")
        base = self.path.parent.resolve()
        target = (base / unquote(uri)).resolve()
        if base != target and base not in target.parents:
            raise self.err(place, f"URI {uri!r} points outside the asset's folder; refused")
        if not target.is_file():
            raise self.err(place, f"external file {uri!r} not found (looked for {target})")
        return target.read_bytes()

    def buffer(self, i: int) -> bytes:
        if i in self._buffers:
            return self._buffers[i]
        b = self.doc["buffers"][i]
        place = f"buffers[{i}]"
        data = self.bin_chunk if b.get("uri") is None else self.resolve_uri(b["uri"], place + ".uri")
        if len(data) < b["byteLength"]:
            raise self.checked.err(place, "BUFFER_BYTE_LENGTH_MISMATCH", f"buffer holds {len(data)} bytes but byteLength says {b['byteLength']} (truncated file?)")
        self._buffers[i] = data
        return data

    def view_bytes(self, vi: int, place: str) -> tuple[bytes, int]:
        """Buffer and start offset of buffer view ``vi``; meshopt-compressed views come decoded."""
        v = self.doc["bufferViews"][vi]
        packed = ext_meshopt_compression.compression(v)
        if packed is None:
            return self.buffer(v["buffer"]), v.get("byteOffset", 0)
        if vi not in self._decoded:
            src = self.buffer(packed["buffer"])
            start = packed.get("byteOffset", 0)
            try:
                self._decoded[vi] = ext_meshopt_compression.decode(packed, src[start : start + packed["byteLength"]])
            except ValueError as e:
                raise self.checked.err(f"bufferViews[{vi}].extensions", "AVATAR_MESHOPT_DATA_INVALID", f"compressed data does not decode ({e})") from None
        return self._decoded[vi], 0

    def accessor(self, ai: int, place: str) -> np.ndarray:
        """Accessor ``ai`` as a ``(count, components)`` array, sparse applied, normalised to float."""
        a = self.doc["accessors"][ai]
        aplace = f"accessors[{ai}]"
        dtype = np.dtype(COMPONENT_DTYPES[a["componentType"]]).newbyteorder("<")
        ncomp, count = NUM_COMPONENTS[a["type"]], a["count"]
        if ai in self._draco:
            out = self._draco[ai].astype(dtype)
        elif a.get("bufferView") is not None:
            out = self._strided(a, dtype, ncomp, count, aplace)
        else:
            out = np.zeros((count, ncomp), dtype=dtype)
        if a.get("sparse"):
            self._sparse(a["sparse"], out, dtype, ncomp, aplace + ".sparse")
        values.raw(self.checked, place, ai, a, out, bounds=ai not in self._draco)
        return _denormalise(out) if a.get("normalized") else out

    def decode_draco(self, place: str, p: dict) -> None:
        """Decode a Draco primitive's stream into the accessors it stands for (then read as any)."""
        ext = p["extensions"][khr_draco_mesh_compression.NAME]
        eplace = f"{place}.extensions.{khr_draco_mesh_compression.NAME}"
        buf, off = self.view_bytes(ext["bufferView"], eplace)
        data = buf[off : off + self.doc["bufferViews"][ext["bufferView"]]["byteLength"]]
        try:
            arrays, faces = khr_draco_mesh_compression.decode(data, ext["attributes"])
        except ValueError as e:
            raise self.checked.err(eplace, "AVATAR_DRACO_DATA_INVALID", f"the Draco stream does not decode ({e})") from None
        if p.get("indices") is not None:
            arrays["indices"] = faces.reshape(-1, 1)
        for sem, arr in arrays.items():
            ai = p["indices"] if sem == "indices" else p["attributes"][sem]
            a = self.doc["accessors"][ai]
            if arr.shape != (a["count"], NUM_COMPONENTS[a["type"]]):
                raise self.checked.err(eplace, "AVATAR_DRACO_COUNT_MISMATCH", f"{sem} decodes to {arr.shape[0]} x {arr.shape[1]} but accessors[{ai}] is {a['count']} x {a['type']}")
            self._draco[ai] = arr

    def _strided(self, a: dict, dtype: np.dtype, ncomp: int, count: int, place: str) -> np.ndarray:
        buf, off = self.view_bytes(a["bufferView"], place)
        off += a.get("byteOffset", 0)
        elem = dtype.itemsize * ncomp
        stride = self.doc["bufferViews"][a["bufferView"]].get("byteStride") or elem
        if stride == elem:
            return np.frombuffer(buf, dtype=dtype, count=count * ncomp, offset=off).reshape(count, ncomp).copy()
        rows = np.lib.stride_tricks.as_strided(np.frombuffer(buf, dtype=np.uint8, count=(count - 1) * stride + elem, offset=off), shape=(count, elem), strides=(stride, 1))
        return np.ascontiguousarray(rows).view(dtype).reshape(count, ncomp)

    def _sparse(self, sp: dict, out: np.ndarray, dtype: np.dtype, ncomp: int, place: str) -> None:
        n, ii, vv = sp["count"], sp["indices"], sp["values"]
        buf, off = self.view_bytes(ii["bufferView"], place + ".indices")
        idt = np.dtype(COMPONENT_DTYPES[ii["componentType"]]).newbyteorder("<")
        idx = np.frombuffer(buf, dtype=idt, count=n, offset=off + ii.get("byteOffset", 0)).astype(np.int64)
        values.sparse_indices(self.checked, place + ".indices", idx, len(out))
        buf, off = self.view_bytes(vv["bufferView"], place + ".values")
        out[idx] = np.frombuffer(buf, dtype=dtype, count=n * ncomp, offset=off + vv.get("byteOffset", 0)).reshape(n, ncomp)


def _denormalise(a: np.ndarray) -> np.ndarray:
    info = np.iinfo(a.dtype)
    f = a.astype(np.float32)
    if info.min < 0:
        return np.maximum(f / info.max, -1.0).astype(np.float32)
    return (f / info.max).astype(np.float32)


# ------------------------------------------------------------------ document
def build_asset(path: Path, doc: dict, bin_chunk: bytes | None) -> Asset:
    """The :class:`Asset` of a parsed document; ``path`` names the file in errors and resolves URIs."""
    checked = check_document(path, doc, None if bin_chunk is None else len(bin_chunk))
    r = _Reader(path, doc, bin_chunk, checked)
    asset = Asset(source_path=str(path))
    asset.warnings.extend(checked.warnings)
    _read_document(asset, doc, doc["asset"])
    _read_textures(r, asset)
    _read_materials(r, asset)
    asset.meshes = [_read_mesh(r, asset, mi, m) for mi, m in enumerate(doc.get("meshes", []))]
    _read_nodes(r, asset)
    _read_skins(r, asset)
    _read_animations(r, asset)
    return asset


def _read_document(asset: Asset, doc: dict, info: dict) -> None:
    """Document-level fields; unknown top-level keys become warnings, never silent drops."""
    asset.asset_info = dict(info)
    asset.extras = dict(doc.get("extras", {}) or {})
    asset.extensions = dict(doc.get("extensions", {}) or {})
    asset.extensions_used = _kept(doc.get("extensionsUsed", []))
    asset.extensions_required = _kept(doc.get("extensionsRequired", []))
    for k in doc:
        if k not in KNOWN_TOP_LEVEL:
            asset.warnings.append(f"top-level key {k!r} is not glTF 2.0 and is not carried")
    asset.scenes = [dict(s) for s in doc.get("scenes", [])]
    asset.scene = doc.get("scene", 0 if asset.scenes else None)
    asset.cameras = [dict(c) for c in doc.get("cameras", [])]


def _kept(names: list[str]) -> list[str]:
    """Extension names the model still uses: decoded codecs (meshopt, quantization) are gone."""
    return [n for n in names if (ext := extensions.lookup(n)) is None or ext.read != "decoded"]


def _read_textures(r: _Reader, asset: Asset) -> None:
    """Samplers, images (kept encoded: saving must be lossless) and textures."""
    doc = r.doc
    for s in doc.get("samplers", []):
        asset.samplers.append(Sampler(s.get("magFilter"), s.get("minFilter"), s.get("wrapS", 10497), s.get("wrapT", 10497), s.get("name"), dict(s.get("extras", {}))))
    for i, im in enumerate(doc.get("images", [])):
        place = f"images[{i}]"
        if im.get("bufferView") is not None:
            buf, off = r.view_bytes(im["bufferView"], place)
            blob = bytes(buf[off : off + doc["bufferViews"][im["bufferView"]]["byteLength"]])
        else:
            blob = r.resolve_uri(im["uri"], place + ".uri")
        mime = values.image(r.checked, place, blob, im.get("mimeType"))
        asset.images.append(Image(blob, mime, im.get("name"), None if str(im.get("uri", "")).startswith("data:") else im.get("uri"), dict(im.get("extras", {}))))
    for t in doc.get("textures", []):
        asset.textures.append(Texture(t.get("source"), t.get("sampler"), t.get("name"), dict(t.get("extras", {})), dict(t.get("extensions", {}))))


def _read_materials(r: _Reader, asset: Asset) -> None:
    """Materials (texture references were checked against the texture list); factors as floats,
    defaults too: pyrender reads an integer colour as 0..255, so a file that left
    ``baseColorFactor`` out (its default) rendered BLEND and MASK parts at 1/255."""
    for m in r.doc.get("materials", []):
        pbr = m.get("pbrMetallicRoughness", {}) or {}
        mat = Material(
            name=m.get("name"),
            base_color_factor=tuple(float(x) for x in pbr.get("baseColorFactor", (1, 1, 1, 1))),
            base_color_texture=_texref(pbr.get("baseColorTexture")),
            metallic_factor=float(pbr.get("metallicFactor", 1.0)),
            roughness_factor=float(pbr.get("roughnessFactor", 1.0)),
            metallic_roughness_texture=_texref(pbr.get("metallicRoughnessTexture")),
            normal_texture=_texref(m.get("normalTexture")),
            occlusion_texture=_texref(m.get("occlusionTexture")),
            emissive_texture=_texref(m.get("emissiveTexture")),
            emissive_factor=tuple(float(x) for x in m.get("emissiveFactor", (0, 0, 0))),
            alpha_mode=m.get("alphaMode", "OPAQUE"),
            alpha_cutoff=float(m.get("alphaCutoff", 0.5)),
            double_sided=bool(m.get("doubleSided", False)),
            extras=dict(m.get("extras", {})),
            extensions=dict(m.get("extensions", {})),
        )
        asset.materials.append(mat)


def _read_mesh(r: _Reader, asset: Asset, mi: int, m: dict) -> Mesh:
    """A mesh; ``extras.targetNames`` becomes the morph names when it names every target."""
    limit = r.checked.joint_limits.get(mi)
    prims = [_read_primitive(r, f"meshes[{mi}].primitives[{pi}]", p, limit) for pi, p in enumerate(m["primitives"])]
    extras = dict(m.get("extras", {}))
    names = extras.get("targetNames")
    n_targets = len(prims[0].targets)
    if names is not None and (not isinstance(names, list) or len(names) != n_targets or not all(isinstance(x, str) for x in names)):
        asset.warnings.append(f"meshes[{mi}].extras.targetNames: not a list of {n_targets} names; kept as plain extras, morphs unnamed")
        names = None
    else:
        extras.pop("targetNames", None)
    return Mesh(m.get("name"), prims, m.get("weights"), list(names) if names else None, extras, dict(m.get("extensions", {})))


def _read_attributes(r: _Reader, place: str, p: dict, joint_limit: int | None) -> dict[str, np.ndarray]:
    """Vertex attributes as float32 (JOINTS_* as uint16, COLOR_* as RGBA), values checked."""
    attrs = {}
    for name, ai in p["attributes"].items():
        arr = r.accessor(ai, f"{place}.attributes.{name}")
        if name.startswith("JOINTS_"):
            arr = arr.astype(np.uint16)
        elif name.startswith("COLOR_") and arr.shape[1] == 3:
            arr = np.concatenate([arr.astype(np.float32), np.ones((len(arr), 1), np.float32)], axis=1)
        else:
            arr = arr.astype(np.float32)
        attrs[name] = arr
    if "POSITION" not in attrs:
        raise r.err(place, "primitive has no POSITION attribute")
    values.attributes(r.checked, place + ".attributes", attrs, joint_limit)
    return attrs


def _read_primitive(r: _Reader, place: str, p: dict, joint_limit: int | None) -> Primitive:
    """One primitive; strips and fans become triangle lists so kernels see one topology."""
    if khr_draco_mesh_compression.NAME in p.get("extensions", {}):
        r.decode_draco(place, p)
    attrs = _read_attributes(r, place, p, joint_limit)
    n = len(attrs["POSITION"])
    idx = None
    if p.get("indices") is not None:
        raw = r.accessor(p["indices"], f"{place}.indices").reshape(-1)
        values.indices(r.checked, f"{place}.indices", raw, n, r.doc["accessors"][p["indices"]]["componentType"])
        idx = raw.astype(np.uint32)
    mode = p.get("mode", 4)
    if mode in (5, 6) and (n if idx is None else len(idx)) >= 3:  # shorter ones draw nothing: kept as they are
        idx = _strip_fan_to_list(idx if idx is not None else np.arange(n, dtype=np.uint32), mode)
        mode = 4
    targets = [{k: r.accessor(ai, f"{place}.targets[{ti}].{k}").astype(np.float32) for k, ai in t.items()} for ti, t in enumerate(p.get("targets") or [])]
    kept = {k: v for k, v in p.get("extensions", {}).items() if k != khr_draco_mesh_compression.NAME}  # written uncompressed
    return Primitive(attrs, idx, mode, p.get("material"), targets, dict(p.get("extras", {})), kept)


def _read_nodes(r: _Reader, asset: Asset) -> None:
    for n in r.doc.get("nodes", []):
        mat = None
        if "matrix" in n:
            mat = _colmajor(np.asarray(n["matrix"], dtype=np.float64))[0]
        node = Node(
            name=n.get("name"),
            children=list(n.get("children", [])),
            mesh=n.get("mesh"),
            skin=n.get("skin"),
            camera=n.get("camera"),
            translation=tuple(n["translation"]) if "translation" in n else None,
            rotation=tuple(n["rotation"]) if "rotation" in n else None,
            scale=tuple(n["scale"]) if "scale" in n else None,
            matrix=mat,
            weights=n.get("weights"),
            extras=dict(n.get("extras", {})),
            extensions=dict(n.get("extensions", {})),
        )
        asset.nodes.append(node)


def _read_skins(r: _Reader, asset: Asset) -> None:
    """Skins with row-major inverse bind matrices (identity where the file has none)."""
    for i, s in enumerate(r.doc.get("skins", [])):
        joints = list(s["joints"])
        place = f"skins[{i}].inverseBindMatrices"
        if s.get("inverseBindMatrices") is not None:
            flat = r.accessor(s["inverseBindMatrices"], place)
            values.inverse_bind_matrices(r.checked, place, flat)
            ibm = _colmajor(flat)
            if len(ibm) > len(joints):
                asset.warnings.append(f"{place}: {len(ibm)} matrices for {len(joints)} joints; the extra {len(ibm) - len(joints)} are not carried")
        else:
            ibm = np.tile(np.eye(4), (len(joints), 1, 1))
        asset.skins.append(Skin(joints, ibm[: len(joints)], s.get("skeleton"), s.get("name"), dict(s.get("extras", {})), dict(s.get("extensions", {}))))


def _read_animations(r: _Reader, asset: Asset) -> None:
    """Animations; key times must increase and rotation keys be unit quaternions."""
    for i, a in enumerate(r.doc.get("animations", [])):
        samplers = []
        for k, s in enumerate(a["samplers"]):
            place = f"animations[{i}].samplers[{k}]"
            t = r.accessor(s["input"], place + ".input").reshape(-1).astype(np.float32)
            values.animation_input(r.checked, place + ".input", t)
            samplers.append(AnimationSampler(t, r.accessor(s["output"], place + ".output").astype(np.float32), s.get("interpolation", "LINEAR")))
        channels = []
        for c in a["channels"]:
            target = c["target"]
            if target["path"] == "rotation":
                s = samplers[c["sampler"]]
                values.rotations(r.checked, f"animations[{i}].samplers[{c['sampler']}].output", s.output, s.interpolation == "CUBICSPLINE")
            channels.append(AnimationChannel(c["sampler"], target.get("node"), target["path"], dict(c.get("extras", {})), dict(c.get("extensions", {}))))
        asset.animations.append(Animation(a.get("name"), channels, samplers, dict(a.get("extras", {}))))


def _texref(d: dict | None) -> TextureRef | None:
    if not d:
        return None
    return TextureRef(
        index=int(d["index"]),
        tex_coord=int(d.get("texCoord", 0)),
        scale=d.get("scale", d.get("strength")),
        extras=dict(d.get("extras", {})),
        extensions=dict(d.get("extensions", {})),
    )


def _colmajor(m: np.ndarray) -> np.ndarray:
    return np.asarray(m, dtype=np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)


def _strip_fan_to_list(idx: np.ndarray, mode: int) -> np.ndarray:
    k = np.arange(len(idx) - 2)
    if mode == 5:  # strip: flip every other triangle to keep winding
        a = idx[k]
        b = np.where(k % 2 == 0, idx[k + 1], idx[k + 2])
        c = np.where(k % 2 == 0, idx[k + 2], idx[k + 1])
    else:
        a = np.full(len(k), idx[0])
        b = idx[k + 1]
        c = idx[k + 2]
    return np.stack([a, b, c], axis=1).reshape(-1).astype(np.uint32)
