"""benchmarks/cosim_scaling.py runs end to end for N = 4 (figures only; no timed assertion)."""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from bench_helpers import benchmark_module

from niswarm.models import laplacians
from niswarm.orchestrator import ScenarioSignals
from niswarm.orchestrator.scenario import scenario_topology


def _module():  # noqa: ANN202 - the benchmark script as a module
    return benchmark_module("cosim_scaling")


@pytest.fixture(scope="module")
def bench():  # noqa: ANN201
    return _module()


@pytest.fixture(scope="module")
def fmus(bench, tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN001, ANN201
    return bench.build_benchmark_fmus(tmp_path_factory.mktemp("bench-fmus"))


def test_scenario_is_a_ring_with_slots_apart(bench) -> None:  # noqa: ANN001
    sc = bench.scaling_scenario(16, duration=0.1, rng=np.random.default_rng(0))
    assert len(sc.agents) == 16 and len(sc.graph.edges) == 16 and len(sc.graph.pins) == 1
    # every agent appears in exactly two ring edges
    degree = {a.name: 0 for a in sc.agents}
    for edge in sc.graph.edges:
        for name in edge.between:
            degree[name] += 1
    assert set(degree.values()) == {2}
    # the closest formation slots (evaluated by the scenario's own signals) are
    # neighbours 0.3 m of arc apart: chord 2 R sin(pi/N) with R = N * 0.3 / (2 pi)
    # = 0.29808 m for N = 16 (1e-12: floating point only)
    h = ScenarioSignals.from_scenario(sc).formation(np.array([0.0]))[0]
    gaps = np.linalg.norm(h[:, None, :] - h[None, :, :], axis=2)[np.triu_indices(16, 1)]
    radius = 16 * 0.3 / (2 * math.pi)
    assert gaps.min() == pytest.approx(2 * radius * math.sin(math.pi / 16), rel=1e-12)


def test_measure_size_gives_finite_positive_figures(bench, fmus, tmp_path: Path) -> None:  # noqa: ANN001
    f = bench.measure_size(4, duration=0.1, fmus=fmus, workdir=tmp_path, repeats=1)
    assert f.n_steps == 10  # 0.1 s / 0.01 s, exact
    assert f.simulated_s == pytest.approx(0.1, rel=1e-12)
    figures = [f.setup_s, f.loop_s, f.loop_cpu_s, f.raw_s, f.wall_per_sim, f.agent_steps_per_s,
               f.real_time_factor, f.master_over_raw, f.us_per_dostep]
    assert all(math.isfinite(x) and x > 0 for x in figures), figures
    # the libcosim child must run the same system (6 N connections) without failing
    assert f.libcosim is not None and f.libcosim.error == ""
    assert all(math.isfinite(x) and x > 0 for x in (f.libcosim.wall_s, f.libcosim.cpu_s,
                                                     f.twin_loop_s, f.twin_loop_cpu_s))
    if bench.thread_times():  # schedstat: the loop's thread ran (on-CPU <= the wall, but the
        # snapshots are read just outside the wall clock's window: 5 ms for reading them;
        # /proc/stat counts in 10 ms ticks, so the others' CPU of a 1 ms loop is only finite)
        assert 0 < f.loop_busiest_s <= f.loop_s + 0.005 and 0 < f.thr_busiest_s
        assert f.thr_wait_s >= 0 and math.isfinite(f.thr_others_cores)
    for table in (bench.format_table([f]), bench.format_libcosim_table([f])):
        assert table.splitlines()[2].split()[0] == "4"
        assert "nan" not in table and "failed" not in table


def test_libcosim_system_is_connected(bench, fmus, tmp_path: Path) -> None:  # noqa: ANN001
    """The comparison system really closes each loop: xi <- own pos, a_cmd <- u.

    Unconnected, a_cmd stays 0 and each quadcopter hovers at z = 1 m.  Connected,
    xi = pos gives u(0+) = sigma N(inf) pos = -20 * pos, so a_cmd.z = -20 m/s^2 and the
    plant drops (collective at its minimum, -7.45 m/s^2 through the 0.072 s thrust lag):
    after 0.1 s at least 5 mm lower (the lag-filtered drop over the 0.09 s after the
    command arrives is 7.45 (T^2/2 - tau T + tau^2 (1 - e^(-T/tau))) = 9.4 mm; measured
    8.9-9.2 mm; unconnected it is 0).
    """
    scenario = bench.scaling_scenario(4, duration=0.1, rng=np.random.default_rng(0))
    loaded = bench.LoadedScenario(scenario, tmp_path / "s.toml", "")
    structure = bench.SystemStructure.build(
        loaded, plant_fmus={k: b.path for k, b in fmus.plants.items()},
        controller_fmu=fmus.controller.path)
    lc = bench._run_libcosim(structure, one_cpu=True, probe=True)
    assert lc.error == ""
    final = np.array(lc.final_positions)
    assert final.shape == (4, 3) and np.isfinite(final).all()
    assert (final[:, 2] < 1.0 - 0.005).all(), final


def test_twin_scenario_feeds_each_controller_its_own_position(bench) -> None:  # noqa: ANN001
    """xi = L_f (y - h) + L_tau r must equal y for the own-position system (exact:
    L_f = I, L_tau = -1, r = 0 and h = 0 are all exact in floating point)."""
    sc = bench.own_position_scenario(5, duration=0.1, rng=np.random.default_rng(1))
    lap = laplacians(scenario_topology(sc))
    sig = ScenarioSignals.from_scenario(sc)
    y = np.random.default_rng(2).normal(size=(5, 3))
    t = np.array([0.05])
    xi = lap.L_f @ (y - sig.formation(t)[0]) + lap.L_tau @ sig.targets(t)[0]
    np.testing.assert_array_equal(xi, y)
    # same initial positions as the ring scenario drawn from the same seed
    ring = bench.scaling_scenario(5, duration=0.1, rng=np.random.default_rng(1))
    assert [a.position for a in sc.agents] == [a.position for a in ring.agents]


def test_scheduling_takes_the_stepping_threads_between_two_snapshots(bench) -> None:  # noqa: ANN001
    """Threads 1 and 2 ran 0.6 and 0.5 s, thread 4 (started after the first snapshot) 0.3 s;
    thread 3 ran 1 ms (< 1 % of the 1 s wall: not a stepping thread) and thread 5 ended
    before the second snapshot.  The machine was busy 3.0 CPU-s, this process 1.4 of them."""
    before = {1: (1.0, 0.5), 2: (0.2, 0.1), 3: (5.0, 0.0), 5: (9.0, 9.0)}
    after = {1: (1.6, 0.9), 2: (0.7, 0.2), 3: (5.001, 0.0), 4: (0.3, 0.3)}
    s = bench.scheduling(before, after, 3.0, 1.4, 1.0)
    assert s.busiest_s == pytest.approx(0.6, abs=1e-12)
    assert s.wait_s == pytest.approx((0.4 + 0.1 + 0.3) / 3, abs=1e-12)
    assert s.others_cores == pytest.approx(1.6, abs=1e-12)


def test_thread_times_and_machine_busy_read_the_proc_files(bench, tmp_path: Path) -> None:  # noqa: ANN001
    (tmp_path / "123").mkdir()
    (tmp_path / "123" / "schedstat").write_text("1500000000 250000000 42\n")
    (tmp_path / "124").mkdir()  # a thread that ended: no schedstat, skipped
    assert bench.thread_times(tmp_path) == {123: (1.5, 0.25)}
    assert bench.thread_times(tmp_path / "none") == {}
    stat = tmp_path / "stat"  # user nice system idle iowait irq softirq steal [guest ...]
    stat.write_text("cpu  100 20 30 400 50 6 7 8 0 0\ncpu0 1 2 3 4 5 6 7 8 0 0\n")
    assert bench.machine_busy_s(stat) == pytest.approx(171 / os.sysconf("SC_CLK_TCK"), rel=1e-12)
    assert math.isnan(bench.machine_busy_s(tmp_path / "none"))


def test_thread_times_agree_with_the_thread_cpu_clock(bench) -> None:  # noqa: ANN001
    """A thread spins 0.2 s of CPU, then sleeps: its schedstat on-CPU time (exact once it
    is off the CPU) equals its own CLOCK_THREAD_CPUTIME_ID within 1 ms; the calling
    thread's entry is its thread_time()."""
    if threading.get_native_id() not in bench.thread_times():
        pytest.skip("no /proc/self/task/*/schedstat")
    spun, done, release = {}, threading.Event(), threading.Event()

    def spin() -> None:
        spun["tid"], c0 = threading.get_native_id(), time.thread_time()
        while time.thread_time() - c0 < 0.2:
            pass
        spun["cpu"] = time.thread_time()
        done.set()
        release.wait(10.0)

    worker = threading.Thread(target=spin)
    worker.start()
    try:
        assert done.wait(30.0)
        time.sleep(0.01)  # the worker is asleep in release.wait
        times = bench.thread_times()
    finally:
        release.set()
        worker.join()
    assert times[spun["tid"]][0] == pytest.approx(spun["cpu"], abs=1e-3)
    mine = bench.thread_times()[threading.get_native_id()][0]
    assert 0 < mine <= time.thread_time()
