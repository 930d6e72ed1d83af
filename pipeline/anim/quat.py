"""Quaternion and rotation helpers, glTF order ``(x, y, z, w)``.

Two flavours live here on purpose.  The vectorised numpy functions (``qmul``,
``qrot``, ...) work on ``(..., 4)`` arrays and are used where many joints are
handled at once (key solving, interpolation of the whole skeleton).  The ``p*``
functions work on plain Python tuples: for a single 3-vector or quaternion a
numpy call costs about a microsecond of dispatch, while the arithmetic itself
is a few dozen flops, so the per-frame IK and spine code uses plain floats
(see ``bench/anim.py`` for the measured difference).
"""

from __future__ import annotations

import math

import numpy as np

# ------------------------------------------------------------------ numpy, vectorised


def _qmul_table() -> np.ndarray:
    """(16, 4) signs so that ``qmul(a, b) = (a_j b_k) @ table`` for the outer product a_j b_k."""
    t = np.zeros((4, 4, 4))
    # x, y, z, w components of the Hamilton product, as (index of a, index of b, sign)
    terms = {
        0: [(3, 0, 1), (0, 3, 1), (1, 2, 1), (2, 1, -1)],
        1: [(3, 1, 1), (0, 2, -1), (1, 3, 1), (2, 0, 1)],
        2: [(3, 2, 1), (0, 1, 1), (1, 0, -1), (2, 3, 1)],
        3: [(3, 3, 1), (0, 0, -1), (1, 1, -1), (2, 2, -1)],
    }
    for i, ts in terms.items():
        for j, k, sgn in ts:
            t[j, k, i] = sgn
    return t.reshape(16, 4)


_QMUL = _qmul_table()


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``), broadcasting leading axes.

    Written as one outer product and one small matrix product: three numpy calls
    instead of a few dozen elementwise ones, which matters for (J, 4) arrays.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    outer = a[..., :, None] * b[..., None, :]
    return outer.reshape(outer.shape[:-2] + (16,)) @ _QMUL


def qconj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def qnormalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / np.where(n > 0, n, 1.0)


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def q_axis_angle(axis, angle) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` radians about ``axis`` (normalised here)."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    axis = axis / np.where(n > 0, n, 1.0)
    h = 0.5 * angle[..., None]
    return np.concatenate([axis * np.sin(h), np.cos(h)], axis=-1)


def q_to_matrix(q: np.ndarray) -> np.ndarray:
    q = qnormalize(q)
    x, y, z, w = np.moveaxis(q, -1, 0)
    m = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def q_from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternion of a 3x3 rotation matrix (Shepperd's method, one matrix)."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def euler_xyz_from_matrix(m: np.ndarray) -> tuple[float, float, float]:
    """Angles ``(a, b, c)`` with ``m = Rx(a) @ Ry(b) @ Rz(c)`` (Shoemake's extraction)."""
    sb = max(-1.0, min(1.0, float(m[0, 2])))
    b = math.asin(sb)
    if abs(sb) < 1 - 1e-9:
        a = math.atan2(-m[1, 2], m[2, 2])
        c = math.atan2(-m[0, 1], m[0, 0])
    else:  # gimbal lock: put everything in a
        a = math.atan2(m[2, 1], m[1, 1])
        c = 0.0
    return a, b, c


# ------------------------------------------------------------------ plain floats


def pmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def pconj(q):
    return (-q[0], -q[1], -q[2], q[3])


def prot(q, v):
    """Rotate 3-tuple ``v`` by unit quaternion ``q`` (tuples, no numpy)."""
    x, y, z, w = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + y * tz - z * ty,
        vy + w * ty + z * tx - x * tz,
        vz + w * tz + x * ty - y * tx,
    )

