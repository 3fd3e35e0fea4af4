"""Rotation helpers on CasADi symbols: unit quaternions (w, x, y, z) and SO(3).

Every function accepts ``casadi.SX``/``MX``/``DM`` column vectors or matrices and
returns the same kind, so the same code builds symbolic models and evaluates numbers.
Quaternions are Hamilton quaternions ordered (w, x, y, z); ``q`` rotates body vectors
into the world frame: ``v_world = R(q) v_body``.
"""

from __future__ import annotations

import casadi as ca

__all__ = [
    "hat",
    "quat_derivative",
    "quat_from_yaw",
    "quat_multiply",
    "quat_normalise",
    "quat_to_rotmat",
    "vee",
]

Sym = ca.SX | ca.MX | ca.DM


def hat(v: Sym) -> Sym:
    """Skew-symmetric matrix ``[v]x`` (3, 3) with ``hat(v) @ w = v × w``."""
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]),
        ca.horzcat(v[2], 0, -v[0]),
        ca.horzcat(-v[1], v[0], 0),
    )


def vee(m: Sym) -> Sym:
    """Inverse of :func:`hat` for a skew-symmetric (3, 3) matrix: a (3,) vector."""
    return ca.vertcat(m[2, 1], m[0, 2], m[1, 0])


def quat_multiply(a: Sym, b: Sym) -> Sym:
    """Hamilton product ``a ⊗ b`` of two (4,) quaternions (w, x, y, z)."""
    aw, av = a[0], a[1:4]
    bw, bv = b[0], b[1:4]
    w = aw * bw - ca.dot(av, bv)
    v = aw * bv + bw * av + ca.cross(av, bv)
    return ca.vertcat(w, v)


def quat_normalise(q: Sym) -> Sym:
    """``q / |q|`` for a (4,) quaternion."""
    return q / ca.norm_2(q)


def quat_to_rotmat(q: Sym) -> Sym:
    """Rotation matrix (3, 3), body → world, of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_derivative(q: Sym, omega_body: Sym) -> Sym:
    """``q' = ½ q ⊗ (0, ω)`` for body rates ``omega_body`` (3,) [rad/s]."""
    return 0.5 * quat_multiply(q, ca.vertcat(0, omega_body))


def quat_from_yaw(yaw: Sym) -> Sym:
    """Quaternion (4,) of a rotation by ``yaw`` [rad] about world +Z."""
    return ca.vertcat(ca.cos(yaw / 2), 0, 0, ca.sin(yaw / 2))
