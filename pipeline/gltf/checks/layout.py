"""Data layout checks: buffers, buffer views, accessors and the formats each use allows.

These run before any byte is read, so every size the reader will allocate or slice is
known to fit the bytes that exist: an accessor fits its buffer view with its stride and
alignment, a view fits its buffer, a buffer fits the GLB chunk, and an accessor without
data (zeros) is no longer than the longest accessor with data.
"""

from __future__ import annotations

import re

from pipeline.gltf.checks.doc import Doc
from pipeline.gltf.checks.schema import check_kind, index
from pipeline.gltf.extensions import ext_meshopt_compression, khr_draco_mesh_compression

F, B, UB, S, US, UI = 5126, 5120, 5121, 5122, 5123, 5125
COMPONENT_SIZE = {B: 1, UB: 1, S: 2, US: 2, UI: 4, F: 4}
NUM_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
COMPONENT_NAMES = {B: "BYTE", UB: "UNSIGNED_BYTE", S: "SHORT", US: "UNSIGNED_SHORT", UI: "UNSIGNED_INT", F: "FLOAT"}
_NORM = ((UB, True), (US, True))
_SNORM = tuple((c, True) for c in (B, UB, S, US))


def formats(types, pairs) -> set:
    return {(t, c, n) for t in types for c, n in pairs}


# formats a use allows, as (type, componentType, normalized), after the validator
ATTRIBUTE_FORMATS = {
    "POSITION": formats(["VEC3"], [(F, False)]),
    "NORMAL": formats(["VEC3"], [(F, False)]),
    "TANGENT": formats(["VEC4"], [(F, False)]),
    "TEXCOORD": formats(["VEC2"], [(F, False), *_NORM]),
    "COLOR": formats(["VEC3", "VEC4"], [(F, False), *_NORM]),
    "JOINTS": formats(["VEC4"], [(UB, False), (US, False)]),
    "WEIGHTS": formats(["VEC4"], [(F, False), *_NORM]),
}
QUANTIZED_ATTRIBUTE_FORMATS = {  # added by KHR_mesh_quantization
    "POSITION": formats(["VEC3"], [(c, n) for c in (B, UB, S, US) for n in (False, True)]),
    "NORMAL": formats(["VEC3"], [(B, True), (S, True)]),
    "TANGENT": formats(["VEC4"], [(B, True), (S, True)]),
    "TEXCOORD": formats(["VEC2"], [(B, False), (B, True), (UB, False), (S, False), (S, True), (US, False)]),
}
MORPH_FORMATS = {
    "POSITION": formats(["VEC3"], [(F, False)]),
    "NORMAL": formats(["VEC3"], [(F, False)]),
    "TANGENT": formats(["VEC3"], [(F, False)]),
    "TEXCOORD": formats(["VEC2"], [(F, False), *_SNORM]),
    "COLOR": formats(["VEC3", "VEC4"], [(F, False), *_SNORM]),
}
QUANTIZED_MORPH_FORMATS = {
    "POSITION": formats(["VEC3"], [(c, n) for c in (B, S) for n in (False, True)]),
    "NORMAL": formats(["VEC3"], [(B, True), (S, True)]),
    "TANGENT": formats(["VEC3"], [(B, True), (S, True)]),
    "TEXCOORD": formats(["VEC2"], [(B, False), (S, False)]),
}
INDEX_FORMATS = formats(["SCALAR"], [(UB, False), (US, False), (UI, False)])
IBM_FORMATS = formats(["MAT4"], [(F, False)])
# decoded bytes per compressed byte a meshopt view may claim: the codec's best case (runs of
# zeros) is below 64:1; a larger claim would let a tiny file allocate gigabytes
MESHOPT_MAX_RATIO = 1024
SEMANTIC = re.compile(r"^(POSITION|NORMAL|TANGENT|(TEXCOORD|COLOR|JOINTS|WEIGHTS)_(0|[1-9][0-9]*)|_.+)$")


