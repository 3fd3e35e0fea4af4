"""Linear time-invariant models: what the FMU builder discretises exactly.

A :class:`LinearModel` is the linear counterpart of :class:`ContinuousModel`: named
scalar variables plus one CasADi function that maps the parameters to the realisation
``(A, B, C, D)``.  The FMU evaluates it once when it leaves initialisation mode and
discretises ``x' = A x + B u`` exactly (zero-order hold on ``u``) for whatever
communication step it is given; ``y = C x + D u`` uses the current input, so a nonzero
``D`` is direct feedthrough.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca

from ._spec import ContinuousModel, Variable

__all__ = ["LinearModel"]


@dataclass(frozen=True, slots=True)
class LinearModel:
    """``x' = A(p) x + B(p) u``, ``y = C(p) x + D(p) u``, ``x(0) = init(p)``.

    * ``matrices``: ``casadi.Function`` ``(p) -> (A, B, C, D)`` with shapes
      ``(nx, nx)``, ``(nx, nu)``, ``(ny, nx)``, ``(ny, nu)``.  Structural zeros of ``D``
      are what the model description declares as *no* direct feedthrough, so a ``D``
      that is zero by construction must be a structural zero, not a zero parameter.
    * ``init``: ``casadi.Function`` ``(p) -> x0``.
    """

    name: str
    description: str
    states: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    matrices: ca.Function
    init: ca.Function
    extra: dict[str, str] = field(default_factory=dict)

    def check(self) -> list[str]:
        """Return every size mismatch between the variable lists and the functions."""
        nx, nu, ny, np_ = (len(self.states), len(self.inputs), len(self.outputs),
                           len(self.parameters))
        problems: list[str] = []
        if self.matrices.n_in() != 1 or self.matrices.n_out() != 4:
            problems.append("matrices: expected (p) -> (A, B, C, D) "
                            f"(got {self.matrices.n_in()} inputs, {self.matrices.n_out()} outputs)")
        else:
            if self.matrices.numel_in(0) != np_:
                problems.append(f"matrices: input must have {np_} elements "
                                f"(got {self.matrices.numel_in(0)})")
            for k, (label, shape) in enumerate((("A", (nx, nx)), ("B", (nx, nu)),
                                                ("C", (ny, nx)), ("D", (ny, nu)))):
                got = (self.matrices.size1_out(k), self.matrices.size2_out(k))
                if got != shape:
                    problems.append(f"matrices: {label} must be {shape[0]}x{shape[1]} "
                                    f"(got {got[0]}x{got[1]})")
        if self.init.n_in() != 1 or self.init.numel_in(0) != np_:
            problems.append(f"init: expected one input of {np_} elements")
        elif self.init.numel_out(0) != nx:
            problems.append(f"init: output must have {nx} elements (got {self.init.numel_out(0)})")
        return problems

    def as_continuous(self) -> ContinuousModel:
        """The same model as a :class:`ContinuousModel` (``ode``/``output`` from A, B, C, D)."""
        x = ca.SX.sym("x", len(self.states))
        u = ca.SX.sym("u", len(self.inputs))
        p = ca.SX.sym("p", len(self.parameters))
        a, b, c, d = self.matrices(p)
        return ContinuousModel(
            name=self.name, description=self.description, states=self.states,
            inputs=self.inputs, outputs=self.outputs, parameters=self.parameters,
            ode=ca.Function("ode", [x, u, p], [ca.mtimes(a, x) + ca.mtimes(b, u)],
                            ["x", "u", "p"], ["xdot"]),
            output=ca.Function("output", [x, u, p], [ca.mtimes(c, x) + ca.mtimes(d, u)],
                               ["x", "u", "p"], ["y"]),
            init=self.init, extra=dict(self.extra))
