"""The on-board estimator: a linear Kalman filter fusing the IMU with positioning fixes.

Per world axis (x, y, z), state ``(p, v, b)`` (position, velocity, accelerometer bias
seen in the world frame) and its covariance ``P`` (3 x 3, in the state too: the filter is
the time-varying Kalman filter, so fixes every n steps and rejected fixes are handled
exactly).  Inputs at a communication point t_k: the IMU's specific force f_b (body
frame), the attitude q (wxyz, body to world), a position fix z and ``fix.valid`` (1 when
a fix arrived at this point, else 0).

* **Output (correction, direct feedthrough)** at t_k, from the prior (x⁻, P⁻) held in
  the state::

      S = P⁻_pp + r,   ν = z − p⁻,   d² = Σ_axes ν² / S       (r = fix_std²)
      accepted = fix.valid and (gate <= 0 or d² <= gate)      (innovation gate, χ² with 3 dof)
      K = P⁻[:, p] / S,   x⁺ = x⁻ + K ν,   P⁺ = P⁻ − K K^T S   (when accepted)

  outputs ``pos.*``, ``vel.*``, ``acc_bias.*`` (x⁺), ``pos_std.*`` (√P⁺_pp),
  ``innovation_chi2`` (d²) and ``fix.accepted``.
* **Update (fmi2DoStep(t_k, h), prediction)** from the posterior, with the world
  acceleration a = R(q) f_b + g_vec (g_vec = (0, 0, −g)) held over the step::

      p ← p + h v + h²/2 (a − b),   v ← v + h (a − b),   b ← b
      P ← F P F^T + (q_a / h) G G^T + diag(0, 0, q_b h),  G = (h²/2, h, 0)

  q_a [m²/s³] is the intensity of the white acceleration error (the IMU's noise: a sample
  averaged over h has variance density² / h; plus what the model misses), q_b [m²/s⁵] the
  bias random walk.

That is the ``held`` prediction (:class:`ImuKalmanPrediction`, the default): the sample at
t_k drives [t_k, t_{k+1}], so the acceleration the filter integrates is on average half a
step old.  With ``interval`` the prediction moves into the output: the state holds the
posterior of t_{k−1}, the world acceleration a_{k−1} of that point and the step h, and the
output at t_k first predicts from t_{k−1} into t_k with the trapezoid ā = (a_{k−1} + a_k)/2
of the samples at both ends of the interval (a_k from this point's inputs: the IMU and q at
t_k must be written before the output is read) in place of a — the same F, G and Q — then
corrects (none at the first point, h = 0); ``fmi2DoStep(t_k, h)`` stores the posterior, a_k
and h.  Both are the same filter on a sampled acceleration; ``interval``'s input is centred
on the interval it drives.

Why linear and not an error-state EKF: the formation loop sees translation only, and
with the attitude given the translational model is linear in (p, v, b) with a known input;
the attitude itself is taken from the plant (the Crazyflie's attitude estimate, good to
< 1°, is not modelled: a tilt error δθ appears as a horizontal acceleration error g δθ,
which the bias state absorbs while it is slow).  See docs/realism.md.
"""

from __future__ import annotations

import enum

import casadi as ca

from ._rotations import quat_normalise, quat_to_rotmat
from ._spec import DiscreteModel, Variable

__all__ = ["IMU_KALMAN_INPUTS", "IMU_KALMAN_OUTPUTS", "ImuKalmanPrediction", "imu_kalman_model"]

_AXES = ("x", "y", "z")
IMU_KALMAN_INPUTS = (*(f"imu.acc.{a}" for a in _AXES), "q.w", "q.x", "q.y", "q.z",
                     *(f"fix.{a}" for a in _AXES), "fix.valid")
IMU_KALMAN_OUTPUTS = (*(f"pos.{a}" for a in _AXES), *(f"vel.{a}" for a in _AXES),
                      *(f"acc_bias.{a}" for a in _AXES), *(f"pos_std.{a}" for a in _AXES),
                      "innovation_chi2", "fix.accepted")
# Per axis: the mean (p, v, b) and the upper triangle of P: pp, pv, pb, vv, vb, bb.
_COV = ("pp", "pv", "pb", "vv", "vb", "bb")
_PARAMETERS = (
    ("acceleration_psd", "m2/s3", 0.01, "white acceleration error intensity q_a"),
    ("bias_psd", "m2/s5", 1e-4, "accelerometer bias random walk intensity q_b"),
    ("fix_std", "m", 0.1, "std of one position fix per axis"),
    ("gate", "1", 16.27, "innovation gate on d^2 (chi^2, 3 dof; 16.27: P = 0.001); <= 0: none"),
    ("gravity", "m/s2", 9.81, "gravitational acceleration, along world -Z"),
    *((f"init_pos.{a}", "m", 0.0, f"initial position estimate ({a})") for a in _AXES),
    *((f"init_vel.{a}", "m/s", 0.0, f"initial velocity estimate ({a})") for a in _AXES),
    ("init_pos_std", "m", 0.1, "initial position std per axis"),
    ("init_vel_std", "m/s", 0.1, "initial velocity std per axis"),
    ("init_bias_std", "m/s2", 0.2, "initial accelerometer bias std per axis"),
)
_P = {name: k for k, (name, *_rest) in enumerate(_PARAMETERS)}
_N_FILTER = 27  # the (p, v, b) means and the covariances of the three axes