def check(d: Doc) -> None:
    """Buffers, views, accessors, then every accessor against the uses the file makes of it."""
    for i, b in enumerate(d.array("buffers")):
        _buffer(d, i, b)
    for i, v in enumerate(d.array("bufferViews")):
        _compressed_view(d, i, v)
        end = v.get("byteOffset", 0) + v["byteLength"]
        size = d.array("buffers")[v["buffer"]]["byteLength"]
        if end > size:
            raise d.err(f"bufferViews[{i}]", "BUFFER_VIEW_TOO_LONG", f"bytes {v.get('byteOffset', 0)}..{end} do not fit buffer {v['buffer']} of {size} bytes")
        if v.get("byteStride", 0) > v["byteLength"]:
            raise d.err(f"bufferViews[{i}].byteStride", "BUFFER_VIEW_TOO_BIG_BYTE_STRIDE", f"byteStride {v['byteStride']} is greater than byteLength {v['byteLength']}")
    backed = [a["count"] for a in d.array("accessors") if "bufferView" in a]
    draco = _draco_accessors(d)
    for i, a in enumerate(d.array("accessors")):
        _accessor(d, i, a, None if i in draco else max(backed, default=0))
    quantized = "KHR_mesh_quantization" in d.doc.get("extensionsUsed", [])
    vertex_views: dict[int, set[int]] = {}
    for mi, m in enumerate(d.array("meshes")):
        if not m["primitives"]:
            raise d.err(f"meshes[{mi}].primitives", "EMPTY_ENTITY", "a mesh must have at least one primitive")
        for pi, p in enumerate(m["primitives"]):
            check_kind(d, p, "dict", f"meshes[{mi}].primitives[{pi}]")
            _primitive(d, f"meshes[{mi}].primitives[{pi}]", p, quantized, vertex_views)
    for vi, users in vertex_views.items():
        if len(users) > 1 and "byteStride" not in d.array("bufferViews")[vi]:
            raise d.err(f"bufferViews[{vi}]", "MESH_PRIMITIVE_ACCESSOR_WITHOUT_BYTESTRIDE", "byteStride must be defined when two or more vertex accessors use the same buffer view")
    for i, s in enumerate(d.array("skins")):
        if s.get("inverseBindMatrices") is not None:
            a = use(d, s["inverseBindMatrices"], IBM_FORMATS, f"skins[{i}].inverseBindMatrices", "SKIN_IBM_INVALID_FORMAT", "SKIN_IBM_ACCESSOR_WITH_BYTESTRIDE")
            if a["count"] < len(s["joints"]):
                raise d.err(f"skins[{i}].inverseBindMatrices", "INVALID_IBM_ACCESSOR_COUNT", f"{a['count']} matrices for {len(s['joints'])} joints")
    for i, im in enumerate(d.array("images")):
        _image(d, i, im)
    _usages(d)


def _buffer(d: Doc, i: int, b: dict) -> None:
    if b.get("uri") is not None or _fallback(b):
        return
    if i != 0 or d.bin_length is None:
        raise d.err(f"buffers[{i}]", "BUFFER_MISSING_GLB_DATA", "buffer has no uri and refers to no GLB binary chunk")
    if d.bin_length < b["byteLength"]:
        raise d.err(f"buffers[{i}]", "BUFFER_BYTE_LENGTH_MISMATCH", f"the binary chunk holds {d.bin_length} bytes but byteLength is {b['byteLength']} (truncated?)")
    if d.bin_length > b["byteLength"] + 3:
        d.warnings.append(f"buffers[{i}]: the binary chunk is {d.bin_length - b['byteLength']} bytes longer than byteLength")


