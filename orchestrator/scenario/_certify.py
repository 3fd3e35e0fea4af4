"""``niswarm check``: the stability certificate of a scenario, as text or JSON."""

from __future__ import annotations

import dataclasses

import numpy as np

from niswarm.models import (
    Certificate,
    CrazyflieParams,
    CrazyflieParamsError,
    DiscreteAgent,
    LTIError,
    PlantKind,
    QuadcopterParams,
    QuadcopterParamsError,
    StateSpace,
    TheoryMemo,
    certificate,
    crazyflie_agent,
    decentralised_spectral_radius,
    laplacians,
    memo_call,
    quadcopter_agent,
)

from ._format import CommunicationMode, Plant, Scenario
from ._graph import ordered_agents, scenario_controller, scenario_realisation, scenario_topology

__all__ = ["CertifyError", "certify", "format_certificate", "latency_steps", "latency_path"]


class CertifyError(ValueError):
    """The certificate could not be computed (e.g. N(s) too ill-conditioned)."""


def latency_steps(scenario: Scenario) -> int:
    """The loop's total latency [communication steps] the certificate checks.

    A delay anywhere in the base-station loop is the same loop: the position reports'
    (``measurement.delay_steps``) plus the commands' (``radio.downlink.delay_steps``).
    (Decentralised mode has neither; its per-link latencies are in the certificate's note.)
    The one place this sum is made: ``check``, ``validate`` and ``run`` all ask it.
    """
    return scenario.measurement.delay_steps + scenario.radio.downlink.delay_steps


def latency_path(scenario: Scenario) -> str:
    """The field a latency problem is reported at (the first that adds to it)."""
    if scenario.measurement.delay_steps or not scenario.radio.downlink.delay_steps:
        return "measurement.delay_steps"
    return "radio.downlink.delay_steps"


def certify(scenario: Scenario, *, figures: bool = True, memo: TheoryMemo | None = None) -> Certificate:
    """Theorem 2's conditions and closed-loop figures for a validated scenario.

    ``figures=False``: the verdict only (every condition of ``ok``), without the scans for
    the largest stable step and latency nor the decentralised note (what validation runs).
    ``memo``: a :class:`~niswarm.models.TheoryMemo` of the caller's plan (a sweep's cases):
    the certificate of inputs an earlier call certified (N(s), σ, graph, step, agent
    models, latency) is served from it, and its graph-only parts are shared between cases.
    """
    try:
        return _certify(scenario, figures, memo)
    except (np.linalg.LinAlgError, FloatingPointError, OverflowError) as exc:
        raise CertifyError(f"controller: the certificate cannot be computed for this N(s): {exc}") from exc


def _certify(scenario: Scenario, figures: bool, memo: TheoryMemo | None = None) -> Certificate:
    cert = memo_call(memo, certificate, controller=scenario_controller(scenario),
                     sigma=scenario.controller.sigma, topology=scenario_topology(scenario),
                     step=scenario.simulation.communication_step,
                     agents=agent_models(scenario, memo), delay_steps=latency_steps(scenario),
                     figures=figures, memo=memo)
    radius, note = _link_latency(scenario, memo)
    notes = [n for n in (*_rejected_models(scenario), note if figures else None) if n]
    return dataclasses.replace(cert, notes=(*cert.notes, *notes), decentralised_spectral_radius=radius)


def _rejected_models(scenario: Scenario) -> list[str]:
    """A note per quadcopter parameter set :class:`QuadcopterParams` refuses (validation
    reports it; ``check`` of such a file certifies the other loops and says so)."""
    out = []
    for key, names in _quadcopter_sets(scenario).items():
        try:
            QuadcopterParams().with_overrides(**dict(key))
        except QuadcopterParamsError as exc:
            out.append(f"no quadcopter agent model for {', '.join(names)}: {exc}")
    return out


def _quadcopter_sets(scenario: Scenario) -> dict[tuple[tuple[str, float], ...], list[str]]:
    """The built-in quadcopters' distinct parameter sets (initial state and IMU noise left
    out: they do not enter the linear model about hover), with the agents flying each."""
    groups: dict[tuple[tuple[str, float], ...], list[str]] = {}
    for agent in ordered_agents(scenario):
        plant: Plant = agent.plant if agent.plant is not None else scenario.plant
        if plant.model is PlantKind.QUADCOPTER and plant.fmu is None:
            key = tuple(sorted((k, v) for k, v in plant.parameters.items()
                               if not k.startswith(_NOT_IN_LINEAR_MODEL)))
            groups.setdefault(key, []).append(agent.name)
    return groups


