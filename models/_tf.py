"""Linear time-invariant systems: transfer functions, state space, realisation, ZOH.

A :class:`TransferFunction` holds a SISO, proper, real-rational ``N(s) = num(s)/den(s)``
with coefficients highest power first (``numpy.polyval`` order).  :func:`realise`
turns it into a minimal :class:`StateSpace` (controllable canonical form after
cancelling common numerator/denominator roots) and :func:`discretise_zoh` gives the
exact zero-order-hold discretisation used by the sampled-data check and reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "LTIError",
    "StateSpace",
    "TransferFunction",
    "discretise_zoh",
    "realise",
]

FloatArray = NDArray[np.float64]


class LTIError(ValueError):
    """A transfer function or state-space description is invalid."""


def _trim_leading_zeros(coeffs: tuple[float, ...]) -> tuple[float, ...]:
    k = 0
    while k < len(coeffs) - 1 and coeffs[k] == 0.0:
        k += 1
    return coeffs[k:]


@dataclass(frozen=True, slots=True)
class TransferFunction:
    """SISO proper rational transfer function ``N(s) = num(s) / den(s)``.

    ``num`` and ``den`` are real coefficients, highest power first.  Leading zeros of
    ``num`` are dropped.  Raises :class:`LTIError` when a coefficient is not finite,
    ``den``'s leading coefficient is zero, or ``deg num > deg den`` (not proper).
    """

    num: tuple[float, ...]
    den: tuple[float, ...]

    def __post_init__(self) -> None:
        num = _as_coeffs("num", self.num)
        den = _as_coeffs("den", self.den)
        if den[0] == 0.0:
            raise LTIError(f"'den' must have a non-zero leading coefficient (got {den})")
        num = _trim_leading_zeros(num)
        if len(num) > len(den):
            raise LTIError(
                f"'num' degree {len(num) - 1} exceeds 'den' degree {len(den) - 1}: "
                "N(s) must be proper")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)

    def __call__(self, s: complex | ArrayLike) -> complex | NDArray[np.complex128]:
        """Evaluate ``N(s)`` at a complex point or array of points (same shape)."""
        s_arr = np.asarray(s, dtype=complex)
        value = np.polyval(self.num, s_arr) / np.polyval(self.den, s_arr)
        return complex(value) if value.ndim == 0 else value

    @property
    def order(self) -> int:
        """Degree of the denominator."""
        return len(self.den) - 1

    @property
    def dc_gain(self) -> float:
        """``N(0)``; raises :class:`LTIError` when ``N`` has a pole at ``s = 0``."""
        if self.den[-1] == 0.0:
            raise LTIError(f"N(s) = {self} has a pole at s = 0: N(0) is undefined")
        return self.num[-1] / self.den[-1]

    @property
    def high_frequency_gain(self) -> float:
        """``N(inf)``: ratio of leading coefficients if biproper, else 0."""
        if len(self.num) == len(self.den):
            return self.num[0] / self.den[0]
        return 0.0

    def poles(self) -> NDArray[np.complex128]:
        """Roots of ``den`` (not cancelled against zeros: see :meth:`minimal`)."""
        return np.roots(self.den).astype(complex)

    def zeros(self) -> NDArray[np.complex128]:
        """Roots of ``num``."""
        return np.roots(self.num).astype(complex)

    def minimal(self, *, tol: float = 1e-7) -> TransferFunction:
        """Cancel common roots of ``num`` and ``den``, normalise ``den`` to be monic.

        Two roots cancel when ``|z - p| <= tol * max(1, |p|)``.
        """
        gain = self.num[0] / self.den[0]
        zeros, poles = _cancel_common_roots(self.zeros(), self.poles(), tol=tol)
        num = gain * np.real(np.poly(zeros)) if zeros.size else np.array([gain])
        den = np.real(np.poly(poles)) if poles.size else np.array([1.0])
        return TransferFunction(tuple(float(c) for c in num), tuple(float(c) for c in den))

    def __str__(self) -> str:
        return f"({_poly_str(self.num)})/({_poly_str(self.den)})"


def _as_coeffs(name: str, coeffs: ArrayLike) -> tuple[float, ...]:
    arr = np.atleast_1d(np.asarray(coeffs, dtype=float))
    if arr.ndim != 1 or arr.size == 0:
        raise LTIError(f"'{name}' must be a non-empty 1-D coefficient sequence (got {coeffs!r})")
    if not np.all(np.isfinite(arr)):
        raise LTIError(f"'{name}' coefficients must be finite (got {tuple(arr.tolist())})")
    return tuple(float(c) for c in arr)


def _poly_str(coeffs: tuple[float, ...]) -> str:
    n = len(coeffs) - 1
    terms = []
    for k, c in enumerate(coeffs):
        p = n - k
        if c == 0.0 and len(coeffs) > 1:
            continue
        var = "" if p == 0 else ("s" if p == 1 else f"s^{p}")
        terms.append(f"{c:g}{'*' + var if var else ''}")
    return " + ".join(terms) if terms else "0"


def _cancel_common_roots(zeros: NDArray[np.complex128], poles: NDArray[np.complex128], *,
                         tol: float) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    keep_zero = np.ones(zeros.size, dtype=bool)
    keep_pole = np.ones(poles.size, dtype=bool)
    for i, z in enumerate(zeros):
        free = np.flatnonzero(keep_pole)
        if free.size == 0:
            break
        dist = np.abs(poles[free] - z)
        j = free[int(np.argmin(dist))]
        if abs(poles[j] - z) <= tol * max(1.0, abs(poles[j])):
            keep_zero[i] = False
            keep_pole[j] = False
    return zeros[keep_zero], poles[keep_pole]


def _frozen_matrix(name: str, value: ArrayLike, shape: tuple[int, int]) -> FloatArray:
    arr = np.array(value, dtype=float, copy=True)
    if arr.size == 0:
        arr = arr.reshape(shape)
    if arr.ndim != 2 or arr.shape != shape:
        raise LTIError(f"'{name}' must have shape {shape} (got {np.shape(value)})")
    if not np.all(np.isfinite(arr)):
        raise LTIError(f"'{name}' entries must be finite")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, eq=False)
class StateSpace:
    """``x' = A x + B u``, ``y = C x + D u`` with read-only float arrays.

    Shapes: ``A (n, n)``, ``B (n, q)``, ``C (p, n)``, ``D (p, q)``; ``n = 0`` is a
    static gain.  Raises :class:`LTIError` on inconsistent shapes or non-finite entries.
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray

    def __post_init__(self) -> None:
        D = np.atleast_2d(np.asarray(self.D, dtype=float))
        p, q = D.shape
        A = np.asarray(self.A, dtype=float)
        n = A.shape[0] if A.ndim == 2 else (0 if A.size == 0 else -1)
        if n < 0:
            raise LTIError(f"'A' must be a square 2-D matrix (got shape {A.shape})")
        object.__setattr__(self, "A", _frozen_matrix("A", A, (n, n)))
        object.__setattr__(self, "B", _frozen_matrix("B", self.B, (n, q)))
        object.__setattr__(self, "C", _frozen_matrix("C", self.C, (p, n)))
        object.__setattr__(self, "D", _frozen_matrix("D", D, (p, q)))

    @classmethod
    def from_matrices(cls, A: ArrayLike, B: ArrayLike, C: ArrayLike,
                      D: ArrayLike) -> StateSpace:
        """Build from nested sequences (e.g. a scenario file); validates shapes."""
        return cls(np.asarray(A, dtype=float), np.asarray(B, dtype=float),
                   np.asarray(C, dtype=float), np.asarray(D, dtype=float))

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    @property
    def is_siso(self) -> bool:
        return self.n_inputs == 1 and self.n_outputs == 1

    def __call__(self, s: complex | ArrayLike) -> NDArray[np.complex128]:
        """Frequency response ``C (sI - A)^-1 B + D``: shape ``(*s.shape, p, q)``."""
        s_arr = np.asarray(s, dtype=complex)
        n = self.n_states
        if n == 0:
            return np.broadcast_to(self.D, (*s_arr.shape, *self.D.shape)).astype(complex)
        eye = np.eye(n)
        M = s_arr[..., None, None] * eye - self.A
        X = np.linalg.solve(M, np.broadcast_to(self.B, (*s_arr.shape, *self.B.shape)))
        return self.C @ X + self.D

    def poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of ``A`` (all internal modes, controllable or not)."""
        return np.linalg.eigvals(self.A).astype(complex) if self.n_states else np.zeros(0, complex)

    @property
    def dc_gain(self) -> FloatArray:
        """``D - C A^-1 B`` of shape ``(p, q)``; :class:`LTIError` if ``A`` is singular."""
        if self.n_states == 0:
            return np.array(self.D)
        try:
            return self.D - self.C @ np.linalg.solve(self.A, self.B)
        except np.linalg.LinAlgError as exc:
            raise LTIError("'A' is singular: the system has a pole at s = 0") from exc

    def minimal(self, *, tol: float = 1e-9) -> StateSpace:
        """Remove uncontrollable then unobservable modes (SVD of Krylov matrices).

        A singular value counts as zero when ``<= tol * (largest singular value)``.
        """
        A, B, C = _controllable_part(self.A, self.B, self.C, tol=tol)
        At, Ct, Bt = _controllable_part(A.T, C.T, B.T, tol=tol)
        return StateSpace(At.T, Bt.T, Ct.T, self.D)

    def to_transfer_function(self) -> TransferFunction:
        """Equivalent SISO transfer function (raises :class:`LTIError` if not SISO)."""
        if not self.is_siso:
            raise LTIError(f"state space must be SISO (got {self.n_outputs}x{self.n_inputs})")
        if self.n_states == 0:
            return TransferFunction((float(self.D[0, 0]),), (1.0,))
        # scipy.signal.ss2tf's SISO formula, without importing scipy.signal (≈ 0.5 s):
        # den = det(sI - A), num = det(sI - A + B C) + (D - 1) den
        den = np.poly(self.A)
        num = np.poly(self.A - np.dot(self.B, np.atleast_2d(self.C[0, :]))) + (self.D[0, 0] - 1) * den
        return TransferFunction(tuple(float(c) for c in num), tuple(float(c) for c in den))


def _controllable_part(A: FloatArray, B: FloatArray, C: FloatArray, *,
                       tol: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    n = A.shape[0]
    if n == 0:
        return A, B, C
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    K = np.hstack(blocks)
    U, sv, _ = np.linalg.svd(K)
    rank = int(np.sum(sv > tol * sv[0])) if sv.size and sv[0] > 0 else 0
    T = U[:, :rank]
    return T.T @ A @ T, T.T @ B, C @ T


def realise(tf: TransferFunction, *, tol: float = 1e-7) -> StateSpace:
    """Minimal realisation of a SISO transfer function, controllable canonical form.

    Common roots of ``num`` and ``den`` are cancelled first (:meth:`TransferFunction.minimal`
    with ``tol``).  For ``N(s) = -(s+1)/(s+10)``: ``A = [[-10]]``, ``B = [[1]]``,
    ``C = [[9]]``, ``D = [[-1]]``.
    """
    red = tf.minimal(tol=tol)
    den = np.asarray(red.den) / red.den[0]
    num = np.asarray(red.num) / red.den[0]
    n = den.size - 1
    num_full = np.concatenate([np.zeros(n + 1 - num.size), num])
    d = num_full[0]
    b = (num_full - d * den)[1:]
    A = np.zeros((n, n))
    if n:
        A[0, :] = -den[1:]
        A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    if n:
        B[0, 0] = 1.0
    return StateSpace(A, B, b.reshape(1, n), np.array([[d]]))


def discretise_zoh(ss: StateSpace, step: float) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order-hold discretisation ``(Ad, Bd)`` over ``step`` seconds.

    ``expm([[A, B], [0, 0]] * step) = [[Ad, Bd], [0, I]]``: with the input held at
    ``u_k`` on ``[t_k, t_k + step)``, ``x_{k+1} = Ad x_k + Bd u_k`` exactly.
    """
    if not (np.isfinite(step) and step > 0):
        raise LTIError(f"'step' must be > 0 (got {step})")
    n, q = ss.n_states, ss.n_inputs
    M = np.zeros((n + q, n + q))
    M[:n, :n] = ss.A
    M[:n, n:] = ss.B
    E = sla.expm(M * step)
    return E[:n, :n].copy(), E[:n, n:].copy()
