"""Checks of decoded arrays: the values the validator requires, vectorised over elements.

Called by the reader as it decodes each accessor, so each array is checked once, where
its use is known (a NORMAL must be unit length, a JOINTS value must name a joint of the
skin drawn with the mesh).  Tolerances are the Khronos validator's, so a file the
validator accepts loads and one it rejects is refused with the same issue code.
"""

from __future__ import annotations

import io

import numpy as np

from pipeline.gltf.checks.doc import Doc
from pipeline.gltf.extensions import image_extensions
from pipeline.gltf.images import KTX2_IDENTIFIER, ktx2_header

UNIT_VEC3_TOLERANCE = 0.00674  # the validator's unitLengthThresholdVec3
UNIT_VEC4_TOLERANCE = 0.00769  # the validator's unitLengthThresholdVec4
WEIGHT_SUM_STEP = 2e-7  # the validator's float32 tolerance per summed weight
PRIMITIVE_RESTART = {5121: 0xFF, 5123: 0xFFFF, 5125: 0xFFFFFFFF}


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask.reshape(len(mask), -1).any(axis=1))[0])


def raw(d: Doc, place: str, ai: int, a: dict, out: np.ndarray, bounds: bool = True) -> None:
    """Stored values of accessor ``ai`` (used at ``place``) before normalisation: finite, min/max exact.

    A float accessor's declared min/max are rounded to float32 (to nearest, ties to even)
    before the exact comparison, as the validator reads them (``getFloatList(...,
    singlePrecision: true)``): writers such as gltfpack print bounds with 9 significant
    digits, which name the float32 value without being its exact decimal expansion.  No
    other tolerance: a bound that rounds to a different float32 is refused.  Integer
    accessors' bounds are compared exactly, on the stored (not normalised) values.
    ``bounds=False`` for values decoded from a lossy codec (Draco quantizes), whose declared
    min/max describe the data before compression; the validator cannot check those either.
    """
    if out.dtype.kind == "f" and not np.isfinite(out).all():
        i = _first(~np.isfinite(out))
        raise d.err(place, "ACCESSOR_INVALID_FLOAT", f"accessors[{ai}] element {i} is NaN or infinite ({out[i].tolist()})")
    if not len(out) or not bounds:
        return
    for key, reduce in (("min", np.min), ("max", np.max)):
        if key in a:  # reduced only where declared: most accessors declare no bounds
            actual = reduce(out, axis=0)
            declared = np.asarray(a[key], dtype=np.float64)
            if out.dtype.kind == "f":
                with np.errstate(over="ignore"):  # beyond float32 range is infinity, as in the validator
                    declared = declared.astype(np.float32)
            bad = np.flatnonzero(declared.astype(np.float64) != actual.astype(np.float64))
            if len(bad):
                c = int(bad[0])
                raise d.err(place, f"ACCESSOR_{key.upper()}_MISMATCH", f"accessors[{ai}].{key}[{c}] is {a[key][c]} but the data's {key} is {actual[c].item()}")


def sparse_indices(d: Doc, place: str, idx: np.ndarray, count: int) -> None:
    if len(idx) > 1 and not (np.diff(idx) > 0).all():
        i = int(np.flatnonzero(np.diff(idx) <= 0)[0]) + 1
        raise d.err(place, "ACCESSOR_SPARSE_INDICES_NON_INCREASING", f"element {i} ({idx[i]}) is not greater than the previous ({idx[i - 1]})")
    if len(idx) and idx.max() >= count:
        raise d.err(place, "ACCESSOR_SPARSE_INDEX_OOB", f"index {int(idx.max())} is not below the accessor count {count}")


