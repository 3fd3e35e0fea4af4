"""What the white-fix model hides: the stock-firmware Crazyflie swarms with white 3-D fixes
against UWB ranges.

Every variant flies ``scenarios/<scenario>.toml`` (``exp1_crazyflie``: 4 agents, one group;
``exp2_crazyflie``: 6 agents, two groups, three targets, wind, radio loss, gyro noise) for
``--seconds`` with the on-board ``imu-kalman`` estimator (q_a = 1e-5, q_b = 1e-6, its
default gate 16.27, as exp2_crazyflie) fed by

- ``ideal``: no sensing error (no fix noise, no outliers, no estimator; exp2 keeps its
  wind and radio loss);
- ``exact fixes + imu-kalman``: fixes without error, through the estimator (``fix_std``
  0.1 m): what the filter in the loop costs by itself;
- ``white 0.1 m``: white 3-D fixes, 0.1 m per axis (the paper's LPS accuracy), no outliers;
- ``white 0.1 m + 1 % outliers``: exp2_crazyflie's own sensing (its outliers 0.5 m off);
- ``tdoa2`` / ``tdoa3`` / ``twr``: the deck's measurements from the default 8-anchor box at
  the firmware's rates and std (0.15 m TDoA, 0.25 m TWR), multilaterated per agent
  (``fix_std`` 0.15 m);
- ``tdoa2 + survey 5 cm``: the anchors surveyed to 5 cm per axis (drawn from the seed);
- ``tdoa2 + nlos 5 %``: NLOS on 5 % of the time per line, in 0.5 s episodes (Lomax excess,
  scale 0.3 m, tail 2.5);
- ``tdoa2 + nlos 5 % + survey 5 cm``: both;
- ``white 0.1 m + bias 5 cm, 10 s``: the white fixes plus a Gauss-Markov bias of 5 cm per
  axis, tau = 10 s (``lps.fix_bias``);
- ``<ideal | exact fixes + imu-kalman | white 0.1 m | tdoa2 | tdoa2 + nlos 5 % + survey 5 cm>,
  no wind``: the same without ``[wind]`` (exp2_crazyflie: the sensing's share without the
  wind's offset);
- ``shipped``: the scenario as it is (e.g. ``--scenario exp1_hardware``: the quadcopters with
  their white fixes, outliers and ``imu-kalman``);
- ``<variant with imu-kalman, or shipped>, interval``: the same with ``[estimator]
  prediction = "interval"`` (the trapezoid of the IMU at t_{k-1} and t_k, docs/scenario.md);
- ``tdoa2 + crazyflie-ekf``: the TDoA2 measurements fused by the firmware's error-state EKF
  per agent (``[estimator] kind = "crazyflie-ekf"``; the plants fly on its estimate), its
  ``metrics.json["crazyflie_ekf"]["error"]`` over the whole run printed too.

It prints per variant and seed, then per variant the mean and the spread (min-max) over the
seeds: the steady RMS ‖e‖ PER GROUP over the group's agents and the steady window (the
formation error of the true positions), the RMS ‖ŷ − y‖ per group over the same window (what
the base station receives against the truth: the estimate's error; an agent that crashed into
the ground counts only until its crash, and the summary leaves a run with a crash out and
counts it), and for the UWB
variants the fix's RMS error per axis, its mean PDOP, the failed fixes and the measurements
the fix's gate dropped (``metrics.json["lps"]``, all agents, whole run).

Run: ``python benchmarks/lps_figures.py [--scenario exp1_crazyflie|exp2_crazyflie|exp1_hardware]
[--seconds S] [--window T0 T1] [variant ...] [--seeds 0 1 2]`` (the old form
``lps_figures.py SECONDS [variant ...]`` still works).  Defaults: exp1 20 s,
window 10-20 s; exp2 25 s, window 15-25 s (its targets are static until 25 s); exp1_hardware
20 s, window 10-20 s; seed 0.
Each UWB variant takes the Python step loop (the LPS stage has no C kernel): about
1.6 ms per agent and point on one idle core, so 13 s (exp1) and 24 s (exp2) per run.
"""

