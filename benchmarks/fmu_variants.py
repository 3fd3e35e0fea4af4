"""Quadcopter FMU speed per build variant, and the per-instance memory cost against N.

Run ``python benchmarks/fmu_variants.py`` (a few minutes), ``--quick`` (fewer steps and
rounds) or ``--baseline-dir DIR`` (a folder with a ``quadcopter.fmu`` and a
``sni_controller.fmu`` built by another version of niswarm: "before" rows measured in the
same invocation).

Two tables, both timed by a small C driver (compiled here, ``dlopen`` of the FMU's
library, no Python in the timed loop), every variant run in turn within each round
(``--rounds``; the minimum over rounds is kept, so load from other jobs on a shared
machine hits every variant alike):

1. **Build variants** — one quadcopter instance, ``fmi2SetReal`` of a varying command,
   ``fmi2DoStep`` of 10 ms (10 RK4 sub-steps of 1 ms), ``fmi2GetReal`` of the position;
   ``ns/sub-step`` = time per doStep / 10.  Variants: every
   :class:`~niswarm.fmus.CodegenOptions` alone and together (compiled with the default
   :data:`~niswarm.fmus.CFLAGS`), then the default sources with portable extra compiler
   flags (no ``-march``, no ``-ffast-math``).  ``ratio`` = ns/sub-step / that of the
   reference row (``--baseline-dir``'s FMU if given, else every option off).  ``bits``:
   a hash of every output at every step equals the reference's (``same``) or not.
2. **Instances against N** — N agents, each a quadcopter and an SNI controller instance
   in a closed loop (``xi`` = the plant's own position: the like-for-like system of
   ``cosim_scaling.py``), one ``fmi2SetReal``/``fmi2GetReal`` per port block and one
   ``fmi2DoStep`` per instance per step.  ``ns/agent-step`` per N, its ratio to the
   smallest N (1.00 = flat: the cost does not grow with the working set), and the bytes and
   allocations each agent's two instances take (counted through the memory callbacks).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

from niswarm.fmus import CFLAGS, CodegenOptions, build_fmu, default_requests, extract_fmu, fmi_header_dir
from niswarm.models import quadcopter_model

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _fmi2_driver import SETUP, compile_driver  # noqa: E402 - the benchmarks folder is no package

__all__ = ["Variant", "main"]

SUB_STEPS = 10  # 10 ms communication step / 1 ms RK4 step
COMM_STEP = 0.01
CODEGEN_VARIANTS = {
    "every option off": CodegenOptions(cse=False, hoist_invariants=False, inline_min_max=False,
                                       share_correction=False),
    "cse": CodegenOptions(cse=True, hoist_invariants=False, inline_min_max=False),
    "hoist_invariants": CodegenOptions(cse=False, hoist_invariants=True, inline_min_max=False),
    "inline_min_max": CodegenOptions(cse=False, hoist_invariants=False, inline_min_max=True),
    "all (default)": CodegenOptions(),
}
FLAG_VARIANTS = {  # on the default sources; CFLAGS' -O2 is replaced where another -O is given
    "-O3": ("-O3",),
    "-fno-math-errno": ("-fno-math-errno",),
    "-fno-math-errno -fno-trapping-math": ("-fno-math-errno", "-fno-trapping-math"),
    "-fno-unroll-loops (the default before session 6)": ("-fno-unroll-loops",),
    "-O3 -fno-semantic-interposition": ("-O3", "-fno-semantic-interposition"),
}

_DRIVER = SETUP + r"""
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

static long n_alloc;
static size_t n_bytes;
static void *count_calloc(size_t n, size_t size) { n_alloc++; n_bytes += n * size; return calloc(n, size); }
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) { (void)e; (void)c; (void)s; fprintf(stderr, "%s: %s\n", n, m); }
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
static uint64_t mix(uint64_t h, const double *v, int n) {  /* FNV-1a over the bytes */
    const unsigned char *b = (const unsigned char *)v;
    for (size_t i = 0; i < sizeof(double) * (size_t)n; i++) h = (h ^ b[i]) * 1099511628211ULL;
    return h;
}

typedef struct {
    Setup s;
    fmi2SetRealTYPE *set; fmi2GetRealTYPE *get; fmi2DoStepTYPE *step; fmi2FreeInstanceTYPE *free;
    const char *guid; fmi2ValueReference in[3], out[3];
} Fmu;

