"""An independent FMI master (libcosimpy / libcosim) runs our FMUs in a closed loop.

One agent pinned to a static target at the origin with g = 1: xi = p, so wiring the
plant's ``pos.*`` to the controller's ``xi.*`` and ``u.*`` back to ``a_cmd.*`` is the
whole loop (no helper FMU).  Per axis the continuous closed loop is linear,
z = (p, v, x_c):  p' = v,  v' = sigma (C x_c + D p),  x_c' = A x_c + B p.

* libcosim exchanges values after all slaves stepped (Jacobi): a Python replica of that
  schedule through fmpy must agree with it to round-off.
* An fmpy Gauss-Seidel run (plant first, then the controller sees the new p) must agree
  to round-off with the exact sampled-data recursion (ZOH on u and xi).
* Both masters converge to the exact continuous solution (scipy expm) at first order in h.

libcosim segfaults on bad FMUs, so it runs in a subprocess: this file is also the script.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

SIGMA = 20.0
A, B, C, D = -10.0, 1.0, 9.0, -1.0  # N(s) = -(s + 1)/(s + 10)
P0 = (0.6, -0.3, 0.5)
DURATION = 3.0
STEPS = (0.001, 0.002)
AXES = "xyz"


def _libcosim_main(plant: str, ctrl: str, out: str) -> None:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    results: dict[str, np.ndarray] = {}
    for h in STEPS:
        h_ns = round(h * 1e9)
        n = round(DURATION / h)
        ex = CosimExecution.from_step_size(step_size=h_ns)
        pl = ex.add_local_slave(CosimLocalSlave(fmu_path=plant, instance_name="plant"))
        ct = ex.add_local_slave(CosimLocalSlave(fmu_path=ctrl, instance_name="ctrl"))
        pv = {v.name.decode(): v.reference for v in ex.slave_variables(pl)}
        cv = {v.name.decode(): v.reference for v in ex.slave_variables(ct)}
        ex.real_initial_value(ct, cv["sigma"], SIGMA)
        obs = CosimObserver.create_time_series(buffer_size=2 * n + 10)
        ex.add_observer(obs)
        for a, p0 in zip(AXES, P0):
            ex.real_initial_value(pl, pv[f"init_pos.{a}"], p0)
            ex.connect_real_variables(pl, pv[f"pos.{a}"], ct, cv[f"xi.{a}"])
            ex.connect_real_variables(ct, cv[f"u.{a}"], pl, pv[f"a_cmd.{a}"])
            obs.start_time_series(pl, pv[f"pos.{a}"], CosimVariableType.REAL)
        # Measured with libcosimpy 0.0.6: after k steps the observer holds steps 0 .. k-1,
        # and a request for c samples returns at most c - 1.  So: one step more, n + 2.
        ex.simulate_until(target_time=(n + 1) * h_ns)
        series = [obs.time_series_real_samples(pl, pv[f"pos.{a}"], 0, n + 2) for a in AXES]
        results[f"t_{h}"] = np.array(series[0][0], dtype=float) * 1e-9
        results[f"steps_{h}"] = np.array(series[0][1])
        results[f"pos_{h}"] = np.array([s[2] for s in series]).T
    np.savez(out, **results)


if __name__ == "__main__":
    _libcosim_main(*sys.argv[1:4])
    sys.exit(0)


from fmu_helpers import Instance, Unit  # noqa: E402

from niswarm.fmus import build_fmu  # noqa: E402  (the script part above needs none of this)
from niswarm.models import controller_model, double_integrator_model  # noqa: E402

POS = [f"pos.{a}" for a in AXES]
XI = [f"xi.{a}" for a in AXES]
U = [f"u.{a}" for a in AXES]
ACC = [f"a_cmd.{a}" for a in AXES]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp("loop")
    plant = build_fmu(double_integrator_model(), out).path
    ctrl = build_fmu(controller_model([[A]], [B], [C], D, sigma=1.0), out).path  # sigma set later
    return plant, ctrl


@pytest.fixture(scope="module")
def libcosim(fmus: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("libcosim") / "run.npz"
    proc = subprocess.run([sys.executable, __file__, str(fmus[0]), str(fmus[1]), str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"libcosim run failed ({proc.returncode}): {proc.stderr[-2000:]}"
    return dict(np.load(out))


def _exact(t: np.ndarray) -> np.ndarray:
    """Continuous closed loop, pos at times t: (len(t), 3)."""
    m = np.array([[0.0, 1.0, 0.0], [SIGMA * D, 0.0, SIGMA * C], [B, 0.0, A]])
    return np.array([[(expm(m * tk) @ np.array([p0, 0.0, 0.0]))[0] for p0 in P0] for tk in t])


def _sampled_data_gauss_seidel(h: float, n: int) -> np.ndarray:
    """Exact recursion with u_k = sigma (C x_c,k + D p_k) and xi_k = p_k held over a step."""
    ad, bd = np.exp(A * h), (np.exp(A * h) - 1.0) / A * B
    phi = np.array([[1.0 + SIGMA * D * h * h / 2, h, SIGMA * C * h * h / 2],
                    [SIGMA * D * h, 1.0, SIGMA * C * h],
                    [bd, 0.0, ad]])
    z = np.array([[p0, 0.0, 0.0] for p0 in P0]).T
    out = [z[0].copy()]
    for _ in range(n):
        z = phi @ z
        out.append(z[0].copy())
    return np.array(out)


def _pair(fmus: tuple[Path, Path], workdir: Path) -> tuple[Instance, Instance]:
    plant = Instance(Unit(fmus[0], workdir / "p"), "plant")
    ctrl = Instance(Unit(fmus[1], workdir / "c"), "ctrl")
    plant.start({f"init_pos.{a}": p0 for a, p0 in zip(AXES, P0)})
    ctrl.start({"sigma": SIGMA})
    return plant, ctrl


def _fmpy_jacobi(fmus: tuple[Path, Path], workdir: Path, h: float, n: int) -> np.ndarray:
    """libcosim's schedule: step everyone, read every output, then set every input."""
    plant, ctrl = _pair(fmus, workdir)
    ctrl.set(dict(zip(XI, plant.get(POS))))
    plant.set(dict(zip(ACC, ctrl.get(U))))
    out = [plant.get(POS)]
    for k in range(n):
        plant.slave.doStep(k * h, h)
        ctrl.slave.doStep(k * h, h)
        p, u = plant.get(POS), ctrl.get(U)
        out.append(p)
        ctrl.set(dict(zip(XI, p)))
        plant.set(dict(zip(ACC, u)))
    plant.free()
    ctrl.free()
    return np.array(out)


