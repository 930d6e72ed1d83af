"""Image comparison: idiff-style pass/fail, PSNR, mean FLIP, region masks, heat maps.

The pass/fail rule is OpenImageIO ``idiff``'s, which Blender's render tests use with
``-fail 0.016 -failpercent 1``: a pixel *fails* when any channel differs by more than
``fail``; the comparison fails when more than ``failpercent`` % of the pixels fail or
any pixel differs by more than ``hardfail``.  That rule is blind to *where* an error is,
so we add NVIDIA's FLIP (``ImageBufAlgo.FLIP_diff``, LDR mode), a perceptual per-pixel
error, whose mean can be capped with ``flip_max``, and scores per region (eyes, mouth):
a sign-language avatar that loses its lashes changes 1 % of a face image but most of
its eye region.

Region scores use OpenImageIO too: pixels outside the mask are copied from ``a`` into
``b``, so they compare equal, and the whole-image statistics are rescaled to the mask's
pixel count.  PSNR of identical images is infinite; it is reported as
:data:`PSNR_CAP` so the JSON stays valid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from pipeline.render.cameras import region_visible
from pipeline.texture.images import read_rgba

PSNR_CAP = 100.0
"""dB reported for identical images (true PSNR is infinite; JSON has no infinity)."""

DEFAULT_FAIL = 0.016
"""Per-channel difference (0-1) above which a pixel fails: idiff ``-fail`` as Blender's render tests use it."""
DEFAULT_FAILPERCENT = 1.0
"""Percent of pixels allowed to fail: idiff ``-failpercent`` as Blender's render tests use it."""


def as_float_rgb(img) -> np.ndarray:
    """An image (array or file path) as ``(H, W, 3)`` float32 in [0, 1]."""
    if isinstance(img, (str, Path)):
        img = read_rgba(img)
    a = np.asarray(img)
    if a.ndim == 2:
        a = a[..., None]
    if a.dtype == np.uint8:
        a = a.astype(np.float32) / 255.0
    elif a.dtype == np.uint16:
        a = a.astype(np.float32) / 65535.0
    else:
        a = a.astype(np.float32)
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[..., :3])


def _buf(a: np.ndarray):
    return oiio.ImageBuf(np.ascontiguousarray(a, dtype=np.float32))


def flip_map(a, b) -> np.ndarray:
    """Per-pixel LDR FLIP error ``(H, W)`` in [0, 1] of ``b`` against reference ``a``."""
    fa, fb = as_float_rgb(a), as_float_rgb(b)
    _same_shape(fa, fb)
    out = oiio.ImageBufAlgo.FLIP_diff(_buf(fa), _buf(fb), hdr=0)
    if out.has_error:
        raise RuntimeError(f"imgdiff: FLIP_diff failed: {out.geterror()}")
    px = np.asarray(out.get_pixels(oiio.FLOAT), dtype=np.float32)
    return px.reshape(fa.shape[0], fa.shape[1], -1)[..., 0]


def _same_shape(fa, fb):
    if fa.shape != fb.shape:
        raise ValueError(f"imgdiff: images differ in size: {fa.shape[1]}x{fa.shape[0]} vs {fb.shape[1]}x{fb.shape[0]}")


