"""Validation cost per case of a sweep over a plant parameter (issue 22 items 3 and 5).

``python benchmarks/validate_sweep.py [--cases 20] [--rounds 3]``: loads ``scenarios/exp1.toml``
with the quadcopter's ``motor_tau`` set to ``--cases`` distinct values (as a sweep's cases
are) and prints the wall time of ``loads_scenario`` per case (its schema, every cross-field
check, the RK4 step limit and the certificate), the first case apart (it pays the one-off
set-up: the plant model the RK4 check linearises is built once per plant kind per process),
twice: each case alone, and with one :class:`~niswarm.models.TheoryMemo` for all of them (what
a sweep's plan passes down: the graph's Assumptions, the formation weights and the SNI test of
the one N(s) are computed once).  Every case's verdict (record or problems) is compared
between the two, and the refused cases are counted, so a before/after comparison shows the
verdicts too.  The rounds alternate the two ways; the medians are of every round's cases.
"""

from __future__ import annotations

import argparse
import copy
import time
import tomllib
from pathlib import Path

import numpy as np

from niswarm.models import TheoryMemo
from niswarm.orchestrator import ScenarioError, loads_scenario

ROOT = Path(__file__).resolve().parents[1]


def _validate(cases: list[dict], memo: TheoryMemo | None) -> tuple[list[float], list[object]]:
    times, verdicts = [], []
    for case in cases:
        t0 = time.perf_counter()
        try:
            verdict: object = loads_scenario(case, file="<case>", memo=memo).scenario
        except ScenarioError as exc:
            verdict = [(p.path, p.message) for p in exc.problems]
        times.append(time.perf_counter() - t0)
        verdicts.append(verdict)
    return times, verdicts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    table = tomllib.loads((ROOT / "scenarios" / "exp1.toml").read_text())
    cases = []
    for tau in np.linspace(0.01, 0.1, args.cases):
        case = copy.deepcopy(table)
        case["plant"].setdefault("parameters", {})["motor_tau"] = float(tau)
        cases.append(case)
    first: dict[str, float] = {}
    rest: dict[str, list[float]] = {"alone": [], "memo": []}
    verdicts: dict[str, list[object]] = {}
    for _ in range(args.rounds):
        for way in ("alone", "memo"):
            times, verdicts[way] = _validate(copy.deepcopy(cases), TheoryMemo() if way == "memo" else None)
            first.setdefault(way, times[0])
            rest[way] += times[1:]
    refused = sum(isinstance(v, list) for v in verdicts["alone"])
    same = verdicts["alone"] == verdicts["memo"]
    for way, label in (("alone", "each case alone"), ("memo", "one memo for the sweep")):
        ms = np.array(rest[way]) * 1e3
        print(f"validate per case [ms], {label}: first {first[way] * 1e3:.1f}; the other "
              f"{ms.size // args.rounds} x {args.rounds} rounds: median {np.median(ms):.2f}, min {ms.min():.2f}")
    print(f"cases refused {refused} of {len(cases)}; verdicts with the memo identical: {same}")


if __name__ == "__main__":
    main()
