"""Decode a glTF 2.0 document (JSON dict + GLB binary chunk) into an :class:`Asset`.

Accessors are read with explicit bounds checks, so a truncated or hostile file gives one
located :class:`~pipeline.errors.InputError` instead of a traceback or a silently wrong
mesh.  Quantised or normalised attributes and sparse accessors are decoded to float
arrays; extensions are handled as :mod:`pipeline.gltf.extensions` declares (refused
codecs are errors naming the place).  Each ``_read_*`` stage reads one top-level array,
in dependency order (images before textures before materials before meshes).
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

COMPONENT_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
NUM_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
KNOWN_TOP_LEVEL = {
    "asset", "scene", "scenes", "nodes", "meshes", "accessors", "bufferViews", "buffers",
    "materials", "textures", "images", "samplers", "skins", "animations", "cameras",
    "extensionsUsed", "extensionsRequired", "extras", "extensions",
}


# ---------------------------------------------------------------- accessors
class _Reader:
    def __init__(self, path: Path, doc: dict, bin_chunk: bytes | None):
        self.path = path
        self.doc = doc
        self.bin_chunk = bin_chunk
        self._buffers: dict[int, bytes] = {}

    def err(self, place: str, msg: str) -> InputError:
        return InputError(self.path, place, msg)

    def resolve_uri(self, uri: str, place: str) -> bytes:
        if uri.startswith("data:"):
            try:
                head, payload = uri.split(",", 1)
                if ";base64" in head:
                    return base64.b64decode(payload, validate=False)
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
        bufs = self.doc.get("buffers", [])
        if not 0 <= i < len(bufs):
            raise self.err(f"buffers[{i}]", "buffer index out of range")
        b = bufs[i]
        place = f"buffers[{i}]"
        if "uri" not in b or b["uri"] is None:
            if i != 0 or self.bin_chunk is None:
                raise self.err(place, "buffer has no uri and the file has no GLB binary chunk")
            data = self.bin_chunk
        else:
            data = self.resolve_uri(b["uri"], place + ".uri")
        n = int(b.get("byteLength", len(data)))
        if len(data) < n:
            raise self.err(place, f"buffer holds {len(data)} bytes but byteLength says {n} (truncated file?)")
        self._buffers[i] = data
        return data

    def view_bytes(self, vi: int, place: str) -> tuple[bytes, int, int, int | None]:
        views = self.doc.get("bufferViews", [])
        if not 0 <= vi < len(views):
            raise self.err(place, f"bufferView {vi} out of range")
        v = views[vi]
        bad = extensions.refused(v.get("extensions", {}))
        if bad:
            raise self.err(f"bufferViews[{vi}]", f"{bad[1]} data; decompress first (gltfpack -noq or gltf-transform copy)")
        buf = self.buffer(int(v["buffer"]))
        off = int(v.get("byteOffset", 0))
        length = int(v["byteLength"])
        if off < 0 or length < 0 or off + length > len(buf):
            raise self.err(f"bufferViews[{vi}]", f"reads bytes {off}..{off + length} past the end of buffer {v['buffer']} ({len(buf)} bytes)")
        return buf, off, length, v.get("byteStride")

    def accessor(self, ai: int, place: str) -> np.ndarray:
        accs = self.doc.get("accessors", [])
        if not isinstance(ai, int) or not 0 <= ai < len(accs):
            raise self.err(place, f"accessor {ai} out of range")
        a = accs[ai]
        aplace = f"accessors[{ai}]"
        try:
            dtype = np.dtype(COMPONENT_DTYPES[a["componentType"]]).newbyteorder("<")
            ncomp = NUM_COMPONENTS[a["type"]]
            count = int(a["count"])
        except KeyError as e:
            raise self.err(aplace, f"missing or invalid {e}") from None
        if count < 0:
            raise self.err(aplace, "negative count")
        if "bufferView" in a and a["bufferView"] is not None:
            buf, off, length, stride = self.view_bytes(int(a["bufferView"]), aplace)
            aoff = int(a.get("byteOffset", 0))
            elem = dtype.itemsize * ncomp
            stride = int(stride) if stride else elem
            need = aoff + (count - 1) * stride + elem if count else 0
            if need > length:
                raise self.err(aplace, f"reads {need} bytes but its bufferView holds {length}")
            if stride == elem:
                out = np.frombuffer(buf, dtype=dtype, count=count * ncomp, offset=off + aoff).reshape(count, ncomp)
            else:
                out = np.lib.stride_tricks.as_strided(
                    np.frombuffer(buf, dtype=np.uint8, count=need - aoff, offset=off + aoff),
                    shape=(count, elem),
                    strides=(stride, 1),
                )
                out = np.ascontiguousarray(out).view(dtype).reshape(count, ncomp)
            out = out.copy()
        else:
            out = np.zeros((count, ncomp), dtype=dtype)
        sp = a.get("sparse")
        if sp:
            scount = int(sp["count"])
            ii = sp["indices"]
            vv = sp["values"]
            idt = np.dtype(COMPONENT_DTYPES[ii["componentType"]]).newbyteorder("<")
            buf, off, length, _ = self.view_bytes(int(ii["bufferView"]), aplace + ".sparse.indices")
            ioff = int(ii.get("byteOffset", 0))
            if ioff + scount * idt.itemsize > length:
                raise self.err(aplace + ".sparse.indices", "reads past its bufferView")
            idx = np.frombuffer(buf, dtype=idt, count=scount, offset=off + ioff).astype(np.int64)
            buf, off, length, _ = self.view_bytes(int(vv["bufferView"]), aplace + ".sparse.values")
            voff = int(vv.get("byteOffset", 0))
            if voff + scount * ncomp * dtype.itemsize > length:
                raise self.err(aplace + ".sparse.values", "reads past its bufferView")
            vals = np.frombuffer(buf, dtype=dtype, count=scount * ncomp, offset=off + voff).reshape(scount, ncomp)
            if scount and (idx.min() < 0 or idx.max() >= count):
                raise self.err(aplace + ".sparse.indices", "index out of range")
            out[idx] = vals
        if a.get("normalized"):
            out = _denormalise(out)
        return out


def _denormalise(a: np.ndarray) -> np.ndarray:
    info = np.iinfo(a.dtype)
    f = a.astype(np.float32)
    if info.min < 0:
        return np.maximum(f / info.max, -1.0).astype(np.float32)
    return (f / info.max).astype(np.float32)


# ------------------------------------------------------------------ document
def build_asset(path: Path, doc: dict, bin_chunk: bytes | None) -> Asset:
    """The :class:`Asset` of a parsed document; ``path`` names the file in errors and resolves URIs."""
    info = doc.get("asset")
    if not isinstance(info, dict) or not str(info.get("version", "")).startswith("2"):
        raise InputError(path, "asset.version", "not a glTF 2.0 file")
    bad = extensions.refused(list(doc.get("extensionsUsed", [])) + list(doc.get("extensionsRequired", [])))
    if bad:
        raise InputError(path, "extensionsUsed", f"{bad[1]} glTF ({bad[0]}) is not supported; decompress it first (e.g. `gltf-transform copy` or `gltfpack -noq`)")
    _check_schema(path, doc)
    r = _Reader(path, doc, bin_chunk)
    asset = Asset(source_path=str(path))
    _read_document(asset, doc, info)
    _read_textures(r, asset)
    _read_materials(r, asset)
    asset.meshes = [_read_mesh(r, asset, mi, m) for mi, m in enumerate(doc.get("meshes", []))]
    _read_nodes(r, asset)
    _read_skins(r, asset)
    _read_animations(r, asset)
    return asset


def _check_schema(path: Path, doc: dict) -> None:
    """Let pygltflib's schema classes parse the document, for structure errors."""
    import warnings

    import pygltflib

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pygltflib.GLTF2.from_dict(doc)
    except Exception as e:  # noqa: BLE001 - report whatever the schema layer rejects
        raise InputError(path, "document", f"not a valid glTF 2.0 document ({type(e).__name__}: {e})") from None