static int load(Fmu *f, const char *so, const char *guid, const char *in0, const char *out0) {
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 1; }
    f->s = setup_of(lib);
    f->set = (fmi2SetRealTYPE *)dlsym(lib, "fmi2SetReal");
    f->get = (fmi2GetRealTYPE *)dlsym(lib, "fmi2GetReal");
    f->step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    f->free = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
    f->guid = guid;
    for (int i = 0; i < 3; i++) {
        f->in[i] = (fmi2ValueReference)(atoi(in0) + i);
        f->out[i] = (fmi2ValueReference)(atoi(out0) + i);
    }
    return 0;
}

/* single <so> <guid> <in_vr> <out_vr> <steps> <h>: ns per (set, doStep, get), output hash
 * loop|loop2 <plant so guid in out> <ctrl so guid in out> <n> <steps> <h>: ns per agent-step,
 *   bytes and allocations per agent, output hash.  loop: each agent's calls of a step one
 *   after the other (each instance touched once per step); loop2: the master's order, two
 *   passes over the agents per step (doSteps and position reads, then xi, u), so each
 *   instance is touched twice per step. */
int main(int argc, char **argv) {
    fmi2CallbackFunctions cb = {logger, count_calloc, free, NULL, NULL};
    uint64_t hash = 1469598103934665603ULL;
    int single = argc == 8 && strcmp(argv[1], "single") == 0;
    int two = argc == 13 && strcmp(argv[1], "loop2") == 0;
    if (!single && !two && !(argc == 13 && strcmp(argv[1], "loop") == 0)) {
        fprintf(stderr, "bad arguments\n");
        return 2;
    }
    Fmu plant, ctrl;
    if (load(&plant, argv[2], argv[3], argv[4], argv[5])) return 1;
    if (!single && load(&ctrl, argv[6], argv[7], argv[8], argv[9])) return 1;
    long n = single ? 1 : atol(argv[10]), steps = atol(argv[single ? 6 : 11]);
    double h = atof(argv[single ? 7 : 12]);
    fmi2Component *p = calloc((size_t)n, sizeof *p), *c = calloc((size_t)n, sizeof *c);
    double *y = calloc((size_t)n * 3, sizeof *y);
    char name[64];
    for (long i = 0; i < n; i++) {
        snprintf(name, sizeof name, "cf%ld.plant", i + 1);
        if (!(p[i] = make(&plant.s, plant.guid, name, &cb))) return 1;
        if (!single) {
            snprintf(name, sizeof name, "cf%ld.controller", i + 1);
            if (!(c[i] = make(&ctrl.s, ctrl.guid, name, &cb))) return 1;
        }
    }
    long warm = steps / 10 + 1;
    double t0 = 0.0;
    for (long k = 0; k < warm + steps; k++) {
        if (k == warm) t0 = now();
        if (two) {  /* the same calls per instance in the same order, agents in two passes */
            for (long i = 0; i < n; i++) {
                double u[3];
                if (ctrl.set(c[i], ctrl.in, 3, y + 3 * i) || ctrl.get(c[i], ctrl.out, 3, u) ||
                    plant.set(p[i], plant.in, 3, u)) return 1;
            }
            for (long i = 0; i < n; i++) {
                double *yi = y + 3 * i;
                if (plant.step(p[i], k * h, h, fmi2True) || ctrl.step(c[i], k * h, h, fmi2True) ||
                    plant.get(p[i], plant.out, 3, yi)) return 1;
                hash = mix(hash, yi, 3);
            }
            continue;
        }
        for (long i = 0; i < n; i++) {
            double u[3] = {2.0 * sin(0.05 * k + i), 1.5 * cos(0.03 * k + 2 * i), 0.5 * sin(0.02 * k)};
            double *yi = y + 3 * i;
            if (!single) {  /* xi = own position: the controller's command drives the plant */
                if (ctrl.set(c[i], ctrl.in, 3, yi) || ctrl.get(c[i], ctrl.out, 3, u)) return 1;
            }
            if (plant.set(p[i], plant.in, 3, u) || plant.step(p[i], k * h, h, fmi2True)) return 1;
            if (!single && ctrl.step(c[i], k * h, h, fmi2True)) return 1;
            if (plant.get(p[i], plant.out, 3, yi)) return 1;
            hash = mix(hash, yi, 3);
        }
    }
    double t = now() - t0;
    printf("%.3f %.1f %.2f %016llx\n", t / (double)(steps * n) * 1e9, (double)n_bytes / (double)n,
           (double)n_alloc / (double)n, (unsigned long long)hash);
    for (long i = 0; i < n; i++) { plant.free(p[i]); if (!single) ctrl.free(c[i]); }
    return 0;
}
"""


@dataclass(frozen=True, slots=True)
class Variant:
    """One compiled quadcopter library: ``label``, ``so`` path, GUID and port references."""

    label: str
    so: Path
    guid: str
    in_vr: int
    out_vr: int


def _compile_driver(work: Path) -> Path:
    return compile_driver(_DRIVER, work / "driver.c", work / "driver", include=fmi_header_dir(),
                          libs=("-ldl", "-lm"))


def _ports(unzip: Path, inputs: str, outputs: str) -> tuple[str, int, int, str]:
    md = read_model_description(str(unzip))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return md.guid, vr[f"{inputs}.x"], vr[f"{outputs}.x"], md.coSimulation.modelIdentifier


def _compile_fmu(unzip: Path, flags: Sequence[str], out: Path) -> Path:
    """The FMU's ``sources/`` compiled with the default CFLAGS plus ``flags``."""
    base = [f for f in CFLAGS if not (f.startswith("-O") and any(x.startswith("-O") for x in flags))]
    srcs = sorted(str(p) for p in (unzip / "sources").glob("*.c"))
    subprocess.run(["gcc", *base, *flags, f"-I{unzip / 'sources'}", f"-I{fmi_header_dir()}", *srcs,
                    "-o", str(out), "-lm"], check=True)
    return out