class ImuKalmanPrediction(enum.StrEnum):
    """What drives the prediction over [t_{k-1}, t_k] (module docstring): ``held`` (the
    sample at t_{k-1} held over the step, in fmi2DoStep) or ``interval`` (the trapezoid of
    the samples at t_{k-1} and t_k, in the output at t_k)."""

    HELD = "held"
    INTERVAL = "interval"


def _variables(interval: bool) -> tuple[tuple[Variable, ...], ...]:
    states = tuple(Variable(f"{s}.{a}", "1", 0.0, f"filter state {s} ({a})")
                   for s in ("p", "v", "b") for a in _AXES)
    states += tuple(Variable(f"P.{c}.{a}", "1", 0.0, f"filter covariance {c} ({a})")
                    for a in _AXES for c in _COV)
    if interval:  # the last point's world acceleration and the step from it
        states += tuple(Variable(f"a_last.{a}", "m/s2", 0.0, f"world acceleration at the last "
                                 f"point ({a})") for a in _AXES)
        states += (Variable("h", "s", 0.0, "the step from the last point (0: none yet)"),)
    inputs = (*(Variable(f"imu.acc.{a}", "m/s2", 0.0, f"IMU specific force, body frame ({a})")
                for a in _AXES),
              *(Variable(f"q.{c}", "1", s, f"attitude quaternion body to world ({c})")
                for c, s in zip("wxyz", (1.0, 0.0, 0.0, 0.0))),
              *(Variable(f"fix.{a}", "m", 0.0, f"position fix, world frame ENU ({a})") for a in _AXES),
              Variable("fix.valid", "1", 0.0, "1: a fix arrived at this point; 0: none"))
    outputs = (*(Variable(f"pos.{a}", "m", 0.0, f"estimated position ({a})") for a in _AXES),
               *(Variable(f"vel.{a}", "m/s", 0.0, f"estimated velocity ({a})") for a in _AXES),
               *(Variable(f"acc_bias.{a}", "m/s2", 0.0, f"estimated accelerometer bias, world ({a})")
                 for a in _AXES),
               *(Variable(f"pos_std.{a}", "m", 0.0, f"posterior position std ({a})") for a in _AXES),
               Variable("innovation_chi2", "1", 0.0, "d^2 of the last fix (0 without one)"),
               Variable("fix.accepted", "1", 0.0, "1: the fix at this point was used"))
    params = tuple(Variable(n, unit, start, desc) for n, unit, start, desc in _PARAMETERS)
    return states, inputs, outputs, params


def _axis(x: ca.SX, i: int) -> tuple[ca.SX, ca.SX]:
    """Mean (3,) and covariance (3, 3) of axis ``i``."""
    mean = ca.vertcat(x[i], x[3 + i], x[6 + i])
    c = [x[9 + 6 * i + k] for k in range(6)]
    cov = ca.vertcat(ca.horzcat(c[0], c[1], c[2]), ca.horzcat(c[1], c[3], c[4]),
                     ca.horzcat(c[2], c[4], c[5]))
    return mean, cov


def _pack(means: list[ca.SX], covs: list[ca.SX]) -> ca.SX:
    flat = [means[i][j] for j in range(3) for i in range(3)]
    for cov in covs:
        flat += [cov[0, 0], cov[0, 1], cov[0, 2], cov[1, 1], cov[1, 2], cov[2, 2]]
    return ca.vertcat(*flat)


def _correct(x: ca.SX, u: ca.SX, p: ca.SX) -> tuple[list[ca.SX], list[ca.SX], ca.SX, ca.SX]:
    """Posterior means and covariances per axis, d² and the accepted flag."""
    r = p[_P["fix_std"]] ** 2
    axes = [_axis(x, i) for i in range(3)]
    nu = [u[7 + i] - axes[i][0][0] for i in range(3)]
    s = [axes[i][1][0, 0] + r for i in range(3)]
    d2 = sum(nu[i] ** 2 / s[i] for i in range(3))
    gate = p[_P["gate"]]
    accepted = ca.logic_and(u[10] > 0.5, ca.logic_or(gate <= 0, d2 <= gate))
    means, covs = [], []
    for i, (mean, cov) in enumerate(axes):
        gain = cov[:, 0] / s[i]
        means.append(mean + ca.if_else(accepted, gain * nu[i], ca.SX.zeros(3)))
        covs.append(cov - ca.if_else(accepted, gain @ gain.T * s[i], ca.SX.zeros(3, 3)))
    return means, covs, ca.if_else(u[10] > 0.5, d2, 0.0), ca.if_else(accepted, 1.0, 0.0)


