"""Sweep scaling benchmark: 16 quadcopter cases of Exp 1 on 1 and 2 Dask workers, and an
``exp1_hardware`` Monte Carlo in cases per minute per core.

Run ``python benchmarks/sweep_scaling.py`` (3 rounds of 16 cases of the full 40 s Exp 1 and
a 200-case ``exp1_hardware`` Monte Carlo, a few minutes on 2 cores) or ``--quick`` (4
cases, 2 s simulated, 20 Monte Carlo cases); ``--rounds R`` (default 3) repeats the plain
loop and a sweep per worker count, interleaved in each round, and prints every round and
the medians; ``--workers 1 2 4`` adds a 4-worker LocalCluster (the issue's ``>= 0.9 x
workers`` goal; the usable cores are printed beside it); ``--mc-cases 10000`` for the
issue's 10,000-case Monte Carlo (about an hour of CPU; ``--mc-plain-cases 400`` times its
plain loop on the first 400 cases only).

The cases: ``scenarios/exp1.toml`` with quadcopters, 5 cm position noise, ``repeats``
copies with derived seeds (a Monte Carlo over noise seeds), CSV output off.

What is measured, all in this invocation:

* ``plain``: the baseline — every case's scenario run in this process, one after the
  other, by ``run_scenario`` with the same prebuilt FMUs (what ``niswarm run`` costs per
  case once its FMUs exist): seconds per case.
* ``sweep W``: ``run_sweep`` on a fresh LocalCluster of W worker processes, FMUs already
  built (their folder copied in, so nothing compiles).  ``span`` = submitting the cases
  to the last outcome; ``startup`` = call to cluster ready (validation, FMU reuse check,
  cluster start); ``first`` = call to the first finished case.
* ``worker CPU``: process CPU time of a case on its worker (``case_cpu_s``), against the
  plain run's CPU time: the overhead free of the machine's load.
* ``speed-up`` = span(1 worker) / span(W workers) (goal >= 1.8 for 2 workers on 2 cores,
  >= 0.9 x W on W local worker processes); ``overhead`` = span(1 worker) / (cases x plain
  per case) - 1 (goal <= 5 %); each round's and their medians over the rounds.
* ``Monte Carlo``: ``scenarios/exp1_hardware.toml`` (quadcopters, IMU estimator, wind,
  radio) with ``--mc-cases`` derived noise seeds, as a plain loop of ``run_scenario`` in
  this process (one core) and as a sweep on 2 workers: cases per minute per core each.
* ``FMU reuse``: per FMU of exp1_hardware, what a case pays to open the file (extract +
  model description: what the cases of one task share) and, measured with fmpy on the
  same binaries, one instance's instantiate + set-up + initialise + free against
  fmi2Reset + set-up + initialise (what reusing instances would save).

The machine may be shared: the load average is printed first; compare only the ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _sweep_text(cases: int, duration: float) -> str:
    return f"""