def _read_document(asset: Asset, doc: dict, info: dict) -> None:
    """Document-level fields; unknown top-level keys become warnings, never silent drops."""
    asset.asset_info = dict(info)
    asset.extras = dict(doc.get("extras", {}) or {})
    asset.extensions = dict(doc.get("extensions", {}) or {})
    asset.extensions_used = list(doc.get("extensionsUsed", []))
    asset.extensions_required = list(doc.get("extensionsRequired", []))
    for k in doc:
        if k not in KNOWN_TOP_LEVEL:
            asset.warnings.append(f"top-level key {k!r} is not glTF 2.0 and is not carried")
    asset.scenes = [dict(s) for s in doc.get("scenes", [])]
    asset.scene = doc.get("scene", 0 if asset.scenes else None)
    asset.cameras = [dict(c) for c in doc.get("cameras", [])]


def _read_textures(r: _Reader, asset: Asset) -> None:
    """Samplers, images (kept encoded: saving must be lossless) and textures."""
    doc = r.doc
    for s in doc.get("samplers", []):
        asset.samplers.append(Sampler(s.get("magFilter"), s.get("minFilter"), s.get("wrapS", 10497), s.get("wrapT", 10497), s.get("name"), dict(s.get("extras", {}))))
    for i, im in enumerate(doc.get("images", [])):
        place = f"images[{i}]"
        if im.get("bufferView") is not None:
            buf, off, length, _ = r.view_bytes(int(im["bufferView"]), place)
            blob = bytes(buf[off : off + length])
        elif im.get("uri"):
            blob = r.resolve_uri(im["uri"], place + ".uri")
        else:
            raise r.err(place, "image has neither uri nor bufferView")
        mime = im.get("mimeType") or ("image/jpeg" if blob[:2] == b"\xff\xd8" else "image/png")
        asset.images.append(Image(blob, mime, im.get("name"), None if str(im.get("uri", "")).startswith("data:") else im.get("uri"), dict(im.get("extras", {}))))
    for i, t in enumerate(doc.get("textures", [])):
        src = t.get("source")
        if src is not None and not 0 <= src < len(asset.images):
            raise r.err(f"textures[{i}].source", f"image {src} out of range")
        asset.textures.append(Texture(src, t.get("sampler"), t.get("name"), dict(t.get("extras", {})), dict(t.get("extensions", {}))))