def _compressed_view(d: Doc, i: int, v: dict) -> None:
    """A meshopt view: its compressed range fits its buffer, it decodes to the view's length,
    and only compressed views may point into a fallback buffer (which holds no data)."""
    place = f"bufferViews[{i}]"
    ext = ext_meshopt_compression.compression(v)
    if ext is None:
        if _fallback(d.array("buffers")[v["buffer"]]):
            raise d.err(place, "AVATAR_MESHOPT_FALLBACK_READ", f"buffer {v['buffer']} is a meshopt fallback with no data, and this view is not compressed")
        return
    check_kind(d, ext, "dict", place + ".extensions")
    for key, kind in (("buffer", "uint"), ("byteOffset", "uint"), ("byteLength", "pos"), ("byteStride", "pos"), ("count", "pos"), ("mode", ("enum", ext_meshopt_compression.MODES)), ("filter", ("enum", ext_meshopt_compression.FILTERS))):
        if key in ext:
            check_kind(d, ext[key], kind, f"{place}.extensions.{key}")
        elif key not in ("byteOffset", "filter"):
            raise d.err(place + ".extensions", "UNDEFINED_PROPERTY", f"property {key!r} must be defined")
    index(d, ext["buffer"], "buffers", place + ".extensions.buffer")
    if ext.get("byteOffset", 0) + ext["byteLength"] > d.array("buffers")[ext["buffer"]]["byteLength"]:
        raise d.err(place + ".extensions", "BUFFER_VIEW_TOO_LONG", f"compressed bytes do not fit buffer {ext['buffer']}")
    if ext["count"] * ext["byteStride"] != v["byteLength"]:
        raise d.err(place + ".extensions", "AVATAR_MESHOPT_LENGTH_MISMATCH", f"count x byteStride = {ext['count'] * ext['byteStride']} but the view's byteLength is {v['byteLength']}")
    if ext["count"] * ext["byteStride"] > MESHOPT_MAX_RATIO * ext["byteLength"] + 65536:
        raise d.err(place + ".extensions", "AVATAR_MESHOPT_TOO_LARGE", f"{ext['byteLength']} compressed bytes claim to decode to {ext['count'] * ext['byteStride']}")
    strides = {"ATTRIBUTES": set(range(4, 257, 4))}.get(ext["mode"], {2, 4})
    if ext["byteStride"] not in strides or (ext["mode"] == "TRIANGLES" and ext["count"] % 3):
        raise d.err(place + ".extensions", "AVATAR_MESHOPT_INVALID", f"byteStride {ext['byteStride']} / count {ext['count']} invalid for mode {ext['mode']}")


def _fallback(b: dict) -> bool:
    """A meshopt fallback buffer: declared, usually without data, read only through decoding."""
    ext = ext_meshopt_compression.compression(b)
    return isinstance(ext, dict) and bool(ext.get("fallback"))


def _draco_accessors(d: Doc) -> set[int]:
    """Accessors a Draco stream fills (no bufferView; their length is checked against the decoded stream)."""
    out = set()
    for mi, m in enumerate(d.array("meshes")):
        for pi, p in enumerate(m["primitives"]):
            ext = p.get("extensions", {}).get(khr_draco_mesh_compression.NAME) if isinstance(p, dict) else None
            if ext is None:
                continue
            place = f"meshes[{mi}].primitives[{pi}].extensions.{khr_draco_mesh_compression.NAME}"
            check_kind(d, ext, "dict", place)
            for key in ("bufferView", "attributes"):
                if key not in ext:
                    raise d.err(place, "UNDEFINED_PROPERTY", f"property {key!r} must be defined")
            index(d, ext["bufferView"], "bufferViews", place + ".bufferView")
            check_kind(d, ext["attributes"], "dict", place + ".attributes")
            for sem, uid in ext["attributes"].items():
                check_kind(d, uid, "uint", f"{place}.attributes.{sem}")
                if sem not in (p.get("attributes") or {}):
                    raise d.err(f"{place}.attributes.{sem}", "AVATAR_DRACO_INVALID", f"the primitive has no {sem} attribute")
                out.add(p["attributes"][sem])
            if p.get("indices") is not None:
                out.add(p["indices"])
    return out


