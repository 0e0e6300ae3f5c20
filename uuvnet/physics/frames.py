"""Reference frames and the sensor layout (paper section 3.1, eqs 1-4, Figure 3; model §1-2).

The inertial frame {I} is NED (x north, y east, z down). A UUV's attitude is the Euler
triple (psi yaw, theta pitch, phi roll) and ``R(psi, theta, phi) = Rz(psi) Ry(theta)
Rx(phi)`` (eq 4) maps body-frame vectors to the inertial frame: ``v_world = R @ v_body``.
This is the intrinsic z-y'-x'' (``'ZYX'``) Euler composition, equal to the extrinsic
x-y-z (``'xyz'``) composition with the angles reversed.

Attitudes are arrays of shape (..., 3) holding ``(psi, theta, phi)`` in radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "attitudes_from_rotation",
    "body_to_world",
    "drift_attitudes",
    "random_attitudes",
    "rotation",
    "sensor_offsets",
    "sensor_positions",
    "world_to_body",
    "wrap_angle",
]

FloatArray = NDArray[np.float64]

# Below this |cos(theta)| the yaw/roll split of a rotation matrix is ill-conditioned
# (gimbal lock): the roll is set to 0 and the whole in-plane angle goes to the yaw.
_GIMBAL_EPS = 1e-12


def rotation(psi: ArrayLike, theta: ArrayLike, phi: ArrayLike) -> FloatArray:
    """Body-to-world rotation R = Rz(psi) Ry(theta) Rx(phi) (eqs 1-4).

    Scalars give a (3, 3) matrix; arrays broadcast together to shape S and give
    (*S, 3, 3), e.g. (N,) inputs give (N, 3, 3).
    """
    psi, theta, phi = np.broadcast_arrays(
        np.asarray(psi, dtype=float), np.asarray(theta, dtype=float), np.asarray(phi, dtype=float)
    )
    cy, sy = np.cos(psi), np.sin(psi)
    cp, sp = np.cos(theta), np.sin(theta)
    cr, sr = np.cos(phi), np.sin(phi)
    r = np.empty(psi.shape + (3, 3))
    # Product Rz(psi) @ Ry(theta) @ Rx(phi) written out (eq 1 * eq 2 * eq 3).
    r[..., 0, 0] = cy * cp
    r[..., 0, 1] = cy * sp * sr - sy * cr
    r[..., 0, 2] = cy * sp * cr + sy * sr
    r[..., 1, 0] = sy * cp
    r[..., 1, 1] = sy * sp * sr + cy * cr
    r[..., 1, 2] = sy * sp * cr - cy * sr
    r[..., 2, 0] = -sp
    r[..., 2, 1] = cp * sr
    r[..., 2, 2] = cp * cr
    return r


def _rotation_of(attitudes: ArrayLike) -> FloatArray:
    att = np.asarray(attitudes, dtype=float)
    if att.shape[-1:] != (3,):
        raise ValueError(f"attitudes must have shape (..., 3), got {att.shape}")
    return rotation(att[..., 0], att[..., 1], att[..., 2])


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def attitudes_from_rotation(r: ArrayLike) -> FloatArray:
    """Inverse of :func:`rotation`: (..., 3, 3) matrices to (..., 3) ``(psi, theta, phi)``.

    theta in [-pi/2, pi/2], psi and phi in [-pi, pi). At gimbal lock (|cos theta| ~ 0)
    the roll is set to 0.
    """
    r = np.asarray(r, dtype=float)
    sp = np.clip(-r[..., 2, 0], -1.0, 1.0)
    theta = np.arcsin(sp)
    cp = np.hypot(r[..., 0, 0], r[..., 1, 0])
    locked = cp < _GIMBAL_EPS
    psi = np.where(
        locked, np.arctan2(-r[..., 0, 1], r[..., 1, 1]), np.arctan2(r[..., 1, 0], r[..., 0, 0])
    )
    phi = np.where(locked, 0.0, np.arctan2(r[..., 2, 1], r[..., 2, 2]))
    return np.stack([wrap_angle(psi), theta, wrap_angle(phi)], axis=-1)


def sensor_offsets(dr: float) -> FloatArray:
    """Body-frame sensor positions (6, 3), order +x, -x, +y, -y, +z, -z (Figure 3)."""
    if not dr > 0:
        raise ValueError(f"dr must be > 0, got {dr}")
    return np.vstack([np.eye(3), -np.eye(3)])[[0, 3, 1, 4, 2, 5]] * float(dr)


def random_attitudes(n: int, rng: np.random.Generator) -> FloatArray:
    """n attitudes (n, 3) with R uniform on SO(3) (model §1).

    psi, phi ~ U[-pi, pi), theta = arcsin(U[-1, 1]): the Haar measure in ZYX Euler
    angles has density proportional to cos(theta).
    """
    psi = rng.uniform(-np.pi, np.pi, n)
    theta = np.arcsin(rng.uniform(-1.0, 1.0, n))
    phi = rng.uniform(-np.pi, np.pi, n)
    return np.stack([psi, theta, phi], axis=-1)


def body_to_world(attitudes: ArrayLike, v_body: ArrayLike) -> FloatArray:
    """Rotate body-frame vectors into the inertial frame: ``R @ v`` (eq 16).

    ``attitudes`` (..., 3) and ``v_body`` (..., 3) broadcast over the leading axes.
    """
    return np.einsum("...ij,...j->...i", _rotation_of(attitudes), np.asarray(v_body, float))


def world_to_body(attitudes: ArrayLike, v_world: ArrayLike) -> FloatArray:
    """Rotate inertial-frame vectors into the body frame: ``R^T @ v``."""
    return np.einsum("...ji,...j->...i", _rotation_of(attitudes), np.asarray(v_world, float))


def sensor_positions(positions: ArrayLike, attitudes: ArrayLike, offsets: ArrayLike) -> FloatArray:
    """World positions (N, 6, 3) of the six sensors of N UUVs.

    ``positions`` (N, 3) centres, ``attitudes`` (N, 3), ``offsets`` (6, 3) from
    :func:`sensor_offsets`: sensor r of UUV i sits at ``u_i + R_i @ c^r``.
    """
    r = _rotation_of(attitudes)
    off = np.asarray(offsets, dtype=float)
    return np.asarray(positions, float)[..., None, :] + np.einsum("...ij,rj->...ri", r, off)


def _axis_angle_matrices(axes: FloatArray, angles: FloatArray) -> FloatArray:
    """Rodrigues' formula for unit axes (N, 3) and angles (N,): (N, 3, 3)."""
    k = np.zeros(axes.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -axes[..., 2], axes[..., 1]
    k[..., 1, 0], k[..., 1, 2] = axes[..., 2], -axes[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -axes[..., 1], axes[..., 0]
    s = np.sin(angles)[..., None, None]
    c = (1.0 - np.cos(angles))[..., None, None]
    return np.eye(3) + s * k + c * (k @ k)


def drift_attitudes(
    att: ArrayLike, rate_rad_s: float, dt: float, rng: np.random.Generator
) -> FloatArray:
    """Slow attitude drift (model §1): turn each UUV by ``rate*dt`` about a random axis.

    ``att`` (N, 3) or (3,); the axis is uniform on the unit sphere, drawn per UUV and per
    call, and applied in the body frame (``R_new = R @ R_delta``). Returns new attitudes
    of the same shape; ``rate_rad_s == 0`` returns a copy without drawing numbers.
    """
    att = np.asarray(att, dtype=float)
    if rate_rad_s == 0.0 or dt == 0.0:
        return att.copy()
    flat = att.reshape(-1, 3)
    axes = rng.normal(size=flat.shape)
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    delta = _axis_angle_matrices(axes, np.full(len(flat), float(rate_rad_s) * float(dt)))
    new = attitudes_from_rotation(_rotation_of(flat) @ delta)
    return new.reshape(att.shape)