def _read_materials(r: _Reader, asset: Asset) -> None:
    """Materials with their texture references checked against the texture list."""
    for i, m in enumerate(r.doc.get("materials", [])):
        pbr = m.get("pbrMetallicRoughness", {}) or {}
        mat = Material(
            name=m.get("name"),
            base_color_factor=tuple(pbr.get("baseColorFactor", (1, 1, 1, 1))),
            base_color_texture=_texref(pbr.get("baseColorTexture")),
            metallic_factor=float(pbr.get("metallicFactor", 1.0)),
            roughness_factor=float(pbr.get("roughnessFactor", 1.0)),
            metallic_roughness_texture=_texref(pbr.get("metallicRoughnessTexture")),
            normal_texture=_texref(m.get("normalTexture")),
            occlusion_texture=_texref(m.get("occlusionTexture")),
            emissive_texture=_texref(m.get("emissiveTexture")),
            emissive_factor=tuple(m.get("emissiveFactor", (0, 0, 0))),
            alpha_mode=m.get("alphaMode", "OPAQUE"),
            alpha_cutoff=float(m.get("alphaCutoff", 0.5)),
            double_sided=bool(m.get("doubleSided", False)),
            extras=dict(m.get("extras", {})),
            extensions=dict(m.get("extensions", {})),
        )
        for slot, ref in mat.texture_refs().items():
            if not 0 <= ref.index < len(asset.textures):
                raise r.err(f"materials[{i}].{slot}.index", f"texture {ref.index} out of range")
        asset.materials.append(mat)


def _read_mesh(r: _Reader, asset: Asset, mi: int, m: dict) -> Mesh:
    prims = [_read_primitive(r, asset, f"meshes[{mi}].primitives[{pi}]", p) for pi, p in enumerate(m.get("primitives", []))]
    extras = dict(m.get("extras", {}) or {})
    names = extras.pop("targetNames", None)
    return Mesh(m.get("name"), prims, m.get("weights"), list(names) if names else None, extras, dict(m.get("extensions", {})))


def _read_attributes(r: _Reader, place: str, p: dict) -> dict[str, np.ndarray]:
    """Vertex attributes as float32 (JOINTS_* as uint16, COLOR_* as RGBA), all the same length."""
    attrs = {}
    for name, ai in p.get("attributes", {}).items():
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
    pos = attrs["POSITION"]
    if not np.isfinite(pos).all():
        bad = int(np.argwhere(~np.isfinite(pos).all(axis=1))[0, 0])
        raise r.err(f"{place}.attributes.POSITION", f"vertex {bad} has a NaN or infinite coordinate")
    n = len(pos)
    for name, arr in attrs.items():
        if len(arr) != n:
            raise r.err(f"{place}.attributes.{name}", f"has {len(arr)} elements but POSITION has {n}")
    return attrs


