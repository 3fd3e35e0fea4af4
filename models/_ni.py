"""Negative-imaginary tests: is ``N(s)`` strictly negative imaginary with ``N(0) < 0``?

Theorem 2 of the paper needs an SNI controller ``N(s)`` (Definition 2) with a negative
DC gain.  :func:`check_sni` tests each condition and reports every failure with the
frequency where it fails:

* poles: every pole in the open left half plane (``Re s < 0``);
* imaginary part: SISO ``Im N(jw) < 0`` on ``(0, inf)``, decided exactly from the
  positive real roots of the numerator polynomial of ``Im N(jw)`` (no grid); MIMO
  ``lambda_min(j(N(jw) - N(jw)*)) >= 0`` on a dense logarithmic grid;
* DC gain: ``N(0) < 0`` (MIMO: ``N(0)`` negative definite).

The SISO test is strict (``Im N(jw) = 0`` at some ``w > 0`` fails): the paper's
Definition 2 writes ``>= 0`` but the proof of Theorem 2 (Case II) uses the strict
inequality, and ``N(s) = -1`` (``Im N = 0`` everywhere) gives a marginally stable loop.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._tf import LTIError, StateSpace, TransferFunction

__all__ = [
    "NICheckMethod",
    "NICondition",
    "NIFailure",
    "NIReport",
    "check_sni",
    "imaginary_part_margin",
]

_POLE_TOL = 1e-10
_ROOT_REL_TOL = 1e-5


class NICondition(enum.Enum):
    """Which condition of Theorem 2's controller requirement failed.

    ``NOT_PROPER`` is for callers validating raw coefficients (a :class:`TransferFunction`
    is proper by construction, so :func:`check_sni` never reports it); ``IMAG_PART_ZERO``
    marks ``Im N(jw) = 0`` at some ``w > 0`` (or everywhere), which strict SNI excludes.
    """

    NOT_PROPER = "not_proper"
    NOT_SQUARE = "not_square"
    UNSTABLE_POLE = "unstable_pole"
    IMAG_PART_POSITIVE = "imag_part_positive"
    IMAG_PART_ZERO = "imag_part_zero"
    DC_GAIN_NOT_NEGATIVE = "dc_gain_not_negative"


class NICheckMethod(enum.Enum):
    SISO_EXACT = "siso_exact"
    MIMO_GRID = "mimo_grid"


@dataclass(frozen=True, slots=True)
class NIFailure:
    """One failed condition; ``omega`` [rad/s] locates it, ``band`` the failing interval."""

    condition: NICondition
    omega: float | None
    message: str
    band: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True, eq=False)
class NIReport:
    """Result of :func:`check_sni`.

    ``ok``: SNI and ``N(0) < 0`` (what Theorem 2 needs); ``sni``: SNI alone.
    ``dc_gain`` is ``N(0)`` (float for SISO, ``(p, p)`` array for MIMO, ``None`` when
    ``N`` has a pole at 0); ``high_frequency_gain`` likewise ``N(inf)``.
    """

    failures: tuple[NIFailure, ...]
    method: NICheckMethod
    poles: tuple[complex, ...]
    dc_gain: float | NDArray[np.float64] | None
    high_frequency_gain: float | NDArray[np.float64]

    @property
    def ok(self) -> bool:
        return not self.failures

    @property
    def sni(self) -> bool:
        return all(f.condition is NICondition.DC_GAIN_NOT_NEGATIVE for f in self.failures)

    @property
    def dc_gain_negative(self) -> bool:
        return all(f.condition is not NICondition.DC_GAIN_NOT_NEGATIVE for f in self.failures)

    def failed(self, condition: NICondition) -> tuple[NIFailure, ...]:
        """The failures of one condition."""
        return tuple(f for f in self.failures if f.condition is condition)


def check_sni(system: TransferFunction | StateSpace, *, mimo_grid: int = 4000) -> NIReport:
    """Test ``system`` for SNI (Definition 2) and ``N(0) < 0``; report every failure.

    A :class:`TransferFunction` is tested after cancelling common roots (the realised
    controller is minimal).  A :class:`StateSpace` is tested on all eigenvalues of its
    ``A`` (hidden unstable modes would still run in an FMU).  SISO state spaces use the
    exact test on their transfer function; MIMO ones a log grid of ``mimo_grid``
    frequencies spanning 4 decades beyond the slowest and fastest pole moduli.
    """
    if isinstance(system, TransferFunction):
        reduced = system.minimal()
        return _check_siso(reduced, reduced.poles())
    if system.n_inputs != system.n_outputs:
        failure = NIFailure(NICondition.NOT_SQUARE, None,
                            f"N(s) must be square (got {system.n_outputs} outputs x "
                            f"{system.n_inputs} inputs)")
        return NIReport((failure,), NICheckMethod.MIMO_GRID, tuple(system.poles()), None,
                        np.array(system.D))
    if system.is_siso:
        return _check_siso(system.to_transfer_function().minimal(), system.poles())
    if mimo_grid < 10:
        raise ValueError(f"'mimo_grid' must be >= 10 (got {mimo_grid})")
    return _check_mimo(system, mimo_grid=mimo_grid)


def imaginary_part_margin(system: TransferFunction | StateSpace,
                          omega: ArrayLike) -> NDArray[np.float64]:
    """``lambda_min(j(N(jw) - N(jw)*))`` at each ``omega`` [rad/s]; SISO: ``-2 Im N(jw)``.

    SNI needs it positive on ``(0, inf)``.  Shape of ``omega``.
    """
    w = np.asarray(omega, dtype=float)
    if isinstance(system, TransferFunction):
        return -2.0 * np.imag(np.asarray(system(1j * w)))
    N = system(1j * w)
    H = 1j * (N - np.conj(np.swapaxes(N, -1, -2)))
    return np.linalg.eigvalsh(H)[..., 0]


def _pole_failures(poles: NDArray[np.complex128]) -> list[NIFailure]:
    failures = []
    for p in poles:
        if p.real > -_POLE_TOL * max(1.0, abs(p)):
            on_axis = abs(p.real) <= _POLE_TOL * max(1.0, abs(p))
            where = "on the imaginary axis" if on_axis else "in the right half plane"
            failures.append(NIFailure(
                NICondition.UNSTABLE_POLE, abs(p.imag) if on_axis else None,
                f"pole s = {_cstr(p)} is {where}: SNI needs every pole in Re s < 0"))
    return failures


def _dc_gain(system: TransferFunction | StateSpace, failures: list[NIFailure]) -> Any:
    """N(0), or None with a failure appended when s = 0 is a pole."""
    try:
        return system.dc_gain
    except LTIError:
        failures.append(NIFailure(NICondition.DC_GAIN_NOT_NEGATIVE, 0.0,
                                  "N(s) has a pole at s = 0: N(0) is undefined"))
        return None


def _check_siso(tf: TransferFunction, poles: NDArray[np.complex128]) -> NIReport:
    failures = _pole_failures(poles)
    failures += _siso_imag_failures(tf)
    dc = _dc_gain(tf, failures)
    if dc is not None and not dc < 0:
        failures.append(NIFailure(NICondition.DC_GAIN_NOT_NEGATIVE, 0.0,
                                  f"N(0) must be < 0 (got {dc:.6g})"))
    return NIReport(tuple(failures), NICheckMethod.SISO_EXACT,
                    tuple(complex(p) for p in poles), dc, tf.high_frequency_gain)


def _imag_numerator_in_w2(tf: TransferFunction) -> NDArray[np.float64]:
    """Coefficients (ascending in x = w^2) of Q with Im[n(jw) d(-jw)] = w Q(w^2)."""
    jpow = np.array([1, 1j, -1, -1j])
    num = np.asarray(tf.num[::-1], dtype=complex) * jpow[np.arange(len(tf.num)) % 4]
    den = np.asarray(tf.den[::-1], dtype=complex) * np.conj(jpow[np.arange(len(tf.den)) % 4])
    prod = np.imag(np.convolve(num, den))
    # Each coefficient is a sum of products: it is round-off when it is tiny compared
    # with the sum of the magnitudes of those products.
    size = np.convolve(np.abs(num), np.abs(den))
    q = prod[1::2].copy()
    q[np.abs(q) <= 1e-13 * size[1::2]] = 0.0
    return q


def _siso_imag_failures(tf: TransferFunction) -> list[NIFailure]:
    q = _imag_numerator_in_w2(tf)
    nz = np.flatnonzero(q)
    if nz.size == 0:
        return [NIFailure(NICondition.IMAG_PART_ZERO, None,
                          "Im N(jw) = 0 for every w: N(s) is not strictly negative imaginary")]
    q = q[: nz[-1] + 1]
    roots = np.roots(q[::-1]) if q.size > 1 else np.zeros(0)
    real = _merge_clusters(np.sort([r.real for r in roots if _is_positive_real_root(q, r)]))
    probes = _probe_points(real)
    signs = np.sign(np.polyval(q[::-1], probes))
    failures: list[NIFailure] = []
    edges = np.concatenate([[0.0], real, [np.inf]])
    for k, sgn in enumerate(signs):
        if sgn > 0:
            lo, hi = np.sqrt(edges[k]), np.sqrt(edges[k + 1])
            w = _worst_in_band(tf, lo, hi)
            failures.append(NIFailure(
                NICondition.IMAG_PART_POSITIVE, w,
                f"Im N(jw) > 0 for w in ({lo:.6g}, {hi:.6g}) rad/s "
                f"(e.g. Im N(j{w:.6g}) = {np.imag(tf(1j * w)):.6g}): SNI needs Im N(jw) < 0",
                band=(float(lo), float(hi))))
    for k, x in enumerate(real):
        if signs[k] < 0 and signs[k + 1] < 0:
            w = float(np.sqrt(x))
            failures.append(NIFailure(
                NICondition.IMAG_PART_ZERO, w,
                f"Im N(jw) touches 0 at w = {w:.6g} rad/s: SNI needs Im N(jw) < 0"))
    return failures


def _is_positive_real_root(q: NDArray[np.float64], r: complex) -> bool:
    """``r`` is (numerically) a positive real root of ``Q`` (ascending coefficients).

    Multiple roots split into nearby or complex pairs at ~sqrt(eps); accept a root whose
    imaginary part is small and where ``|Q(Re r)|`` is round-off compared with
    ``sum |q_k| x^k``.
    """
    x = r.real
    if x <= 0 or abs(r.imag) > _ROOT_REL_TOL * abs(r):
        return False
    value = np.polyval(q[::-1], x)
    size = np.polyval(np.abs(q[::-1]), x)
    return bool(abs(value) <= 1e-7 * size)


def _merge_clusters(roots: NDArray[np.float64]) -> NDArray[np.float64]:
    """Merge roots closer than ``_ROOT_REL_TOL`` (relative): a multiple root splits."""
    merged: list[list[float]] = []
    for r in roots:
        if merged and r - merged[-1][-1] <= _ROOT_REL_TOL * r:
            merged[-1].append(float(r))
        else:
            merged.append([float(r)])
    return np.array([float(np.exp(np.mean(np.log(c)))) for c in merged])


def _probe_points(roots: NDArray[np.float64]) -> NDArray[np.float64]:
    if roots.size == 0:
        return np.array([1.0])
    mids = np.sqrt(roots[:-1] * roots[1:])
    return np.concatenate([[roots[0] / 2.0], mids, [roots[-1] * 2.0]])


def _worst_in_band(tf: TransferFunction, lo: float, hi: float) -> float:
    a = np.log10(lo) if lo > 0 else np.log10(hi) - 6 if np.isfinite(hi) else -6.0
    b = np.log10(hi) if np.isfinite(hi) else max(a, 0.0) + 6
    w = np.logspace(a, b, 2001)[1:-1]
    return float(w[int(np.argmax(np.imag(np.asarray(tf(1j * w)))))])


def _check_mimo(ss: StateSpace, *, mimo_grid: int) -> NIReport:
    poles = ss.poles()
    failures = _pole_failures(poles)
    moduli = np.abs(poles[np.abs(poles) > 0])
    lo = np.min(moduli) if moduli.size else 1.0
    hi = np.max(moduli) if moduli.size else 1.0
    w = np.logspace(np.log10(lo) - 4, np.log10(hi) + 4, mimo_grid)
    N = ss(1j * w)
    margin = np.linalg.eigvalsh(1j * (N - np.conj(np.swapaxes(N, -1, -2))))[:, 0]
    tol = 1e-12 * (1.0 + np.linalg.norm(N, axis=(1, 2)))
    failures += _grid_bands(w, margin, tol)
    dc = _dc_gain(ss, failures)
    if dc is not None:
        top = float(np.max(np.linalg.eigvalsh((dc + dc.T) / 2)))
        if not top < 0:
            failures.append(NIFailure(
                NICondition.DC_GAIN_NOT_NEGATIVE, 0.0,
                f"N(0) must be negative definite (largest eigenvalue {top:.6g})"))
    return NIReport(tuple(failures), NICheckMethod.MIMO_GRID, tuple(complex(p) for p in poles),
                    dc, np.array(ss.D))


def _grid_bands(w: NDArray[np.float64], margin: NDArray[np.float64],
                tol: NDArray[np.float64]) -> list[NIFailure]:
    bad = margin < -tol
    failures = []
    k = 0
    while k < w.size:
        if not bad[k]:
            k += 1
            continue
        start = k
        while k < w.size and bad[k]:
            k += 1
        seg = slice(start, k)
        worst = start + int(np.argmin(margin[seg]))
        lo, hi = float(w[start]), float(w[k - 1])
        failures.append(NIFailure(
            NICondition.IMAG_PART_POSITIVE, float(w[worst]),
            f"lambda_min(j(N(jw) - N(jw)*)) < 0 for w in [{lo:.6g}, {hi:.6g}] rad/s on the "
            f"grid (min {margin[worst]:.6g} at w = {w[worst]:.6g}): SNI needs it >= 0",
            band=(lo, hi)))
    return failures


def _cstr(z: complex) -> str:
    return f"{z.real:.6g}{z.imag:+.6g}j" if z.imag else f"{z.real:.6g}"
