"""The SNI controller u = sigma * N(s) * xi, one SISO realisation per axis x, y, z.

The realisation ``(A, B, C, D)`` of N(s) (order n) is repeated block-diagonally on the
three axes, and sigma scales the output: ``x_c' = A x_c + B xi``,
``u = sigma (C x_c + D xi)``.  sigma and every entry of the realisation are FMU
parameters (settable before initialisation).  When ``D == 0`` the feedthrough is a
structural zero (no parameter), so the FMU declares no direct feedthrough; otherwise
``u.<axis>`` depends directly on ``xi.<axis>`` only.  The initial controller state is
the parameter block ``init_xc.*`` (zero unless chosen).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ._linear import LinearModel
from ._spec import Variable

__all__ = ["controller_model"]

_AXES = ("x", "y", "z")


def _as_realisation(a: ArrayLike, b: ArrayLike, c: ArrayLike, d: ArrayLike
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    a_m = np.atleast_2d(np.asarray(a, dtype=float))
    n = a_m.shape[0]
    b_m = np.asarray(b, dtype=float).reshape(-1, 1) if np.size(b) == n else np.atleast_2d(b)
    c_m = np.asarray(c, dtype=float).reshape(1, -1)
    d_m = np.asarray(d, dtype=float).reshape(-1)
    if a_m.shape != (n, n) or n < 1:
        raise ValueError(f"'A' must be square n x n with n >= 1 (got shape {a_m.shape})")
    if b_m.shape != (n, 1):
        raise ValueError(f"'B' must be {n} x 1 for a SISO realisation (got shape {b_m.shape})")
    if c_m.shape != (1, n):
        raise ValueError(f"'C' must be 1 x {n} for a SISO realisation (got shape {c_m.shape})")
    if d_m.shape != (1,):
        raise ValueError(f"'D' must be a scalar (got shape {np.shape(d)})")
    for label, arr in (("A", a_m), ("B", b_m), ("C", c_m), ("D", d_m)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"'{label}' must be finite (got {arr.tolist()})")
    return a_m, b_m, c_m, float(d_m[0])


def _parameters(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float, sigma: float
                ) -> tuple[Variable, ...]:
    n = a.shape[0]
    params = [Variable("sigma", "1", sigma, "SNI gain sigma > 0 multiplying N(s)")]
    params += [Variable(f"A[{i + 1},{j + 1}]", "1/s", float(a[i, j]),
                        f"realisation A[{i + 1},{j + 1}] of N(s)")
               for i in range(n) for j in range(n)]
    params += [Variable(f"B[{i + 1}]", "1", float(b[i, 0]), f"realisation B[{i + 1}] of N(s)")
               for i in range(n)]
    params += [Variable(f"C[{j + 1}]", "1/s", float(c[0, j]), f"realisation C[{j + 1}] of N(s)")
               for j in range(n)]
    if d != 0.0:
        params.append(Variable("D", "1", d, "realisation D = N(inf) of N(s) (direct feedthrough)"))
    return tuple(params)


def _matrices(n: int, with_d: bool, n_par: int) -> ca.Function:
    p = ca.SX.sym("p", n_par)
    sigma = p[0]
    a = ca.reshape(p[1:1 + n * n], n, n).T  # row-major parameter order
    b = p[1 + n * n:1 + n * n + n]
    c = p[1 + n * n + n:1 + n * n + 2 * n].T
    d = p[1 + n * n + 2 * n] if with_d else ca.SX(1, 1)
    eye3 = ca.SX.eye(3)
    return ca.Function("matrices", [p], [ca.kron(eye3, a), ca.kron(eye3, b),
                                         sigma * ca.kron(eye3, c), sigma * ca.kron(eye3, d)],
                       ["p"], ["A", "B", "C", "D"])


def _initial_state(initial_state: ArrayLike | None, n: int) -> np.ndarray:
    if initial_state is None:
        return np.zeros((3, n))
    x0 = np.asarray(initial_state, dtype=float)
    if x0.shape != (3, n) or not np.all(np.isfinite(x0)):
        raise ValueError(f"'initial_state' must be a finite (3, {n}) array (got shape {x0.shape})")
    return x0


def controller_model(a: ArrayLike, b: ArrayLike, c: ArrayLike, d: ArrayLike, *, sigma: float,
                     name: str = "sni_controller",
                     initial_state: ArrayLike | None = None) -> LinearModel:
    """The SNI controller ``u = sigma N(s) xi`` on three axes, N(s) = C (sI - A)^-1 B + D.

    ``a``: (n, n) [1/s]; ``b``: (n,) or (n, 1); ``c``: (n,) or (1, n) [1/s]; ``d``: scalar;
    ``sigma`` > 0 [dimensionless].  Input ``xi.x/y/z`` [m], output ``u.x/y/z`` [m/s2].
    The controller state starts at ``initial_state`` ((3, n), rows x, y, z; the
    parameters ``init_xc.<axis>[k]``), zero by default as in the paper; a "bumpless"
    start is an explicit choice of these parameters, never a default.
    """
    if not (np.isfinite(sigma) and sigma > 0.0):
        raise ValueError(f"'sigma' must be > 0 and finite (got {sigma})")
    a_m, b_m, c_m, d_v = _as_realisation(a, b, c, d)
    n = a_m.shape[0]
    x0 = _initial_state(initial_state, n)
    params = _parameters(a_m, b_m, c_m, d_v, float(sigma))
    n_mat = len(params)
    params += tuple(Variable(f"init_xc.{ax}[{k + 1}]", "m", float(x0[i, k]),
                             f"initial controller state {k + 1}, axis {ax}")
                    for i, ax in enumerate(_AXES) for k in range(n))
    states = tuple(Variable(f"xc.{ax}[{k + 1}]", "m", 0.0, f"controller state {k + 1}, axis {ax}")
                   for ax in _AXES for k in range(n))
    inputs = tuple(Variable(f"xi.{ax}", "m", 0.0, f"formation error xi on axis {ax}")
                   for ax in _AXES)
    outputs = tuple(Variable(f"u.{ax}", "m/s2", 0.0, f"control u = sigma N(s) xi on axis {ax}")
                    for ax in _AXES)
    p = ca.SX.sym("p", len(params))
    return LinearModel(
        name=name,
        description=f"SNI controller u = sigma N(s) xi on x, y, z (order {n} per axis)",
        states=states, inputs=inputs, outputs=outputs, parameters=params,
        matrices=_matrices(n, d_v != 0.0, len(params)),
        init=ca.Function("init", [p], [p[n_mat:]], ["p"], ["x0"]),
    )