from __future__ import annotations

import argparse
import copy
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from niswarm.orchestrator import loads_scenario, run_scenario

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = {"exp1_crazyflie": (20.0, (10.0, 20.0)), "exp2_crazyflie": (25.0, (15.0, 25.0)),
            "exp1_hardware": (20.0, (10.0, 20.0))}
DELETE = object()  # an override that removes the field (or table)

_NO_FIX_NOISE = {"measurement.position_noise_std": 0.0, "measurement.outlier_probability": 0.0}


def _estimator(fix_std: float) -> dict[str, Any]:
    return {"estimator": DELETE, "estimator.kind": "imu-kalman", "estimator.acceleration_psd": 1e-5,
            "estimator.bias_psd": 1e-6, "estimator.fix_std": fix_std}


def _uwb(**lps: Any) -> dict[str, Any]:
    return {**_NO_FIX_NOISE, **{f"lps.{k}": v for k, v in lps.items()}, **_estimator(0.15)}


_NLOS = {"nlos_probability": 0.05, "nlos_mean_duration": 0.5}
_WHITE = {"measurement.position_noise_std": 0.1, "measurement.outlier_probability": 0.0}
VARIANTS: dict[str, dict[str, Any]] = {
    "shipped": {},
    "ideal": {**_NO_FIX_NOISE, "estimator": DELETE},
    "exact fixes + imu-kalman": {**_NO_FIX_NOISE, **_estimator(0.1)},
    "white 0.1 m": {**_WHITE, **_estimator(0.1)},
    "white 0.1 m + 1 % outliers": {**_WHITE, "measurement.outlier_probability": 0.01,
                                   "measurement.outlier_distance": 0.5, **_estimator(0.1)},
    "tdoa2": _uwb(mode="tdoa2"),
    "tdoa3": _uwb(mode="tdoa3"),
    "twr": _uwb(mode="twr"),
    "tdoa2 + survey 5 cm": _uwb(mode="tdoa2", survey_error_std=0.05),
    "tdoa2 + nlos 5 %": _uwb(mode="tdoa2", **_NLOS),
    "tdoa2 + nlos 5 % + survey 5 cm": _uwb(mode="tdoa2", survey_error_std=0.05, **_NLOS),
    "white 0.1 m + bias 5 cm, 10 s": {**_WHITE, "lps.fix_bias": {"std": 0.05, "time_constant": 10.0},
                                      **_estimator(0.1)},
    "tdoa2 + crazyflie-ekf": {**_NO_FIX_NOISE, "lps.mode": "tdoa2", "estimator": DELETE,
                              "estimator.kind": "crazyflie-ekf"},
}
# exp2_crazyflie: the sensing's share without the wind's offset
for _name in ("ideal", "exact fixes + imu-kalman", "white 0.1 m", "tdoa2", "tdoa2 + nlos 5 % + survey 5 cm"):
    VARIANTS[f"{_name}, no wind"] = {**VARIANTS[_name], "wind": DELETE}
# imu-kalman predicting with the trapezoid of the IMU at both ends of each step
for _name in [n for n in VARIANTS if n == "shipped" or VARIANTS[n].get("estimator.kind") == "imu-kalman"]:
    VARIANTS[f"{_name}, interval"] = {**VARIANTS[_name], "estimator.prediction": "interval"}
DEFAULT_VARIANTS = [v for v in VARIANTS if v not in ("shipped", "white 0.1 m + 1 % outliers", "tdoa2 + crazyflie-ekf")
                    and not v.endswith((", no wind", ", interval"))]


