"""The largest RK4 step at which an ODE model's linearisation stays stable.

An FMU integrates ``x' = f(x, u, p)`` with classical RK4 (fixed step h, the inputs held).
Near an equilibrium the error of each mode λ of the Jacobian ``A = ∂f/∂x`` is multiplied
per step by RK4's amplification ``R(hλ) = 1 + z + z²/2 + z³/6 + z⁴/24`` (z = hλ); the mode
stays bounded while ``|R(hλ)| <= 1``.  On the negative real axis that holds up to
``z = -2.7853`` (:data:`RK4_REAL_AXIS_LIMIT`), so a plant whose fastest mode is λ = -35 rad/s
(the quadcopter's attitude poles) is stable for h < 2.7853 / 35 = 0.0796 s.
:func:`rk4_stability_step` returns that limit for a model at its start state (hover for the
quadcopter) with its start inputs; beyond it the discrete loop grows and the FMU's state
becomes non-finite.  The nonlinear model leaves the linear regime only far from hover.
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np

from ._spec import ContinuousModel

__all__ = ["RK4_REAL_AXIS_LIMIT", "rk4_amplification", "rk4_stability_step"]

#: The root of |R(z)| = 1 on the negative real axis: RK4 is stable for -2.7853 <= hλ <= 0.
RK4_REAL_AXIS_LIMIT = 2.785293563405282

_SLOW = 1e-9  # |λ| below this [1/s] is a neutral mode (an integrator): no step limit


def rk4_amplification(z: complex | np.ndarray) -> complex | np.ndarray:
    """RK4's amplification factor R(z) of one step on x' = λx (z = hλ)."""
    return 1.0 + z + z * z / 2.0 + z ** 3 / 6.0 + z ** 4 / 24.0


def _ray_limit(lam: complex) -> float:
    """The smallest h > 0 with |R(hλ)| > 1 (λ with Re λ < 0): scan, then bisect."""
    scale = 1.0 / abs(lam)
    grid = np.linspace(0.0, 4.0, 4001)[1:] * scale  # hλ up to |z| = 4: past RK4's region
    outside = np.abs(rk4_amplification(grid * lam)) > 1.0 + 1e-12
    if not outside.any():
        return float("inf")
    i = int(np.argmax(outside))
    lo, hi = (grid[i - 1] if i else 0.0), grid[i]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if abs(rk4_amplification(mid * lam)) <= 1.0 + 1e-12 else (lo, mid)
    return float(lo)


def model_jacobian(model: ContinuousModel, parameters: Mapping[str, float] | None = None) -> np.ndarray:
    """∂f/∂x of ``model`` at its start state and start inputs (``parameters``: overrides by
    FMU name of the parameters' start values)."""
    p = np.array([parameters.get(v.name, v.start) if parameters else v.start
                  for v in model.parameters], dtype=float)
    x0 = np.asarray(ca.DM(model.init(p)).full(), dtype=float).ravel()
    u0 = np.array([v.start for v in model.inputs], dtype=float)
    x = ca.SX.sym("x", x0.size)
    jac = ca.Function("start_jacobian", [x], [ca.jacobian(model.ode(x, u0, p), x)])
    return np.asarray(jac(x0).full(), dtype=float)


def rk4_stability_step(model: ContinuousModel, parameters: Mapping[str, float] | None = None) -> float:
    """The largest RK4 step [s] at which every mode of ``model``'s linearisation at its start
    state (the start inputs held; ``parameters`` overriding start values by name) stays
    inside RK4's stability region; ``inf`` when no mode limits it (a model with only neutral
    or unstable modes).  Raises ValueError when the Jacobian is not finite."""
    a = model_jacobian(model, parameters)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{model.name}: the Jacobian at the start state is not finite")
    # a conjugate pair (or a repeated mode) has one limit: |R(h conj λ)| = |R(hλ)| exactly
    # in floating point (R's coefficients are real), so each is scanned once
    modes = {(lam.real, abs(lam.imag)) for lam in map(complex, np.linalg.eigvals(a))
             if abs(lam) > _SLOW and lam.real < 0.0}
    return min((_ray_limit(complex(re, im)) for re, im in modes), default=float("inf"))