def _variant(label: str, fmu: Path, work: Path, flags: Sequence[str] = ()) -> Variant:
    slug = "".join(ch if ch.isalnum() else "_" for ch in label)
    unzip = extract_fmu(fmu, work / slug)
    guid, in_vr, out_vr, ident = _ports(unzip, "a_cmd", "pos")
    so = (_compile_fmu(unzip, flags, work / f"{slug}.so") if flags
          else unzip / "binaries" / "linux64" / f"{ident}.so")
    return Variant(label, so, guid, in_vr, out_vr)


def _run(driver: Path, args: Sequence[str]) -> tuple[float, float, float, str]:
    out = subprocess.run(["nice", "-n", "10", str(driver), *args], capture_output=True, text=True,
                         check=True).stdout.split()
    return float(out[0]), float(out[1]), float(out[2]), out[3]


def _single(driver: Path, v: Variant, steps: int) -> tuple[float, float, float, str]:
    return _run(driver, ["single", str(v.so), v.guid, str(v.in_vr), str(v.out_vr), str(steps),
                         repr(COMM_STEP)])


def _loop(driver: Path, plant: Variant, ctrl: Variant, n: int,
          agent_steps: int, mode: str = "loop") -> tuple[float, float, float, str]:
    steps = max(20, agent_steps // n)
    return _run(driver, [mode, str(plant.so), plant.guid, str(plant.in_vr), str(plant.out_vr),
                         str(ctrl.so), ctrl.guid, str(ctrl.in_vr), str(ctrl.out_vr), str(n),
                         str(steps), repr(COMM_STEP)])


def _controller_variant(label: str, fmu: Path, work: Path) -> Variant:
    unzip = extract_fmu(fmu, work / f"ctrl_{label}")
    guid, in_vr, out_vr, ident = _ports(unzip, "xi", "u")
    return Variant(label, unzip / "binaries" / "linux64" / f"{ident}.so", guid, in_vr, out_vr)


def _build_variants(work: Path, baseline: Path | None) -> list[Variant]:
    model = quadcopter_model()
    variants = []
    if baseline is not None:
        variants.append(_variant("baseline (--baseline-dir)", baseline / "quadcopter.fmu", work))
    fmus = {label: build_fmu(model, work / "fmus" / str(i), codegen=opts, cache=False).path
            for i, (label, opts) in enumerate(CODEGEN_VARIANTS.items())}
    variants += [_variant(label, path, work) for label, path in fmus.items()]
    default = fmus["all (default)"]
    variants += [_variant(f"all + {label}", default, work, flags)
                 for label, flags in FLAG_VARIANTS.items()]
    return variants


def _machine() -> str:
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{len(os.sched_getaffinity(0))} CPU(s) available, load average {load}"


def _variant_table(driver: Path, variants: list[Variant], *, rounds: int, steps: int) -> str:
    best: dict[str, float] = {}
    hashes: dict[str, str] = {}
    for _ in range(rounds):
        for v in variants:
            ns, _, _, digest = _single(driver, v, steps)
            best[v.label] = min(best.get(v.label, math.inf), ns)
            hashes[v.label] = digest
    ref = variants[0].label
    width = max(len(v.label) for v in variants)
    lines = [f"{'variant':<{width}}  {'ns/doStep':>10}  {'ns/sub-step':>11}  {'ratio':>6}  bits",
             "-" * (width + 42)]
    for v in variants:
        ns = best[v.label]
        same = "same" if hashes[v.label] == hashes[ref] else "DIFFERENT"
        lines.append(f"{v.label:<{width}}  {ns:>10.0f}  {ns / SUB_STEPS:>11.1f}  "
                     f"{ns / best[ref]:>6.3f}  {same}")
    return "\n".join(lines) + f"\n(ratio and bits against '{ref}')"


def _size_table(driver: Path, pairs: dict[str, tuple[Variant, Variant]], sizes: Sequence[int], *,
                rounds: int, agent_steps: int) -> str:
    best: dict[tuple[str, int], float] = {}
    mem: dict[str, tuple[float, float]] = {}
    hashes: dict[int, set[str]] = {}
    current = pairs["current"]
    for _ in range(rounds):
        for n in sizes:
            for label, (plant, ctrl) in pairs.items():
                ns, nbytes, nalloc, digest = _loop(driver, plant, ctrl, n, agent_steps)
                best[label, n] = min(best.get((label, n), math.inf), ns)
                mem[label] = (nbytes, nalloc)
                hashes.setdefault(n, set()).add(digest)
            ns, _, _, digest = _loop(driver, *current, n, agent_steps, mode="loop2")
            best["two passes", n] = min(best.get(("two passes", n), math.inf), ns)
            hashes[n].add(digest)
    lines = [f"{'FMUs':<10}  {'bytes/agent':>11}  {'allocs/agent':>12}  " +
             "  ".join(f"{f'N={n}':>9}" for n in sizes), "-" * (40 + 11 * len(sizes))]
    for label in pairs:
        nbytes, nalloc = mem[label]
        per = [best[label, n] for n in sizes]
        lines.append(f"{label:<10}  {nbytes:>11.0f}  {nalloc:>12.1f}  " +
                     "  ".join(f"{x:>9.0f}" for x in per) + "   ns/agent-step")
        lines.append(f"{'':<10}  {'':>11}  {'':>12}  " +
                     "  ".join(f"{x / per[0]:>9.3f}" for x in per) + f"   / N={sizes[0]}")
    if len(pairs) == 2:
        a, b = list(pairs)
        lines.append(f"{b} / {a}:" + "".join(f"  N={n}: {best[b, n] / best[a, n]:.3f}" for n in sizes))
    same = all(len(h) == 1 for h in hashes.values())
    lines.append(f"bits: every output of every step {'the same' if same else 'DIFFERENT'} "
                 f"for {', '.join(pairs)} and current in two passes")
    lines.append("current in the master's order (two passes over the agents per step, each "
                 "instance touched twice) / one pass:" + "".join(
                     f"  N={n}: {best['two passes', n] / best['current', n]:.3f}" for n in sizes))
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer steps, rounds and sizes")
    p.add_argument("--rounds", type=int, help="rounds over every variant; the minimum is kept")
    p.add_argument("--sizes", type=int, nargs="+", help="agent counts of the second table "
                   "(default 16 256 1024 2048 4096 8192)")
    p.add_argument("--baseline-dir", type=Path,
                   help="folder with quadcopter.fmu and sni_controller.fmu of another build")
    p.add_argument("--no-sizes", action="store_true", help="only the build-variant table")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    rounds = args.rounds or (2 if args.quick else 5)
    steps = 2000 if args.quick else 10000
    sizes = args.sizes or ((16, 1024, 4096) if args.quick else (16, 256, 1024, 2048, 4096, 8192))
    agent_steps = 40_000 if args.quick else 200_000
    print(f"fmu_variants: {_machine()}; python {sys.version.split()[0]}", flush=True)
    with tempfile.TemporaryDirectory(prefix="niswarm-fmu-variants-") as tmp:
        work = Path(tmp)
        driver = _compile_driver(work)
        variants = _build_variants(work, args.baseline_dir)
        print(f"\n1. one quadcopter instance, doStep of {COMM_STEP * 1e3:g} ms = {SUB_STEPS} RK4 "
              f"sub-steps; min over {rounds} rounds of {steps} steps", flush=True)
        print(_variant_table(driver, variants, rounds=rounds, steps=steps), flush=True)
        if args.no_sizes:
            return 0
        ctrl_fmu = build_fmu(next(r.model for r in default_requests()
                                  if r.model.name == "sni_controller"), work / "ctrl").path
        pairs = {"current": (next(v for v in variants if v.label == "all (default)"),
                             _controller_variant("current", ctrl_fmu, work))}
        if args.baseline_dir is not None:
            pairs = {"baseline": (variants[0], _controller_variant(
                "baseline", args.baseline_dir / "sni_controller.fmu", work)), **pairs}
        print(f"\n2. N agents (quadcopter + SNI controller each, xi = own position), "
              f"{agent_steps} agent-steps per run; min over {rounds} rounds", flush=True)
        print(_size_table(driver, pairs, sizes, rounds=rounds, agent_steps=agent_steps))
    print(f"\nmachine after: {_machine()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