def _accessor(d: Doc, i: int, a: dict, longest_backed: int | None) -> None:
    """Declared sizes fit the bytes that exist (no allocation may depend on a lie); Draco accessors pass ``None``."""
    place = f"accessors[{i}]"
    ctype, kind, count = a["componentType"], a["type"], a["count"]
    size, ncomp = COMPONENT_SIZE[ctype], NUM_COMPONENTS[kind]
    if a.get("normalized") and ctype not in (B, UB, S, US):
        raise d.err(place, "ACCESSOR_NORMALIZED_INVALID", "only (u)byte and (u)short accessors can be normalized")
    if kind in ("MAT2", "MAT3") and (size == 1 or (kind == "MAT3" and size == 2)):
        raise d.err(place, "AVATAR_UNSUPPORTED_ACCESSOR", f"{kind} of {size}-byte components (padded columns) is not supported")
    for key in ("min", "max"):
        if key in a and len(a[key]) != ncomp:
            raise d.err(f"{place}.{key}", "ARRAY_LENGTH_NOT_IN_LIST", f"{len(a[key])} values for a {kind} accessor")
        if key in a and ctype != F:
            _integer_bounds(d, f"{place}.{key}", a[key], ctype)
    if "bufferView" in a:
        _fits(d, place, a["bufferView"], a.get("byteOffset", 0), count, size, size * ncomp)
    else:
        if "byteOffset" in a:
            raise d.err(f"{place}.byteOffset", "UNSATISFIED_DEPENDENCY", "byteOffset needs a bufferView")
        if longest_backed is not None and count > max(longest_backed, a.get("sparse", {}).get("count", 0) if isinstance(a.get("sparse"), dict) else 0):
            raise d.err(f"{place}.count", "AVATAR_ACCESSOR_COUNT_UNBACKED", f"count {count} with no bufferView is longer than any accessor with data ({longest_backed})")
    if "sparse" in a:
        _sparse(d, place + ".sparse", a["sparse"], count, size, size * ncomp)


def _integer_bounds(d: Doc, place: str, values: list, ctype: int) -> None:
    """An integer accessor's min or max holds integers its component type can store.

    The validator reads them as such (``getGlIntList``) before comparing them with the data,
    so ``0.5`` is ARRAY_TYPE_MISMATCH and ``-1`` on an unsigned type INVALID_GL_VALUE, never
    a min/max mismatch; ``2.0`` is the integer 2.
    """
    bits = 8 * COMPONENT_SIZE[ctype]
    low, high = (0, 2**bits - 1) if ctype in (UB, US, UI) else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
    for k, v in enumerate(values):
        if v != int(v):
            raise d.err(f"{place}[{k}]", "ARRAY_TYPE_MISMATCH", f"{v} is not an integer")
        if not low <= v <= high:
            raise d.err(f"{place}[{k}]", "INVALID_GL_VALUE", f"{v} does not fit {COMPONENT_NAMES[ctype]}")


def _fits(d: Doc, place: str, vi: int, offset: int, count: int, size: int, elem: int) -> None:
    """``count`` elements of ``elem`` bytes from ``offset`` fit buffer view ``vi``, aligned."""
    view = d.array("bufferViews")[vi]
    if offset % size:
        raise d.err(place, "ACCESSOR_OFFSET_ALIGNMENT", f"offset {offset} is not a multiple of the component size {size}")
    if (view.get("byteOffset", 0) + offset) % size:
        raise d.err(place, "ACCESSOR_TOTAL_OFFSET_ALIGNMENT", f"total byteOffset {view.get('byteOffset', 0) + offset} is not a multiple of {size}")
    stride = view.get("byteStride", elem)
    if stride < elem:
        raise d.err(place, "ACCESSOR_SMALL_BYTESTRIDE", f"bufferView {vi} byteStride {stride} is less than the element length {elem}")
    need = offset + stride * (count - 1) + elem
    if need > view["byteLength"]:
        raise d.err(place, "ACCESSOR_TOO_LONG", f"reads {need} bytes from bufferView {vi} of {view['byteLength']}")


