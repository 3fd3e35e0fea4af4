"""Cost of one fmi2DoStep of each niswarm FMU: through fmpy, raw ctypes, and pure C.

Builds the default FMUs (paper controller, double integrator, quadcopter if available)
in a temporary directory, then for each one and a communication step h (default 10 ms,
i.e. 10 RK4 sub-steps of 1 ms for the ODE models) measures

* ``fmpy``:   ``FMU2Slave.doStep`` in a Python loop [us per call],
* ``ctypes``: the raw ``fmi2DoStep`` function pointer with preconverted arguments,
* ``C``:      a small C driver (compiled here against the same .so, ``dlopen``) calling
              ``fmi2DoStep`` in a loop timed with ``clock_gettime`` — no Python at all,

and prints the ratios fmpy / C and ctypes / C (the Python overhead factor).  Usage:

    python benchmarks/fmu_step.py [--steps N] [--h SECONDS]
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.model_description import ModelDescription

from niswarm.fmus import build_all, default_requests, extract_fmu, fmi_header_dir

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _fmi2_driver import SETUP, compile_driver  # noqa: E402 - the benchmarks folder is no package

_DRIVER = SETUP + r"""
#include <time.h>

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) { (void)e; (void)c; fprintf(stderr, "%s [%d] %s\n", n, s, m); }

int main(int argc, char **argv) {
    if (argc != 6) { fprintf(stderr, "usage: so guid h steps input_vr\n"); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 1; }
    Setup s = setup_of(lib);
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)dlsym(lib, "fmi2SetReal");
    fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    fmi2FreeInstanceTYPE *free_inst = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    double h = atof(argv[3]);
    long n = atol(argv[4]), k;
    fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[5]);
    fmi2Real one = 1.0;
    struct timespec t0, t1;
    fmi2Component c = make(&s, argv[2], "bench", &cb);
    if (!c) return 1;
    if (set_real(c, &vr, 1, &one)) return 1;
    /* warm-up, then the timed steps continue the same clock (the FMU checks the time) */
    for (k = 0; k < n / 10; k++)
        if (do_step(c, k * h, h, fmi2True) != fmi2OK) return 1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = n / 10; k < n / 10 + n; k++)
        if (do_step(c, k * h, h, fmi2True) != fmi2OK) return 1;
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.6f\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / n);
    free_inst(c);
    return 0;
}
"""


@dataclass(frozen=True, slots=True)
class Figures:
    """One FMU's cost of fmi2DoStep [us per call]."""

    model: str
    fmpy_us: float
    ctypes_us: float
    c_us: float


def _compile_driver(workdir: Path) -> Path:
    return compile_driver(_DRIVER, workdir / "driver.c", workdir / "driver", include=fmi_header_dir())


def _slave(unzip: Path, md: ModelDescription, name: str) -> FMU2Slave:
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.setReal([0], [1.0])  # first input = 1 (xi.x or a_cmd.x): a moving trajectory
    return slave


def _time_fmpy(slave: FMU2Slave, h: float, n: int) -> float:
    """Steps 0 .. n + n // 10 - 1 (the first tenth is a warm-up)."""
    for k in range(n // 10):
        slave.doStep(k * h, h)
    t0 = time.perf_counter()
    for k in range(n // 10, n // 10 + n):
        slave.doStep(k * h, h)
    return (time.perf_counter() - t0) / n * 1e6


def _time_ctypes(slave: FMU2Slave, h: float, n: int, *, first: int) -> float:
    """Steps ``first`` .. first + n - 1, continuing the slave's clock (the FMU checks it)."""
    fn, comp = slave.dll.fmi2DoStep, slave.component
    fn.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    fn.restype = ctypes.c_int
    hh = ctypes.c_double(h)
    times = [ctypes.c_double(k * h) for k in range(first, first + n)]
    failed = 0
    t0 = time.perf_counter()
    for k in range(n):
        failed |= fn(comp, times[k], hh, 1)
    elapsed = time.perf_counter() - t0
    if failed:
        raise RuntimeError(f"fmi2DoStep failed while timing {slave.modelIdentifier}")
    return elapsed / n * 1e6


def _time_c(driver: Path, unzip: Path, md: ModelDescription, h: float, n: int) -> float:
    so = unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    out = subprocess.run([str(driver), str(so), md.guid, repr(h), str(n), "0"],
                         capture_output=True, text=True, check=True)
    return float(out.stdout) / 1e3


def measure(*, h: float, steps: int) -> list[Figures]:
    figures = []
    with tempfile.TemporaryDirectory(prefix="niswarm_bench_") as tmp:
        work = Path(tmp)
        driver = _compile_driver(work)
        for built in build_all(default_requests(), work / "fmus"):
            unzip = extract_fmu(built.path, work / built.model_name)
            md = read_model_description(str(unzip))
            slave = _slave(unzip, md, built.model_name)
            fmpy_us = _time_fmpy(slave, h, steps)
            ctypes_us = _time_ctypes(slave, h, steps, first=steps // 10 + steps)
            slave.freeInstance()
            c_us = min(_time_c(driver, unzip, md, h, steps * 5) for _ in range(3))
            figures.append(Figures(built.model_name, fmpy_us, ctypes_us, c_us))
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="doStep calls per timing")
    parser.add_argument("--h", type=float, default=0.01, help="communication step [s]")
    args = parser.parse_args()
    sub = round(args.h / 1e-3)
    print(f"fmi2DoStep, h = {args.h:g} s ({sub} RK4 sub-steps of 1 ms for ODE models), "
          f"{args.steps} calls per timing")
    print(f"{'FMU':<20}{'fmpy [us]':>11}{'ctypes [us]':>13}{'C [us]':>10}"
          f"{'fmpy/C':>9}{'ctypes/C':>10}{'C per sub-step [ns]':>21}")
    for f in measure(h=args.h, steps=args.steps):
        per_sub = f.c_us * 1e3 / (1 if f.model == "sni_controller" else sub)
        print(f"{f.model:<20}{f.fmpy_us:>11.2f}{f.ctypes_us:>13.2f}{f.c_us:>10.3f}"
              f"{f.fmpy_us / f.c_us:>9.1f}{f.ctypes_us / f.c_us:>10.1f}{per_sub:>21.1f}")


if __name__ == "__main__":
    main()
