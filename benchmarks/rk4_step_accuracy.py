"""The quadcopter's RK4 step as an accuracy-checked choice: error at the communication points
and cost per agent-step for each ``[simulation] integration_step``.

For each scenario (Experiment 1 and 2 on the ``quadcopter`` plant: the shipped files, the
whole 40 s flight) and each RK4 step h it runs the scenario with
``integration_step = h`` and compares the recorded positions ``y`` (every agent, every
communication point) with a run at the fine reference step (``--reference``, 1e-4 s):
``max |y_h - y_ref|`` over the run [m].  The noise the plant draws is a function of (seed,
communication step), not of h, so the runs differ only by the integration error.  The
cost is the callgrind instruction count per agent-step (a controller doStep and a plant
doStep of 10 ms, ``_instruction_counts.py``; repeatable on a loaded machine) and the CPU
time per agent-step of the bare C driver without valgrind (its start included, the minimum
of a few rounds).  It also prints the linearised stability limit
(:func:`niswarm.models.rk4_stability_step`) the validator checks against.

The ``crazyflie`` plant is not in the table: its integration step is the firmware's 1 kHz
tick (the discrete controller runs once per RK4 step), so the validator holds it at 1 ms.

    python benchmarks/rk4_step_accuracy.py [--steps 0.001 0.002 ...] [--duration 40]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from niswarm.fmus import build_fmu, controller_request, plant_request
from niswarm.models import PlantKind, plant_spec, rk4_stability_step
from niswarm.orchestrator import loads_scenario, run_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _instruction_counts import callgrind_available, count_size  # noqa: E402 - the benchmarks folder is no package

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("exp1.toml", "exp2.toml")
STEPS = (0.001, 0.002, 0.0025, 0.005, 0.01)


def _positions(path: Path, step: float, duration: float | None) -> np.ndarray:
    table = tomllib.loads(path.read_text())
    table["simulation"]["integration_step"] = step
    if duration is not None:
        table["simulation"]["duration"] = duration
    loaded = loads_scenario(table, base_dir=path.parent, file=path.name)
    result = run_scenario(loaded, plant=PlantKind.QUADCOPTER, threads=1)
    if not result.completed:
        raise RuntimeError(f"{path.name} at h = {step}: {result.status}")
    return np.asarray(result.recording.y)


def _cost(step: float, work: Path) -> tuple[float | None, float]:
    """(instructions per agent-step or None without valgrind, wall µs per agent-step)."""
    from niswarm.fmus import fmi_header_dir
    plant = build_fmu(plant_request(PlantKind.QUADCOPTER).model, work / f"p{step}",
                      integration_step=step)
    ctrl_req = controller_request(num=[-1.0, -1.0], den=[1.0, 10.0], sigma=20.0)  # N(s) = -(s+1)/(s+10)
    ctrl = build_fmu(ctrl_req.model, work / f"c{step}")
    counts = None
    if callgrind_available():
        counts = count_size(16, plant_fmu=plant.path, controller_fmu=ctrl.path,
                            include=fmi_header_dir()).instructions
    return counts, _bare_cpu(plant.path, ctrl.path, work / f"bare{step}")


def _bare_cpu(plant_fmu: Path, ctrl_fmu: Path, work: Path, n: int = 256, steps: int = 200) -> float:
    """Wall µs per agent-step of the counts driver run natively, its start and set-up
    included (minimum of 3 rounds)."""
    import subprocess

    from _instruction_counts import _compile, _lib

    from niswarm.fmus import fmi_header_dir
    work.mkdir(parents=True)
    exe = _compile(work, fmi_header_dir())
    p, c = _lib(plant_fmu, work), _lib(ctrl_fmu, work)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([str(exe), str(p.so), p.guid, str(c.so), c.guid, str(n), str(steps), "0.01"],
                       capture_output=True, text=True, check=True)
        best = min(best, time.perf_counter() - t0)
    return best / (n * (steps + 1)) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=float, nargs="+", default=list(STEPS))
    ap.add_argument("--reference", type=float, default=1e-4)
    ap.add_argument("--duration", type=float, default=None, help="default: the scenario's")
    ap.add_argument("--no-cost", action="store_true")
    ap.add_argument("--no-errors", action="store_true")
    args = ap.parse_args()
    print(f"linearised RK4 stability limit of the default quadcopter: "
          f"{rk4_stability_step(plant_spec(PlantKind.QUADCOPTER).model()):.4f} s")
    errors: dict[str, dict[float, float]] = {}
    for name in () if args.no_errors else SCENARIOS:
        path = ROOT / "scenarios" / name
        ref = _positions(path, args.reference, args.duration)
        errors[name] = {}
        for h in args.steps:
            errors[name][h] = float(np.max(np.abs(_positions(path, h, args.duration) - ref)))
            print(f"{name} h = {h:g} s: max |y_h - y_ref| = {errors[name][h]:.3e} m", flush=True)
    costs = {}
    if not args.no_cost:
        with tempfile.TemporaryDirectory(prefix="niswarm-rk4-") as tmp:
            for h in args.steps:
                costs[h] = _cost(h, Path(tmp))
                print(f"h = {h:g} s: cost {costs[h]}", flush=True)
    print("\n| RK4 step [s] | sub-steps per 10 ms | " + " | ".join(
        f"max error {n.removesuffix('.toml')} [m]" for n in errors)
        + " | instructions per agent-step | µs per agent-step (bare, wall) |")
    print("|---|---|" + "---|" * len(errors) + "---|---|")
    for h in args.steps:
        ins, us = costs.get(h, (None, float("nan")))
        print(f"| {h:g} | {round(0.01 / h)} | " + " | ".join(f"{errors[n][h]:.2e}" for n in errors)
              + f" | {ins:,.0f} | {us:.2f} |" if ins is not None else
              f"| {h:g} | {round(0.01 / h)} | " + " | ".join(f"{errors[n][h]:.2e}" for n in errors)
              + f" | – | {us:.2f} |")


if __name__ == "__main__":
    main()