def _sparse(d: Doc, place: str, sp: dict, count: int, size: int, elem: int) -> None:
    """Sparse indices and values fit their views; indices are unsigned and unstrided."""
    for key, kind in (("count", "pos"), ("indices", "dict"), ("values", "dict")):
        if key not in sp:
            raise d.err(place, "UNDEFINED_PROPERTY", f"property {key!r} must be defined")
        check_kind(d, sp[key], kind, f"{place}.{key}")
    if sp["count"] > count:
        raise d.err(place + ".count", "ACCESSOR_SPARSE_COUNT_OUT_OF_RANGE", f"overrides {sp['count']} elements of {count}")
    ind = sp["indices"]
    check_kind(d, ind.get("componentType"), ("enum", {UB, US, UI}), place + ".indices.componentType")
    isize = COMPONENT_SIZE[ind["componentType"]]
    for sub, part, size_, elem_ in (("indices", ind, isize, isize), ("values", sp["values"], size, elem)):
        if "bufferView" not in part:
            raise d.err(f"{place}.{sub}", "UNDEFINED_PROPERTY", "property 'bufferView' must be defined")
        check_kind(d, part.get("byteOffset", 0), "uint", f"{place}.{sub}.byteOffset")
        index(d, part["bufferView"], "bufferViews", f"{place}.{sub}.bufferView")
        if "byteStride" in d.array("bufferViews")[part["bufferView"]]:
            raise d.err(f"{place}.{sub}", "BUFFER_VIEW_INVALID_BYTE_STRIDE", "sparse data views cannot have byteStride")
        _fits(d, f"{place}.{sub}", part["bufferView"], part.get("byteOffset", 0), sp["count"], size_, elem_)


def format_of(a: dict) -> tuple[str, int, bool]:
    return a["type"], a["componentType"], bool(a.get("normalized", False))


def use(d: Doc, ai: int, allowed: set, place: str, code: str, stride_code: str | None = None) -> dict:
    """Accessor ``ai`` used at ``place`` has an ``allowed`` format; uses with a ``stride_code`` forbid byteStride."""
    a = d.array("accessors")[ai]
    if format_of(a) not in allowed:
        raise d.err(place, code, f"accessor {ai} is {_name(format_of(a))}; must be one of {', '.join(sorted(map(_name, allowed)))}")
    if stride_code and "bufferView" in a and "byteStride" in d.array("bufferViews")[a["bufferView"]]:
        raise d.err(place, stride_code, f"the buffer view of accessor {ai} must not have byteStride")
    return a


def _name(fmt: tuple[str, int, bool]) -> str:
    return f"{fmt[0]} {COMPONENT_NAMES[fmt[1]]}{' normalized' if fmt[2] else ''}"