_MAX_LOOP_STATES = 2000  # a dense eigenvalue problem of this size takes about a second


def _link_latency(scenario: Scenario, memo: TheoryMemo | None = None) -> tuple[float | None, str | None]:
    """Decentralised mode: the spectral radius of the sampled loop with every link's
    latency (the agents' own positions undelayed), part of the verdict, and its note;
    (None, None) in base-station mode, (None, note) for a loop too large to compute."""
    comm = scenario.communication
    if comm.mode is not CommunicationMode.DECENTRALISED:
        return None, None
    topology = scenario_topology(scenario)
    index = topology.agent_index()
    m = len(topology.agents)
    latency = np.full((m, m), comm.link.latency_steps, dtype=int)
    for override in comm.links:  # an override naming an unknown agent is a validation problem
        if override.sink in index and override.source in index:
            latency[index[override.sink], index[override.source]] = comm.settings(override).latency_steps
    controller = scenario_realisation(scenario)
    d = int(latency.max(initial=0))
    models = agent_models(scenario, memo)
    states = max([2, *(model.n_states for _, model in models)])
    size = m * (states + controller.A.shape[0] + d)
    which = (f"every link {d} step(s) late" if {comm.settings(o).latency_steps for o in comm.links}
             <= {comm.link.latency_steps} else f"link latencies up to {d} step(s)")
    if size > _MAX_LOOP_STATES:
        return None, (f"decentralised mode: the loop with {which} has {size} states per axis "
                      f"(> {_MAX_LOOP_STATES}); its spectral radius is not computed")
    loops = [("double integrator", None), *models]
    radii = [(decentralised_spectral_radius(
        controller, sigma=scenario.controller.sigma, L_f=memo_call(memo, laplacians, topology).L_f,
        step=scenario.simulation.communication_step, delay_steps=latency, agent=agent), label)
        for label, agent in loops]
    radius, label = max(radii, key=lambda r: r[0])
    verdict = "stable" if radius < 1.0 else "UNSTABLE"
    each = ", ".join(f"{name} {rho:.6f}" for rho, name in radii)
    return radius, (f"decentralised mode, {which} (own positions undelayed): spectral radius "
                    f"{radius:.6f} ({verdict}; {each}; loss and broadcast period not included)")


_NOT_IN_LINEAR_MODEL = ("init_", "imu_")


def agent_models(scenario: Scenario,
                 memo: TheoryMemo | None = None) -> tuple[tuple[str, StateSpace | DiscreteAgent], ...]:
    """Linear agent models of the scenario's built-in quadcopter and crazyflie plants, per axis.

    One ``("quadcopter horizontal", P_xy)``, ``("quadcopter vertical", P_z)`` pair per
    distinct parameter set (labelled with the agents that fly it when there are several);
    for the crazyflie plant ``("crazyflie horizontal", ...)`` pairs of :class:`DiscreteAgent`
    models (its firmware loops linearised at the communication step, which must be a whole
    number of 10 ms).  Double integrators, third-party plant FMUs and parameter sets the
    parameter records reject add none (the certificate's own loop is the double integrator's).
    ``memo``: a :class:`~niswarm.models.TheoryMemo` that serves a parameter set's models
    from an earlier case.
    """
    groups: dict[tuple[PlantKind, tuple[tuple[str, float], ...]], list[str]] = {}
    for agent in ordered_agents(scenario):
        plant: Plant = agent.plant if agent.plant is not None else scenario.plant
        if plant.model in (PlantKind.QUADCOPTER, PlantKind.CRAZYFLIE) and plant.fmu is None:
            # initial state and IMU noise do not enter the linear model about hover
            key = tuple(sorted((k, v) for k, v in plant.parameters.items()
                               if not k.startswith(_NOT_IN_LINEAR_MODEL)))
            groups.setdefault((plant.model, key), []).append(agent.name)
    out: list[tuple[str, StateSpace | DiscreteAgent]] = []
    for (kind, key), names in groups.items():
        suffix = "" if sum(1 for k, _ in groups if k is kind) == 1 else f" ({', '.join(names)})"
        step = scenario.simulation.communication_step if kind is PlantKind.CRAZYFLIE else None
        axes = memo_call(memo, _agent_axes, kind, key, step)
        out += [(f"{kind.value} {axis}{suffix}", model) for axis, model in axes]
    return tuple(out)


