"""Per-step cost of the estimator FMUs with the correction evaluated once or twice per step.

The estimator FMUs (``imu_kalman``, the Crazyflie EKF ``cf_ekf_m<M>_a<N>``) are discrete
models whose outputs (the corrected estimate at t_k, direct feedthrough of the
measurements) and update (the correction again, then the prediction) share the measurement
correction.  ``CodegenOptions.share_correction`` (the default) evaluates it once per step:
``correct(x, u, p) -> c`` with the outputs, kept for the ``fmi2DoStep``.  This builds each
FMU with the option on and off (``cache=False``) in a temporary folder and times, in a
small C driver (``dlopen``, no Python in the timed loop), the master's pattern per step:
``fmi2SetReal`` of every input, ``fmi2GetReal`` of every output, ``fmi2DoStep`` of 10 ms
("read"), and without the read ("step only").  The variants run in turn within each round
(``--rounds``; the minimum over rounds is kept, so load from other jobs hits both alike).
Printed: µs per step, the ratio on / off, and whether a checksum of every output at every
step (and of the final state's outputs in "step only") is bit-identical.

Inputs: the EKF hovers at the origin of a 6 x 6 x 3 m box of 8 anchors, every slot
measured every step (TWR ranges for M = 8, TDoA differences for M = 28), the IMU reading
gravity with a small varying x component; ``imu_kalman`` gets a fix every step.  Usage:

    python benchmarks/estimator_step.py [--steps 2000] [--rounds 5]
"""

from __future__ import annotations

import argparse
import itertools
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from niswarm.fmus import CodegenOptions, build_fmu, extract_fmu, fmi_header_dir
from niswarm.models import cf_ekf_model, imu_kalman_model

_DRIVER = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) { (void)e; (void)c; fprintf(stderr, "%s [%d] %s\n", n, s, m); }