def indices(d: Doc, place: str, idx: np.ndarray, vertex_count: int, component_type: int) -> None:
    """Indices name existing vertices and never the primitive-restart value."""
    restart = idx == PRIMITIVE_RESTART[component_type]
    if restart.any():
        raise d.err(place, "ACCESSOR_INDEX_PRIMITIVE_RESTART", f"element {_first(restart)} is the primitive restart value {PRIMITIVE_RESTART[component_type]}")
    if len(idx) and int(idx.max()) >= vertex_count:
        raise d.err(place, "ACCESSOR_INDEX_OOB", f"element {_first(idx >= vertex_count)} is {int(idx.max())}, out of range for {vertex_count} vertices")


def attributes(d: Doc, place: str, attrs: dict[str, np.ndarray], joint_limit: int | None) -> None:
    """Unit normals and tangents with a sign, clamped colours, valid skin influences."""
    for name, limit in (("NORMAL", 3), ("TANGENT", 3)):
        if name in attrs:
            length = np.linalg.norm(attrs[name][:, :limit].astype(np.float64), axis=1)
            bad = np.abs(length - 1.0) > UNIT_VEC3_TOLERANCE
            if bad.any():
                i = _first(bad)
                raise d.err(f"{place}.{name}", "ACCESSOR_VECTOR3_NON_UNIT", f"vector {i} has length {length[i]:.6g}, not 1")
    if "TANGENT" in attrs and not np.isin(attrs["TANGENT"][:, 3], (-1.0, 1.0)).all():
        i = _first(~np.isin(attrs["TANGENT"][:, 3], (-1.0, 1.0)))
        raise d.err(f"{place}.TANGENT", "ACCESSOR_INVALID_SIGN", f"tangent {i} has w {attrs['TANGENT'][i, 3]}, not 1 or -1")
    color = attrs.get("COLOR_0")
    if color is not None and ((color < 0) | (color > 1)).any():
        raise d.err(f"{place}.COLOR_0", "ACCESSOR_NON_CLAMPED", f"element {_first((color < 0) | (color > 1))} is not within 0..1")
    if "JOINTS_0" in attrs and joint_limit is not None:
        _influences(d, place, attrs, joint_limit)


def _influences(d: Doc, place: str, attrs: dict[str, np.ndarray], joint_limit: int) -> None:
    """Joint indices exist in the skin, are unique per vertex, and weights sum to one."""
    sets = sum(1 for k in attrs if k.startswith("JOINTS_"))
    # the validator's order: component by component, each set in turn
    joints = np.stack([attrs[f"JOINTS_{s}"] for s in range(sets)], axis=2).reshape(len(attrs["JOINTS_0"]), -1).astype(np.int64)
    weights = np.stack([attrs[f"WEIGHTS_{s}"] for s in range(sets)], axis=2).reshape(len(joints), -1)
    if (joints >= joint_limit).any():
        raise d.err(f"{place}.JOINTS", "ACCESSOR_JOINTS_INDEX_OOB", f"vertex {_first(joints >= joint_limit)} names joint {int(joints.max())}, but the skin has {joint_limit} joints")
    if (weights < 0).any():
        raise d.err(f"{place}.WEIGHTS", "ACCESSOR_WEIGHTS_NEGATIVE", f"vertex {_first(weights < 0)} has a negative weight")
    used = np.where(weights != 0, joints, -1 - np.arange(joints.shape[1]))
    ordered = np.sort(used, axis=1)
    dup = (ordered[:, 1:] == ordered[:, :-1]).any(axis=1)
    if dup.any():
        raise d.err(f"{place}.JOINTS", "ACCESSOR_JOINTS_INDEX_DUPLICATE", f"vertex {_first(dup)} uses a joint twice")
    total = np.zeros(len(weights), np.float32)
    for k in range(weights.shape[1]):
        total = (total + weights[:, k]).astype(np.float32)
    tolerance = (weights != 0).sum(axis=1) * WEIGHT_SUM_STEP
    bad = np.abs(total.astype(np.float64) - 1.0) > tolerance
    if bad.any():
        i = _first(bad)
        raise d.err(f"{place}.WEIGHTS", "ACCESSOR_WEIGHTS_NON_NORMALIZED", f"vertex {i} weights sum to {total[i]:.7g}, not 1")


