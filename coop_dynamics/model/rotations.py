"""Rotation utilities: skew matrices, roll-pitch-yaw, quaternions, axis-angle.

All functions accept arrays with leading batch dimensions (``(..., 3)`` vectors,
``(..., 3, 3)`` matrices) so one call serves a single sample or a whole trajectory.
Quaternions are ``(x, y, z, w)`` as in ROS ``geometry_msgs/Quaternion``.
"""

from __future__ import annotations

import math

import numpy as np


def skew(a: np.ndarray) -> np.ndarray:
    """Skew matrix ``[a]x`` with ``[a]x b = a x b``; shape ``(..., 3) -> (..., 3, 3)``."""
    a = np.asarray(a, dtype=float)
    out = np.zeros(a.shape[:-1] + (3, 3))
    out[..., 0, 1] = -a[..., 2]
    out[..., 0, 2] = a[..., 1]
    out[..., 1, 0] = a[..., 2]
    out[..., 1, 2] = -a[..., 0]
    out[..., 2, 0] = -a[..., 1]
    out[..., 2, 1] = a[..., 0]
    return out


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw angles (rad): ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = np.asarray(rpy, dtype=float)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation by ``angle`` (rad, shape ``(...)``) about unit ``axis`` (3,)."""
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)
    k = skew(axis)
    s = np.sin(angle)[..., None, None]
    c = np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def matrix_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` of rotation matrices ``(..., 3, 3)``, with ``w >= 0``."""
    rot = np.asarray(rot, dtype=float)
    batch = rot.shape[:-2]
    m = rot.reshape(-1, 3, 3)
    q = np.empty((m.shape[0], 4))
    for k, r in enumerate(m):
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        if tr > 0.0:
            s = 2.0 * np.sqrt(tr + 1.0)
            q[k] = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
        elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
            q[k] = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
        elif r[1, 1] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
            q[k] = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
        else:
            s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
            q[k] = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    q *= np.where(q[:, 3:4] < 0.0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(batch + (4,))


def quaternion_matrix_of(x: float, y: float, z: float, w: float) -> np.ndarray:
    """The rotation matrix of one quaternion ``(x, y, z, w)`` on Python floats (normalised first; zero or not
    finite: ``ValueError``): :func:`quaternion_to_matrix`'s one-quaternion path, ~3 us (a joint-state set's)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (n >= 1e-12 and math.isfinite(n)):
        raise ValueError("quaternion is zero or not finite")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` given as ``(x, y, z, w)``.

    The quaternion is normalised first; a zero quaternion raises ``ValueError``.
    """
    q = np.asarray(quat, dtype=float)
    if q.shape == (4,):  # one quaternion (a message): plain floats, ~40x cheaper than the batch path
        return quaternion_matrix_of(*q.tolist())
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12) or not np.all(np.isfinite(q)):
        raise ValueError("quaternion is zero or not finite")
    x, y, z, w = np.moveaxis(q / n, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def rotation_log(rot: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, rad) of rotation matrices ``(..., 3, 3)``; inverse of :func:`rotation_exp`.

    With ``vee(R - R^T) = 2 sin(a) k`` and ``tr R = 1 + 2 cos(a)``, the angle is
    ``atan2(|vee| / 2, cos a)`` (accurate on the whole of [0, pi], unlike ``arccos`` near 0 and pi).
    Beyond 2 pi / 3 the axis comes from the symmetric part ``(R + R^T) / 2 - cos(a) I = (1 - cos a) k k^T``
    (well conditioned up to pi), its sign from ``vee``; at exactly pi either sign is the same rotation.
    """
    rot = np.asarray(rot, dtype=float)
    vee = np.stack(
        [rot[..., 2, 1] - rot[..., 1, 2], rot[..., 0, 2] - rot[..., 2, 0], rot[..., 1, 0] - rot[..., 0, 1]], -1
    )
    vnorm = np.linalg.norm(vee, axis=-1)  # 2 sin(angle)
    cos = (np.trace(rot, axis1=-2, axis2=-1) - 1.0) / 2.0
    angle = np.arctan2(0.5 * vnorm, cos)
    nonzero = vnorm > 1e-300
    scale = np.where(nonzero, angle / np.where(nonzero, vnorm, 1.0), 0.5)
    out = vee * scale[..., None]
    far = cos < -0.5
    if np.any(far):
        sym = 0.5 * (rot + np.swapaxes(rot, -1, -2)) - cos[..., None, None] * np.eye(3)
        diag = np.diagonal(sym, axis1=-2, axis2=-1)
        col = np.take_along_axis(sym, np.argmax(diag, axis=-1)[..., None, None], axis=-1)[..., 0]
        norm = np.linalg.norm(col, axis=-1, keepdims=True)
        axis = col / np.where(norm > 0.0, norm, 1.0)  # norm > 0 wherever far
        axis = np.where(np.sum(axis * vee, -1, keepdims=True) < 0.0, -axis, axis)
        out = np.where(far[..., None], axis * angle[..., None], out)
    return out


def rotation_exp(vec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector ``(..., 3)`` (axis * angle)."""
    vec = np.asarray(vec, dtype=float)
    angle = np.linalg.norm(vec, axis=-1)
    k = skew(vec)
    small = angle < 1e-9
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0, np.sin(safe) / safe)[..., None, None]
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)[..., None, None]
    return np.eye(3) + a * k + b * (k @ k)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (3); several times faster than ``np.cross`` on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out