def _agent_axes(kind: PlantKind, key: tuple[tuple[str, float], ...],
                step: float | None) -> tuple[tuple[str, StateSpace | DiscreteAgent], ...]:
    """One parameter set's ``(axis, model)`` pairs (empty: not a flyable vehicle, or not a
    10 ms grid: the FMU takes it, no model); ``step``: the crazyflie's communication step."""
    try:
        if kind is PlantKind.QUADCOPTER:
            return tuple(quadcopter_agent(QuadcopterParams().with_overrides(**dict(key))).items())
        return tuple(crazyflie_agent(CrazyflieParams().with_overrides(**dict(key)), step=step).items())
    except (QuadcopterParamsError, CrazyflieParamsError, LTIError):
        return ()


def _mark(ok: bool) -> str:
    return "✓" if ok else "✗"


def _c(z: complex) -> str:
    z = complex(z)
    if abs(z.imag) < 1e-12:
        return f"{z.real:.6f}"
    return f"{z.real:.6f} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.6f}j"


def _eta_rows(eta: np.ndarray) -> str:
    eta = np.round(np.atleast_2d(eta), 6) + 0.0  # no "-0"
    rows = {tuple(r) for r in eta}
    if len(rows) == 1:
        return "(" + ", ".join(f"{v:g}" for v in next(iter(rows))) + ") for every agent"
    return "; ".join("(" + ", ".join(f"{v:g}" for v in r) + ")" for r in np.atleast_2d(eta))


def format_certificate(cert: Certificate, *, title: str) -> str:
    """Human-readable certificate, one condition per line."""
    lines = [f"stability certificate: {title}", f"  controller N(s) = {cert.controller}, "
             f"sigma = {cert.sigma:g}"]
    lines.append(f"  {_mark(cert.ni.sni)} N(s) strictly negative imaginary")
    for failure in cert.ni.failures:
        lines.append(f"      {failure.message}")
    dc = cert.dc_gain
    lines.append(f"  {_mark(bool(cert.ni.dc_gain_negative))} N(0) = "
                 f"{'n/a' if dc is None else f'{dc:.6g}'} < 0")
    for result in cert.assumptions.results:
        lines.append(f"  {_mark(result.ok)} Assumption {result.assumption.value}: {result.message}")
    targets = "targets in scenario order"
    for f in cert.formation:
        lines.append(f"    eta[{f.group}] ({targets}): {_eta_rows(f.eta)}")
    for g in cert.groups:
        eig = ", ".join(f"{m.eigenvalue.real:.6f}" for m in g.modes)
        lines.append(f"  {_mark(g.stable)} group {g.group}: eig(L_ii) = {{{eig}}}; slowest "
                     f"closed-loop pole {_c(g.slowest.slowest)} (lambda = {g.slowest.eigenvalue.real:.6f})")
    group, mode = cert.slowest
    lines.append(f"    slowest pole overall: {_c(mode.slowest)} (group {group})")
    s = cert.sampled
    bound = "none found up to 10 s" if s.max_stable_step is None else f"{s.max_stable_step:.6g} s"
    lines.append(f"  {_mark(s.stable)} sampled data at h = {s.step:g} s: spectral radius "
                 f"{s.spectral_radius:.6f} {'<' if s.stable else '>='} 1; largest stable h: {bound}")
    if cert.delay_steps:
        delay = ("none found up to 100" if cert.max_stable_delay is None
                 else f"{cert.max_stable_delay}")
        lines.append(f"  {_mark(cert.latency_stable)} with {cert.delay_steps} steps of latency: "
                     f"spectral radius {cert.delayed_spectral_radius:.6f} "
                     f"{'<' if cert.latency_stable else '>='} 1; largest stable latency {delay} steps")
    for a in cert.agents:
        sa = a.sampled
        worst = max((g.slowest for g in a.groups), key=lambda m: m.slowest.real)
        delay = "none found up to 100" if a.max_stable_delay is None else f"{a.max_stable_delay}"
        lines.append(f"  {_mark(a.stable)} agent model {a.label}: slowest pole "
                     f"{_c(worst.slowest)}; spectral radius at h = {sa.step:g} s "
                     f"{sa.spectral_radius:.6f}, with {a.delay_steps} steps of latency "
                     f"{a.delayed_spectral_radius:.6f}; largest stable latency {delay} steps")
    for note in cert.notes:
        lines.append(f"  note: {note}")
    lines.append(f"  => {'all conditions hold' if cert.ok else 'FAILED: ' + '; '.join(cert.problems())}")
    return "\n".join(lines)
