"""Figures of docs/realism.md, "Decentralised mode": latency and loss per link.

Run ``python benchmarks/decentral_figures.py`` (a few minutes on 2 cores; ``--quick``:
fewer bisection steps).  Prints, for Exp 1 without noise or wind:

1. the certificate's spectral radius of the sampled loop with a uniform latency d, base
   station (``delayed_spectral_radius``: xi = L_f p_{k-d}) beside decentralised
   (``decentralised_spectral_radius``: xi_i = L_ii p_i,k + sum_j L_ij p_j,k-d), and the
   co-simulated decay rate of the error (double integrators, constant formation around a
   static target; envelope of 5 s windows over [10, 45) s) against log rho;
2. the largest uniform link latency and the largest Bernoulli link loss rate at which the
   formation still settles below 5 cm before the target moves (max_i ‖e_i‖ over
   t in [15, 25) s), decentralised, double integrators and quadcopters, by bisection
   (loss: seeded, seed 0);
3. the cost of the per-link messages: the stepping loop's wall time for a ring of N
   double integrators (``cosim_scaling``'s scenario), base station on the Python path
   (the reference) vs decentralised with ideal and with Bernoulli links, measured in the
   same invocation (ratios; absolute times depend on the machine's load).
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

import numpy as np

from niswarm.models import PlantKind, decentralised_spectral_radius, delayed_spectral_radius, laplacians
from niswarm.orchestrator import LoopPath, loads_scenario, run_scenario
from niswarm.orchestrator.scenario import scenario_realisation, scenario_topology

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _settling import settles  # noqa: E402 - the benchmarks folder is no package

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def _exp1(plant: PlantKind, link: dict, duration: float = 25.0) -> dict:
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["simulation"]["duration"] = duration
    data["plant"] = {"model": plant.value}
    data["communication"] = {"mode": "decentralised", "link": link}
    return data


def _hover(delay: int) -> dict:
    data = _exp1(PlantKind.DOUBLE_INTEGRATOR, {"latency_steps": delay}, duration=50.0)
    data["targets"][0]["trajectory"] = {"kind": "static", "position": [0.0, 0.0, 1.0]}
    data["groups"][0]["formation"] = {"kind": "constant", "offsets": [
        [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]}
    return data


def _largest(settles, lo: float, hi: float, *, iterations: int, integer: bool) -> float:  # noqa: ANN001
    for _ in range(iterations):
        if integer and hi - lo <= 1:
            break
        mid = (lo + hi) // 2 if integer else 0.5 * (lo + hi)
        lo, hi = (mid, hi) if settles(mid) else (lo, mid)
    return lo


def _loop_wall(sc, communication: dict | None) -> float:  # noqa: ANN001
    """Best of two: the stepping loop's wall time [s] on the Python path."""
    if communication is not None:
        sc = sc.model_copy(update={"communication": type(sc.communication).model_validate(communication)})
    return min(run_scenario(sc, plant=PlantKind.DOUBLE_INTEGRATOR, loop=LoopPath.PYTHON).run_info[
        "loop_wall_time_s"] for _ in range(2))


def cost(sizes: tuple[int, ...] = (4, 64, 256)) -> None:
    """Section 3: loop wall time, decentralised against the base station (Python path)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from cosim_scaling import scaling_scenario  # the benchmark ring, as a scenario

    for n in sizes:
        sc = scaling_scenario(n, duration=2.0, rng=np.random.default_rng(0))
        base = _loop_wall(sc, None)
        ideal = _loop_wall(sc, {"mode": "decentralised"})
        lossy = _loop_wall(sc, {"mode": "decentralised",
                                "link": {"loss": "bernoulli", "loss_probability": 0.02}})
        print(f"  N = {n:4d} ({2 * n} links), 200 points: base station {base * 1e3:8.1f} ms; "
              f"decentralised ideal x{ideal / base:.2f}, Bernoulli x{lossy / base:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer bisection steps")
    args = parser.parse_args()
    sc = loads_scenario(_hover(0)).scenario
    N, sigma, h = scenario_realisation(sc), sc.controller.sigma, sc.simulation.communication_step
    L_f = laplacians(scenario_topology(sc)).L_f.toarray()
    eigs = np.linalg.eigvals(L_f)
    print("1. uniform latency d: spectral radius, base station vs decentralised; co-simulated rate")
    for d in (0, 5, 9, 10, 20, 50, 100, 200):
        base = delayed_spectral_radius(N, sigma=sigma, eigenvalues=eigs, step=h, delay_steps=d)
        dec = decentralised_spectral_radius(N, sigma=sigma, L_f=L_f, step=h, delay_steps=d)
        line = f"  d = {d:3d}: base station rho = {base:.6f}   decentralised rho = {dec:.6f}"
        if d in (20, 50):
            run = run_scenario(loads_scenario(_hover(d), allow_unstable=True), allow_unstable=True)
            e = np.abs(run.recording.e).max(axis=(1, 2))
            env = np.array([e[k:k + 500].max() for k in range(1000, 4500, 500)])
            rate = np.median(np.diff(np.log(env))) / 500
            line += f"   co-sim rate {rate:.4e} vs log rho {np.log(dec):.4e} per step"
        print(line)
    print("2. decentralised Exp 1 settles below 5 cm (t in [15, 25) s): largest link latency, loss")
    iterations = 5 if args.quick else 8
    for plant in (PlantKind.DOUBLE_INTEGRATOR, PlantKind.QUADCOPTER):
        delay = _largest(lambda d, plant=plant: settles(_exp1(plant, {"latency_steps": int(d)})), 0, 256,
                         iterations=iterations + 1, integer=True)
        loss = _largest(lambda p, plant=plant: settles(_exp1(plant, {"loss": "bernoulli", "loss_probability": p})),
                        0.0, 0.99, iterations=iterations, integer=False)
        print(f"  {plant.value:17s}: link latency {int(delay)} steps ({int(delay) * 10} ms); "
              f"Bernoulli link loss {loss:.3f}")
    print("3. cost of the links: stepping loop on the Python path (loaded machine: ratios)")
    cost()


if __name__ == "__main__":
    main()
