"""The double-integrator agent: the ideal plant of the paper's proof, p'' = a_cmd.

With wind: p'' = a_cmd - D (p' - wind), D = diag(drag_xy, drag_xy, drag_z) [1/s], 0 by
default (the ideal agent has no aerodynamics; set the drag to let the wind act).

It has the same ports as the quadcopter (inputs ``a_cmd.x/y/z``, ``yaw_cmd``,
``wind.x/y/z`` [m/s] and ``motors_off``: 1 makes it fall, p'' = -g e_z minus the drag;
outputs ``pos.*``, ``vel.*``, ``q.*``, ``omega.*``), so a scenario can swap one for
the other per run.  The attitude is level and still: ``q = (1, 0, 0, 0)``,
``omega = 0``; ``yaw_cmd`` is accepted and ignored.  No output depends directly on an
input (no direct feedthrough).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import casadi as ca

from ._spec import ContinuousModel, Variable

__all__ = ["double_integrator_model", "double_integrator_parameter_problems"]

_AXES = ("x", "y", "z")
GRAVITY = 9.81  # [m/s2] the fall of an agent whose motors stop (``motors_off = 1``)


def _ports() -> tuple[tuple[Variable, ...], tuple[Variable, ...], tuple[Variable, ...],
                      tuple[Variable, ...]]:
    states = (tuple(Variable(f"pos.{a}", "m", 0.0, f"position {a} (ENU world)") for a in _AXES)
              + tuple(Variable(f"vel.{a}", "m/s", 0.0, f"velocity {a} (ENU world)")
                      for a in _AXES))
    inputs = (tuple(Variable(f"a_cmd.{a}", "m/s2", 0.0, f"commanded acceleration {a} (ENU world)")
                    for a in _AXES)
              + (Variable("yaw_cmd", "rad", 0.0, "commanded yaw (ignored: attitude stays level)"),)
              + tuple(Variable(f"wind.{a}", "m/s", 0.0, f"air velocity at the agent {a} (ENU world)")
                      for a in _AXES)
              + (Variable("motors_off", "1", 0.0, "0: a_cmd acts; 1: the agent falls, "
                          f"p'' = (0, 0, -{GRAVITY}) m/s2 (minus the drag)"),))
    outputs = (states
               + tuple(Variable(f"q.{c}", "1", s, f"attitude quaternion {c} (level)")
                       for c, s in zip("wxyz", (1.0, 0.0, 0.0, 0.0)))
               + tuple(Variable(f"omega.{a}", "rad/s", 0.0, f"body rate {a} (zero)") for a in _AXES))
    parameters = (tuple(Variable(f"init_pos.{a}", "m", 0.0, f"initial position {a}") for a in _AXES)
                  + tuple(Variable(f"init_vel.{a}", "m/s", 0.0, f"initial velocity {a}")
                          for a in _AXES)
                  + (Variable("drag_xy", "1/s", 0.0, "drag per unit mass on the x/y airspeed"),
                     Variable("drag_z", "1/s", 0.0, "drag per unit mass on the z airspeed")))
    return states, inputs, outputs, parameters


_NON_NEGATIVE = ("drag_xy", "drag_z")  # a negative drag feeds energy in: p' grows as e^{|D| t}


def double_integrator_parameter_problems(values: Mapping[str, float]) -> list[tuple[str, str]]:
    """Every invalid value among the parameters ``values`` (FMU names), as ``(name, message)``:
    the drag must be >= 0 and every value finite."""
    out = [(name, f"{name!r} must be finite (got {value!r})") for name, value in values.items()
           if not math.isfinite(value)]
    out += [(name, f"{name!r} must be >= 0 (got {values[name]!r})") for name in _NON_NEGATIVE
            if name in values and math.isfinite(values[name]) and not values[name] >= 0.0]
    return out


def double_integrator_model(*, name: str = "double_integrator") -> ContinuousModel:
    """Three decoupled double integrators ``p'' = a_cmd - D (p' - wind)`` [m, m/s, m/s2].

    State ``x = (pos (3), vel (3))``; ``x(0) = (init_pos, init_vel)``; inputs
    ``(a_cmd (3), yaw_cmd, wind (3), motors_off)``; parameters ``(init_pos, init_vel, drag_xy, drag_z)``.
    """
    states, inputs, outputs, parameters = _ports()
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 8)
    p = ca.SX.sym("p", 8)
    drag = ca.vertcat(p[6], p[6], p[7])
    level = ca.DM([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    # motors_off = 0: exactly a_cmd (1 * a - 0 * g); 1: the fall of an agent without thrust
    accel = (1.0 - u[7]) * u[0:3] - u[7] * ca.vertcat(0.0, 0.0, GRAVITY)
    return ContinuousModel(
        name=name,
        description="Double-integrator agent p'' = a_cmd with the quadcopter's ports",
        states=states, inputs=inputs, outputs=outputs, parameters=parameters,
        ode=ca.Function("ode", [x, u, p], [ca.vertcat(x[3:6], accel - drag * (x[3:6] - u[4:7]))],
                        ["x", "u", "p"], ["xdot"]),
        output=ca.Function("output", [x, u, p], [ca.vertcat(x, level)],
                           ["x", "u", "p"], ["y"]),
        init=ca.Function("init", [p], [p[0:6]], ["p"], ["x0"]),
    )