name = "sweep_scaling"
seed = 1
scenario = "{ROOT / 'scenarios' / 'exp1.toml'}"
repeats = {cases}
seeds = "derived"
[overrides]
"plant.model" = "quadcopter"
"measurement.position_noise_std" = 0.05
"simulation.duration" = {duration}
"outputs.csv" = false
"""


def _context() -> str:
    load = os.getloadavg()
    return (f"CPUs usable: {len(os.sched_getaffinity(0))}; load average {load[0]:.1f} "
            f"{load[1]:.1f} {load[2]:.1f} (shared machine: compare ratios only)")


def _plain(loaded, store_dir: Path, limit: int | None = None) -> tuple[float, float, int]:  # noqa: ANN001
    """Wall and CPU seconds per case of run_scenario with the prebuilt FMUs, in process
    (the scenario validated before the clock starts, as the sweep's client does), over the
    first ``limit`` cases (all when None)."""
    from niswarm.fmus import BuiltFmu
    from niswarm.orchestrator import ScenarioFmus, loads_scenario, run_scenario, scenario_requests
    from niswarm.orchestrator.sweep import iter_cases, request_key

    base = loaded.base_source
    total = cpu = 0.0
    n = 0
    estimator = next(iter((store_dir / "estimator").glob("*.fmu")), None)
    for case in iter_cases(loaded):
        if limit is not None and n >= limit:
            break
        sc = loads_scenario(case.scenario, base_dir=base.parent, file=base.name)
        controller, plants = None, {}
        for request in scenario_requests(sc.scenario):
            path = next((store_dir / request_key(request)[:16]).glob("*.fmu"))
            built = BuiltFmu(path, "", request.model.name)
            if request.plant is None:
                controller = built
            else:
                plants[request.plant] = built
        wants = estimator is not None and sc.scenario.estimator.kind.value != "none"
        est = BuiltFmu(estimator, "", "imu_kalman") if wants else None
        n += 1
        t0, c0 = time.perf_counter(), time.thread_time()
        result = run_scenario(sc, fmus=ScenarioFmus(controller, plants, est))
        total += time.perf_counter() - t0
        cpu += time.thread_time() - c0
        if not result.completed:
            raise SystemExit(f"plain run of case {case.index} failed: {result.status}")
    return total / n, cpu / n, n


def _mc_text(cases: int) -> str:
    return f"""
name = "mc_hardware"
seed = 2
scenario = "{ROOT / 'scenarios' / 'exp1_hardware.toml'}"
repeats = {cases}
seeds = "derived"
[overrides]
"outputs.csv" = false
"""


def _cycles(slave) -> dict[str, object]:  # noqa: ANN001
    """One instance's life, three ways (fmpy calls on one FMU2Slave)."""

    def init() -> None:
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        slave.terminate()

    def fresh() -> None:  # the library stays loaded (another instance holds it)
        slave.instantiate()
        init()
        slave.fmi2FreeInstance(slave.component)

    def reset() -> None:
        slave.reset()
        init()

    return {"re-instantiate": fresh, "fmi2Reset": reset}


@contextlib.contextmanager
def _cluster(workers: int):  # noqa: ANN202
    """The LocalCluster run_sweep starts (``local_cluster``; started here so the benchmark
    can read its processes' CPU time): yields (address, cpu()) with cpu() = (CPU seconds of
    this process: client and scheduler, CPU seconds of every worker process) so far."""
    import psutil
    from distributed import Client

    from niswarm.orchestrator.sweep import local_cluster

    with local_cluster(workers) as cluster, Client(cluster) as client:
        pids = list(client.run(os.getpid).values())

        def cpu() -> tuple[float, float]:
            return (time.process_time(),
                    sum(sum(psutil.Process(p).cpu_times()[:2]) for p in pids))

        yield cluster.scheduler_address, cpu


_IDLE_S = 5.0


def _sweep_on(loaded, out: Path, workers: int):  # noqa: ANN001, ANN202
    """run_sweep on a fresh cluster of ``workers``, warmed by a sweep of the same file with a
    quarter of its repeats (at most 200) first (worker imports, FMUs written to the workers): returns
    (result, client + scheduler CPU seconds, workers' CPU seconds, marginal CPU seconds per
    case: the difference of the two sweeps' CPU over the difference of their cases, free of
    a sweep's fixed costs)."""
    from niswarm.orchestrator.sweep import loads_sweep, run_sweep

    n = loaded.spec.repeats
    small = max(1, min(n // 4, 200))  # a 10,000-case Monte Carlo warms on 200
    with _cluster(workers) as (address, cpu):
        part = loads_sweep(loaded.text.replace(f"repeats = {n}", f"repeats = {small}"),
                           file=loaded.source)
        warm = out.parent / f"{out.name}-warm"
        shutil.copytree(out / "fmus", warm / "fmus")
        c0, w0 = cpu()
        first = run_sweep(part, warm, scheduler=address)
        c1, w1 = cpu()
        r = run_sweep(loaded, out, scheduler=address)
        c2, w2 = cpu()
        time.sleep(_IDLE_S)  # the idle cluster's own CPU (heartbeats, monitors) per second
        c3, w3 = cpu()
    idle = (c3 - c2 + w3 - w2) / _IDLE_S
    marginal = ((c2 - c1 + w2 - w1) - (c1 - c0 + w1 - w0)) / max(1, r.cases - first.cases)
    busy = ((c2 - c1 + w2 - w1 - idle * r.span_s) - (c1 - c0 + w1 - w0 - idle * first.span_s)) \
        / max(1, r.cases - first.cases)
    print(f"  (idle cluster of {workers}: {idle:.3f} CPU-s per s; marginal CPU per case less "
          f"the idle rate over the spans: {busy:.3f} s)")
    return r, c2 - c1, w2 - w1, marginal


def _fmu_reuse(fmu_dir: Path) -> None:
    """Per FMU: open (extract + model description: what a task's cases share) and, with
    fmpy on the same binary, one instance re-instantiated against fmi2Reset (best of 3
    rounds of 50 cycles each)."""
    import tempfile as tf

    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    from niswarm.fmus import extract_fmu
    from niswarm.orchestrator.master import FmuUnitCache

    for path in sorted(fmu_dir.glob("*/*.fmu")):
        with tf.TemporaryDirectory() as tmp:
            opens = []
            for k in range(20):
                t = time.perf_counter()
                FmuUnitCache(Path(tmp) / f"o{k}").open(path)
                opens.append(time.perf_counter() - t)
            unzip = extract_fmu(path, Path(tmp) / "x")
            md = read_model_description(str(unzip / "modelDescription.xml"))
            slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip),
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="b")
            times = {}
            for name, cycle in _cycles(slave).items():
                if name == "fmi2Reset":
                    slave.instantiate()
                best = float("inf")
                for _ in range(3):
                    t = time.perf_counter()
                    for _ in range(50):
                        cycle()
                    best = min(best, (time.perf_counter() - t) / 50)
                times[name] = best
            slave.freeInstance()
        print(f"  {path.name:24s} open {1e3 * min(opens):6.2f} ms; per instance: "
              f"re-instantiate {1e6 * times['re-instantiate']:7.1f} us, "
              f"fmi2Reset {1e6 * times['fmi2Reset']:7.1f} us")


def _monte_carlo(tmp_path: Path, cases: int, plain_cases: int | None = None) -> None:
    from niswarm.orchestrator.sweep import loads_sweep, run_sweep

    file = tmp_path / "mc.toml"
    file.write_text(_mc_text(cases))
    loaded = loads_sweep(file.read_text(), file=file)
    warm = run_sweep(loads_sweep(_mc_text(1), file=file), tmp_path / "mc_warm", workers=1)
    fmus = tmp_path / "mc_warm" / "fmus"
    per_case, per_case_cpu, n_plain = _plain(loaded, fmus, plain_cases)
    n = cases
    print(f"\nMonte Carlo: {n} cases of exp1_hardware (quadcopters, IMU estimator, wind, radio; "
          f"derived seeds), FMUs built once ({len(warm.fmus)} files)")
    print(f"plain run_scenario loop over the first {n_plain} of them, one core: "
          f"{60.0 / per_case:.0f} cases/min "
          f"({per_case:.3f} s per case, CPU {per_case_cpu:.3f} s)")
    out = tmp_path / "mc2"
    shutil.copytree(fmus, out / "fmus")
    r, client_cpu, worker_cpu, marginal = _sweep_on(loaded, out, 2)
    total_cpu = client_cpu + worker_cpu
    if not r.complete:
        raise SystemExit(f"Monte Carlo sweep incomplete: {r.counts}")
    rows = r.rows
    cpu = sum(row["case_cpu_s"] for row in rows) / n
    rate = n / r.span_s * 60.0 / 2
    print(f"sweep, 2 workers: span {r.span_s:.2f} s -> {rate:.0f} cases/min per core "
          f"({rate / (60.0 / per_case):.2f}x the plain loop's per core); CPU per case "
          f"{cpu:.3f} s in the case's thread ({100.0 * (cpu / per_case_cpu - 1.0):+.1f} % against "
          f"plain), {worker_cpu / n:.3f} s in the workers + {client_cpu / n:.3f} s in the client "
          f"and scheduler = {total_cpu / n:.3f} s; marginal {marginal:.3f} s "
          f"({100.0 * (marginal / per_case_cpu - 1.0):+.1f} %)"
          f"({100.0 * (total_cpu / n / per_case_cpu - 1.0):+.1f} %; by CPU: "
          f"{60.0 * n / total_cpu:.0f} cases per CPU-minute); "
          f"startup {r.startup_s:.2f} s; statuses {dict((k, v) for k, v in r.counts.items() if v)}")
    print("FMU reuse (exp1_hardware's FMUs):")
    _fmu_reuse(fmus)


def _plan_scale(tmp_path: Path, cases: int) -> None:
    """Pass one of a ``cases``-case exp1_hardware Monte Carlo, nothing run: its time per
    case, the process's peak RSS (``ru_maxrss``) before and after, the spool per case."""
    import resource

    from niswarm.orchestrator.sweep import loads_sweep, plan_sweep

    def rss_mb() -> float:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    file = tmp_path / "plan.toml"
    file.write_text(_mc_text(cases).replace("repeats", "max_cases = 10000000\nrepeats"))
    loaded = loads_sweep(file.read_text(), file=file)
    out = tmp_path / "plan"
    out.mkdir()
    before = rss_mb()
    t, c = time.perf_counter(), time.process_time()
    plan = plan_sweep(loaded, out)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    spool = plan.spool.stat().st_size
    print(f"\npass one of a {cases}-case exp1_hardware Monte Carlo: {wall:.1f} s wall, "
          f"{1e3 * cpu / cases:.2f} ms CPU per case; spool {spool / cases:.0f} B per case; "
          f"peak RSS {before:.0f} -> {rss_mb():.0f} MB")
    plan.discard()


def _sweep_round(loaded, tmp_path: Path, fmus: Path, k: int, workers: int, n: int,
                 per_case_cpu: float) -> float:  # noqa: ANN001
    """One measured sweep on a fresh cluster of ``workers``: its line, and its span [s]."""
    out = tmp_path / f"r{k}-w{workers}"
    shutil.copytree(fmus, out / "fmus")
    r, client_cpu, worker_cpu, marginal = _sweep_on(loaded, out, workers)
    if not r.complete:
        raise SystemExit(f"sweep on {workers} worker(s) incomplete: {r.counts}")
    cpu = sum(row["case_cpu_s"] for row in r.rows) / n
    print(f"  sweep, {workers} worker(s): span {r.span_s:.2f} s ({r.span_s / n:.3f} s per case), "
          f"startup {r.startup_s:.2f} s, first result after {r.time_to_first_s:.2f} s; CPU per "
          f"case: {cpu:.3f} s in the case's thread ({100.0 * (cpu / per_case_cpu - 1.0):+.1f} % "
          f"against plain), {worker_cpu / n:.3f} s in the worker processes, {client_cpu / n:.3f} s "
          f"in the client + scheduler (planning included); marginal over every process "
          f"{marginal:.3f} s")
    shutil.rmtree(out, ignore_errors=True)
    return r.span_s


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


def _scaling(loaded, tmp_path: Path, fmus: Path, rounds: int, workers: list[int],
             duration: float) -> None:  # noqa: ANN001
    """``rounds`` rounds of: the plain loop, then a sweep on each worker count (each on a
    fresh cluster); every round's figures, then the medians over the rounds."""
    cores = len(os.sched_getaffinity(0))
    speedups: dict[int, list[float]] = {w: [] for w in workers if w != 1}
    overheads: list[float] = []
    n = 0
    for k in range(rounds):
        per_case, per_case_cpu, n = _plain(loaded, fmus)
        load = os.getloadavg()[0]
        print(f"round {k + 1} of {rounds} (load average {load:.2f}): {n} cases of Exp 1 "
              f"(quadcopters, {duration:g} s simulated, 5 cm noise)")
        print(f"  plain run_scenario, in process: {per_case:.3f} s per case ({n * per_case:.2f} s "
              f"for {n}); CPU {per_case_cpu:.3f} s per case")
        spans = {w: _sweep_round(loaded, tmp_path, fmus, k, w, n, per_case_cpu) for w in workers}
        overheads.append(spans[1] / (n * per_case) - 1.0)
        parts = []
        for w, values in speedups.items():
            values.append(spans[1] / spans[w])
            parts.append(f"{w} vs 1 worker {values[-1]:.2f}x ({values[-1] / w:.2f} x workers)")
        print(f"  round {k + 1}: speed-up {'; '.join(parts) or '-'}; overhead 1 worker vs plain "
              f"{100.0 * overheads[-1]:+.1f} %")
    load = os.getloadavg()
    print(f"\nmedian over {rounds} round(s), {n} cases, {cores} cores usable, load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end:")
    for w, values in speedups.items():
        goal = ("goal >= 1.8x on 2 cores" if w == 2 else
                f"goal >= {0.9 * w:.1f}x = 0.9 x {w} workers on {w} local worker processes"
                f"{'' if cores >= w else f'; this machine has {cores} cores, so at most {cores}x'}")
        print(f"  speed-up {w} vs 1 worker: {_median(values):.2f}x wall "
              f"(rounds: {', '.join(f'{v:.2f}' for v in values)}; {goal})")
    print(f"  per-case overhead of the sweep (1 worker) vs plain: {100.0 * _median(overheads):+.1f} % "
          f"wall (rounds: {', '.join(f'{100.0 * v:+.1f}' for v in overheads)}; goal <= 5 %)")


def main(argv: list[str] | None = None) -> int:
    from niswarm.orchestrator.sweep import loads_sweep, run_sweep

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 cases, 2 s simulated")
    parser.add_argument("--cases", type=int, default=None)
    parser.add_argument("--duration", type=float, default=None, help="simulated s per case")
    parser.add_argument("--rounds", type=int, default=3,
                        help="rounds of plain loop + a sweep per worker count, interleaved "
                             "(medians printed; default 3; 0: skip the Exp 1 part)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2],
                        help="worker counts of each round (default 1 2; 1 is always included: "
                             "the speed-ups are against it), e.g. 1 2 4")
    parser.add_argument("--mc-cases", type=int, default=None,
                        help="exp1_hardware Monte Carlo cases (default 200; --quick 20; 0: skip)")
    parser.add_argument("--mc-plain-cases", type=int, default=None,
                        help="time the Monte Carlo's plain loop on its first this many cases "
                             "only (default: all of them)")
    parser.add_argument("--plan-cases", type=int, default=0,
                        help="also plan (validate, spool; run nothing) a Monte Carlo this large "
                             "and print its time and peak memory (e.g. 100000)")
    args = parser.parse_args(argv)
    if args.rounds < 0 or any(w < 1 for w in args.workers):
        parser.error("--rounds must be >= 0 and every --workers count >= 1")
    cases = args.cases or (4 if args.quick else 16)
    duration = args.duration or (2.0 if args.quick else 40.0)
    mc_cases = args.mc_cases if args.mc_cases is not None else (20 if args.quick else 200)
    workers = sorted({1, *args.workers})
    print(_context())
    with tempfile.TemporaryDirectory(prefix="niswarm-sweep-bench-") as tmp:
        tmp_path = Path(tmp)
        if args.rounds > 0:
            file = tmp_path / "bench.toml"
            file.write_text(_sweep_text(cases, duration))
            loaded = loads_sweep(file.read_text(), file=file)
            warm = run_sweep(loads_sweep(_sweep_text(1, 0.1), file=file), tmp_path / "warm", workers=1)
            print(f"FMUs built once ({len(warm.fmus)} files) before timing")
            _scaling(loaded, tmp_path, tmp_path / "warm" / "fmus", args.rounds, workers, duration)
        if mc_cases > 0:
            _monte_carlo(tmp_path, mc_cases, args.mc_plain_cases)
        if args.plan_cases > 0:
            _plan_scale(tmp_path, args.plan_cases)
    return 0


if __name__ == "__main__":
    sys.exit(main())
