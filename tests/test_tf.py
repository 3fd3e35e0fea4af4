"""Transfer functions, state space, minimal realisation and exact ZOH discretisation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.signal as ssig
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from theory_cases import N_PAPER

from niswarm.models import LTIError, StateSpace, TransferFunction, discretise_zoh, realise

OMEGAS = np.array([0.01, 0.1, 1.0, 3.0, 10.0, 100.0, 1e4])


def test_paper_controller_gains() -> None:
    # N(s) = -(s+1)/(s+10): N(0) = -1/10, N(inf) = -1, single pole at -10 (exact).
    assert N_PAPER.dc_gain == pytest.approx(-0.1, rel=1e-15)
    assert N_PAPER.high_frequency_gain == -1.0
    np.testing.assert_allclose(N_PAPER.poles(), [-10.0], rtol=1e-15)
    np.testing.assert_allclose(N_PAPER.zeros(), [-1.0], rtol=1e-15)


def test_paper_controller_imaginary_part() -> None:
    # Im N(jw) = -9w / (100 + w^2) by hand; a few ulps of rounding.
    values = N_PAPER(1j * OMEGAS)
    np.testing.assert_allclose(np.imag(values), -9 * OMEGAS / (100 + OMEGAS**2), rtol=1e-13)
    # Re N(jw) = -(10 + w^2) / (100 + w^2) by hand.
    np.testing.assert_allclose(np.real(values), -(10 + OMEGAS**2) / (100 + OMEGAS**2),
                               rtol=1e-13)
    assert isinstance(N_PAPER(2j), complex)


@pytest.mark.parametrize(("num", "den", "fragment"), [
    ((1.0,), (0.0, 1.0), "leading coefficient"),
    ((1.0, 0.0, 0.0), (1.0, 1.0), "proper"),
    ((np.nan,), (1.0, 1.0), "'num'"),
    ((1.0,), (1.0, np.inf), "'den'"),
    ((), (1.0,), "'num'"),
])
def test_transfer_function_rejects_bad_coefficients(num, den, fragment) -> None:
    with pytest.raises(LTIError, match=fragment):
        TransferFunction(num, den)
    assert issubclass(LTIError, ValueError)


def test_leading_zeros_of_numerator_are_dropped() -> None:
    tf = TransferFunction((0.0, 0.0, 2.0), (1.0, 3.0))
    assert tf.num == (2.0,)


def test_dc_gain_with_pole_at_origin_raises() -> None:
    with pytest.raises(LTIError, match="pole at s = 0"):
        _ = TransferFunction((1.0,), (1.0, 0.0)).dc_gain


def test_realise_paper_controller_is_first_order_with_feedthrough() -> None:
    ss = realise(N_PAPER)
    assert ss.n_states == 1
    # Controllable canonical form of -1 + 9/(s+10), exact.
    np.testing.assert_array_equal(ss.A, [[-10.0]])
    np.testing.assert_array_equal(ss.B, [[1.0]])
    np.testing.assert_array_equal(ss.C, [[9.0]])
    np.testing.assert_array_equal(ss.D, [[-1.0]])


def test_realise_cancels_common_roots() -> None:
    # -(s+1)(s+2) / ((s+10)(s+2)) is N_PAPER after cancelling s = -2.
    tf = TransferFunction((-1.0, -3.0, -2.0), (1.0, 12.0, 20.0))
    ss = realise(tf)
    assert ss.n_states == 1
    np.testing.assert_allclose(ss(1j * OMEGAS)[:, 0, 0], N_PAPER(1j * OMEGAS), rtol=1e-12)


def test_realise_matches_frequency_response_third_order() -> None:
    tf = TransferFunction((2.0, -1.0, 3.0, 0.5), (1.0, 6.0, 11.0, 6.0))
    ss = realise(tf)
    assert ss.n_states == 3
    # Solve-based evaluation vs polyval: round-off of a 3x3 solve.
    np.testing.assert_allclose(ss(1j * OMEGAS)[:, 0, 0], tf(1j * OMEGAS), rtol=1e-11)
    back = ss.to_transfer_function()
    np.testing.assert_allclose(back.num, tf.num, rtol=1e-12)
    np.testing.assert_allclose(back.den, tf.den, rtol=1e-12)


def test_static_gain_realisation() -> None:
    ss = realise(TransferFunction((-3.0,), (2.0,)))
    assert ss.n_states == 0
    assert ss.D[0, 0] == -1.5
    Ad, Bd = discretise_zoh(ss, 0.01)
    assert Ad.shape == (0, 0) and Bd.shape == (0, 1)


def test_state_space_is_read_only_and_checks_shapes() -> None:
    ss = StateSpace.from_matrices([[-1.0]], [[1.0]], [[2.0]], [[0.0]])
    with pytest.raises(ValueError):
        ss.A[0, 0] = 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        ss.A = np.eye(1)  # type: ignore[misc]
    with pytest.raises(LTIError, match="'B' must have shape"):
        StateSpace.from_matrices([[-1.0, 0.0], [0.0, -2.0]], [[1.0]], [[1.0, 1.0]], [[0.0]])
    with pytest.raises(LTIError, match="'C' must have shape"):
        StateSpace.from_matrices([[-1.0]], [[1.0]], [[1.0, 1.0]], [[0.0]])


def test_minimal_removes_hidden_modes() -> None:
    # Mode at -3 is uncontrollable (B row 0), mode at -5 unobservable (C column 0).
    A = np.diag([-1.0, -3.0, -5.0])
    ss = StateSpace(A, np.array([[1.0], [0.0], [1.0]]), np.array([[2.0, 1.0, 0.0]]),
                    np.array([[0.5]]))
    red = ss.minimal()
    assert red.n_states == 1
    np.testing.assert_allclose(np.linalg.eigvals(red.A), [-1.0], rtol=1e-12)
    np.testing.assert_allclose(red(1j * OMEGAS), ss(1j * OMEGAS), rtol=1e-12)


def test_zoh_scalar_matches_closed_form() -> None:
    # x' = a x + b u: Ad = e^{ah}, Bd = b (e^{ah} - 1)/a.
    a, b, h = -10.0, 1.0, 0.01
    Ad, Bd = discretise_zoh(StateSpace([[a]], [[b]], [[1.0]], [[0.0]]), h)
    assert Ad[0, 0] == pytest.approx(np.exp(a * h), rel=1e-14)
    assert Bd[0, 0] == pytest.approx(b * (np.exp(a * h) - 1) / a, rel=1e-13)


def test_zoh_double_integrator_is_exact() -> None:
    h = 0.037
    ss = StateSpace([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
    Ad, Bd = discretise_zoh(ss, h)
    np.testing.assert_allclose(Ad, [[1.0, h], [0.0, 1.0]], atol=1e-16)
    np.testing.assert_allclose(Bd, [[h * h / 2], [h]], rtol=1e-14)


def test_zoh_matches_scipy_cont2discrete() -> None:
    ss = realise(TransferFunction((2.0, -1.0, 3.0, 0.5), (1.0, 6.0, 11.0, 6.0)))
    Ad, Bd = discretise_zoh(ss, 0.02)
    Ad_ref, Bd_ref, *_ = ssig.cont2discrete((ss.A, ss.B, ss.C, ss.D), 0.02, method="zoh")
    np.testing.assert_allclose(Ad, Ad_ref, atol=1e-14)
    np.testing.assert_allclose(Bd, Bd_ref, atol=1e-14)


def test_zoh_rejects_non_positive_step() -> None:
    with pytest.raises(LTIError, match="'step' must be > 0"):
        discretise_zoh(realise(N_PAPER), 0.0)


@settings(max_examples=50, deadline=None)
@given(poles=st.lists(st.floats(-2.0, 2.0).map(lambda x: -(10.0**x)), min_size=1, max_size=4),
       num=st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=5))
def test_realise_reproduces_any_proper_transfer_function(poles, num) -> None:
    num = num[: len(poles) + 1]
    assume(abs(num[0]) > 1e-3)
    tf = TransferFunction(tuple(num), tuple(np.poly(poles)))
    ss = realise(tf)
    assert ss.n_states <= len(poles)
    w = np.logspace(-2, 2, 7)
    expected = tf(1j * w)
    # Cancellation tolerance 1e-7 on roots: responses agree to ~1e-6 of their size.
    np.testing.assert_allclose(ss(1j * w)[:, 0, 0], expected,
                               atol=1e-6 * (1 + np.max(np.abs(expected))))
