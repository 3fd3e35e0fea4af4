"""Figures of docs/realism.md: what sensing, radio and wind do to Exp 1 and Exp 2.

Run ``python benchmarks/realism_figures.py`` (a few minutes on 2 cores) or with
``--quick`` (fewer bisection steps).  Prints, for the shipped scenarios:

1. steady RMS and 95th percentile of ‖e_i‖ per group (second half of the first segment)
   for ``exp1_hardware`` / ``exp2_hardware`` with quadcopters, with the scenarios'
   estimator (the on-board IMU filter, ``imu-kalman``) and with raw fixes, and with one
   realism source at a time (the estimator stays on unless "raw"); then the scenarios with
   the command-driven filter instead (``command-kalman``), and the IMU filter without its
   innovation gate;
2. for Exp 1 (no noise, no wind): the largest latency [steps] and the largest Bernoulli
   loss rate at which the formation still settles below 5 cm before the target moves
   (max_i ‖e_i‖ over t in [15, 25) s), double integrators and quadcopters, found by
   bisection (loss: seeded, seed 0), beside the certificate's exact prediction for pure
   latency (``niswarm.models.largest_stable_delay``: the double integrator, and each axis
   of the quadcopter's linearised inner loop, ``niswarm.models.quadcopter_agent``);
3. the same two figures with the latency and the loss on the command link instead
   (``[radio.downlink]``, base station -> agent); ``--downlink-only`` prints only this part.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

import numpy as np

from niswarm.models import PlantKind, diagonal_blocks, largest_stable_delay, quadcopter_agent
from niswarm.orchestrator import loads_scenario, run_scenario
from niswarm.orchestrator.scenario import scenario_realisation, scenario_topology

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _settling import settles  # noqa: E402 - the benchmarks folder is no package

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def _data(name: str) -> dict:
    return tomllib.loads((SCENARIOS / f"{name}.toml").read_text())


def _steady(data: dict) -> dict[str, tuple[float, float, str]]:
    result = run_scenario(loads_scenario(data, allow_unstable=True), allow_unstable=True)
    out = {}
    for g, entry in result.metrics["groups"].items():
        seg = entry["segments"][0]  # before the target moves
        out[g] = (seg["rms_e_norm_m"], seg["p95_e_norm_m"], str(result.status))
    return out


def _exp1(plant: PlantKind, **sections: dict) -> dict:
    data = _data("exp1")
    data["simulation"]["duration"] = 25.0
    data["plant"] = {"model": plant.value}
    data.update(sections)
    return data


def _delayed(plant: PlantKind, delay: int, *, downlink: bool) -> dict:
    if downlink:
        return _exp1(plant, radio={"downlink": {"delay_steps": delay}})
    return _exp1(plant, measurement={"delay_steps": delay})


def _lossy(plant: PlantKind, p: float, *, downlink: bool) -> dict:
    loss = {"loss": "bernoulli", "loss_probability": p}
    return _exp1(plant, radio={"downlink": loss} if downlink else loss)


def largest_settling_delay(plant: PlantKind, hi: int = 40, *, downlink: bool = False) -> int:
    """Largest delay [steps] that settles, by bisection on [0, hi] (on the position
    reports, or on the commands with ``downlink``)."""
    lo = 0
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if settles(_delayed(plant, mid, downlink=downlink)) else (lo, mid)
    return lo


def largest_settling_loss(plant: PlantKind, *, iterations: int, downlink: bool = False) -> float:
    """Largest Bernoulli loss rate that settles, by bisection on [0, 0.99] (reports, or
    commands with ``downlink``)."""
    lo, hi = 0.0, 0.99
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if settles(_lossy(plant, mid, downlink=downlink)) else (lo, mid)
    return lo


def _command_link(*, iterations: int) -> None:
    print("3. the same on the command link (radio.downlink): largest latency and loss rate")
    for plant in (PlantKind.DOUBLE_INTEGRATOR, PlantKind.QUADCOPTER):
        delay = largest_settling_delay(plant, downlink=True)
        loss = largest_settling_loss(plant, iterations=iterations, downlink=True)
        print(f"  {plant.value:17s}: latency {delay} steps ({delay * 10} ms); "
              f"Bernoulli loss {loss:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer bisection steps")
    parser.add_argument("--steady-only", action="store_true", help="only part 1 (no bisection)")
    parser.add_argument("--downlink-only", action="store_true", help="only part 3")
    args = parser.parse_args()
    if args.downlink_only:
        _command_link(iterations=5 if args.quick else 8)
        return
    print("1. steady ‖e_i‖ per group, first segment's second half (quadcopters)")
    for name in ("exp1_hardware", "exp2_hardware"):
        full = _data(name)
        raw = {k: v for k, v in full.items() if k != "estimator"}
        sources = {"measurement", "radio", "wind"}
        variants = {"all, estimator": full, "all, raw fixes": raw}
        for keep in sorted(sources):
            off = sources - {keep} | ({"estimator"} if keep != "measurement" else set())
            variants[f"{keep} only"] = {k: val for k, val in full.items() if k not in off}
        variants["measurement, raw"] = {k: val for k, val in raw.items()
                                        if k not in sources - {"measurement"}}
        variants["no wind"] = {k: val for k, val in full.items() if k != "wind"}
        command = {"kind": "command-kalman", "acceleration_psd": 0.003}
        no_outliers = full["measurement"] | {"outlier_probability": 0.0}
        variants["all, command-kalman"] = full | {"estimator": command,
                                                  "measurement": no_outliers}
        variants["no wind, cmd-kalman"] = {k: val for k, val in variants["all, command-kalman"].items()
                                           if k != "wind"}
        variants["no wind, no gate"] = variants["no wind"] | {
            "estimator": full["estimator"] | {"gate": 0.0}}
        for label, data in variants.items():
            for g, (rms, p95, status) in _steady(data).items():
                print(f"  {name:14s} {label:20s} group {g}: RMS {rms * 100:7.2f} cm   "
                      f"p95 {p95 * 100:7.2f} cm   ({status})")
    if args.steady_only:
        return
    print("2. Exp 1 settles below 5 cm (t in [15, 25) s): largest latency and loss rate")
    sc = loads_scenario(_exp1(PlantKind.DOUBLE_INTEGRATOR)).scenario
    eigs = np.concatenate([np.linalg.eigvals(b) for b in diagonal_blocks(scenario_topology(sc))])
    predicted = largest_stable_delay(scenario_realisation(sc), sigma=sc.controller.sigma,
                                     eigenvalues=eigs, step=sc.simulation.communication_step)
    print(f"  certificate (double integrator, pure latency): stable up to {predicted} steps")
    for axis, agent in quadcopter_agent().items():
        quad = largest_stable_delay(scenario_realisation(sc), sigma=sc.controller.sigma,
                                    eigenvalues=eigs, step=sc.simulation.communication_step,
                                    agent=agent)
        print(f"  certificate (quadcopter {axis}, pure latency): stable up to {quad} steps")
    for plant in (PlantKind.DOUBLE_INTEGRATOR, PlantKind.QUADCOPTER):
        delay = largest_settling_delay(plant)
        loss = largest_settling_loss(plant, iterations=5 if args.quick else 8)
        print(f"  {plant.value:17s}: latency {delay} steps ({delay * 10} ms); "
              f"Bernoulli loss {loss:.3f}")
    _command_link(iterations=5 if args.quick else 8)


if __name__ == "__main__":
    main()