/* argv: so guid h steps read(0/1) config; config lines "P vr value", "I vr value", "O vr" */
int main(int argc, char **argv) {
    if (argc != 7) { fprintf(stderr, "usage: so guid h steps read config\n"); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 1; }
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)dlsym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter =
        (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *leave =
        (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)dlsym(lib, "fmi2SetReal");
    fmi2GetRealTYPE *get_real = (fmi2GetRealTYPE *)dlsym(lib, "fmi2GetReal");
    fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    fmi2FreeInstanceTYPE *free_inst = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    double h = atof(argv[3]);
    long n = atol(argv[4]), k;
    int read = atoi(argv[5]), np = 0, ni = 0, no = 0, i;
    fmi2ValueReference pvr[4096], ivr[1024], ovr[1024];
    fmi2Real pval[4096], ival[1024], in[1024], out[1024];
    char kind;
    unsigned int vr;
    double value;
    FILE *f = fopen(argv[6], "r");
    while (f && fscanf(f, " %c %u", &kind, &vr) == 2) {
        if (kind == 'O') { ovr[no++] = vr; continue; }
        if (fscanf(f, "%lf", &value) != 1) return 2;
        if (kind == 'P') { pvr[np] = vr; pval[np++] = value; }
        else { ivr[ni] = vr; ival[ni++] = value; }
    }
    if (f) fclose(f);
    double check = 0.0;
    struct timespec t0, t1;
    fmi2Component c = inst("bench", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2False);
    if (!c || setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0)) return 1;
    if (np && set_real(c, pvr, np, pval)) return 1;
    if (enter(c) || leave(c)) return 1;
    for (k = 0; k < n / 10 + n; k++) {
        if (k == n / 10) clock_gettime(CLOCK_MONOTONIC, &t0); /* the first tenth warms up */
        memcpy(in, ival, sizeof(fmi2Real) * ni);
        in[0] += 0.01 * (double)(k % 7);
        if (set_real(c, ivr, ni, in)) return 1;
        if (read) {
            if (get_real(c, ovr, no, out)) return 1;
            for (i = 0; i < no; i++) check += out[i];
        }
        if (do_step(c, k * h, h, fmi2True) != fmi2OK) return 1;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    if (get_real(c, ovr, no, out)) return 1;
    for (i = 0; i < no; i++) check += out[i];
    printf("%.6f %a\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / n / 1e3,
           check);
    free_inst(c);
    return 0;
}
"""

_BOX = np.array([[x, y, z] for z in (0.0, 3.0) for y in (-3.0, 3.0) for x in (-3.0, 3.0)])
VARIANTS = {"twice (share_correction off)": CodegenOptions(share_correction=False),
            "once (default)": CodegenOptions()}


def _ekf_values(slots: int, anchors: int) -> tuple[dict[str, float], dict[str, float]]:
    """Parameters and inputs of a hovering EKF with every slot measured."""
    tdoa = slots > anchors
    pairs = list(itertools.combinations(range(1, anchors + 1), 2))[:slots] if tdoa else \
        [(j, j) for j in range(1, slots + 1)]
    params = {"uwb.mode": 1.0 if tdoa else 0.0, "uwb.std": 0.15 if tdoa else 0.25}
    for i, anchor in enumerate(_BOX[:anchors], 1):
        params |= {f"anchor.{i}.{a}": float(v) for a, v in zip("xyz", anchor)}
    inputs = {"imu.acc.x": 0.0, "imu.acc.y": 0.0, "imu.acc.z": 9.81, "imu.gyro.x": 0.0,
              "imu.gyro.y": 0.0, "imu.gyro.z": 0.01}
    for j, (a, b) in enumerate(pairs, 1):
        da, db = np.linalg.norm(_BOX[a - 1]), np.linalg.norm(_BOX[b - 1])
        params |= {f"uwb.a.{j}": float(a), f"uwb.b.{j}": float(b)}
        inputs |= {f"uwb.z.{j}": float(db - da if tdoa else da) + 0.01, f"uwb.ok.{j}": 1.0}
    return params, inputs


def _cases() -> list[tuple[object, dict[str, float], dict[str, float]]]:
    kalman_inputs = {"imu.acc.x": 0.0, "imu.acc.y": 0.0, "imu.acc.z": 9.81, "q.w": 1.0,
                     "fix.x": 0.01, "fix.y": -0.01, "fix.z": 0.02, "fix.valid": 1.0}
    return [(imu_kalman_model(), {}, kalman_inputs),
            (cf_ekf_model(slots=8, anchors=8), *_ekf_values(8, 8)),
            (cf_ekf_model(slots=28, anchors=8), *_ekf_values(28, 8))]


def _config(folder: Path, unzip: Path, params: dict[str, float], inputs: dict[str, float]) -> Path:
    md = read_model_description(str(unzip / "modelDescription.xml"))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    lines = [f"P {vr[n]} {v!r}" for n, v in params.items()]
    lines += [f"I {vr[n]} {v!r}" for n, v in inputs.items()]
    lines += [f"O {v.valueReference}" for v in md.modelVariables if v.causality == "output"]
    path = folder / "config.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    print(f"CPUs {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}; h = 10 ms, "
          f"{args.steps} steps x {args.rounds} rounds (minimum kept)")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        driver = root / "driver"
        (root / "driver.c").write_text(_DRIVER)
        subprocess.run(["gcc", "-O2", f"-I{fmi_header_dir()}", str(root / "driver.c"), "-o",
                        str(driver), "-ldl"], check=True)
        for model, params, inputs in _cases():
            runs = {}
            for name, options in VARIANTS.items():
                folder = root / model.name / name.split()[0]
                built = build_fmu(model, folder, codegen=options, cache=False)
                unzip = extract_fmu(built.path, folder / "x")
                md = read_model_description(str(unzip / "modelDescription.xml"))
                so = next((unzip / "binaries").glob("*/*.so"))
                runs[name] = (so, md.guid, _config(folder, unzip, params, inputs))
            for read in (1, 0):
                best = {name: (float("inf"), "") for name in VARIANTS}
                for _ in range(args.rounds):
                    for name, (so, guid, config) in runs.items():
                        out = subprocess.run([str(driver), str(so), guid, "0.01", str(args.steps),
                                              str(read), str(config)], check=True,
                                             capture_output=True, text=True).stdout.split()
                        best[name] = (min(best[name][0], float(out[0])), out[1])
                (off, off_sum), (on, on_sum) = best.values()
                print(f"{model.name:14s} {'read' if read else 'step only':9s}: twice "
                      f"{off:8.2f} us/step, once {on:8.2f} us/step, ratio {on / off:.3f}; bits "
                      f"{'same' if on_sum == off_sum else 'DIFFER'}")


if __name__ == "__main__":
    main()
