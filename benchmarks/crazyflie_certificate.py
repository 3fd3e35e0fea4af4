"""The certificate with the stock-firmware Crazyflie, against co-simulated growth.

For ``scenarios/exp1_crazyflie.toml``'s graph, σ and N(s), per setpoint interface: the
spectral radius of the sampled formation loop with the ``crazyflie`` plant's agent model
(:func:`niswarm.models.crazyflie_agent`: the FMU's one-step map linearised about hover, per
axis) for link latencies 0..3 steps and the largest stable latency; then, at the first
unstable latency of the attitude interface, a co-simulation of the same swarm (static target
and formation, agents started 1-2 cm off their slots, 16-bit PWM so that the 8-bit motor
timer's limit cycle does not mask the linear growth) whose horizontal error envelope's
growth per step is compared with the predicted log ρ.

Run: ``python benchmarks/crazyflie_certificate.py`` (about 20 s).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

from niswarm.models import (
    CrazyflieParams,
    SetpointInterface,
    crazyflie_agent,
    diagonal_blocks,
    discrete_agent_spectral_radius,
)
from niswarm.orchestrator import load_scenario, loads_scenario, run_scenario
from niswarm.orchestrator.scenario import scenario_controller, scenario_topology

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _envelope_growth import envelope_growth  # noqa: E402 - the benchmarks folder is no package

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "exp1_crazyflie.toml"


def _growth_scenario(delay: int, seconds: float) -> str:
    text = SCENARIO.read_text()
    text = text.replace("duration = 40.0", f"duration = {seconds}")
    # 16-bit PWM (nothing truncated, so no trim to make up for it)
    text = text.replace("parameters = { setpoint_interface = 0.0, base_thrust_trim = 254.5 }",
                        "parameters = { setpoint_interface = 0.0, motor_pwm_bits = 16.0 }")
    text = text.replace("angular_rate = 0.02", "angular_rate = 0.0").replace("t_start = 25.0", "t_start = 1e6")
    slots = [(1.02, 0.0), (0.0, 0.98), (-1.01, 0.01), (0.015, -0.995)]
    for old, (x, y) in zip(re.findall(r"position = \[[^\]]*\]\n", text)[:4], slots):
        text = text.replace(old, f"position = [{x}, {y}, 1.0]\n", 1)
    return text.replace("[simulation]", f"[measurement]\ndelay_steps = {delay}\n\n[simulation]")


def main() -> None:
    """Print the table (module docstring)."""
    loaded = load_scenario(SCENARIO)
    sc = loaded.scenario
    eigs = np.concatenate([np.linalg.eigvalsh(b) for b in diagonal_blocks(scenario_topology(sc))])
    controller = scenario_controller(sc)
    sigma, step = sc.controller.sigma, sc.simulation.communication_step
    print(f"{SCENARIO.name}: sigma = {sigma:g}, step = {step:g} s, eig(L_ii) = {np.round(eigs, 4).tolist()}")
    first_unstable = None
    for interface in SetpointInterface:
        agents = crazyflie_agent(CrazyflieParams(setpoint_interface=float(interface)), step=step)
        for axis, agent in agents.items():
            rho = [discrete_agent_spectral_radius(agent, controller, sigma=sigma, eigenvalues=eigs,
                                                  delay_steps=d) for d in range(4)]
            below = [r < 1.0 for r in rho]
            largest = below.index(False) - 1 if False in below else len(rho) - 1
            verdict = ("none (unstable at 0)" if largest < 0 else
                       f">= {largest}" if largest == len(rho) - 1 else str(largest))
            print(f"{interface.name.lower():9s} {axis:10s} ({agent.n_states:2d} states): rho(latency 0..3) = "
                  + ", ".join(f"{r:.6f}" for r in rho) + f"; largest stable latency {verdict}")
            if interface is SetpointInterface.ATTITUDE and axis == "horizontal" and 0 <= largest < len(rho) - 1:
                first_unstable = (largest + 1, float(np.log(rho[largest + 1])))
    if first_unstable is None:
        return
    delay, predicted = first_unstable
    result = run_scenario(loads_scenario(_growth_scenario(delay, 30.0), allow_unstable=True),
                          allow_unstable=True)
    rec = result.recording
    measured = envelope_growth(np.asarray(rec.t), np.asarray(rec.e), 5.0, 20.0, step)
    print(f"co-simulation, attitude interface, latency {delay}: horizontal error growth {measured:.6g} "
          f"per step (5-20 s) against log rho = {predicted:.6g}: {100 * (measured / predicted - 1):+.2f} %")


if __name__ == "__main__":
    main()
