"""Validation cost per case of a sweep over a plant parameter (issue 22 item 3).

``python benchmarks/validate_sweep.py [--cases 20]``: loads ``scenarios/exp1.toml`` with the
quadcopter's ``motor_tau`` set to ``--cases`` distinct values (as a sweep's cases are) and
prints the wall time of ``loads_scenario`` per case (its schema, every cross-field check, the
RK4 step limit and the certificate), the first case apart (it pays the one-off set-up: the
plant model the RK4 check linearises is built once per plant kind per process).  Every
case's problems are printed as a count so a before/after comparison shows the verdicts too.
"""

from __future__ import annotations

import argparse
import copy
import time
import tomllib
from pathlib import Path

import numpy as np

from niswarm.orchestrator import ScenarioError, loads_scenario

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=20)
    args = parser.parse_args()
    table = tomllib.loads((ROOT / "scenarios" / "exp1.toml").read_text())
    times, refused = [], 0
    for tau in np.linspace(0.01, 0.1, args.cases):
        case = copy.deepcopy(table)
        case["plant"].setdefault("parameters", {})["motor_tau"] = float(tau)
        t0 = time.perf_counter()
        try:
            loads_scenario(case, file="<case>")
        except ScenarioError:
            refused += 1
        times.append(time.perf_counter() - t0)
    rest = np.array(times[1:]) * 1e3
    print(f"validate per case [ms]: first {times[0] * 1e3:.1f}; the other {rest.size}: "
          f"median {np.median(rest):.1f}, min {rest.min():.1f}; cases refused {refused} of {len(times)}")


if __name__ == "__main__":
    main()
