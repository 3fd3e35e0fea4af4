"""Negative-imaginary test: the paper's N(s) passes, each counter-example fails for its reason."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from theory_cases import N_PAPER

from niswarm.models import (
    NICheckMethod,
    NICondition,
    StateSpace,
    TransferFunction,
    check_sni,
    imaginary_part_margin,
    realise,
)


def conditions(report) -> set[NICondition]:
    return {f.condition for f in report.failures}


def test_paper_controller_is_sni_with_negative_dc_gain() -> None:
    report = check_sni(N_PAPER)
    assert report.ok and report.sni and report.dc_gain_negative
    assert report.failures == ()
    assert report.method is NICheckMethod.SISO_EXACT
    assert report.dc_gain == pytest.approx(-0.1, rel=1e-15)
    assert report.high_frequency_gain == -1.0


def test_margin_is_minus_twice_imaginary_part() -> None:
    # j[N - N*] = -2 Im N = 18 w / (100 + w^2) for the paper's N(s).
    w = np.logspace(-3, 3, 13)
    np.testing.assert_allclose(imaginary_part_margin(N_PAPER, w), 18 * w / (100 + w**2),
                               rtol=1e-12)


def test_realised_paper_controller_is_sni() -> None:
    report = check_sni(realise(N_PAPER))
    assert report.ok and report.method is NICheckMethod.SISO_EXACT


def test_rhp_pole_only() -> None:
    # 1/(s-1): Im N(jw) = -w/(1+w^2) < 0 and N(0) = -1 < 0, but a pole at s = 1.
    report = check_sni(TransferFunction((1.0,), (1.0, -1.0)))
    assert conditions(report) == {NICondition.UNSTABLE_POLE}
    assert "s = 1" in report.failures[0].message


def test_issue_rhp_example_reports_the_pole() -> None:
    # -(s+1)/(s-10) also has Im N > 0 and N(0) = 0.1 > 0; the pole must be among them.
    report = check_sni(TransferFunction((-1.0, -1.0), (1.0, -10.0)))
    assert NICondition.UNSTABLE_POLE in conditions(report)
    assert "s = 10" in report.failed(NICondition.UNSTABLE_POLE)[0].message


def test_positive_imaginary_part_on_low_band_only() -> None:
    # -(s^2+s+1)/(s^2+3s+2): Im N(jw) = -w (2w^2 - 1)/|d(jw)|^2 > 0 for w < 1/sqrt 2;
    # stable poles -1, -2; N(0) = -1/2.
    report = check_sni(TransferFunction((-1.0, -1.0, -1.0), (1.0, 3.0, 2.0)))
    assert conditions(report) == {NICondition.IMAG_PART_POSITIVE}
    failure = report.failures[0]
    assert failure.band is not None
    assert failure.band[0] == 0.0
    assert failure.band[1] == pytest.approx(1 / np.sqrt(2), rel=1e-12)  # polynomial root
    assert 0 < failure.omega < 1 / np.sqrt(2)


def _mid_band_example() -> TransferFunction:
    # 1/(s+1) - 3/(s+10) + 5/(s+100) - 1: stable, N(0) = -0.25, N(inf) = -1, and
    # Im N(jw) = -w [1/(1+w^2) - 3/(100+w^2) + 5/(1e4+w^2)] > 0 around w = 10.
    num = (np.polymul([1.0], np.polymul([1, 10], [1, 100]))
           - 3 * np.polymul([1, 1], [1, 100]) + 5 * np.polymul([1, 1], [1, 10]))
    den = np.polymul(np.polymul([1, 1], [1, 10]), [1, 100])
    return TransferFunction(tuple(np.polysub(num, den)), tuple(den.astype(float)))


def test_positive_imaginary_part_on_inner_band_matches_bracketing() -> None:
    tf = _mid_band_example()
    report = check_sni(tf)
    assert conditions(report) == {NICondition.IMAG_PART_POSITIVE}
    lo, hi = report.failures[0].band
    # Independent: sign changes of Im N on a dense grid, refined by brentq.
    grid = np.logspace(-3, 4, 20001)
    im = np.imag(tf(1j * grid))
    flips = np.flatnonzero(np.diff(np.sign(im)) != 0)
    edges = [brentq(lambda w: np.imag(tf(1j * w)), grid[k], grid[k + 1], xtol=1e-14)
             for k in flips]
    assert len(edges) == 2
    np.testing.assert_allclose([lo, hi], edges, rtol=1e-9)  # root finding accuracy
    assert lo < report.failures[0].omega < hi
    assert np.imag(tf(1j * report.failures[0].omega)) > 0


def test_positive_dc_gain_only() -> None:
    # 1/(s+1) is SNI (Im = -w/(1+w^2)) with N(0) = 1 > 0.
    report = check_sni(TransferFunction((1.0,), (1.0, 1.0)))
    assert conditions(report) == {NICondition.DC_GAIN_NOT_NEGATIVE}
    assert report.sni and not report.ok
    assert report.failures[0].omega == 0.0


def test_issue_positive_dc_example_fails_imaginary_part_too() -> None:
    # (s+1)/(s+10): Im N(jw) = +9w/(100+w^2) > 0 everywhere and N(0) = 0.1 > 0.
    report = check_sni(TransferFunction((1.0, 1.0), (1.0, 10.0)))
    assert conditions(report) == {NICondition.IMAG_PART_POSITIVE,
                                  NICondition.DC_GAIN_NOT_NEGATIVE}
    assert report.failed(NICondition.IMAG_PART_POSITIVE)[0].band == (0.0, np.inf)


def test_constant_gain_is_not_strictly_ni() -> None:
    # N(s) = -1: Im N = 0 for every w, so u = -sigma xi leaves s^2 + sigma lam undamped.
    report = check_sni(TransferFunction((-1.0,), (1.0,)))
    assert conditions(report) == {NICondition.IMAG_PART_ZERO}


def test_integrator_pole_on_axis() -> None:
    # 1/s: Im N(jw) = -1/w < 0 but the pole at 0 is not in the open LHP; N(0) undefined.
    report = check_sni(TransferFunction((1.0,), (1.0, 0.0)))
    assert conditions(report) == {NICondition.UNSTABLE_POLE, NICondition.DC_GAIN_NOT_NEGATIVE}
    assert report.dc_gain is None


def test_hidden_unstable_mode_of_state_space_is_caught() -> None:
    # Transfer function -(s+1)/(s+10), plus an uncontrollable mode at s = +2.
    ss = StateSpace([[-10.0, 0.0], [0.0, 2.0]], [[1.0], [0.0]], [[9.0, 1.0]], [[-1.0]])
    report = check_sni(ss)
    assert conditions(report) == {NICondition.UNSTABLE_POLE}
    assert check_sni(ss.minimal()).ok


# MIMO: N(s) = D + C (sI - A)^-1 B with A symmetric and C = B^T = I gives
# j(N - N*) = 2w (w^2 I + A^2)^-1 > 0; lambda_min = 2w / (w^2 + mu_max^2).
A_SYM = np.array([[-2.0, 1.0], [1.0, -3.0]])
MU_MAX2 = ((5 + np.sqrt(5)) / 2) ** 2  # largest |eigenvalue of A_SYM|, squared


def test_mimo_sni_example() -> None:
    ss = StateSpace(A_SYM, np.eye(2), np.eye(2), -np.eye(2))
    report = check_sni(ss)
    assert report.ok and report.method is NICheckMethod.MIMO_GRID
    # N(0) = -I + (-A)^-1 = -I + [[3, 1], [1, 2]]/5.
    np.testing.assert_allclose(report.dc_gain, -np.eye(2) + np.array([[3, 1], [1, 2]]) / 5,
                               rtol=1e-14)
    w = np.logspace(-2, 2, 9)
    np.testing.assert_allclose(imaginary_part_margin(ss, w), 2 * w / (w**2 + MU_MAX2),
                               rtol=1e-10)


def test_mimo_sign_flip_fails_imaginary_part_only() -> None:
    # C = -I flips j(N - N*); N(0) = -I - (-A)^-1 stays negative definite.
    report = check_sni(StateSpace(A_SYM, np.eye(2), -np.eye(2), -np.eye(2)))
    assert conditions(report) == {NICondition.IMAG_PART_POSITIVE}


def test_mimo_positive_dc_gain_only() -> None:
    # D = 0: N(0) = (-A)^-1 > 0.
    report = check_sni(StateSpace(A_SYM, np.eye(2), np.eye(2), np.zeros((2, 2))))
    assert conditions(report) == {NICondition.DC_GAIN_NOT_NEGATIVE}


def test_mimo_unstable_pole_only() -> None:
    # A = diag(1, -2): imaginary part still 2w (w^2 + A^2)^-1 > 0; N(0) = -2I - A^-1 < 0.
    report = check_sni(StateSpace(np.diag([1.0, -2.0]), np.eye(2), np.eye(2), -2 * np.eye(2)))
    assert conditions(report) == {NICondition.UNSTABLE_POLE}


def test_mimo_not_square() -> None:
    report = check_sni(StateSpace([[-1.0]], [[1.0]], [[1.0], [2.0]], [[0.0], [0.0]]))
    assert conditions(report) == {NICondition.NOT_SQUARE}


# Property: the exact SISO decision agrees with a dense frequency grid.
_log_mag = st.floats(-2.0, 2.0).map(lambda x: 10.0**x)


@settings(max_examples=60, deadline=None)
@given(poles=st.lists(_log_mag, min_size=1, max_size=4),
       zeros=st.lists(st.tuples(_log_mag, st.booleans()), max_size=4),
       gain=st.floats(0.1, 10.0), negative=st.booleans())
def test_exact_imaginary_test_agrees_with_dense_grid(poles, zeros, gain, negative) -> None:
    zeros = zeros[: len(poles)]
    zero_roots = [z if rhp else -z for z, rhp in zeros]
    num = (-gain if negative else gain) * np.poly(zero_roots) if zero_roots else \
        np.array([-gain if negative else gain])
    tf = TransferFunction(tuple(np.atleast_1d(num)), tuple(np.poly([-p for p in poles])))
    bands = [f.band for f in check_sni(tf).failed(NICondition.IMAG_PART_POSITIVE)]
    w = np.logspace(-5, 5, 20001)
    values = tf(1j * w)
    im = np.imag(values)
    clearly_positive = im > 1e-9 * np.abs(values)
    # Band edges are roots found to ~1e-7 relative: compare away from them.
    near = np.zeros_like(w, dtype=bool)
    strictly_inside = np.zeros_like(w, dtype=bool)
    for lo, hi in bands:
        near |= (w >= lo * (1 - 1e-6)) & (w <= hi * (1 + 1e-6))
        strictly_inside |= (w > lo * (1 + 1e-6)) & (w < hi * (1 - 1e-6))
    # Every grid point with clearly positive Im N lies in a reported band ...
    assert not np.any(clearly_positive & ~near)
    # ... and every reported band holds Im N >= 0 wherever the grid samples it.
    assert np.all(im[strictly_inside] >= -1e-9 * np.abs(values[strictly_inside]))


def test_imaginary_part_touching_zero_is_reported_at_its_frequency() -> None:
    # a/(s+1) + b/(s+3) + c/(s+10) with a, b, c chosen so Im N(jw) = -w (w^2-1)^2 / |d|^2
    # (coefficient matching in x = w^2); subtract 1 so N(0) < 0.  Im N = 0 only at w = 1.
    def pair(r1: float, r2: float) -> np.ndarray:
        return np.polymul([1.0, r1], [1.0, r2])

    a, b, c = np.linalg.solve(np.column_stack([pair(9, 100), pair(1, 100), pair(1, 9)]),
                              [1.0, -2.0, 1.0])
    num = a * pair(3, 10) + b * pair(1, 10) + c * pair(1, 3)
    den = np.polymul(pair(1, 3), [1.0, 10.0])
    report = check_sni(TransferFunction(tuple(np.polysub(num, den)), tuple(den)))
    assert conditions(report) == {NICondition.IMAG_PART_ZERO}
    assert report.failures[0].omega == pytest.approx(1.0, rel=1e-6)  # double-root accuracy