def _world_acceleration(u: ca.SX, p: ca.SX) -> ca.SX:
    """a = R(q) f_b + g_vec (3,) from this point's inputs."""
    rot = quat_to_rotmat(quat_normalise(u[3:7]))
    return rot @ u[0:3] - ca.vertcat(0.0, 0.0, p[_P["gravity"]])


def _predict(means: list[ca.SX], covs: list[ca.SX], acc: ca.SX, p: ca.SX, h: ca.SX) -> ca.SX:
    """The filter state (27,) predicted over ``h`` with the world acceleration ``acc``."""
    f = ca.vertcat(ca.horzcat(1.0, h, -h * h / 2), ca.horzcat(0.0, 1.0, -h),
                   ca.horzcat(0.0, 0.0, 1.0))
    g = ca.vertcat(h * h / 2, h, 0.0)
    q = p[_P["acceleration_psd"]] / h * (g @ g.T)
    q[2, 2] = p[_P["bias_psd"]] * h
    new_means, new_covs = [], []
    for i in range(3):
        new_means.append(f @ means[i] + g * acc[i])
        new_covs.append(f @ covs[i] @ f.T + q)
    return _pack(new_means, new_covs)


def _prior(x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
    """``interval``: the filter state at t_k before the fix: the posterior of t_{k-1}
    predicted over the state's h with the trapezoid of the state's a_last and this point's
    a (the state as it is at the first point, h = 0)."""
    n, h = _N_FILTER, x[_N_FILTER + 3]
    axes = [_axis(x, i) for i in range(3)]
    acc = (x[n:n + 3] + _world_acceleration(u, p)) / 2
    predicted = _predict([m for m, _ in axes], [c for _, c in axes], acc, p, h)
    return ca.if_else(h > 0, predicted, x[0:n])


def imu_kalman_model(prediction: ImuKalmanPrediction = ImuKalmanPrediction.HELD) -> DiscreteModel:
    """The on-board estimator (module docstring) as a :class:`DiscreteModel`: 27 states
    (``interval``: 31), inputs :data:`IMU_KALMAN_INPUTS`, outputs :data:`IMU_KALMAN_OUTPUTS`;
    ``held`` is the FMU ``imu_kalman``, ``interval`` the FMU ``imu_kalman_interval``."""
    interval = ImuKalmanPrediction(prediction) is ImuKalmanPrediction.INTERVAL
    states, inputs, outputs, params = _variables(interval)
    x, u, p = (ca.SX.sym(n, len(v)) for n, v in (("x", states), ("u", inputs), ("p", params)))
    h = ca.SX.sym("h")
    means, covs, d2, accepted = _correct(_prior(x, u, p) if interval else x, u, p)
    pos_std = [ca.sqrt(covs[i][0, 0]) for i in range(3)]
    y = ca.vertcat(*(means[i][0] for i in range(3)), *(means[i][1] for i in range(3)),
                   *(means[i][2] for i in range(3)), *pos_std, d2, accepted)
    init_means = [ca.vertcat(p[_P[f"init_pos.{a}"]], p[_P[f"init_vel.{a}"]], 0.0) for a in _AXES]
    init_cov = ca.diag(ca.vertcat(p[_P["init_pos_std"]], p[_P["init_vel_std"]],
                                  p[_P["init_bias_std"]]) ** 2)
    x0 = _pack(init_means, [init_cov] * 3)
    if interval:
        x_next = ca.vertcat(_pack(means, covs), _world_acceleration(u, p), h)
        x0 = ca.vertcat(x0, ca.SX.zeros(4))
    else:
        x_next = _predict(means, covs, _world_acceleration(u, p), p, h)
    name = "imu_kalman_interval" if interval else "imu_kalman"
    return DiscreteModel(
        name=name,
        description="On-board estimator: linear Kalman filter per axis (p, v, accelerometer "
                    "bias) fusing the IMU (world acceleration R(q) f_b + g) with position "
                    "fixes, with an innovation gate" + ("; predicts into t_k with the trapezoid "
                    "of the IMU at t_{k-1} and t_k" if interval else ""),
        states=states, inputs=inputs, outputs=outputs, parameters=params,
        update=ca.Function(f"{name}_update", [x, u, p, h], [x_next], ["x", "u", "p", "h"], ["x_next"]),
        output=ca.Function(f"{name}_output", [x, u, p], [y], ["x", "u", "p"], ["y"]),
        init=ca.Function(f"{name}_init", [p], [x0], ["p"], ["x0"]),
    )