def compare_images(
    a,
    b,
    mask=None,
    fail: float = DEFAULT_FAIL,
    failpercent: float = DEFAULT_FAILPERCENT,
    hardfail: float | None = None,
    flip_max: float | None = None,
    flip: np.ndarray | None = None,
) -> dict:
    """Compare ``b`` against reference ``a`` (arrays or paths), optionally inside ``mask``.

    Parameters
    ----------
    a, b : array or path
        Images of equal size; uint8, uint16 or float in [0, 1]; RGB is compared.
    mask : (H, W) bool array, optional
        Pixels that count (a region such as the eyes); default all.
    fail, failpercent, hardfail : float
        idiff semantics: a pixel fails when a channel differs by more than ``fail``; the
        test fails when more than ``failpercent`` % of the counted pixels fail, or when a
        pixel differs by more than ``hardfail`` (off when ``None``).
    flip_max : float, optional
        Also fail when the mean FLIP over the counted pixels exceeds this.
    flip : (H, W) array, optional
        A precomputed :func:`flip_map` of the same pair (saves recomputing per region).

    Returns
    -------
    dict
        ``flip_mean``, ``psnr`` (dB, capped at :data:`PSNR_CAP`), ``rmse``, ``mean_error``,
        ``max_error``, ``failed_pixels``, ``failed_pixel_pct``, ``pixels`` and ``passed``.
    """
    fa, fb = as_float_rgb(a), as_float_rgb(b)
    _same_shape(fa, fb)
    n = fa.shape[0] * fa.shape[1]
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != fa.shape[:2]:
            raise ValueError(f"imgdiff: mask is {m.shape[1]}x{m.shape[0]}, images are {fa.shape[1]}x{fa.shape[0]}")
        fb = np.where(m[..., None], fb, fa)
        nm = int(m.sum())
    else:
        m, nm = None, n
    if nm == 0:
        return {"flip_mean": 0.0, "psnr": PSNR_CAP, "rmse": 0.0, "mean_error": 0.0, "max_error": 0.0,
                "failed_pixels": 0, "failed_pixel_pct": 0.0, "pixels": 0, "passed": True}
    r = oiio.ImageBufAlgo.compare(_buf(fa), _buf(fb), float(fail), float(fail))
    scale = n / nm
    rmse = float(r.rms_error) * float(np.sqrt(scale))
    mean_error = float(r.meanerror) * scale
    psnr = PSNR_CAP if rmse <= 0 else float(min(PSNR_CAP, 20.0 * np.log10(1.0 / rmse)))
    pct = 100.0 * float(r.nfail) / nm
    if flip is None:
        flip = flip_map(fa, as_float_rgb(b))
    flip_mean = float(flip[m].mean()) if m is not None else float(flip.mean())
    passed = pct <= failpercent
    if hardfail is not None and float(r.maxerror) > hardfail:
        passed = False
    if flip_max is not None and flip_mean > flip_max:
        passed = False
    return {
        "flip_mean": flip_mean,
        "psnr": psnr,
        "rmse": rmse,
        "mean_error": mean_error,
        "max_error": float(r.maxerror),
        "failed_pixels": int(r.nfail),
        "failed_pixel_pct": pct,
        "pixels": nm,
        "passed": bool(passed),
    }


# magma-like ramp: black (no error) through purple and orange to pale yellow (large)
_RAMP = np.array(
    [[0, 0, 4], [40, 11, 84], [101, 21, 110], [159, 42, 99], [212, 72, 66], [245, 125, 21], [250, 193, 39], [252, 255, 164]],
    dtype=np.float32,
)


def heatmap(err: np.ndarray, vmax: float = 1.0) -> np.ndarray:
    """Colour a per-pixel error map ``(H, W)`` as an ``(H, W, 3)`` uint8 heat map."""
    t = np.clip(np.asarray(err, dtype=np.float32) / max(vmax, 1e-9), 0, 1) * (len(_RAMP) - 1)
    i = np.minimum(t.astype(np.int64), len(_RAMP) - 2)
    f = (t - i)[..., None]
    return np.clip(np.rint(_RAMP[i] * (1 - f) + _RAMP[i + 1] * f), 0, 255).astype(np.uint8)


def diff_image(a, b, flip: np.ndarray | None = None, masks: dict | None = None) -> np.ndarray:
    """Heat map of FLIP error of ``b`` against ``a``, region outlines drawn in cyan."""
    err = flip_map(a, b) if flip is None else flip
    img = heatmap(err)
    for m in (masks or {}).values():
        m = np.asarray(m, bool)
        edge = m & ~(np.roll(m, 1, 0) & np.roll(m, -1, 0) & np.roll(m, 1, 1) & np.roll(m, -1, 1))
        img[edge] = (0, 220, 255)
    return img


def ellipse_mask(size: int, centre, rx: float, ry: float) -> np.ndarray:
    """Boolean ``(size, size)`` mask of an axis-aligned ellipse in pixel units."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) + 0.5
    return ((xx - centre[0]) / max(rx, 0.5)) ** 2 + ((yy - centre[1]) / max(ry, 0.5)) ** 2 <= 1.0


def region_masks(frame, cam, size: int) -> dict[str, np.ndarray]:
    """Eye and mouth masks for a view, projected from the avatar's landmarks.

    The eye ellipses are centred a little above the eye joints so they take in the lids,
    lashes and brows (the eyes' non-manual signals); the mouth ellipse covers lips,
    teeth and tongue.  Views from behind get no regions (they would score hair).
    """
    if not region_visible(frame, cam):
        return {}
    ipd = frame.ipd
    up = frame.up
    eyes = np.zeros((size, size), bool)
    for e in (frame.eye_l, frame.eye_r):
        c = e + up * 0.12 * ipd
        (xy,), (d,) = cam.project(c[None], size)
        if d <= 0:
            continue
        ppm = cam.pixels_per_metre(size, d)
        eyes |= ellipse_mask(size, xy, 0.5 * ipd * ppm, 0.45 * ipd * ppm)
    out = {"eyes": eyes} if eyes.any() else {}
    (xy,), (d,) = cam.project(frame.mouth[None], size)
    if d > 0:
        ppm = cam.pixels_per_metre(size, d)
        mouth = ellipse_mask(size, xy, 0.75 * ipd * ppm, 0.45 * ipd * ppm)
        if mouth.any():
            out["mouth"] = mouth
    return out
