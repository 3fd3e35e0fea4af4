"""Tracking error, settling time and peak on signals with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from niswarm.models import peak, settle_time, tracking_error, worst_agent_error


def test_tracking_error_subtracts_formation_and_target_mixture() -> None:
    rng = np.random.default_rng(3)
    h, r = rng.normal(size=(5, 2, 3)), rng.normal(size=(5, 3, 3))
    eta = np.array([[0.5, 0.5, 0.0], [0.0, 0.0, 1.0]])
    offset = np.array([0.1, -0.2, 0.3])
    y = h + np.stack([0.5 * r[:, 0] + 0.5 * r[:, 1], r[:, 2]], axis=1) + offset
    e = tracking_error(y, h, r, eta)
    np.testing.assert_allclose(e, np.broadcast_to(offset, (5, 2, 3)), atol=1e-14)
    np.testing.assert_allclose(worst_agent_error(e), np.full(5, np.linalg.norm(offset)),
                               rtol=1e-14)


def test_tracking_error_checks_shapes() -> None:
    with pytest.raises(ValueError, match="'eta'"):
        tracking_error(np.zeros((4, 2, 3)), np.zeros((4, 2, 3)), np.zeros((4, 1, 3)),
                       np.ones((3, 1)))


def test_settle_time_interpolates_the_last_crossing() -> None:
    # e^-t crosses 0.05 at ln 20; linear interpolation on a 1 ms grid: error < 1e-6 s.
    t = np.linspace(0.0, 10.0, 10001)
    assert settle_time(t, np.exp(-t), 0.05) == pytest.approx(np.log(20.0), abs=1e-6)
    # A late bump above the threshold moves the answer to its end (t = 6 exactly).
    bumped = np.exp(-t) + 0.2 * ((t > 5.0) & (t < 6.0))
    assert settle_time(t, bumped, 0.05) == pytest.approx(6.0, abs=1e-3)


def test_settle_time_edge_cases() -> None:
    t = np.linspace(0.0, 1.0, 11)
    assert settle_time(t, np.full(11, 0.01), 0.05) == 0.0
    assert settle_time(t, np.linspace(0.0, 1.0, 11), 0.5) is None


def test_peak_of_a_sine() -> None:
    t = np.linspace(0.0, np.pi, 100001)
    value, when = peak(t, 2.0 * np.sin(t))
    assert value == pytest.approx(2.0, abs=1e-9)
    assert when == pytest.approx(np.pi / 2, abs=1e-4)  # grid spacing 3e-5