def apply_overrides(doc: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of the scenario document with each dotted path set (``DELETE``: removed;
    missing tables are made), in the overrides' order."""
    out = copy.deepcopy(dict(doc))
    for path, value in overrides.items():
        *tables, leaf = path.split(".")
        node = out
        for key in tables:
            node = node.setdefault(key, {})
        if value is DELETE:
            node.pop(leaf, None)
        else:
            node[leaf] = copy.deepcopy(value)
    return out


class _Received:
    """Keeps t and ‖ŷ − y‖² per point and agent (on_step and on_block, so the C loop may
    run blocks)."""

    def __init__(self) -> None:
        self.t: list[np.ndarray] = []
        self.rows: list[np.ndarray] = []

    def on_start(self, event: object) -> None:
        pass

    def on_step(self, event: Any) -> None:
        self.t.append(np.array([event.t]))
        self.rows.append(np.sum((event.y_measured - event.y) ** 2, axis=1)[None, :])

    def on_block(self, event: Any) -> None:
        self.t.append(np.array(event.t))
        self.rows.append(np.sum((event.y_measured - event.y) ** 2, axis=2))

    def on_end(self, status: object) -> None:
        pass


def run(doc: Mapping[str, Any], overrides: Mapping[str, Any], seconds: float,
        window: tuple[float, float], seed: int) -> dict[str, Any]:
    """One run's figures: per group (steady RMS ‖e‖, RMS ‖ŷ − y‖) over the window, the fix's
    figures and the loop path."""
    text = apply_overrides(doc, {**overrides, "simulation.duration": seconds, "seed": seed,
                                 "outputs.csv": False})
    received = _Received()
    result = run_scenario(loads_scenario(text), observers=[received])
    rec = result.recording
    t0, t1 = window
    steady = (rec.t >= t0 - 1e-9) & (rec.t <= t1 + 1e-9)
    t_est, est = np.concatenate(received.t), np.concatenate(received.rows)
    crashes = {c["agent"]: c["t_crash_s"] for c in result.metrics.get("crashes") or []}
    # an agent that crashed into the ground counts only until its crash (as a failure does)
    alive = np.array([[t < crashes.get(a, np.inf) - 1e-9 for a in rec.agents] for t in rec.t[steady]])
    alive_est = np.array([[t < crashes.get(a, np.inf) - 1e-9 for a in rec.agents] for t in t_est])
    e = np.linalg.norm(rec.e[steady], axis=2)
    window_est = (t_est >= t0 - 1e-9) & (t_est <= t1 + 1e-9)
    est, alive_est = est[window_est], alive_est[window_est]
    groups = {}
    for g, name in enumerate(rec.group_names):
        members = rec.group_members(g)
        keep, keep_est = alive[:, members], alive_est[:, members]
        groups[name] = (float(np.sqrt(np.mean(e[:, members][keep] ** 2))) if keep.any() else float("nan"),
                        float(np.sqrt(np.mean(est[:, members][keep_est]))) if keep_est.any() else float("nan"))
    out: dict[str, Any] = {"groups": groups, "path": result.run_info["loop_path"], "status": str(result.status),
                           "crashes": crashes}
    lps = result.metrics.get("lps")
    if lps and lps["agents"] and "fix_error" in next(iter(lps["agents"].values())):
        rms = np.array([a["fix_error"]["rms_m"] for a in lps["agents"].values()])
        out["fix"] = (np.sqrt((rms ** 2).mean(axis=0)),
                      float(np.mean([a["pdop"]["mean"] for a in lps["agents"].values()])),
                      int(lps["failed"]), int(lps["rejected_gate"]))
    ekf = result.metrics.get("crazyflie_ekf")
    if ekf and ekf["error"]:
        err = ekf["error"]
        out["ekf"] = (f"EKF (whole run) pos RMS {100 * err['rms_norm_m']:.2f} cm, p95 {100 * err['p95_norm_m']:.2f}"
                      f", max {100 * err['max_norm_m']:.2f} cm, vel {100 * err['vel_rms_norm_m_s']:.2f} cm/s"
                      f", att RMS {err['att_rms_deg']:.2f} max {err['att_max_deg']:.2f} deg, NIS {ekf['nis_mean']:.2f}")
    return out


def _line(name: str, figures: dict[str, Any]) -> str:
    line = f"{name:32s}" + "".join(f"   {g}: |e| {100 * s:6.2f} cm  |y_hat - y| {100 * y:6.2f} cm"
                                   for g, (s, y) in figures["groups"].items())
    if "fix" in figures:
        axes, pdop, failed, gated = figures["fix"]
        line += (f"   fix RMS x/y/z {' / '.join(f'{100 * v:.1f}' for v in axes)} cm"
                 f"   PDOP {pdop:.2f}   failed {failed}   gated {gated}")
    if "ekf" in figures:
        line += "   " + figures["ekf"]
    if figures["crashes"]:
        line += "   CRASHED: " + ", ".join(f"{a} at {t:g} s" for a, t in figures["crashes"].items())
    return line


def _summary(name: str, all_runs: list[dict[str, Any]]) -> str:
    """Mean [min-max] over the seeds without a crash, per group; the crashed runs counted."""
    runs = [r for r in all_runs if not r["crashes"]]
    crashed = len(all_runs) - len(runs)
    if not runs:
        return f"{name:32s}   every run crashed"
    parts = []
    for g in runs[0]["groups"]:
        cols = []
        for j, label in enumerate(("|e|", "|y_hat - y|")):
            v = 100 * np.array([r["groups"][g][j] for r in runs])
            cols.append(f"{label} {v.mean():6.2f} [{v.min():.2f}-{v.max():.2f}] cm")
        parts.append(f"{g}: " + "  ".join(cols))
    line = f"{name:32s}   " + "   ".join(parts)
    if crashed:
        line += f"   ({crashed} of {len(all_runs)} runs crashed, left out)"
    if "fix" in runs[0]:
        axes = np.mean([r["fix"][0] for r in runs], axis=0)
        line += (f"   fix RMS x/y/z {' / '.join(f'{100 * v:.1f}' for v in axes)} cm"
                 f"   PDOP {np.mean([r['fix'][1] for r in runs]):.2f}"
                 f"   failed {'/'.join(str(r['fix'][2]) for r in runs)}"
                 f"   gated {'/'.join(str(r['fix'][3]) for r in runs)}")
    return line


def _number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("variants", nargs="*", help=f"default: {DEFAULT_VARIANTS}")
    parser.add_argument("--scenario", choices=sorted(DEFAULTS), default="exp1_crazyflie")
    parser.add_argument("--seconds", type=float)
    parser.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = parser.parse_args(argv)
    if args.variants and _number(args.variants[0]):  # the old form: lps_figures.py SECONDS [variant ...]
        args.seconds, args.variants = float(args.variants[0]), args.variants[1:]
    seconds, window = DEFAULTS[args.scenario]
    seconds = args.seconds if args.seconds is not None else seconds
    if args.window:
        window = tuple(args.window)
    elif window[1] > seconds:  # a shorter run: its second half
        window = (seconds / 2, seconds)
    doc = tomllib.loads((ROOT / "scenarios" / f"{args.scenario}.toml").read_text(encoding="utf-8"))
    print(f"{args.scenario}, {seconds:g} s, steady window {window[0]:g}-{window[1]:g} s, seeds {args.seeds}",
          flush=True)
    chosen = args.variants or DEFAULT_VARIANTS
    unknown = [v for v in chosen if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; known: {list(VARIANTS)}")
    summaries = []
    for name in chosen:
        runs = []
        for seed in args.seeds:
            figures = run(doc, VARIANTS[name], seconds, window, seed)
            runs.append(figures)
            print(_line(f"{name} (seed {seed})", figures), f"   ({figures['path']}, {figures['status']})",
                  flush=True)
        summaries.append(_summary(name, runs))
    if len(args.seeds) > 1:
        print(f"\nmean [min-max] over seeds {args.seeds}:")
        print("\n".join(summaries), flush=True)


if __name__ == "__main__":
    main()
