"""Small closed triangle meshes for the replays: a quadcopter, a star, a diamond.

Every mesh is a union of closed shells with outward (counter-clockwise seen from
outside) faces, in its body frame (x forward, y left, z up) [m].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["TriMesh", "quadcopter_mesh", "star_mesh", "diamond_mesh", "signed_volume"]


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: compare fields explicitly
class TriMesh:
    """vertices: (V, 3) float64 [m]; faces: (F, 3) uint32 vertex indices, CCW outward."""

    vertices: NDArray[np.float64]
    faces: NDArray[np.uint32]


def _merge(parts: Sequence[TriMesh]) -> TriMesh:
    offsets = np.cumsum([0] + [p.vertices.shape[0] for p in parts[:-1]])
    vertices = np.concatenate([p.vertices for p in parts])
    faces = np.concatenate([p.faces.astype(np.int64) + off for p, off in zip(parts, offsets, strict=True)])
    return TriMesh(vertices, faces.astype(np.uint32))


def _transform(mesh: TriMesh, *, rot: NDArray[np.float64] | None = None, shift: Sequence[float] = (0, 0, 0)) -> TriMesh:
    v = mesh.vertices if rot is None else mesh.vertices @ np.asarray(rot).T
    return TriMesh(v + np.asarray(shift, dtype=np.float64), mesh.faces)


def _rot_z(angle: float) -> NDArray[np.float64]:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x(angle: float) -> NDArray[np.float64]:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def prism(polygon: NDArray[np.float64], *, z0: float, z1: float) -> TriMesh:
    """Extrude a CCW polygon (k, 2), star-shaped about its vertex mean, from z0 to z1 > z0."""
    k = polygon.shape[0]
    centre = polygon.mean(axis=0)
    ring = np.concatenate([polygon, [centre]])
    bottom = np.column_stack([ring, np.full(k + 1, z0)])
    top = np.column_stack([ring, np.full(k + 1, z1)])
    vertices = np.concatenate([bottom, top])
    cb, ct = k, 2 * k + 1
    faces = []
    for i in range(k):
        j = (i + 1) % k
        faces.append([cb, j, i])  # bottom cap faces -z
        faces.append([ct, k + 1 + i, k + 1 + j])  # top cap faces +z
        faces.append([i, j, k + 1 + j])  # side
        faces.append([i, k + 1 + j, k + 1 + i])
    return TriMesh(vertices, np.array(faces, dtype=np.uint32))


def _rect(lx: float, ly: float) -> NDArray[np.float64]:
    return np.array([[-lx / 2, -ly / 2], [lx / 2, -ly / 2], [lx / 2, ly / 2], [-lx / 2, ly / 2]])


def _circle(radius: float, segments: int) -> NDArray[np.float64]:
    a = 2.0 * np.pi * np.arange(segments) / segments
    return radius * np.column_stack([np.cos(a), np.sin(a)])


def quadcopter_mesh(
    *, arm: float = 0.15, rotor_radius: float = 0.065, body: float = 0.09, segments: int = 20
) -> TriMesh:
    """An X-configuration quadcopter: body box, four arms, four motor hubs and rotor discs.

    arm: hub centre to motor axis [m]; rotor_radius [m]; body: body box side [m].
    Motors sit at (±arm/√2, ±arm/√2); rotor discs are 8 mm thick, 3 cm above the arms.
    The front (+x) arms carry a small nose box so heading is visible.
    """
    parts = [prism(_rect(body, body * 0.8), z0=-0.02, z1=0.025)]
    nose = prism(_rect(0.04, 0.025), z0=-0.01, z1=0.015)
    parts.append(_transform(nose, shift=(body / 2 + 0.02, 0.0, 0.0)))
    for angle in (np.pi / 4, 3 * np.pi / 4, 5 * np.pi / 4, 7 * np.pi / 4):
        rot = _rot_z(angle)
        tip = rot @ np.array([arm, 0.0, 0.0])
        arm_box = prism(_rect(arm, 0.018), z0=-0.006, z1=0.006)
        parts.append(_transform(arm_box, rot=rot, shift=rot @ np.array([arm / 2, 0.0, 0.0])))
        parts.append(_transform(prism(_circle(0.014, segments), z0=-0.012, z1=0.03), shift=tip))
        parts.append(_transform(prism(_circle(rotor_radius, 2 * segments), z0=0.03, z1=0.038), shift=tip))
    return _merge(parts)


def _star_polygon(radius: float, *, points: int = 5, inner: float = 0.42) -> NDArray[np.float64]:
    a = np.pi / 2 + np.pi * np.arange(2 * points) / points
    rad = np.where(np.arange(2 * points) % 2 == 0, radius, inner * radius)
    return np.column_stack([rad * np.cos(a), rad * np.sin(a)])


def star_mesh(*, radius: float = 0.16, thickness: float = 0.03) -> TriMesh:
    """Two crossed five-point stars (in the xz and yz planes), readable from any side."""
    flat = prism(_star_polygon(radius), z0=-thickness / 2, z1=thickness / 2)
    upright = _transform(flat, rot=_rot_x(np.pi / 2))  # star in the xz plane
    return _merge([upright, _transform(upright, rot=_rot_z(np.pi / 2))])


def diamond_mesh(*, radius: float = 0.07) -> TriMesh:
    """A regular octahedron (formation-centre marker)."""
    v = radius * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
    f = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    return TriMesh(v, np.array(f, dtype=np.uint32))


def signed_volume(mesh: TriMesh) -> float:
    """Σ over faces of det[a, b, c]/6 [m³]: the enclosed volume for closed outward shells."""
    tri = mesh.vertices[mesh.faces.astype(np.int64)]
    return float(np.sum(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))) / 6.0)