def _primitive(d: Doc, place: str, p: dict, quantized: bool, vertex_views: dict) -> None:
    """Attribute names, formats and counts; indices; morph targets against their base."""
    for key, kind in (("attributes", "dict"), ("mode", ("enum", set(range(7)))), ("targets", "list")):
        if key in p:
            check_kind(d, p[key], kind, f"{place}.{key}")
    attrs = p.get("attributes")
    if not attrs:
        raise d.err(place + ".attributes", "EMPTY_ENTITY" if attrs == {} else "UNDEFINED_PROPERTY", "a primitive needs vertex attributes")
    counts = {}
    for sem, ai in attrs.items():
        counts[sem] = _attribute(d, f"{place}.attributes.{sem}", sem, ai, ATTRIBUTE_FORMATS, QUANTIZED_ATTRIBUTE_FORMATS if quantized else {})["count"]
        if "bufferView" in d.array("accessors")[ai]:
            vertex_views.setdefault(d.array("accessors")[ai]["bufferView"], set()).add(ai)
        _aligned(d, f"{place}.attributes.{sem}", ai)
    if len(set(counts.values())) > 1:
        raise d.err(place + ".attributes", "MESH_PRIMITIVE_UNEQUAL_ACCESSOR_COUNT", f"attribute counts differ: {counts}")
    _semantic_sets(d, place, attrs)
    pos = attrs.get("POSITION")
    if pos is not None and not {"min", "max"} <= set(d.array("accessors")[pos]):
        raise d.err(place + ".attributes.POSITION", "MESH_PRIMITIVE_POSITION_ACCESSOR_WITHOUT_BOUNDS", "accessor.min and accessor.max must be defined for POSITION")
    if p.get("indices") is not None:
        use(d, p["indices"], INDEX_FORMATS, place + ".indices", "MESH_PRIMITIVE_INDICES_ACCESSOR_INVALID_FORMAT", "MESH_PRIMITIVE_INDICES_ACCESSOR_WITH_BYTESTRIDE")
    for ti, t in enumerate(p.get("targets") or []):
        if not t:
            raise d.err(f"{place}.targets[{ti}]", "EMPTY_ENTITY", "a morph target needs at least one attribute")
        for sem, ai in t.items():
            tplace = f"{place}.targets[{ti}].{sem}"
            _aligned(d, tplace, ai)
            if sem not in attrs:
                raise d.err(tplace, "MESH_PRIMITIVE_MORPH_TARGET_NO_BASE_ACCESSOR", f"the primitive has no {sem} attribute")
            a = _attribute(d, tplace, sem, ai, MORPH_FORMATS, QUANTIZED_MORPH_FORMATS if quantized else {})
            if sem == "POSITION" and not {"min", "max"} <= set(a):
                raise d.err(tplace, "MESH_PRIMITIVE_POSITION_ACCESSOR_WITHOUT_BOUNDS", "accessor.min and accessor.max must be defined for POSITION")
            if a["count"] != counts[sem]:
                raise d.err(tplace, "MESH_PRIMITIVE_MORPH_TARGET_INVALID_ATTRIBUTE_COUNT", f"count {a['count']} differs from the base accessor's {counts[sem]}")


def _aligned(d: Doc, place: str, ai: int) -> None:
    """Vertex elements start on 4-byte boundaries (the validator's rule: offset, and packed length)."""
    a = d.array("accessors")[ai]
    if "bufferView" not in a:
        return
    elem = COMPONENT_SIZE[a["componentType"]] * NUM_COMPONENTS[a["type"]]
    if a.get("byteOffset", 0) % 4 or ("byteStride" not in d.array("bufferViews")[a["bufferView"]] and elem % 4):
        raise d.err(place, "MESH_PRIMITIVE_ACCESSOR_UNALIGNED", "vertex attribute data must be aligned to 4-byte boundaries")


def _attribute(d: Doc, place: str, sem: str, ai: int, formats: dict, extra: dict) -> dict:
    if not SEMANTIC.match(sem):
        raise d.err(place, "MESH_PRIMITIVE_INVALID_ATTRIBUTE", f"invalid attribute name {sem!r}")
    base = sem.split("_")[0] if not sem.startswith("_") else None
    a = d.array("accessors")[ai]
    if base is None:
        if a["componentType"] == UI:
            raise d.err(place, "MESH_PRIMITIVE_ATTRIBUTES_ACCESSOR_UNSIGNED_INT", "mesh attributes cannot use UNSIGNED_INT")
        return a
    if base not in formats:
        raise d.err(place, "MESH_PRIMITIVE_INVALID_ATTRIBUTE", f"{sem} is not allowed here")
    return use(d, ai, formats[base] | extra.get(base, set()), place, "MESH_PRIMITIVE_ATTRIBUTES_ACCESSOR_INVALID_FORMAT")