def _read_primitive(r: _Reader, asset: Asset, place: str, p: dict) -> Primitive:
    """One primitive; strips and fans become triangle lists so kernels see one topology."""
    bad = extensions.refused(p.get("extensions", {}))
    if bad:
        raise r.err(place, f"{bad[1]} primitive is not supported; decompress it first")
    attrs = _read_attributes(r, place, p)
    n = len(attrs["POSITION"])
    idx = None
    if p.get("indices") is not None:
        idx = r.accessor(p["indices"], f"{place}.indices").reshape(-1).astype(np.uint32)
        if len(idx) and int(idx.max()) >= n:
            raise r.err(f"{place}.indices", f"index {int(idx.max())} out of range for {n} vertices")
    mode = int(p.get("mode", 4))
    if mode in (5, 6):
        idx = _strip_fan_to_list(idx if idx is not None else np.arange(n, dtype=np.uint32), mode)
        mode = 4
    targets = []
    for ti, t in enumerate(p.get("targets", []) or []):
        tgt = {k: r.accessor(ai, f"{place}.targets[{ti}].{k}").astype(np.float32) for k, ai in t.items()}
        for k, arr in tgt.items():
            if len(arr) != n:
                raise r.err(f"{place}.targets[{ti}].{k}", f"has {len(arr)} elements but POSITION has {n}")
        targets.append(tgt)
    mat = p.get("material")
    if mat is not None and not 0 <= mat < len(asset.materials):
        raise r.err(f"{place}.material", f"material {mat} out of range")
    return Primitive(attrs, idx, mode, mat, targets, dict(p.get("extras", {})), dict(p.get("extensions", {})))


def _read_nodes(r: _Reader, asset: Asset) -> None:
    nodes = r.doc.get("nodes", [])
    for i, n in enumerate(nodes):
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
        if node.mesh is not None and not 0 <= node.mesh < len(asset.meshes):
            raise r.err(f"nodes[{i}].mesh", f"mesh {node.mesh} out of range")
        for c in node.children:
            if not 0 <= c < len(nodes):
                raise r.err(f"nodes[{i}].children", f"node {c} out of range")
        asset.nodes.append(node)


def _read_skins(r: _Reader, asset: Asset) -> None:
    """Skins with row-major inverse bind matrices (identity where the file has none)."""
    for i, s in enumerate(r.doc.get("skins", [])):
        joints = list(s["joints"])
        for j in joints:
            if not 0 <= j < len(asset.nodes):
                raise r.err(f"skins[{i}].joints", f"node {j} out of range")
        if s.get("inverseBindMatrices") is not None:
            ibm = _colmajor(r.accessor(s["inverseBindMatrices"], f"skins[{i}].inverseBindMatrices"))
            if len(ibm) < len(joints):
                raise r.err(f"skins[{i}].inverseBindMatrices", f"{len(ibm)} matrices for {len(joints)} joints")
        else:
            ibm = np.tile(np.eye(4), (len(joints), 1, 1))
        asset.skins.append(Skin(joints, ibm[: len(joints)], s.get("skeleton"), s.get("name"), dict(s.get("extras", {})), dict(s.get("extensions", {}))))


def _read_animations(r: _Reader, asset: Asset) -> None:
    for i, a in enumerate(r.doc.get("animations", [])):
        samplers = [
            AnimationSampler(
                r.accessor(s["input"], f"animations[{i}].samplers[{k}].input").reshape(-1).astype(np.float32),
                r.accessor(s["output"], f"animations[{i}].samplers[{k}].output").astype(np.float32),
                s.get("interpolation", "LINEAR"),
            )
            for k, s in enumerate(a.get("samplers", []))
        ]
        channels = [
            AnimationChannel(int(c["sampler"]), c.get("target", {}).get("node"), c["target"]["path"], dict(c.get("extras", {})), dict(c.get("extensions", {})))
            for c in a.get("channels", [])
        ]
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