def inverse_bind_matrices(d: Doc, place: str, m: np.ndarray) -> None:
    """Column-major matrices whose last row is exactly (0, 0, 0, 1)."""
    bad = (m[:, [3, 7, 11, 15]] != [0, 0, 0, 1]).any(axis=1)
    if bad.any():
        raise d.err(place, "ACCESSOR_INVALID_IBM", f"matrix {_first(bad)} does not end in the row (0, 0, 0, 1)")


def animation_input(d: Doc, place: str, t: np.ndarray) -> None:
    if len(t) and t.min() < 0:
        raise d.err(place, "ACCESSOR_ANIMATION_INPUT_NEGATIVE", f"element {_first(t < 0)} is negative")
    if len(t) > 1 and not (np.diff(t) > 0).all():
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise d.err(place, "ACCESSOR_ANIMATION_INPUT_NON_INCREASING", f"element {i} ({t[i]}) is not greater than the previous ({t[i - 1]})")


def rotations(d: Doc, place: str, q: np.ndarray, cubic: bool) -> None:
    """Keyframe quaternions are unit length (cubic-spline tangents are not checked)."""
    values = q.reshape(-1, 3, 4)[:, 1] if cubic else q
    length = np.linalg.norm(values.astype(np.float64), axis=1)
    bad = np.abs(length - 1.0) > UNIT_VEC4_TOLERANCE
    if bad.any():
        raise d.err(place, "ACCESSOR_ANIMATION_SAMPLER_OUTPUT_NON_NORMALIZED_QUATERNION", f"key {_first(bad)} has length {length[_first(bad)]:.6g}, not 1")


IMAGE_SIGNATURES = {"image/png": b"\x89PNG\r\n\x1a\n", "image/jpeg": b"\xff\xd8\xff", "image/webp": b"RIFF", "image/ktx2": KTX2_IDENTIFIER}


def image(d: Doc, place: str, blob: bytes, declared: str | None) -> str:
    """The image's format from its bytes (matching ``declared``), its container intact.

    A WebP or KTX2 image needs its extension declared (a viewer without it cannot show the
    texture).  PNG chunks are read to the end with their checksums, JPEG and WebP headers must
    parse and a KTX2 container's index must fit its data
    (:func:`pipeline.gltf.images.ktx2_header`), so a cut or corrupted embedded image is
    refused here rather than failing in the renderer; the pixels are decoded only where
    an op uses them.
    """
    found = next((m for m, sig in IMAGE_SIGNATURES.items() if blob.startswith(sig)), None)
    if found == "image/webp" and blob[8:12] != b"WEBP":
        found = None
    if found is None:
        raise d.err(place, "IMAGE_UNRECOGNIZED_FORMAT", f"{len(blob)} bytes that are not PNG, JPEG, WebP or KTX2")
    if declared is not None and declared != found:
        raise d.err(place, "IMAGE_MIME_TYPE_INVALID", f"the data is {found} but mimeType says {declared}")
    needs = next((e.names[0] for e in image_extensions() if e.image_mime == found), None)
    if needs is not None and needs not in (d.doc.get("extensionsUsed") or []):
        raise d.err(place, "IMAGE_NON_ENABLED_MIME_TYPE", f"{found} images need {needs} in extensionsUsed")
    if found == "image/ktx2":
        try:
            ktx2_header(blob)
        except ValueError as e:
            raise d.err(place, "IMAGE_DATA_INVALID", f"{found} data is corrupt ({e})") from None
    else:
        from PIL import Image as _PIL

        try:
            with _PIL.open(io.BytesIO(blob), formats=[found.split("/")[1].upper()]) as im:
                im.verify()
        except Exception as e:  # noqa: BLE001 - any decoder complaint is bad data
            raise d.err(place, "IMAGE_DATA_INVALID", f"{found} data is corrupt ({type(e).__name__}: {e})") from None
    return found
