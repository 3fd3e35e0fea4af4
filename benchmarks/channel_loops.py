"""Loop wall time of the radio channel stages on the Python path and on the C loop.

Run ``python benchmarks/channel_loops.py`` (``--repeats N``, default 3; ``--duration`` of
the run, default the scenario's 40 s).  In one invocation, Exp 1 with quadcopters and the
position noise of the hardware scenarios (0.1 m), alone and with each channel stage —
the uplink (``[radio]``, exp1_hardware's Gilbert–Elliott loss), the command link
(``[radio.downlink]``, Bernoulli 2 %, 1 step), the decentralised peer links
(``[communication]``, exp1_decentralised's links) — on the Python reference path and on
the C loop (``c-block``).  Prints the median loop wall time (``run.json``'s
``loop_wall_time_s``) of each and its ratio to the noise-only C loop measured in the same
invocation (absolute times depend on the machine's load; the ratios less so).
"""

from __future__ import annotations

import argparse
import statistics
import tomllib
from pathlib import Path

from niswarm.models import PlantKind
from niswarm.orchestrator import LoopPath, loads_scenario, run_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
_GE = {"loss": "gilbert-elliott", "p_good_to_bad": 0.0102, "p_bad_to_good": 0.5}
CASES: dict[str, dict] = {
    "noise only": {},
    "uplink": {"radio": _GE},
    "downlink": {"radio": {"downlink": {"loss": "bernoulli", "loss_probability": 0.02, "delay_steps": 1}}},
    "peer links": {"communication": {"mode": "decentralised", "link": {**_GE, "latency_steps": 1}}},
}


def _scenario(case: dict, duration: float | None) -> dict:
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    if duration is not None:
        data["simulation"]["duration"] = duration
    data["measurement"] = {"position_noise_std": 0.1}
    data.update(case)
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=None)
    args = parser.parse_args()
    walls: dict[tuple[str, str], float] = {}
    for name, case in CASES.items():
        loaded = loads_scenario(_scenario(case, args.duration))
        for label, loop in (("python", LoopPath.PYTHON), ("c", None)):
            times = []
            for _ in range(args.repeats):
                result = run_scenario(loaded, plant=PlantKind.QUADCOPTER, loop=loop)
                assert result.completed, result.status
                times.append(result.run_info["loop_wall_time_s"])
            walls[name, label] = statistics.median(times)
            print(f"{name:12s} {label:7s} {result.run_info['loop_path']:12s} "
                  f"{walls[name, label]:7.3f} s", flush=True)
    base = walls["noise only", "c"]
    print(f"\nratio to the noise-only C loop ({base:.3f} s), median of {args.repeats}:")
    for name in CASES:
        print(f"{name:12s} python x{walls[name, 'python'] / base:5.2f}   C x{walls[name, 'c'] / base:5.2f}")


if __name__ == "__main__":
    main()
