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

__all__ = ["Variable", "ContinuousModel", "DiscreteModel", "NoiseStates", "StaticModel"]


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
class NoiseStates:
    """Seeded white noise inside an ODE model's FMU (``ContinuousModel.noise``).

    After every ``fmi2DoStep(t, h)`` the FMU writes ``count`` independent N(0, 1/h) draws
    (the mean over the step of white noise of unit intensity) into the states
    ``first .. first + count - 1`` and adds 1 to the state ``counter`` (steps drawn so far,
    0 at initialisation, when the noise states hold ``init``'s values).  Draw j of step n
    is a pure function of (seed, n, j) (SplitMix64 at a counter, Box-Muller), the seed
    being the parameter at index ``seed_parameter``: an integer in [0, 2^53).  Because
    the counter and the samples are states, ``fmi2GetFMUstate``/``fmi2SetFMUstate`` and
    serialisation restore the noise exactly.  The model's ``ode`` must give these states
    a zero derivative (they are constant within a step) and ``project`` must keep them.
    """

    first: int
    count: int
    counter: int
    seed_parameter: int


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
    * ``update``: optional ``casadi.Function`` ``(x, u, p, dt) -> x``: a discrete update
      (e.g. a flight controller's tick) applied after every integration sub-step (after
      ``project``), ``dt`` the sub-step [s].  The sub-step is then the update's period: the
      FMU fixes ``integration_step`` at its start value and takes only communication steps
      that are whole multiples of it.  States the update writes should have a zero
      derivative in ``ode`` (held between ticks).  ``None`` for none.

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
    noise: NoiseStates | None = None
    update: ca.Function | None = None

    def check(self) -> list[str]:
        """Return every size mismatch between the variable lists and the functions."""
        problems: list[str] = _noise_problems(self.noise, len(self.states), len(self.parameters))
        if self.update is not None:
            problems += _update_problems(self.update, len(self.states), len(self.inputs),
                                         len(self.parameters))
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


@dataclass(frozen=True, slots=True)
class StaticModel:
    """A memoryless, time-varying map ``y = output(t, u, p)``: no state.

    * ``output``: ``casadi.Function`` with inputs ``(t, u, p)`` (``t`` one element, the
      FMU's current time [s]) and one output ``y``.  Output dependencies on inputs are
      read from its Jacobian sparsity, as for :class:`ContinuousModel`.

    The FMU evaluates ``output`` on demand at its current time (``startTime`` during
    initialisation, ``t + h`` after ``fmi2DoStep(t, h)``) and the current inputs, so a
    nonzero dependency is direct feedthrough; ``fmi2DoStep`` only advances the time.
    """

    name: str
    description: str
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    output: ca.Function
    extra: dict[str, str] = field(default_factory=dict)

    def check(self) -> list[str]:
        """Return every size mismatch between the variable lists and ``output``."""
        fun = self.output
        sizes_in = (1, len(self.inputs), len(self.parameters))
        if fun.n_in() != 3 or fun.n_out() != 1:
            return [f"output: expected (t, u, p) -> y (got {fun.n_in()} inputs, "
                    f"{fun.n_out()} outputs)"]
        problems = [f"output: input {k} must have {want} elements (got {fun.numel_in(k)})"
                    for k, want in enumerate(sizes_in) if fun.numel_in(k) != want]
        if fun.numel_out(0) != len(self.outputs):
            problems.append(f"output: output must have {len(self.outputs)} elements "
                            f"(got {fun.numel_out(0)})")
        return problems

    def as_continuous(self) -> ContinuousModel:
        """The same map as a :class:`ContinuousModel` whose one state is the time (t' = 1),
        for port and dependency analysis; the FMU itself never integrates it."""
        x = ca.SX.sym("x", 1)
        u = ca.SX.sym("u", len(self.inputs))
        p = ca.SX.sym("p", len(self.parameters))
        return ContinuousModel(
            name=self.name, description=self.description,
            states=(Variable("time", "s", 0.0, "the FMU's current time"),),
            inputs=self.inputs, outputs=self.outputs, parameters=self.parameters,
            ode=ca.Function("ode", [x, u, p], [ca.SX.ones(1)], ["x", "u", "p"], ["xdot"]),
            output=ca.Function("output", [x, u, p], [self.output(x, u, p)],
                               ["x", "u", "p"], ["y"]),
            init=ca.Function("init", [p], [ca.SX.zeros(1)], ["p"], ["x0"]),
            extra=dict(self.extra))


