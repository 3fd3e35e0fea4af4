"""Shared helpers for the co-simulation tests: scenario variants and exact references."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np

from niswarm.models import ReferenceSolution, continuous_reference, laplacians, sampled_reference
from niswarm.orchestrator import LoadedScenario, load_scenario
from niswarm.orchestrator.scenario import ScenarioSignals, ordered_agents, scenario_realisation, scenario_topology

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def variant(tmp_path: Path, name: str, *, replace: dict[str, str] | None = None,
            filename: str | None = None, first_only: bool = False) -> Path:
    """Write ``scenarios/<name>.toml`` with text replacements into ``tmp_path`` (in order;
    every occurrence of each, or only its first with ``first_only``)."""
    text = (SCENARIOS / f"{name}.toml").read_text()
    for old, new in (replace or {}).items():
        if old not in text:
            raise AssertionError(f"test setup: {old!r} not in {name}.toml")
        text = text.replace(old, new, 1 if first_only else -1)
    path = tmp_path / (filename or f"{name}.toml")
    path.write_text(text)
    return path


def crazyflie_variant(tmp_path: Path, *changes: tuple[str, str]) -> Path:
    """``scenarios/exp1_crazyflie.toml`` with the first occurrence of each ``(old, new)``
    replaced, in order, written as ``tmp_path/variant.toml``."""
    return variant(tmp_path, "exp1_crazyflie", replace=dict(changes), filename="variant.toml", first_only=True)


def with_step(tmp_path: Path, name: str, step: float) -> LoadedScenario:
    """The shipped scenario with another communication step [s]."""
    return load_scenario(variant(tmp_path, name, filename=f"{name}-{step:g}.toml", replace={
        "communication_step = 0.01": f"communication_step = {step!r}"}))


def reference_inputs(loaded: LoadedScenario):  # noqa: ANN202
    sc = loaded.scenario
    sig = ScenarioSignals.from_scenario(sc)
    lap = laplacians(scenario_topology(sc))
    agents = ordered_agents(sc)
    return dict(L_f=lap.L_f, L_tau=lap.L_tau, controller=scenario_realisation(sc),
                sigma=sc.controller.sigma,
                p0=np.array([a.position for a in agents]), v0=np.array([a.velocity for a in agents]),
                formation=lambda t: sig.formation(np.array([t]))[0],
                targets=lambda t: sig.targets(np.array([t]))[0]), sig


def sampled(loaded: LoadedScenario) -> ReferenceSolution:
    """Exact sampled-data reference on the scenario's own communication grid."""
    kw, _ = reference_inputs(loaded)
    sim = loaded.scenario.simulation
    n = round(sim.duration / sim.communication_step)
    return sampled_reference(**kw, step=sim.communication_step, n_steps=n, t0=sim.start_time)


def continuous(loaded: LoadedScenario, times: np.ndarray) -> ReferenceSolution:
    """Continuous-time reference sampled at ``times``."""
    kw, sig = reference_inputs(loaded)
    return continuous_reference(**kw, times=times, breakpoints=sig.breakpoints)


RUN_FIELDS = ("t", "y", "e", "xi", "u", "r", "h", "c", "q", "thrust")


def same_run(a: object, b: object) -> None:
    """Two runs agree bit for bit: status text, every recorded array (NaN where NaN) and the
    metrics as metrics.json writes them."""
    import json

    assert str(a.status) == str(b.status)
    for name in RUN_FIELDS:
        x, y = getattr(a.recording, name), getattr(b.recording, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), name  # bit for bit
    assert json.dumps(a.metrics, sort_keys=True, default=str) == json.dumps(b.metrics, sort_keys=True, default=str)
def unvalidated_plant(loaded, **parameters: float):  # noqa: ANN001, ANN201
    """``loaded`` with its scenario-wide plant's ``parameters`` replaced after validation:
    for tests that fly a plant the scenario format refuses (e.g. ``mass = 1e-300``, which
    cannot hover: overflow and NaN handling of the master)."""
    sc = loaded.scenario
    plant = sc.plant.model_copy(update={"parameters": {**sc.plant.parameters, **parameters}})
    return type(loaded)(sc.model_copy(update={"plant": plant}), loaded.source, loaded.text)


class MeasuredPositions:
    """An observer keeping every point's measured positions (on_step on the Python path,
    on_block on the C block loop)."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []

    def on_start(self, event: object) -> None:
        self.rows = []

    def on_step(self, event: object) -> None:
        self.rows.append(event.y_measured.copy())

    def on_block(self, event: object) -> None:
        self.rows.extend(event.y_measured.copy())

    def on_end(self, status: object) -> None:
        pass


class MeasuredEveryPoint(MeasuredPositions):
    """The same without on_block: it forces the C loop's per-point path."""

    on_block = None


class StopAt:
    """An observer that stops the run at communication point ``k``: raises KeyboardInterrupt
    (as Ctrl-C would) or, with ``sigterm``, sends this process SIGTERM (as `timeout` would).

    Without ``blocks`` it has no ``on_block``, which forces the C loop's per-point path;
    with it, it also fires in the block of the C block loop that holds point ``k``."""

    def __init__(self, k: int, *, sigterm: bool = False, blocks: bool = False) -> None:
        self.k, self.sigterm = k, sigterm
        if blocks:
            self.on_block = self._block

    def on_start(self, event: object) -> None: ...

    def _fire(self) -> None:
        if not self.sigterm:
            raise KeyboardInterrupt
        os.kill(os.getpid(), signal.SIGTERM)

    def on_step(self, event: object) -> None:
        if event.k == self.k:
            self._fire()

    def _block(self, event: object) -> None:
        if event.k0 <= self.k < event.k0 + event.count:
            self._fire()

    def on_end(self, status: object) -> None: ...
