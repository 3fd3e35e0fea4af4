"""Stability certificate of the NI group formation scheme (Theorem 2) for one scenario.

Per axis, agent ``i`` is a double integrator ``p'' = u`` driven by ``u = sigma N(s) xi``
with ``xi = L_f (p - h) + L_tau r`` (positive feedback).  Because ``L_f`` is block lower
triangular (Assumption 2), the closed loop's modes are those of each diagonal block
``L_ii``; for an eigenvalue ``lam`` of ``L_ii`` they are the roots of

    s^2 den(s) - sigma lam num(s) = 0.

The sampled-data check models a co-simulation master with communication step ``h``
(see :mod:`._stability`).  ``agents`` adds the same checks with other agent models in
place of the double integrator, e.g. the quadcopter's closed inner loop per axis
(:func:`quadcopter_agent`): :class:`AgentLoopCheck`, including the latency
``delay_steps`` of the link.  The latency enters the double integrator's own loop too
(``Certificate.delayed_spectral_radius``): every loop of the certificate must be stable
with the scenario's latency for ``ok``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._agent_loop import agent_mode_matrices, agent_mode_matrix, agent_state_space
from ._assumptions import AssumptionReport, check_assumptions
from ._cf_agent import DiscreteAgent, discrete_agent_spectral_radius
from ._formation import FormationCheck, SingularLaplacianError, check_formation_weights
from ._graph import Topology, laplacians
from ._memo import TheoryMemo, memo_call
from ._ni import NIReport, check_sni
from ._stability import (
    CertificateError,
    closed_loop_roots,
    delayed_spectral_radius,
    largest_stable_delay,
    largest_stable_step,
    minimal_loop_roots,
    mode_radii,
    positive,
    sampled_mode_matrices,
    sampled_mode_matrix,
    siso_state_space,
)
from ._tf import StateSpace, TransferFunction, discretise_zoh

__all__ = ["AgentLoopCheck", "Certificate", "GroupStability", "MAX_CERTIFIED_DELAY", "ModeStability",
           "SampledDataCheck", "certificate"]

FloatArray = NDArray[np.float64]
NETWORK = "<network>"
MAX_CERTIFIED_DELAY = 1000
"""Largest latency [communication steps] the certificate evaluates: the delayed loop has
a state per step of latency (a 1000-step latency: about a second per mode); beyond it the
loop is reported as not certified (``delayed_spectral_radius`` = inf)."""


@dataclass(frozen=True, slots=True)
class ModeStability:
    """One eigenvalue ``lam`` of ``L_ii``: closed-loop roots and sampled radius at ``step``."""

    eigenvalue: complex
    roots: tuple[complex, ...]
    slowest: complex
    stable: bool
    spectral_radius: float


@dataclass(frozen=True, slots=True)
class GroupStability:
    """All modes of one group (``group == "<network>"``: eig(L_f) when groups cycle)."""

    group: str
    modes: tuple[ModeStability, ...]

    @property
    def stable(self) -> bool:
        return all(m.stable for m in self.modes)

    @property
    def slowest(self) -> ModeStability:
        return max(self.modes, key=lambda m: m.slowest.real)

    @property
    def spectral_radius(self) -> float:
        return max(m.spectral_radius for m in self.modes)


@dataclass(frozen=True, slots=True)
class SampledDataCheck:
    """Sampled-data loop at ``step`` [s]; ``max_stable_step`` None: stable up to 10 s."""

    step: float
    spectral_radius: float
    max_stable_step: float | None

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0


@dataclass(frozen=True, slots=True)
class AgentLoopCheck:
    """The loop with one agent model ``P(s) = p/u`` (label e.g. ``"quadcopter horizontal"``).

    ``groups`` hold the continuous roots per mode, each mode's ``spectral_radius`` at
    ``sampled.step`` without latency; ``delayed_spectral_radius`` is the largest over the
    modes with the link latency ``delay_steps``; ``max_stable_delay`` the largest stable
    latency [steps] (None: stable up to 100 steps).  For a :class:`DiscreteAgent` (a model
    sampled at the communication step, e.g. :func:`crazyflie_agent`) the roots are the
    sampled loop's eigenvalues z mapped to ``log(z) / step`` and ``sampled.max_stable_step``
    is None (the model exists at its own step only).
    """

    label: str
    groups: tuple[GroupStability, ...]
    sampled: SampledDataCheck
    delay_steps: int
    delayed_spectral_radius: float
    max_stable_delay: int | None

    @property
    def stable(self) -> bool:
        return (all(g.stable for g in self.groups) and self.sampled.stable
                and self.delayed_spectral_radius < 1.0)

    def problems(self) -> tuple[str, ...]:
        """One message per failed condition of this agent model."""
        out = [f"{self.label}: group '{g.group}': closed-loop pole {_cstr(m.slowest)} for "
               f"eigenvalue {_cstr(m.eigenvalue)} is not in Re s < 0"
               for g in self.groups for m in g.modes if not m.stable]
        if not self.sampled.stable:
            out.append(f"{self.label}: sampled-data loop unstable at step "
                       f"{self.sampled.step:g} s (spectral radius "
                       f"{self.sampled.spectral_radius:.6g})")
        if self.delay_steps > MAX_CERTIFIED_DELAY:
            out.append(_uncertified(self.delay_steps, self.label))
        elif self.delayed_spectral_radius >= 1.0 and self.delay_steps:
            out.append(f"{self.label}: unstable with a latency of {self.delay_steps} steps "
                       f"(spectral radius {self.delayed_spectral_radius:.6g}; largest stable "
                       f"latency {self.max_stable_delay} steps)")
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {"label": self.label, "stable": self.stable,
                "groups": [{"group": g.group, "stable": g.stable, "slowest": _cjson(g.slowest.slowest),
                            "modes": [{"eigenvalue": _cjson(m.eigenvalue),
                                       "slowest": _cjson(m.slowest), "stable": m.stable,
                                       "spectral_radius": m.spectral_radius} for m in g.modes]}
                           for g in self.groups],
                "sampled": {"step": self.sampled.step,
                            "spectral_radius": self.sampled.spectral_radius,
                            "stable": self.sampled.stable,
                            "max_stable_step": self.sampled.max_stable_step},
                "delay_steps": self.delay_steps,
                "delayed_spectral_radius": self.delayed_spectral_radius,
                "max_stable_delay": self.max_stable_delay}


@dataclass(frozen=True, slots=True, eq=False)
class Certificate:
    """Theorem 2's conditions and the closed-loop figures for one scenario."""

    controller: str
    sigma: float
    ni: NIReport
    assumptions: AssumptionReport
    formation: tuple[FormationCheck, ...]
    groups: tuple[GroupStability, ...]
    sampled: SampledDataCheck
    notes: tuple[str, ...]
    agents: tuple[AgentLoopCheck, ...] = ()
    delay_steps: int = 0
    delayed_spectral_radius: float = 0.0
    max_stable_delay: int | None = None
    """The double integrator's loop with ``delay_steps`` of latency: its spectral radius at
    ``sampled.step`` and the largest stable latency [steps] (None: stable up to 100 steps,
    or not computed: ``certificate(figures=False)``)."""

    decentralised_spectral_radius: float | None = None
    """Decentralised mode: the sampled loop with every link's own latency (the agents' own
    positions undelayed); None: not computed (base-station mode, or too large a loop)."""

    @property
    def latency_stable(self) -> bool:
        """The double integrator's sampled loop is stable with ``delay_steps`` of latency
        (and, in decentralised mode, with the links' latencies)."""
        return self.delayed_spectral_radius < 1.0 and (
            self.decentralised_spectral_radius is None or self.decentralised_spectral_radius < 1.0)

    @property
    def dc_gain(self) -> float | None:
        dc = self.ni.dc_gain
        return None if dc is None else float(np.asarray(dc).ravel()[0])

    @property
    def continuous_stable(self) -> bool:
        return all(g.stable for g in self.groups)

    @property
    def slowest(self) -> tuple[str, ModeStability]:
        """``(group, mode)`` holding the closed-loop pole with the largest real part."""
        group = max(self.groups, key=lambda g: g.slowest.slowest.real)
        return group.group, group.slowest

    @property
    def ok(self) -> bool:
        return (self.ni.ok and self.assumptions.ok and self.continuous_stable
                and self.sampled.stable and self.latency_stable
                and all(a.stable for a in self.agents))

    def problems(self) -> tuple[str, ...]:
        """One human message per failed condition (empty when ``ok``)."""
        out = [f.message for f in self.ni.failures]
        out += [r.message for r in self.assumptions.results if not r.ok]
        out += [f"group '{g.group}': closed-loop pole {_cstr(m.slowest)} for eigenvalue "
                f"{_cstr(m.eigenvalue)} is not in Re s < 0"
                for g in self.groups for m in g.modes if not m.stable]
        if not self.sampled.stable:
            out.append(f"sampled-data loop unstable at step {self.sampled.step:g} s "
                       f"(spectral radius {self.sampled.spectral_radius:.6g})")
        rho = self.decentralised_spectral_radius
        if rho is not None and not rho < 1.0:
            out.append(f"decentralised mode: the sampled loop with the links' latencies is unstable "
                       f"(spectral radius {rho:.6g})")
        if self.delay_steps > MAX_CERTIFIED_DELAY:
            out.append(_uncertified(self.delay_steps))
        elif not self.delayed_spectral_radius < 1.0 and self.delay_steps:
            out.append(f"sampled-data loop unstable with a latency of {self.delay_steps} steps "
                       f"(spectral radius {self.delayed_spectral_radius:.6g}; largest stable "
                       f"latency {self.max_stable_delay} steps)")
        out += [msg for a in self.agents for msg in a.problems()]
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (complex numbers as ``{"re": .., "im": ..}``)."""
        group, mode = self.slowest
        return {
            "ok": self.ok,
            "controller": self.controller,
            "sigma": self.sigma,
            "sni": {"ok": self.ni.sni, "failures": [
                {"condition": f.condition.value, "omega": f.omega, "message": f.message,
                 "band": list(f.band) if f.band else None} for f in self.ni.failures],
                "poles": [_cjson(p) for p in self.ni.poles]},
            "dc_gain": self.dc_gain,
            "dc_gain_negative": self.ni.dc_gain_negative,
            "high_frequency_gain": float(np.asarray(self.ni.high_frequency_gain).ravel()[0]),
            "assumptions": {
                "ok": self.assumptions.ok,
                "group_order": list(self.assumptions.group_order)
                if self.assumptions.group_order else None,
                "results": [{"assumption": r.assumption.value, "ok": r.ok,
                             "subject": r.subject, "message": r.message, "value": r.value}
                            for r in self.assumptions.results]},
            "formation": [{"group": f.group, "agents": list(f.agents),
                           "eta": _clean(f.eta).tolist(),
                           "closed_form": _clean(f.closed_form).tolist(),
                           "rows_agree": f.rows_agree,
                           "matches_closed_form": f.matches_closed_form,
                           "message": f.message} for f in self.formation],
            "groups": [{"group": g.group, "stable": g.stable, "modes": [
                {"eigenvalue": _cjson(m.eigenvalue), "roots": [_cjson(r) for r in m.roots],
                 "slowest": _cjson(m.slowest), "stable": m.stable,
                 "spectral_radius": m.spectral_radius} for m in g.modes]}
                for g in self.groups],
            "slowest_pole": {"group": group, "eigenvalue": _cjson(mode.eigenvalue),
                             "pole": _cjson(mode.slowest)},
            "sampled": {"step": self.sampled.step,
                        "spectral_radius": self.sampled.spectral_radius,
                        "stable": self.sampled.stable,
                        "max_stable_step": self.sampled.max_stable_step},
            "delay_steps": self.delay_steps,
            "delayed_spectral_radius": self.delayed_spectral_radius,
            "max_stable_delay": self.max_stable_delay,
            "decentralised_spectral_radius": self.decentralised_spectral_radius,
            "agents": [a.to_dict() for a in self.agents],
            "notes": list(self.notes),
            "problems": list(self.problems()),
        }


def certificate(*, controller: TransferFunction | StateSpace, sigma: float,
                topology: Topology, step: float,
                agents: Sequence[tuple[str, TransferFunction | StateSpace | DiscreteAgent]] = (),
                delay_steps: int = 0, figures: bool = True,
                memo: TheoryMemo | None = None) -> Certificate:
    """Check Theorem 2's conditions and compute the closed-loop figures.

    ``sigma`` > 0 is the control gain, ``step`` [s] the communication step.  ``agents``:
    ``(label, P(s))`` agent models checked besides the double integrator (continuous roots,
    sampled loop, largest stable step and the loop with ``delay_steps`` of latency), e.g.
    ``quadcopter_agent(params).items()`` (or :class:`DiscreteAgent` models sampled at
    ``step``, ``crazyflie_agent(params, step=step).items()``); their stability is part of ``ok``.  Modes are
    taken per group from the eigenvalues of ``L_ii`` (block triangular ``L_f``); when
    the groups form a cycle (Assumption 2 fails) the eigenvalues of the whole ``L_f``
    are used instead (group ``"<network>"``).  The largest stable step comes from
    :func:`largest_stable_step` (scan, then bisection on the first crossing).
    ``delay_steps`` [communication steps] is the loop's latency (a position seen, or a
    command applied, that many steps late): the double integrator's loop and every agent
    model's must be stable with it.  ``figures=False``: the verdict only (``ok`` and every
    spectral radius), without the scans for the largest stable step and latency (those
    fields are then None); what a validator needs, ~100x faster.  ``memo``: a
    :class:`TheoryMemo` of the caller's plan, which serves the parts that depend on the
    graph or on N(s) alone (Assumptions 1-3, the formation weights, the SNI test) when an
    earlier case computed them for the same inputs (the certificate is the same either way).
    """
    positive("sigma", sigma)
    positive("step", step)
    ss = siso_state_space(controller)
    assumptions = memo_call(memo, check_assumptions, topology)
    notes: list[str] = []
    try:
        formation = memo_call(memo, check_formation_weights, topology)
    except SingularLaplacianError as exc:
        formation = ()
        notes.append(str(exc))
    notes += [f.message for f in formation if not f.rows_agree]
    eig_sets = _mode_eigenvalues(topology, assumptions, memo)
    Ad, Bd = discretise_zoh(ss, step)
    minimal = controller.minimal() if isinstance(controller, TransferFunction) else None
    groups = tuple(GroupStability(name, tuple(
        _mode(controller, minimal, ss, sigma, lam, rho)
        for lam, rho in zip(eigs, mode_radii(lambda v: sampled_mode_matrix(ss, sigma, _value(v), step, Ad, Bd),
                                             eigs, lambda v: sampled_mode_matrices(ss, sigma, v, step, Ad, Bd),
                                             ).tolist())))
        for name, eigs in eig_sets)
    all_eigs = np.concatenate([e for _, e in eig_sets])
    radius = max(g.spectral_radius for g in groups)
    max_step = largest_stable_step(ss, sigma=sigma, eigenvalues=all_eigs) if figures else None
    label = (str(controller) if isinstance(controller, TransferFunction)
             else f"state space ({ss.n_states} states)")
    if delay_steps < 0:
        raise CertificateError(f"'delay_steps' must be >= 0 (got {delay_steps})")
    delayed = (radius if delay_steps == 0 else math.inf if delay_steps > MAX_CERTIFIED_DELAY else
               delayed_spectral_radius(ss, sigma=sigma, eigenvalues=all_eigs, step=step,
                                       delay_steps=delay_steps))
    max_delay = (largest_stable_delay(ss, sigma=sigma, eigenvalues=all_eigs, step=step,
                                      max_delay=100) if figures else None)
    checks = tuple(_agent_check(name, agent, ss, sigma, step, eig_sets, all_eigs, delay_steps,
                                figures) for name, agent in agents)
    return Certificate(controller=label, sigma=float(sigma), ni=memo_call(memo, check_sni, controller),
                       assumptions=assumptions, formation=formation, groups=groups,
                       sampled=SampledDataCheck(float(step), radius, max_step),
                       notes=tuple(notes), agents=checks, delay_steps=int(delay_steps),
                       delayed_spectral_radius=delayed, max_stable_delay=max_delay)


def _discrete_agent_check(label: str, agent: DiscreteAgent, ss: StateSpace, sigma: float, step: float,
                          eig_sets: list[tuple[str, NDArray[Any]]], all_eigs: NDArray[Any],
                          delay: int) -> AgentLoopCheck:
    if abs(agent.step - step) > 1e-12 * step:
        raise CertificateError(f"agent model {label!r} is sampled at {agent.step:g} s, not at the "
                               f"communication step {step:g} s")
    zoh = discretise_zoh(ss, step)
    stand_in = StateSpace(np.zeros((agent.n_states, agent.n_states)), agent.Gamma, agent.C, np.zeros((1, 1)))
    groups = []
    for name, eigs in eig_sets:
        modes = []
        for lam in eigs:
            value = complex(lam) if np.imag(lam) != 0 else float(np.real(lam))
            z = np.linalg.eigvals(agent_mode_matrix(stand_in, ss, sigma=sigma, eigenvalue=value, step=step,
                                                    agent_zoh=(agent.Phi, agent.Gamma), controller_zoh=zoh))
            roots = np.array([np.log(complex(v)) / step if v != 0 else complex(-np.inf) for v in z])
            slowest = _slowest(roots)
            rho = float(np.max(np.abs(z)))
            modes.append(ModeStability(value, tuple(complex(r) for r in sorted(roots, key=_root_key)),
                                       slowest, bool(rho < 1.0), rho))
        groups.append(GroupStability(name, tuple(modes)))
    radius = max(m.spectral_radius for g in groups for m in g.modes)

    def rho_at(d: int) -> float:
        return discrete_agent_spectral_radius(agent, ss, sigma=sigma, eigenvalues=all_eigs, delay_steps=d)

    max_delay = next((d - 1 for d in range(101) if rho_at(d) >= 1.0), None)
    return AgentLoopCheck(label, tuple(groups), SampledDataCheck(float(step), radius, None), int(delay),
                          rho_at(delay), max_delay)


def _agent_check(label: str, agent: TransferFunction | StateSpace | DiscreteAgent, ss: StateSpace,
                 sigma: float, step: float, eig_sets: list[tuple[str, NDArray[Any]]],
                 all_eigs: NDArray[Any], delay: int, figures: bool = True) -> AgentLoopCheck:
    if isinstance(agent, DiscreteAgent):
        return _discrete_agent_check(label, agent, ss, sigma, step, eig_sets, all_eigs, delay)
    groups = []
    plant = agent_state_space(agent)
    zoh, controller_zoh = discretise_zoh(plant, step), discretise_zoh(ss, step)  # once for every mode
    for name, eigs in eig_sets:
        modes = []
        radii = mode_radii(lambda v: agent_mode_matrix(plant, ss, sigma=sigma, eigenvalue=_value(v), step=step,
                                                       agent_zoh=zoh, controller_zoh=controller_zoh),
                           eigs, lambda v: agent_mode_matrices(plant, ss, sigma=sigma, eigenvalues=v, step=step,
                                                               agent_zoh=zoh, controller_zoh=controller_zoh),
                           ).tolist()
        for lam, rho in zip(eigs, radii):
            value = _value(lam)
            roots = closed_loop_roots(ss, sigma=sigma, eigenvalue=value, agent=agent)
            slowest = _slowest(roots)
            modes.append(ModeStability(value, tuple(complex(r) for r in sorted(roots, key=_root_key)),
                                       slowest, bool(slowest.real < 0), rho))
        groups.append(GroupStability(name, tuple(modes)))
    radius = max(m.spectral_radius for g in groups for m in g.modes)
    max_step = (largest_stable_step(ss, sigma=sigma, eigenvalues=all_eigs, agent=agent)
                if figures else None)
    delayed = (radius if delay == 0 else math.inf if delay > MAX_CERTIFIED_DELAY else
               delayed_spectral_radius(ss, sigma=sigma, eigenvalues=all_eigs, step=step,
                                       delay_steps=delay, agent=agent))
    max_delay = (largest_stable_delay(ss, sigma=sigma, eigenvalues=all_eigs, step=step,
                                      max_delay=100, agent=agent) if figures else None)
    return AgentLoopCheck(label, tuple(groups), SampledDataCheck(float(step), radius, max_step),
                          int(delay), delayed, max_delay)


def _mode_eigenvalues(topology: Topology, assumptions: AssumptionReport,
                      memo: TheoryMemo | None = None) -> list[tuple[str, NDArray[Any]]]:
    if assumptions.group_order is None:
        L_f = memo_call(memo, laplacians, topology).L_f.toarray()
        return [(NETWORK, np.linalg.eigvals(L_f))]
    spectra = dict(zip(topology.group_names, assumptions.group_eigenvalues))  # eigvalsh of each L_ii
    return [(name, spectra[name]) for name in assumptions.group_order]


def _value(lam: complex) -> complex | float:
    """A mode's eigenvalue as the mode's functions take it: a float when it is real."""
    return complex(lam) if np.imag(lam) != 0 else float(np.real(lam))


def _mode(controller: TransferFunction | StateSpace, minimal: TransferFunction | None, ss: StateSpace,
          sigma: float, lam: complex, rho: float) -> ModeStability:
    """One mode; ``minimal``: the transfer function's ``minimal()`` (None: a state space);
    ``rho``: its sampled loop's spectral radius (:func:`mode_radii`, all modes at once)."""
    value = _value(lam)
    roots = (minimal_loop_roots(minimal, sigma=sigma, eigenvalue=value) if minimal is not None
             else closed_loop_roots(controller, sigma=sigma, eigenvalue=value))
    slowest = _slowest(roots)
    return ModeStability(value, tuple(complex(r) for r in sorted(roots, key=_root_key)),
                         slowest, bool(slowest.real < 0), rho)


def _uncertified(delay: int, label: str = "") -> str:
    where = f"{label}: " if label else ""
    return (f"{where}a latency of {delay} steps is beyond the {MAX_CERTIFIED_DELAY} steps the "
            "certificate evaluates (not certified)")


def _slowest(roots: NDArray[np.complex128]) -> complex:
    """Root with the largest real part (of a conjugate pair: the one with Im >= 0)."""
    if roots.size == 0:
        return complex(-np.inf)
    top = np.max(roots.real)
    near = roots[roots.real >= top - 1e-9 * max(1.0, abs(top))]
    return complex(near[int(np.argmax(near.imag))])


def _root_key(z: complex) -> tuple[float, float]:
    return (-z.real, z.imag)


def _cjson(z: complex | float) -> dict[str, float]:
    z = complex(z)
    return {"re": z.real, "im": z.imag}


def _clean(a: FloatArray) -> FloatArray:
    return np.where(np.abs(a) < 1e-12, 0.0, a) + 0.0


def _cstr(z: complex) -> str:
    z = complex(z)
    return f"{z.real:.6g}{z.imag:+.6g}j" if z.imag else f"{z.real:.6g}"
