"""Replay meshes are closed, outward-oriented shells of the analytic size and volume."""

from __future__ import annotations

import numpy as np

from niswarm.viz._mesh import diamond_mesh, prism, quadcopter_mesh, signed_volume, star_mesh


def _ngon_area(r: float, n: int) -> float:
    return 0.5 * n * r * r * np.sin(2 * np.pi / n)


def _closed(mesh) -> bool:
    """Every undirected edge is shared by exactly two faces, traversed once each way."""
    f = mesh.faces.astype(np.int64)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    fwd = {tuple(e) for e in directed.tolist()}
    return len(fwd) == directed.shape[0] and all((b, a) in fwd for a, b in fwd)


def test_prism_volume_and_orientation() -> None:
    sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    m = prism(sq, z0=0.0, z1=0.5)
    assert _closed(m)
    assert abs(signed_volume(m) - 1.0) < 1e-12  # 2 × 1 × 0.5 m³, positive ⇒ outward faces


def test_quadcopter_is_body_arms_and_rotors() -> None:
    arm, rotor, body, seg = 0.15, 0.065, 0.09, 20
    m = quadcopter_mesh(arm=arm, rotor_radius=rotor, body=body, segments=seg)
    assert _closed(m)
    vol = (body * body * 0.8 * 0.045 + 0.04 * 0.025 * 0.025 + 4 * arm * 0.018 * 0.012
           + 4 * _ngon_area(0.014, seg) * 0.042 + 4 * _ngon_area(rotor, 2 * seg) * 0.008)
    assert abs(signed_volume(m) - vol) < 1e-12  # sum of the shells' analytic volumes
    reach = arm / np.sqrt(2) + rotor  # motor axis at (±arm/√2, ±arm/√2), disc radius beyond
    np.testing.assert_allclose(np.abs(m.vertices[:, :2]).max(axis=0), [reach, reach], rtol=0, atol=1e-12)
    assert m.vertices[:, 2].max() == 0.038  # rotor discs on top


def test_star_and_diamond() -> None:
    r, th = 0.16, 0.03
    s = star_mesh(radius=r, thickness=th)
    assert _closed(s)
    area = 5 * r * (0.42 * r) * np.sin(np.pi / 5)  # ten triangles (R, r_in, angle π/5)
    assert abs(signed_volume(s) - 2 * area * th) < 1e-12
    assert abs(s.vertices[:, 2].max() - r) < 1e-12  # upright: a point at the top
    d = diamond_mesh(radius=0.07)
    assert _closed(d) and abs(signed_volume(d) - 4 / 3 * 0.07**3) < 1e-15
