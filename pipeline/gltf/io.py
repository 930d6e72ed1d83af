"""glTF 2.0 load/save into :class:`pipeline.gltf.asset.Asset`.

Why not trimesh: its loader drops skins and morph targets.  The GLB container and
accessors are parsed here with explicit bounds checks, so that a truncated or hostile
file gives one located :class:`~pipeline.errors.InputError` instead of a traceback or
a silently wrong mesh; the document is then checked against pygltflib's schema
classes, and saving serialises through pygltflib.

What is carried: the node tree, meshes (all vertex attributes, morph targets and
``extras.targetNames``), materials, textures, images, samplers, skins, animations,
cameras, and every ``extras`` / ``extensions`` object.  Quantised or normalised
attributes and sparse accessors are decoded to float arrays.  Files that need a
decoder we do not have (meshopt, Draco) are refused.  Top-level keys the model does
not know are listed in ``Asset.warnings`` (reported by ``inspect``), never dropped
silently.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.files import atomic_write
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
UNSUPPORTED_EXTENSIONS = {
    "EXT_meshopt_compression": "meshopt-compressed",
    "KHR_meshopt_compression": "meshopt-compressed",
    "KHR_draco_mesh_compression": "Draco-compressed",
}
KNOWN_TOP_LEVEL = {
    "asset", "scene", "scenes", "nodes", "meshes", "accessors", "bufferViews", "buffers",
    "materials", "textures", "images", "samplers", "skins", "animations", "cameras",
    "extensionsUsed", "extensionsRequired", "extras", "extensions",
}
GLB_MAGIC = b"glTF"


# ============================================================================ loading
class _Reader:
    def __init__(self, path: Path, doc: dict, bin_chunk: bytes | None):
        self.path = path
        self.doc = doc
        self.bin_chunk = bin_chunk
        self._buffers: dict[int, bytes] = {}

    def err(self, place: str, msg: str) -> InputError:
        return InputError(self.path, place, msg)

    def _resolve_uri(self, uri: str, place: str) -> bytes:
        if uri.startswith("data:"):
            try:
                head, payload = uri.split(",", 1)
                if ";base64" in head:
                    return base64.b64decode(payload, validate=False)
                from urllib.parse import unquote_to_bytes

                return unquote_to_bytes(payload)
            except Exception as e:  # noqa: BLE001 - any decode error is bad input
                raise self.err(place, f"bad data URI ({e})") from None
        from urllib.parse import unquote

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
            data = self._resolve_uri(b["uri"], place + ".uri")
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
        if "extensions" in v and any(k in UNSUPPORTED_EXTENSIONS for k in v["extensions"]):
            raise self.err(f"bufferViews[{vi}]", "meshopt-compressed data; decompress first (gltfpack -noq or gltf-transform copy)")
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
        return _build(path, doc, bin_chunk)
    except InputError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise InputError(path, "document", f"malformed glTF ({type(e).__name__}: {e})") from None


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


def _build(path: Path, doc: dict, bin_chunk: bytes | None) -> Asset:
    info = doc.get("asset")
    if not isinstance(info, dict) or not str(info.get("version", "")).startswith("2"):
        raise InputError(path, "asset.version", "not a glTF 2.0 file")
    used = set(doc.get("extensionsUsed", [])) | set(doc.get("extensionsRequired", []))
    for ext, what in UNSUPPORTED_EXTENSIONS.items():
        if ext in used:
            raise InputError(path, "extensionsUsed", f"{what} glTF ({ext}) is not supported; decompress it first (e.g. `gltf-transform copy` or `gltfpack -noq`)")
    _check_schema(path, doc)
    r = _Reader(path, doc, bin_chunk)
    asset = Asset(source_path=str(path))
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

    for s in doc.get("samplers", []):
        asset.samplers.append(Sampler(s.get("magFilter"), s.get("minFilter"), s.get("wrapS", 10497), s.get("wrapT", 10497), s.get("name"), dict(s.get("extras", {}))))
    for i, im in enumerate(doc.get("images", [])):
        place = f"images[{i}]"
        if im.get("bufferView") is not None:
            buf, off, length, _ = r.view_bytes(int(im["bufferView"]), place)
            blob = bytes(buf[off : off + length])
        elif im.get("uri"):
            blob = r._resolve_uri(im["uri"], place + ".uri")
        else:
            raise r.err(place, "image has neither uri nor bufferView")
        mime = im.get("mimeType") or ("image/jpeg" if blob[:2] == b"\xff\xd8" else "image/png")
        asset.images.append(Image(blob, mime, im.get("name"), None if str(im.get("uri", "")).startswith("data:") else im.get("uri"), dict(im.get("extras", {}))))
    for i, t in enumerate(doc.get("textures", [])):
        src = t.get("source")
        if src is not None and not 0 <= src < len(asset.images):
            raise r.err(f"textures[{i}].source", f"image {src} out of range")
        asset.textures.append(Texture(src, t.get("sampler"), t.get("name"), dict(t.get("extras", {})), dict(t.get("extensions", {}))))
    for i, m in enumerate(doc.get("materials", [])):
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

    for mi, m in enumerate(doc.get("meshes", [])):
        prims = []
        for pi, p in enumerate(m.get("primitives", [])):
            place = f"meshes[{mi}].primitives[{pi}]"
            if any(k in UNSUPPORTED_EXTENSIONS for k in p.get("extensions", {})):
                raise r.err(place, "Draco-compressed primitive is not supported; decompress it first")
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
            prims.append(Primitive(attrs, idx, mode, mat, targets, dict(p.get("extras", {})), dict(p.get("extensions", {}))))
        extras = dict(m.get("extras", {}) or {})
        names = extras.pop("targetNames", None)
        asset.meshes.append(Mesh(m.get("name"), prims, m.get("weights"), list(names) if names else None, extras, dict(m.get("extensions", {}))))

    for i, n in enumerate(doc.get("nodes", [])):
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
            if not 0 <= c < len(doc.get("nodes", [])):
                raise r.err(f"nodes[{i}].children", f"node {c} out of range")
        asset.nodes.append(node)

    for i, s in enumerate(doc.get("skins", [])):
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

    for i, a in enumerate(doc.get("animations", [])):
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
    return asset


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


# ============================================================================= saving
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
        ctype = {np.dtype(v): k for k, v in COMPONENT_DTYPES.items()}[arr.dtype]
        vi = self.view(arr.astype(arr.dtype.newbyteorder("<")).tobytes(), target)
        a = {"bufferView": vi, "componentType": ctype, "count": int(len(arr)), "type": kind}
        if minmax and len(arr):
            a["min"] = [float(x) for x in arr.min(axis=0)]
            a["max"] = [float(x) for x in arr.max(axis=0)]
        self.accessors.append(a)
        return len(self.accessors) - 1


def _clean(d: dict) -> dict:
    return {k: v for k, v in d.items() if v is not None and v != {} and v != []}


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


def to_document(asset: Asset) -> tuple[dict, bytes]:
    """Serialise to a glTF JSON dict and one binary buffer (deterministic)."""
    w = _Writer()
    doc: dict[str, Any] = {"asset": dict(asset.asset_info)}
    doc["asset"].setdefault("version", "2.0")
    doc["asset"]["generator"] = "avatar-pipeline"
    if asset.scenes:
        doc["scenes"] = asset.scenes
        doc["scene"] = asset.scene if asset.scene is not None else 0
    nodes = []
    for n in asset.nodes:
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
        nodes.append(_clean(d))
    meshes = []
    for m in asset.meshes:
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
        meshes.append(_clean({"name": m.name, "primitives": prims, "weights": m.weights, "extras": extras, "extensions": m.extensions}))
    doc["nodes"] = nodes
    doc["meshes"] = meshes
    mats = []
    for m in asset.materials:
        pbr = _clean(
            {
                "baseColorFactor": [float(x) for x in m.base_color_factor] if tuple(m.base_color_factor) != (1, 1, 1, 1) else None,
                "baseColorTexture": _texref_json(m.base_color_texture),
                "metallicFactor": float(m.metallic_factor) if m.metallic_factor != 1.0 else None,
                "roughnessFactor": float(m.roughness_factor) if m.roughness_factor != 1.0 else None,
                "metallicRoughnessTexture": _texref_json(m.metallic_roughness_texture),
            }
        )
        mats.append(
            _clean(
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
        )
    doc["materials"] = mats
    doc["textures"] = [_clean({"source": t.source, "sampler": t.sampler, "name": t.name, "extras": t.extras, "extensions": t.extensions}) for t in asset.textures]
    doc["images"] = [_clean({"bufferView": w.view(im.data), "mimeType": im.mime_type, "name": im.name, "extras": im.extras}) for im in asset.images]
    doc["samplers"] = [
        _clean({"magFilter": s.mag_filter, "minFilter": s.min_filter, "wrapS": s.wrap_s if s.wrap_s != 10497 else None, "wrapT": s.wrap_t if s.wrap_t != 10497 else None, "name": s.name, "extras": s.extras})
        for s in asset.samplers
    ]
    doc["skins"] = [
        _clean(
            {
                "joints": s.joints,
                "inverseBindMatrices": w.accessor(np.asarray(s.inverse_bind_matrices, dtype=np.float64).transpose(0, 2, 1).reshape(-1, 16).astype(np.float32), "MAT4"),
                "skeleton": s.skeleton,
                "name": s.name,
                "extras": s.extras,
                "extensions": s.extensions,
            }
        )
        for s in asset.skins
    ]
    anims = []
    for a in asset.animations:
        samplers = []
        for s in a.samplers:
            out = s.output if s.output.ndim == 2 else s.output[:, None]
            kind = {1: "SCALAR", 3: "VEC3", 4: "VEC4"}.get(out.shape[1], "SCALAR")
            if kind == "SCALAR":
                out = out.reshape(-1, 1)
            samplers.append({"input": w.accessor(s.input.astype(np.float32), "SCALAR", minmax=True), "output": w.accessor(out.astype(np.float32), kind), "interpolation": s.interpolation})
        chans = [_clean({"sampler": c.sampler, "target": _clean({"node": c.node, "path": c.path}), "extras": c.extras, "extensions": c.extensions}) for c in a.channels]
        anims.append(_clean({"name": a.name, "channels": chans, "samplers": samplers, "extras": a.extras}))
    doc["animations"] = anims
    doc["cameras"] = asset.cameras
    doc["accessors"] = w.accessors
    doc["bufferViews"] = w.views
    if w.blob:
        while len(w.blob) % 4:
            w.blob.append(0)
        doc["buffers"] = [{"byteLength": len(w.blob)}]
    doc["extensionsUsed"] = sorted(set(asset.extensions_used))
    doc["extensionsRequired"] = sorted(set(asset.extensions_required))
    doc["extras"] = asset.extras
    doc["extensions"] = asset.extensions
    return _clean(doc), bytes(w.blob)


def _attr_order(name: str):
    order = ["POSITION", "NORMAL", "TANGENT", "TEXCOORD_0", "TEXCOORD_1", "COLOR_0", "JOINTS_0", "WEIGHTS_0"]
    return (order.index(name) if name in order else len(order), name)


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
