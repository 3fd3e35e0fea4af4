"""Per-step cost of the estimator FMUs with the correction evaluated once or twice per step.

The estimator FMUs (``imu_kalman``, the Crazyflie EKF ``cf_ekf_m<M>_a<N>``) are discrete
models whose outputs (the corrected estimate at t_k, direct feedthrough of the
measurements) and update (the correction again, then the prediction) share the measurement
correction.  ``CodegenOptions.share_correction`` (the default) evaluates it once per step:
``correct(x, u, p) -> c`` with the outputs, kept for the ``fmi2DoStep``.  This builds each
FMU with the option on and off (``cache=False``) in a temporary folder and times, in a
small C driver (``dlopen``, no Python in the timed loop), the master's pattern per step:
``fmi2SetReal`` of every input, ``fmi2GetReal`` of every output, ``fmi2DoStep`` of 10 ms
("read"), and without the read ("step only").  Both variants run in one driver process, in
turn by chunks of 50 steps (so load from other jobs hits both alike), timed by the thread's
CPU clock (``CLOCK_THREAD_CPUTIME_ID``: time preempted by other jobs is not counted),
``--rounds`` times (the minimum over rounds is kept).
Printed: µs per step, the ratio on / off, and whether a checksum of every output at every
step (and of the final state's outputs in "step only") is bit-identical.

Inputs: the EKF hovers at the origin of a 6 x 6 x 3 m box of 8 anchors, every slot
measured every step (TWR ranges for M = 8, TDoA differences for M = 28), the IMU reading
gravity with a small varying x component; ``imu_kalman`` gets a fix every step.  Usage:

    python benchmarks/estimator_step.py [--steps 10000] [--rounds 5]
"""

from __future__ import annotations

import argparse
import itertools
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from niswarm.fmus import CodegenOptions, build_fmu, extract_fmu, fmi_header_dir
from niswarm.models import cf_ekf_model, imu_kalman_model

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _fmi2_driver import SETUP, compile_driver  # noqa: E402 - the benchmarks folder is no package

_DRIVER = SETUP + r"""
#include <string.h>
#include <time.h>

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) { (void)e; (void)c; fprintf(stderr, "%s [%d] %s\n", n, s, m); }

typedef struct {
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2Component c;
    int np, ni, no;
    fmi2ValueReference pvr[4096], ivr[1024], ovr[1024];
    fmi2Real pval[4096], ival[1024], in[1024], out[1024];
    double check, ns;
    long k;
} Fmu;

static int open_fmu(Fmu *f, const char *so, const char *guid, const char *config) {
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    char kind;
    unsigned int vr;
    double value;
    FILE *cf = fopen(config, "r");
    if (!lib || !cf) { fprintf(stderr, "cannot open %s / %s\n", so, config); return 1; }
    Setup s = setup_of(lib);
    f->set_real = (fmi2SetRealTYPE *)dlsym(lib, "fmi2SetReal");
    f->get_real = (fmi2GetRealTYPE *)dlsym(lib, "fmi2GetReal");
    f->do_step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    while (fscanf(cf, " %c %u", &kind, &vr) == 2) {
        if (kind == 'O') { f->ovr[f->no++] = vr; continue; }
        if (fscanf(cf, "%lf", &value) != 1) return 2;
        if (kind == 'P') { f->pvr[f->np] = vr; f->pval[f->np++] = value; }
        else { f->ivr[f->ni] = vr; f->ival[f->ni++] = value; }
    }
    fclose(cf);
    f->c = s.inst("bench", fmi2CoSimulation, guid, "", &cb, fmi2False, fmi2False);
    if (!f->c || s.setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0)) return 1;
    if (f->np && f->set_real(f->c, f->pvr, f->np, f->pval)) return 1;
    return s.enter(f->c) || s.leave(f->c);
}

/* n steps of the master's pattern: set every input, read every output (read), step. */
static int steps(Fmu *f, long n, int read, double h) {
    int i;
    for (long j = 0; j < n; j++, f->k++) {
        memcpy(f->in, f->ival, sizeof(fmi2Real) * f->ni);
        f->in[0] += 0.01 * (double)(f->k % 7);
        if (f->set_real(f->c, f->ivr, f->ni, f->in)) return 1;
        if (read) {
            if (f->get_real(f->c, f->ovr, f->no, f->out)) return 1;
            for (i = 0; i < f->no; i++) f->check += f->out[i];
        }
        if (f->do_step(f->c, f->k * h, h, fmi2True) != fmi2OK) return 1;
    }
    return 0;
}

/* argv: steps chunk read, then per FMU: so guid config.  The FMUs step in turn, `chunk`
 * steps each, so load from other jobs hits every one alike; printed per FMU: us per step
 * (after a warm-up tenth) and a checksum (hex) of every output read and the final ones. */
int main(int argc, char **argv) {
    long n = atol(argv[1]), chunk = atol(argv[2]);
    int read = atoi(argv[3]), nf = (argc - 4) / 3, v, i;
    static Fmu fmus[8];
    struct timespec t0, t1;
    if (argc < 7 || (argc - 4) % 3 || nf > 8) { fprintf(stderr, "bad arguments\n"); return 2; }
    for (v = 0; v < nf; v++)
        if (open_fmu(&fmus[v], argv[4 + 3 * v], argv[5 + 3 * v], argv[6 + 3 * v])) return 1;
    for (v = 0; v < nf; v++)
        if (steps(&fmus[v], n / 10, read, 0.01)) return 1;
    for (long done = 0; done < n; done += chunk)
        for (v = 0; v < nf; v++) {
            clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t0);
            if (steps(&fmus[v], chunk, read, 0.01)) return 1;
            clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t1);
            fmus[v].ns += (t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec);
        }
    for (v = 0; v < nf; v++) {
        Fmu *f = &fmus[v];
        if (f->get_real(f->c, f->ovr, f->no, f->out)) return 1;
        for (i = 0; i < f->no; i++) f->check += f->out[i];
        printf("%.6f %a\n", f->ns / (double)((n + chunk - 1) / chunk * chunk) / 1e3, f->check);
    }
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
    parser.add_argument("--steps", type=int, default=10000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    print(f"CPUs {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}; h = 10 ms, "
          f"{args.steps} steps x {args.rounds} rounds (minimum kept)")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        driver = compile_driver(_DRIVER, root / "driver.c", root / "driver", include=fmi_header_dir())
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
                best = {name: float("inf") for name in VARIANTS}
                sums: dict[str, str] = {}
                for _ in range(args.rounds):
                    cmd = [str(driver), str(args.steps), "50", str(read)]
                    for so, guid, config in runs.values():
                        cmd += [str(so), guid, str(config)]
                    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
                    for name, line in zip(VARIANTS, out.stdout.splitlines()):
                        us, sums[name] = line.split()
                        best[name] = min(best[name], float(us))
                off, on = best.values()
                same = len(set(sums.values())) == 1
                print(f"{model.name:14s} {'read' if read else 'step only':9s}: twice "
                      f"{off:8.2f} us/step, once {on:8.2f} us/step, ratio {on / off:.3f}; bits "
                      f"{'same' if same else 'DIFFER'}")

if __name__ == "__main__":
    main()