def _fmpy_gauss_seidel(fmus: tuple[Path, Path], workdir: Path, h: float, n: int) -> np.ndarray:
    """Plant output -> controller input -> controller output (feedthrough) -> plant input."""
    plant, ctrl = _pair(fmus, workdir)
    out = []
    for k in range(n + 1):
        p = plant.get(POS)
        out.append(p)
        ctrl.set(dict(zip(XI, p)))
        plant.set(dict(zip(ACC, ctrl.get(U))))
        if k < n:
            plant.slave.doStep(k * h, h)
            ctrl.slave.doStep(k * h, h)
    plant.free()
    ctrl.free()
    return np.array(out)


@pytest.mark.parametrize("h", STEPS)
def test_libcosim_matches_the_jacobi_schedule(libcosim: dict, fmus: tuple[Path, Path],
                                              tmp_path: Path, h: float) -> None:
    n = round(DURATION / h)
    t = libcosim[f"t_{h}"]
    assert np.array_equal(libcosim[f"steps_{h}"], np.arange(n + 1))
    assert np.allclose(t, np.arange(n + 1) * h, rtol=0, atol=1e-12)
    # The same FMUs, the same schedule, the same arithmetic: round-off only (|p| ~ 1).
    ours = _fmpy_jacobi(fmus, tmp_path, h, n)
    assert np.max(np.abs(libcosim[f"pos_{h}"] - ours)) < 1e-12


def test_gauss_seidel_equals_the_exact_sampled_data_loop(fmus: tuple[Path, Path],
                                                         tmp_path: Path) -> None:
    h = 0.01
    n = round(DURATION / h)
    got = _fmpy_gauss_seidel(fmus, tmp_path, h, n)
    # RK4 is exact for the plant under constant a_cmd and the controller is discretised
    # exactly, so only round-off separates them (~1e-15 per step over 300 steps).
    assert np.max(np.abs(got - _sampled_data_gauss_seidel(h, n))) < 1e-11


def test_both_masters_converge_to_the_exact_solution(libcosim: dict, fmus: tuple[Path, Path],
                                                     tmp_path: Path) -> None:
    errors: dict[str, list[float]] = {"libcosim": [], "fmpy": []}
    for h in STEPS:
        n = round(DURATION / h)
        t = np.arange(n + 1) * h
        exact = _exact(t[::round(0.1 / h)])
        lc = libcosim[f"pos_{h}"][::round(0.1 / h)]
        gs = _fmpy_gauss_seidel(fmus, tmp_path / str(h), h, n)[::round(0.1 / h)]
        errors["libcosim"].append(float(np.max(np.abs(lc - exact))))
        errors["fmpy"].append(float(np.max(np.abs(gs - exact))))
    for master, (e1, e2) in errors.items():
        # First order in h: doubling h doubles the error (ratio 2 within 15 %), and at
        # h = 1 ms the error stays a few 1e-3 m (theory notes: ~1.6e-3 m in Exp 1).
        assert 1.7 < e2 / e1 < 2.3, (master, e1, e2)
        assert e1 < 1e-2, (master, e1)
    # The two masters differ, but only at first order (one-step delay vs none).
    assert errors["libcosim"][0] != errors["fmpy"][0]
