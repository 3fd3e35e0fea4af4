"""Instruction and cache-miss counts of the bare doStep loop per N, under callgrind.

Repeatable on a loaded machine (valgrind simulates the machine: the counts do not depend on
what else runs), so they are the primary figures of ``cosim_scaling.py``; wall times are
the secondary ones.  A C driver (compiled here, ``dlopen`` of the two FMUs' libraries)
instantiates N agents (controller then plant, the master's stepping order) through a
counting ``calloc``, takes one warm-up communication step and then ``steps`` steps of
``fmi2DoStep`` on every instance (inputs at their start values, as ``raw`` holds one
exchange's); callgrind counts only inside ``fmi2DoStep`` (``--toggle-collect``).  Two runs
(1 and 1 + ``steps`` measured steps) are differenced, so set-up and one-time work (the
controller's first discretisation) drop out: what is left is the cost of ``steps``
agent-steps per agent.

Cache model (``--cache-sim=yes``): D1 = this machine's L1d (48 KiB, 12-way), LL = one core's
L2 (1 MiB, 16-way), 64-byte lines.  A D1 miss per agent-step is a cache line of instance
memory (the work arrays on the stack stay in L1), so ``D1 miss/agent-step`` is the hot
footprint in lines; ``LL miss`` counts those that also miss the L2 (then served by the
shared L3 or memory: the cost that grows with N on real hardware).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

from niswarm.fmus import extract_fmu

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _fmi2_driver import SETUP, compile_driver  # noqa: E402 - the benchmarks folder is no package

__all__ = ["CountFigures", "callgrind_available", "count_size", "format_count_table"]

D1 = "49152,12,64"
LL = "1048576,16,64"

_DRIVER = SETUP + r"""
static size_t n_bytes;
#ifdef NSW_ARENA /* the master's instance arena (orchestrator/master/c/niswarm_arena.c) */
#include "niswarm_arena.c"
static niswarm_arena *arena;
static void *count_calloc(size_t n, size_t s) { n_bytes += n * s; return niswarm_arena_calloc(n, s); }
#define FREE niswarm_arena_free
#define OPEN niswarm_arena_begin(arena)
#define CLOSE niswarm_arena_end()
#else
static void *count_calloc(size_t n, size_t s) { n_bytes += n * s; return calloc(n, s); }
#define FREE free
#define OPEN
#define CLOSE
#endif
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) { (void)e; (void)s; (void)c; fprintf(stderr, "%s: %s\n", n, m); }
typedef struct { Setup s; fmi2DoStepTYPE *step; const char *guid; } Fmu;
static int load(Fmu *f, const char *so, const char *guid) {
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 1; }
    f->s = setup_of(lib);
    f->step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    f->guid = guid;
    return 0;
}
/* <plant so> <guid> <controller so> <guid> <n> <steps> <h>: prints bytes per agent */
int main(int argc, char **argv) {
    fmi2CallbackFunctions cb = {logger, count_calloc, FREE, NULL, NULL};
#ifdef NSW_ARENA
    arena = niswarm_arena_new((size_t)8 << 20, 1);
#endif
    Fmu p, c;
    if (argc != 8 || load(&p, argv[1], argv[2]) || load(&c, argv[3], argv[4])) return 2;
    long n = atol(argv[5]), steps = atol(argv[6]);
    double h = atof(argv[7]);
    fmi2Component *inst = calloc(2 * (size_t)n, sizeof *inst);
    char name[64];
    for (long i = 0; i < n; i++) {
        snprintf(name, sizeof name, "cf%ld.controller", i + 1);
        OPEN;
        inst[2 * i] = make(&c.s, c.guid, name, &cb);
        CLOSE;
        if (!inst[2 * i]) return 1;
        snprintf(name, sizeof name, "cf%ld.plant", i + 1);
        OPEN;
        inst[2 * i + 1] = make(&p.s, p.guid, name, &cb);
        CLOSE;
        if (!inst[2 * i + 1]) return 1;
    }
    for (long k = 0; k < 1 + steps; k++)
        for (long i = 0; i < n; i++)
            if (c.step(inst[2 * i], k * h, h, fmi2True) || p.step(inst[2 * i + 1], k * h, h, fmi2True))
                return 1;
    printf("%.1f\n", (double)n_bytes / (double)n);
    return 0;
}
"""


@dataclass(frozen=True, slots=True)
class CountFigures:
    """Callgrind counts per agent-step (a controller and a plant doStep) for one N."""

    n: int
    bytes_per_agent: float  # allocated through the callbacks
    instructions: float
    d1_misses: float
    ll_misses: float


def callgrind_available() -> bool:
    """Whether valgrind and a C compiler are on PATH."""
    return shutil.which("valgrind") is not None and shutil.which("gcc") is not None


ARENA_SOURCES = Path(__file__).resolve().parents[1] / "orchestrator" / "master" / "c"


def _compile(work: Path, include: Path, arena: bool = False) -> Path:
    """The driver; ``arena``: instances from the master's instance arena (huge pages asked),
    each ``fmi2Instantiate`` inside its window, as ``master/_arena.py`` does."""
    extra = ["-DNSW_ARENA", f"-I{ARENA_SOURCES}"] if arena else []
    return compile_driver(_DRIVER, work / "counts.c", work / ("counts-arena" if arena else "counts"),
                          include=include, flags=extra)


def _summary(out: Path) -> dict[str, int]:
    text = out.read_text()
    events = re.search(r"^events: (.*)$", text, re.M).group(1).split()
    values = re.search(r"^summary: (.*)$", text, re.M).group(1).split()
    counts = dict.fromkeys(events, 0)  # callgrind leaves trailing zero counts out
    counts.update(zip(events, map(int, values)))
    return counts


def _callgrind(exe: Path, args: list[str], out: Path) -> tuple[dict[str, int], float]:
    proc = subprocess.run(
        ["nice", "-n", "10", "valgrind", "--tool=callgrind", "--cache-sim=yes", f"--D1={D1}",
         f"--LL={LL}", "--toggle-collect=fmi2DoStep", f"--callgrind-out-file={out}",
         str(exe), *args], capture_output=True, text=True, check=True)
    return _summary(out), float(proc.stdout.split()[-1])


@dataclass(frozen=True, slots=True)
class _Lib:
    so: Path
    guid: str


def _lib(fmu: Path, work: Path) -> _Lib:
    unzip = extract_fmu(fmu, work / fmu.stem)
    md = read_model_description(str(unzip))
    return _Lib(unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so", md.guid)


def count_size(n: int, *, plant_fmu: Path, controller_fmu: Path, include: Path,
               steps: int = 2, h: float = 0.01, arena: bool = False) -> CountFigures:
    """Callgrind counts per agent-step of ``n`` agents (the two runs' difference / (n steps));
    ``arena``: the instances from the master's instance arena instead of calloc."""
    with tempfile.TemporaryDirectory(prefix="niswarm-counts-") as tmp:
        work = Path(tmp)
        exe = _compile(work, include, arena)
        plant, ctrl = _lib(plant_fmu, work), _lib(controller_fmu, work)
        base = [str(plant.so), plant.guid, str(ctrl.so), ctrl.guid, str(n)]
        a, bytes_per_agent = _callgrind(exe, [*base, "1", repr(h)], work / "a.out")
        b, _ = _callgrind(exe, [*base, str(1 + steps), repr(h)], work / "b.out")
    per = float(n * steps)
    return CountFigures(n, bytes_per_agent, (b["Ir"] - a["Ir"]) / per,
                        (b["D1mr"] + b["D1mw"] - a["D1mr"] - a["D1mw"]) / per,
                        (b["DLmr"] + b["DLmw"] - a["DLmr"] - a["DLmw"]) / per)


def format_count_table(rows: list[CountFigures]) -> str:
    """One line per N, and the growth of the instructions per agent-step."""
    head = ("N", "bytes/agent", "instructions/agent-step", "D1 miss/agent-step",
            "LL(1 MiB) miss/agent-step", "hot KiB (D1 miss x 64 x N)")
    body = [(str(r.n), f"{r.bytes_per_agent:.0f}", f"{r.instructions:,.0f}", f"{r.d1_misses:.2f}",
             f"{r.ll_misses:.2f}", f"{r.d1_misses * 64 * r.n / 1024:,.0f}") for r in rows]
    cells = [head, *body]
    widths = [max(len(c[i]) for c in cells) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(line, widths)) for line in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
