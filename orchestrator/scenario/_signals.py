"""Time functions built from a scenario: target positions r_k(t) and offsets h_i(t).

Each builder turns a frozen trajectory/formation record into a small evaluator with
``__call__(t)`` for an array of times ``t`` (shape ``(n,)``), returning ``(n, 3)`` for a
target and ``(n, m_g, 3)`` for a group's formation.  ``breakpoints`` lists the times at
which the signal is not smooth (target events): the master lands a communication point
on each, and metrics are split there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import singledispatch

import numpy as np
from numpy.typing import NDArray

from ._format import (
    CircleFormation,
    CircleTrajectory,
    ConstantFormation,
    LissajousTrajectory,
    PiecewiseFormation,
    Scenario,
    StaticThenVelocityTrajectory,
    StaticTrajectory,
    WaypointsTrajectory,
)

__all__ = ["TimeSignal", "TargetSignal", "FormationSignal", "ScenarioSignals", "target_signal",
           "formation_signal"]

Array = NDArray[np.float64]
TimeFunction = Callable[[Array], Array]


@dataclass(frozen=True, slots=True)
class TimeSignal:
    """A piecewise-smooth function of time: ``fn`` maps times (n,) to (n, 3) for a
    target or (n, m_g, 3) for a group's formation [m]; ``breakpoints`` [s]."""

    fn: TimeFunction
    breakpoints: tuple[float, ...] = ()

    def __call__(self, t: Array) -> Array:
        return self.fn(np.atleast_1d(np.asarray(t, dtype=float)))


TargetSignal = TimeSignal
FormationSignal = TimeSignal


# ------------------------------------------------------------------------------ targets
@singledispatch
def target_signal(trajectory: object) -> TargetSignal:
    raise TypeError(f"no target signal for {type(trajectory).__name__}")


@target_signal.register
def _(tr: StaticTrajectory) -> TargetSignal:
    p = np.asarray(tr.position, dtype=float)
    return TargetSignal(lambda t: np.broadcast_to(p, (t.size, 3)).copy())


@target_signal.register
def _(tr: StaticThenVelocityTrajectory) -> TargetSignal:
    p, v = np.asarray(tr.position, dtype=float), np.asarray(tr.velocity, dtype=float)
    t0 = tr.t_start
    return TargetSignal(lambda t: p + np.maximum(t - t0, 0.0)[:, None] * v, (t0,))


@target_signal.register
def _(tr: WaypointsTrajectory) -> TargetSignal:
    times = np.asarray(tr.times, dtype=float)
    from scipy.interpolate import CubicSpline  # here, not at import: scipy.interpolate costs ≈ 0.3 s

    spline = CubicSpline(times, np.asarray(tr.positions, dtype=float), bc_type="clamped")
    lo, hi = times[0], times[-1]
    return TargetSignal(lambda t: spline(np.clip(t, lo, hi)), (float(lo), float(hi)))


def _moving_time(t: Array, t_start: float | None) -> Array:
    """The time a moving target's formula sees: t, or max(t - t_start, 0) when it waits."""
    return t if t_start is None else np.maximum(t - t_start, 0.0)


def _events(t_start: float | None) -> tuple[float, ...]:
    return () if t_start is None else (float(t_start),)


@target_signal.register
def _(tr: CircleTrajectory) -> TargetSignal:
    c = np.asarray(tr.centre, dtype=float)

    def fn(t: Array) -> Array:
        a = tr.angular_rate * _moving_time(t, tr.t_start) + tr.phase
        return c + tr.radius * np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)

    return TargetSignal(fn, _events(tr.t_start))


@target_signal.register
def _(tr: LissajousTrajectory) -> TargetSignal:
    c, amp = np.asarray(tr.centre, dtype=float), np.asarray(tr.amplitude, dtype=float)
    w, ph = np.asarray(tr.frequency, dtype=float), np.asarray(tr.phase, dtype=float)
    return TargetSignal(lambda t: c + amp * np.sin(_moving_time(t, tr.t_start)[:, None] * w + ph),
                        _events(tr.t_start))


# ------------------------------------------------------------------------------ formations
@singledispatch
def formation_signal(formation: object) -> FormationSignal:
    raise TypeError(f"no formation signal for {type(formation).__name__}")


@formation_signal.register
def _(f: CircleFormation) -> FormationSignal:
    phases = np.asarray(f.phases, dtype=float)
    radius = np.asarray(f.radius, dtype=float)  # () or (m_g,): broadcasts over agents

    def fn(t: Array) -> Array:
        a = f.angular_rate * t[:, None] + phases
        return np.stack([radius * np.cos(a), radius * np.sin(a),
                         np.full_like(a, f.z)], axis=2)

    return FormationSignal(fn)


@formation_signal.register
def _(f: ConstantFormation) -> FormationSignal:
    offsets = np.asarray(f.offsets, dtype=float)
    return FormationSignal(lambda t: np.broadcast_to(offsets, (t.size, *offsets.shape)).copy())


@formation_signal.register
def _(f: PiecewiseFormation) -> FormationSignal:
    starts = np.asarray([s.t_start for s in f.segments], dtype=float)
    table = np.asarray([s.offsets for s in f.segments], dtype=float)

    def fn(t: Array) -> Array:
        index = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1)
        return table[index]

    return FormationSignal(fn, tuple(float(s) for s in starts[1:]))


# ------------------------------------------------------------------------------ scenario
@dataclass(frozen=True, slots=True)
class ScenarioSignals:
    """All targets and formations of a scenario, in the system's agent and target order.

    ``formation(t)`` returns ``(n, m, 3)`` offsets with agents ordered group by group as
    in the scenario's ``groups``; ``targets(t)`` returns ``(n, tau, 3)``.
    """

    target_signals: tuple[TargetSignal, ...]
    formation_signals: tuple[FormationSignal, ...]

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ScenarioSignals:
        return cls(tuple(target_signal(t.trajectory) for t in scenario.targets),
                   tuple(formation_signal(g.formation) for g in scenario.groups))

    def targets(self, t: Array) -> Array:
        return np.stack([sig(t) for sig in self.target_signals], axis=1)

    def formation(self, t: Array) -> Array:
        return np.concatenate([sig(t) for sig in self.formation_signals], axis=1)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Sorted distinct times at which a target or formation is not smooth [s]."""
        times = {b for s in (*self.target_signals, *self.formation_signals) for b in s.breakpoints}
        return tuple(sorted(times))
