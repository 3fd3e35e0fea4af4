"""Model specifications: what a CasADi model hands to the FMU builder.

A :class:`ContinuousModel` is a pure description — named scalar variables with units
and start values, plus CasADi functions for the right-hand side and the outputs.  It
holds no runtime state; ``niswarm.fmus`` turns it into C code and an FMI 2.0
Co-Simulation FMU.

Conventions (see ``docs/conventions.md``): SI units, ENU world frame with +Z up,
quaternions ordered (w, x, y, z).  Vector-valued signals are flattened into scalar
variables named ``<signal>.<component>``, e.g. ``pos.x``, ``q.w``, ``a_cmd.z``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca

__all__ = ["Variable", "ContinuousModel"]


@dataclass(frozen=True, slots=True)
class Variable:
    """One scalar FMI variable.

    ``name`` follows ``<signal>.<component>`` for vector signals (``pos.x``) and a
    bare identifier for scalars (``mass``).  ``unit`` is an SI unit string such as
    ``"m"``, ``"m/s2"``, ``"kg.m2"`` or ``"1"`` for dimensionless values.
    """

    name: str
    unit: str
    start: float
    description: str = ""


@dataclass(frozen=True, slots=True)
class ContinuousModel:
    """An ODE model ``x' = ode(x, u, p)``, ``y = output(x, u, p)``, ``x(0) = init(p)``.

    * ``ode``: ``casadi.Function`` with inputs ``(x, u, p)`` and one output ``xdot``.
    * ``output``: ``casadi.Function`` with inputs ``(x, u, p)`` and one output ``y``.
      Output dependencies on inputs are read from its Jacobian sparsity.
    * ``init``: ``casadi.Function`` with input ``(p)`` and output ``x0``: the initial
      state is computed from parameters (e.g. ``init_pos.x``) when the FMU leaves
      initialisation mode.
    * ``project``: optional ``casadi.Function`` ``(x) -> x`` applied after every
      integration sub-step (e.g. quaternion renormalisation); ``None`` for none.

    Sizes of ``states``, ``inputs``, ``outputs`` and ``parameters`` must match the
    functions' argument sizes; :meth:`check` says which one does not.
    """

    name: str
    description: str
    states: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    ode: ca.Function
    output: ca.Function
    init: ca.Function
    project: ca.Function | None = None
    extra: dict[str, str] = field(default_factory=dict)

    def check(self) -> list[str]:
        """Return every size mismatch between the variable lists and the functions."""
        problems: list[str] = []
        nx, nu, ny, np_ = (len(self.states), len(self.inputs), len(self.outputs),
                           len(self.parameters))
        for fname, fun, sizes_in, size_out in (
            ("ode", self.ode, (nx, nu, np_), nx),
            ("output", self.output, (nx, nu, np_), ny),
            ("init", self.init, (np_,), nx),
        ):
            if fun.n_in() != len(sizes_in):
                problems.append(f"{fname}: expected {len(sizes_in)} inputs (got {fun.n_in()})")
                continue
            for k, want in enumerate(sizes_in):
                got = fun.size1_in(k) * fun.size2_in(k)
                if got != want:
                    problems.append(f"{fname}: input {k} must have {want} elements (got {got})")
            got = fun.size1_out(0) * fun.size2_out(0)
            if got != size_out:
                problems.append(f"{fname}: output must have {size_out} elements (got {got})")
        return problems