def _update_problems(fun: ca.Function, nx: int, nu: int, np_: int) -> list[str]:
    """Size mismatches of an update function ``(x, u, p, dt) -> x``."""
    if fun.n_in() != 4 or fun.n_out() != 1:
        return [f"update: expected (x, u, p, h) -> x (got {fun.n_in()} inputs, "
                f"{fun.n_out()} outputs)"]
    problems = [f"update: input {k} must have {want} elements (got {fun.numel_in(k)})"
                for k, want in enumerate((nx, nu, np_, 1)) if fun.numel_in(k) != want]
    if fun.numel_out(0) != nx:
        problems.append(f"update: output must have {nx} elements (got {fun.numel_out(0)})")
    return problems


def _noise_problems(noise: NoiseStates | None, nx: int, np_: int) -> list[str]:
    if noise is None:
        return []
    problems = []
    if not (noise.count >= 1 and 0 <= noise.first and noise.first + noise.count <= nx):
        problems.append(f"noise: states {noise.first}..{noise.first + noise.count - 1} "
                        f"are not within the {nx} states")
    if not (0 <= noise.counter < nx) or noise.first <= noise.counter < noise.first + noise.count:
        problems.append(f"noise: counter state {noise.counter} must be another state")
    if not 0 <= noise.seed_parameter < np_:
        problems.append(f"noise: seed parameter {noise.seed_parameter} is not within the "
                        f"{np_} parameters")
    return problems


@dataclass(frozen=True, slots=True)
class DiscreteModel:
    """A sampled system: ``x <- update(x, u, p, h)`` once per communication step,
    ``y = output(x, u, p)``, ``x(0) = init(p)`` (e.g. a Kalman filter).

    * ``update``: ``casadi.Function`` ``(x, u, p, h) -> x_next``, ``h`` (one element) the
      communication step [s] that ``fmi2DoStep`` receives; the inputs are those held over
      the step (set at its start).
    * ``output``: ``(x, u, p) -> y``; its dependence on ``u`` is direct feedthrough (read
      from its Jacobian sparsity).
    * ``init``: ``(p) -> x0``.

    The FMU has no ``integration_step`` parameter.
    """

    name: str
    description: str
    states: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    update: ca.Function
    output: ca.Function
    init: ca.Function
    extra: dict[str, str] = field(default_factory=dict)

    def check(self) -> list[str]:
        """Return every size mismatch between the variable lists and the functions."""
        nx, nu, np_ = len(self.states), len(self.inputs), len(self.parameters)
        problems = _update_problems(self.update, nx, nu, np_)
        if problems and problems[0].startswith("update: expected"):
            return problems
        return problems + self.as_continuous().check()

    def as_continuous(self) -> ContinuousModel:
        """The same ports as a :class:`ContinuousModel` (``ode`` = 0), for port and
        dependency analysis; the FMU itself calls ``update``."""
        x = ca.SX.sym("x", len(self.states))
        u = ca.SX.sym("u", len(self.inputs))
        p = ca.SX.sym("p", len(self.parameters))
        return ContinuousModel(
            name=self.name, description=self.description, states=self.states,
            inputs=self.inputs, outputs=self.outputs, parameters=self.parameters,
            ode=ca.Function("ode", [x, u, p], [ca.SX.zeros(len(self.states))],
                            ["x", "u", "p"], ["xdot"]),
            output=self.output, init=self.init, extra=dict(self.extra))