def _semantic_sets(d: Doc, place: str, attrs: dict) -> None:
    """Indexed semantics run 0..n-1 without gaps, and JOINTS_n pair with WEIGHTS_n."""
    sets: dict[str, list[int]] = {}
    for sem in attrs:
        if "_" in sem and not sem.startswith("_"):
            base, n = sem.split("_")
            sets.setdefault(base, []).append(int(n))
    for base, ns in sets.items():
        if sorted(ns) != list(range(len(ns))):
            raise d.err(f"{place}.attributes", "MESH_PRIMITIVE_INDEXED_SEMANTIC_CONTINUITY", f"{base}_n must start at 0 and be continuous (found {sorted(ns)})")
    if len(sets.get("JOINTS", [])) != len(sets.get("WEIGHTS", [])):
        raise d.err(f"{place}.attributes", "MESH_PRIMITIVE_JOINTS_WEIGHTS_MISMATCH", f"{len(sets.get('JOINTS', []))} JOINTS sets but {len(sets.get('WEIGHTS', []))} WEIGHTS sets")


def _usages(d: Doc) -> None:
    """One use per accessor and per buffer view (the validator's usage override rules).

    A view declared or used as an index buffer cannot also feed vertices, inverse bind
    matrices, animation or images, and an accessor cannot be both indices and a vertex
    attribute: a renderer uploads each view to one kind of GPU buffer.
    """
    views: dict[int, str] = {i: {34962: "VertexBuffer", 34963: "IndexBuffer"}[v["target"]] for i, v in enumerate(d.array("bufferViews")) if "target" in v}
    accessors: dict[int, str] = {}

    def use_accessor(ai, usage: str, view_usage: str, place: str) -> None:
        if accessors.setdefault(ai, usage) != usage:
            raise d.err(place, "ACCESSOR_USAGE_OVERRIDE", f"accessors[{ai}] is used as {accessors[ai]} and as {usage}")
        vi = d.array("accessors")[ai].get("bufferView")
        if vi is not None:
            use_view(vi, view_usage, place)

    def use_view(vi, usage: str, place: str) -> None:
        if views.setdefault(vi, usage) != usage:
            raise d.err(place, "BUFFER_VIEW_TARGET_OVERRIDE", f"bufferViews[{vi}] is used as {views[vi]} and as {usage}")

    for mi, m in enumerate(d.array("meshes")):
        for pi, p in enumerate(m["primitives"]):
            place = f"meshes[{mi}].primitives[{pi}]"
            for sem, ai in [*p["attributes"].items(), *(kv for t in p.get("targets") or [] for kv in t.items())]:
                use_accessor(ai, "VertexAttribute", "VertexBuffer", f"{place}.attributes.{sem}")
            if p.get("indices") is not None:
                use_accessor(p["indices"], "PrimitiveIndices", "IndexBuffer", place + ".indices")
    for i, s in enumerate(d.array("skins")):
        if s.get("inverseBindMatrices") is not None:
            use_accessor(s["inverseBindMatrices"], "IBM", "IBM", f"skins[{i}].inverseBindMatrices")
    for i, a in enumerate(d.array("animations")):
        for k, s in enumerate(a["samplers"]):
            use_accessor(s["input"], "AnimationInput", "Other", f"animations[{i}].samplers[{k}].input")
            use_accessor(s["output"], "AnimationOutput", "Other", f"animations[{i}].samplers[{k}].output")
    for i, im in enumerate(d.array("images")):
        if im.get("bufferView") is not None:
            use_view(im["bufferView"], "Image", f"images[{i}]")
    for i, a in enumerate(d.array("accessors")):
        for part in ("indices", "values"):
            if isinstance(a.get("sparse"), dict):
                use_view(a["sparse"][part]["bufferView"], "Other", f"accessors[{i}].sparse.{part}")


def _image(d: Doc, i: int, im: dict) -> None:
    place = f"images[{i}]"
    if ("uri" in im) == ("bufferView" in im):
        raise d.err(place, "ONE_OF_MISMATCH", "exactly one of 'uri' and 'bufferView' must be defined")
    if "bufferView" in im:
        if "mimeType" not in im:
            raise d.err(place, "UNSATISFIED_DEPENDENCY", "'mimeType' must be defined with 'bufferView'")
        if "byteStride" in d.array("bufferViews")[im["bufferView"]]:
            raise d.err(place, "IMAGE_BUFFER_VIEW_WITH_BYTESTRIDE", "the buffer view of an image must not have byteStride")
